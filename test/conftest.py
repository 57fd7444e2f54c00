import os

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def paper():
    from fivebar_dynamics.params import RobotParams
    return RobotParams()


@pytest.fixture(scope="session")
def plans(paper):
    from fivebar_planner.plan import build_plan, case_spec
    return {c: build_plan(case_spec(c), paper) for c in ("A1", "A2", "B", "C", "D")}


def _run_case(*extra, case="D"):
    """The JSON summary of `fivebar run --case CASE --digest` (lockstep) with extra options."""
    import json

    from rosutil import fivebar
    r = fivebar("run", "--case", case, "--json", "--digest", *extra)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


# Case D through the node suite (lockstep, three processes unless said), each run once per
# session for every test that checks a fact of it.
@pytest.fixture(scope="session")
def case_d_recording(tmp_path_factory):
    """(path, summary) of a recorded run: the summary and the digest come from the file."""
    path = tmp_path_factory.mktemp("case_d") / "case_D.mcap"
    return path, _run_case("--record", str(path))


@pytest.fixture(scope="session")
def case_d_live():
    """The summary of an unrecorded run: the digest from the run's own observer."""
    return _run_case()


@pytest.fixture(scope="session")
def alone_digests(case_d_recording):
    """{case: (joint-state digest, count)} of lockstep runs alone: D (recorded) and B."""
    b = _run_case(case="B")
    d = case_d_recording[1]
    return {"D": (d["joint_states_digest"], d["joint_states_count"]),
            "B": (b["joint_states_digest"], b["joint_states_count"])}


@pytest.fixture(scope="session")
def case_d_composed():
    """The summary of a run of the three nodes in one process."""
    return _run_case("--composed")


@pytest.fixture
def rng():
    return np.random.default_rng(20100301)


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """Modules with a slow or soak test first, then the others by their number of tests, most
    first (each group in its order otherwise): pytest-xdist hands out modules in this order
    where scripts/test.sh turns its own reordering, by test count alone, off (the node-suite
    phase; the offline lane keeps xdist's, beside the realtime tests), so the longest start at
    once instead of making the phase's tail. Last among the hooks: after -m deselects."""
    def long(item):
        return any(item.get_closest_marker(m) for m in ("slow", "soak"))
    first = {item.module for item in items if long(item)}
    count = {}
    for item in items:
        count[item.module] = count.get(item.module, 0) + 1
    order = {m: k for k, m in enumerate(dict.fromkeys(item.module for item in items))}
    items.sort(key=lambda i: (i.module not in first, -count[i.module] if i.module not in first
                              else 0, order[i.module]))
