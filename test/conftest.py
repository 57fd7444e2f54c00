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


@pytest.fixture
def rng():
    return np.random.default_rng(20100301)
