"""`fivebar run`'s options: the drive host's settings as options (one table:
fivebar_sim.settings), the parameter files and command-line overrides given to the nodes, and
the checks of all of them before anything starts."""
from __future__ import annotations

import os
import re

from fivebar_common.settings import Setting
from fivebar_dynamics.params import ParameterError
from fivebar_sim.settings import SETTINGS as DRIVE_HOST

from ..bringup import live_overrides, observers, parameter_files, plan_parameters
from .common import UsageError


def config_dir():
    """The installed config/ (share/fivebar_bringup/config), else the package source's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        d = os.path.join(get_package_share_directory("fivebar_bringup"), "config")
        if os.path.isfile(os.path.join(d, "suite.yaml")):
            return d
    except Exception:  # noqa: BLE001 - no ament index: fall back to the checkout
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.normpath(os.path.join(here, "..", "..", "config"))


# the drive host's settings that `fivebar run` takes as options (from fivebar_sim.settings)
RUN_SETTING_NAMES = ("mode", "rate", "hold", "torque_limit", "kp", "kd", "kp_link", "kd_link")
RUN_SETTINGS = tuple(s for s in DRIVE_HOST if s.name in RUN_SETTING_NAMES)

# the supervision of `fivebar run` and `fivebar watch` (options of theirs, no node parameter)
SUPERVISION = (
    Setting("timeout", "float", 300.0, "wall-clock limit of the run: past it the run ends with 1",
            unit="s", lo=0.0, lo_open=True),
    Setting("recorder_wait", "float", 60.0,
            "wall time the run waits after the plan for a lagging recorder to take the rest; "
            "past it the recording is reported incomplete (exit 1)", unit="s", lo=0.0),
)

# the live view of `fivebar watch` (fivebar_bringup.live)
LIVE = (
    Setting("foxglove", "int", None, "serve the robot's topics live on this WebSocket port "
            "(Foxglove: open connection, Foxglove WebSocket; 0: a free port; no PORT: 8765), and "
            "the page of the live view on the next port", lo=0, hi=65534, optional=True),
    Setting("foxglove_host", "str", "127.0.0.1", "the address the live view listens on"),
    Setting("live_rate", "float", 50.0, "rate of the derived series /fivebar/live (sim time)",
            unit="Hz", lo=0.0, hi=1000.0, lo_open=True),
)


def option_name(s) -> str:
    return "--" + s.name.replace("_", "-")


def add_setting_option(group, s, **extra):
    """An argparse option for a setting: its type, arity and choices, its doc line, unit and
    range as help (the value is checked by the setting itself); extra: more of argparse's
    keywords (an optional value's nargs and const)."""
    kw = {"help": f"{s.description}" + (f" [{s.unit}]" if s.unit else "")
          + f"; valid: {s.valid_text()}", "dest": s.name}
    if s.choices is not None:
        kw["choices"] = s.choices
    elif s.kind == "floats":
        kw.update(nargs=s.length or "+", type=float,
                  metavar=tuple(f"J{i + 1}" for i in range(s.length)) if s.length else "V")
    elif s.kind in ("float", "int"):
        kw["type"] = float if s.kind == "float" else int
    group.add_argument(option_name(s), **kw, **extra)


def add_supervision_options(ap):
    """The SUPERVISION options, with the table's defaults (the run's own: no parameter file
    gives them)."""
    for s in SUPERVISION:
        add_setting_option(ap, s)
    ap.set_defaults(**{s.name: s.default for s in SUPERVISION})


def _shown(v):
    return " ".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)


def overrides(args, spec, given_plan):
    """{node: {parameter: value}} of what the user gave on the command line (nothing else: the
    parameter files keep their say on the rest)."""
    sets = {"planner_node": {}, "dynamics_node": {}, "joint_sim_node": {}}
    if given_plan:
        for n, v in plan_parameters(spec).items():
            sets[n].update(v)
    from ..parameters import node_settings
    for s in RUN_SETTINGS:
        v = getattr(args, s.name)
        if v is not None:
            for n in sets:
                if s.name in node_settings(n):
                    sets[n][s.name] = list(v) if isinstance(v, tuple) else v
    sim = sets["joint_sim_node"]
    sim["wait_for_subscribers"] = observers(bool(args.record), monitor=not args.record)
    sim["autostart"] = False            # the run drives the managed drives' transitions
    sim.update(live_overrides(getattr(args, "foxglove", None), getattr(args, "live_rate", 0.0)))
    return sets


def node_args(args, cfg, overrides_file):
    ros = ["--ros-args"] + [a for f in parameter_files(cfg) for a in ("--params-file", f)]
    for f in args.params_file:
        if not os.path.isfile(f):
            raise UsageError(f"--params-file {f}: no such file")
        ros += ["--params-file", f]
    return ros + ["--params-file", overrides_file]


def write_overrides(path, sets):
    """The command line's settings as a parameter file whose sections match the nodes in any
    namespace (/**/name), loaded last so that they win."""
    import yaml
    doc = {f"/**/{n}": {"ros__parameters": v} for n, v in sets.items() if v}
    with open(path, "w") as f:
        yaml.safe_dump(doc, f, sort_keys=True)


NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def add_live_options(ap):
    """The LIVE options of `fivebar watch`, with the table's defaults."""
    from ..live_series import DEFAULT_PORT
    for s in LIVE:
        add_setting_option(ap, s, **({"nargs": "?", "const": DEFAULT_PORT, "metavar": "PORT"}
                                     if s.name == "foxglove" else {}))
    ap.set_defaults(**{s.name: s.default for s in LIVE})


def check_supervision(args, table=SUPERVISION):
    """The SUPERVISION options of `run` and `watch` (or another table's), by its ranges."""
    for s in table:
        try:
            setattr(args, s.name, s.check(getattr(args, s.name)))
        except ParameterError:
            raise UsageError(f"{option_name(s)} {_shown(getattr(args, s.name))} is invalid: "
                             f"must be {s.valid_text()}") from None


def check_run_args(args):
    """The run's own options, before anything starts (the nodes check their parameters again)."""
    for s in RUN_SETTINGS:
        v = getattr(args, s.name)
        if v is not None:
            try:
                setattr(args, s.name, s.check(v))
            except ParameterError:
                raise UsageError(f"{option_name(s)} {_shown(v)} is invalid: must be "
                                 f"{s.valid_text()}") from None
    check_supervision(args)
    ns = args.namespace.strip("/")
    if ns and not NAME.fullmatch(ns):
        raise UsageError(f"--namespace {args.namespace!r} is invalid: ROS names are letters, "
                         f"digits and '_' separated by '/', not starting with a digit")
    if args.record:
        from types import SimpleNamespace

        from ..recorder import RecorderError, check_output
        try:
            check_output(SimpleNamespace(output=args.record, bag_dir=None,
                                         overwrite=args.overwrite))
        except RecorderError as e:
            raise UsageError(f"--record: {e}") from None
    from ..parameters import check_file
    for f in args.params_file:
        try:
            check_file(f)
        except ParameterError as e:
            raise UsageError(f"--params-file {f}: {e}") from None
