"""The node set of a run and how it is started: one definition for `fivebar run` and for
`ros2 launch fivebar_bringup fivebar.launch.py` (no rclpy here)."""
from __future__ import annotations

import os
import sys

# (package, executable, module): the machine's nodes, in start order
NODES = (("fivebar_sim", "joint_sim_node", "fivebar_sim.joint_sim_node"),
         ("fivebar_dynamics", "dynamics_node", "fivebar_dynamics.dynamics_node"),
         ("fivebar_planner", "planner_node", "fivebar_planner.planner_node"))
# the recorder takes fivebar/end_effector (which the drives wait for) only once these are recorded
RECORD_FIRST = ("clock", "joint_states", "fivebar/joint_command", "fivebar/setpoint",
                "fivebar/plan",
                "fivebar/feedforward", "fivebar/markers", "/diagnostics", "fivebar/planner_status")
RECORD_LAST = "fivebar/end_effector"


def parameter_files(cfg_dir: str) -> list:
    """The robot's and the suite's parameter files, in load order."""
    return [os.path.join(cfg_dir, "fivebar.yaml"), os.path.join(cfg_dir, "suite.yaml")]


def remaps(namespace: str) -> list:
    """(from, to) of a machine under /namespace: /clock moves with it."""
    ns = namespace.strip("/")
    return [("/clock", f"/{ns}/clock")] if ns else []


def observers(record: bool, monitor: bool = True) -> int:
    """wait_for_subscribers of the drives: the recorder, and the run's own observer when it takes
    the per-period streams itself (`fivebar watch`; `fivebar run` when it does not record)."""
    return int(record) + int(monitor)


def live_overrides(foxglove: int | None, live_rate: float) -> dict:
    """The drives' parameters that a live view (on port foxglove; None: none) asks for: their
    sample of joint_states at the view's rate, which it reads in lockstep instead of a reader on
    the per-period stream (fivebar_bringup.live)."""
    return {} if foxglove is None else {"sampled_rate": float(live_rate)}


def recorder_command(output: str, overwrite: bool, namespace: str) -> list:
    ns = namespace.strip("/")
    cmd = [sys.executable, "-m", "fivebar_bringup.recorder", "--output", output,
           "--last", RECORD_LAST, "--first", *RECORD_FIRST]
    if overwrite:
        cmd.append("--overwrite")
    cmd += ["--ros-args", "-p", "use_sim_time:=true"]
    if ns:
        cmd += ["-r", f"__ns:=/{ns}"] + [a for f, t in remaps(ns) for a in ("-r", f"{f}:={t}")]
    return cmd


def plan_parameters(spec) -> dict:
    """The planner's parameters (fivebar_planner.settings.PLAN) of a plan spec, and the drives'
    initial position: what `fivebar run` and the launch file give the nodes for a plan."""
    pl = dict(case=spec.case, start=list(spec.start), goal=list(spec.goal),
              duration=float(spec.duration), model=spec.model,
              impose_crossings=bool(spec.impose_crossings))
    for k in ("crossing_times", "crossing_speeds"):
        if getattr(spec, k) is not None:
            pl[k] = [float(v) for v in getattr(spec, k)]
    if spec.waypoints:
        pl["waypoints"] = [float(v) for w in spec.waypoints for v in w]
    if spec.crossing_derivatives:
        pl["crossing_derivatives"] = [float(v) for e in spec.crossing_derivatives for v in e]
    return {"planner_node": pl,
            "joint_sim_node": {"initial_position": [float(v) for v in spec.start]}}


def watch_command(namespace: str, timeout: float, foxglove: int | None = None) -> list:
    """`fivebar watch` beside the nodes; foxglove: its live view's port (None: no live view)."""
    return ([sys.executable, "-m", "fivebar_bringup.cli", "watch",
             "--namespace", namespace.strip("/"), "--timeout", str(timeout)]
            + (["--foxglove", str(foxglove)] if foxglove is not None else []))
