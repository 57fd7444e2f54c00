"""ros2 launch fivebar_bringup fivebar.launch.py [case:=D] [plan_file:=F.yaml] [mode:=lockstep]
    [rate:=1000.0] [params_file:='A.yaml B.yaml'] [namespace:=robot1] [record:=run.mcap]
    [timeout:=300.0] [foxglove:=8765]

The machine's nodes (fivebar_bringup.bringup.NODES, as `fivebar run` starts them) with
config/fivebar.yaml and config/suite.yaml (share/fivebar_bringup/config), then the params_file
files in order, the recorder when record is given, and `fivebar watch`, which ends the launch
when the plan is done (or the drives fail), with the run's summary and its exit status; with
foxglove:=PORT, watch serves the robot live to Foxglove on that port and its page on the next.

Every process gets config/fastdds_discovery.xml as its Fast DDS profile (quicker discovery),
unless FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE names one, and
OPENBLAS_NUM_THREADS=1 unless set (no BLAS thread pool: fivebar_bringup.cli.domains).

The drives are a managed (lifecycle) node: the launch starts them with autostart false and
drives their transitions itself, configure once the node is up, activate once it is inactive.

Exit status: launch returns 1 when an action fails, and only then (launch.LaunchService.run).
So a failed run fails the launch: when `fivebar watch` ends with a status other than 0 (1 the
run failed, 3 the goal missed, 4 another source: watch's last lines say which), or a node or the
recorder ends on its own with any status, the launch raises and `ros2 launch` exits 1; a plan
done with its goal reached exits 0. Bad launch arguments fail at once, naming the argument.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, LogInfo,
                            OpaqueFunction, RegisterEventHandler, SetEnvironmentVariable)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown, matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from fivebar_bringup import bringup


class RunFailed(RuntimeError):
    """The run failed: launch turns this into its exit status 1."""


def _end_on_exit(action, only_failure):
    def on_exit(event, context):
        rc = event.returncode
        if rc == 0:
            if only_failure or context.is_shutdown:
                return None             # one Shutdown only: launch_ros's adapter takes one
            return [LogInfo(msg=f"{event.action.name} ended: ending the launch"),
                    EmitEvent(event=Shutdown(reason=f"{event.action.name} ended"))]
        if context.is_shutdown and rc < 0:
            return None                 # stopped by the launch's own shutdown
        raise RunFailed(f"{event.action.name} ended with status {rc}: the run failed")
    return RegisterEventHandler(OnProcessExit(target_action=action, on_exit=on_exit))


def _managed(node):
    """The transitions of a lifecycle node: configure at its start, activate once inactive."""
    def change(transition):
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                           transition_id=transition))
    return [RegisterEventHandler(OnStateTransition(
                target_lifecycle_node=node, start_state="configuring", goal_state="inactive",
                entities=[LogInfo(msg="the drives are configured: activating them"),
                          change(Transition.TRANSITION_ACTIVATE)])),
            change(Transition.TRANSITION_CONFIGURE)]


def _checked(name, value, setting):
    from fivebar_common.errors import ParameterError
    try:
        return setting.check(value)
    except ParameterError as e:
        raise RunFailed(f"launch argument {name}:={value!r}: "
                        f"{str(e).split(' is invalid: ', 1)[-1]}") from None


def _actions(context):
    from fivebar_bringup.parameters import check_file, node_settings
    arg = {n: LaunchConfiguration(n).perform(context) for n in
           ("case", "plan_file", "mode", "rate", "params_file", "namespace", "record", "timeout",
            "foxglove")}
    cfg = os.path.join(get_package_share_directory("fivebar_bringup"), "config")
    files = bringup.parameter_files(cfg)
    for f in arg["params_file"].replace(",", " ").split():
        try:
            check_file(f)
        except Exception as e:  # noqa: BLE001 - any bad file is the user's to fix
            raise RunFailed(f"launch argument params_file: {f}: {e}") from None
        files.append(os.path.abspath(f))
    ns = arg["namespace"].strip("/")
    record = arg["record"]
    try:
        timeout = float(arg["timeout"])
    except ValueError:
        raise RunFailed(f"launch argument timeout:={arg['timeout']!r}: must be a number of "
                        f"seconds") from None
    foxglove = None
    if arg["foxglove"]:
        from fivebar_bringup.cli.run_options import LIVE
        port = next(s for s in LIVE if s.name == "foxglove")
        try:
            foxglove = port.check(int(arg["foxglove"]))
        except ValueError:
            raise RunFailed(f"launch argument foxglove:={arg['foxglove']!r}: must be "
                            f"{port.valid_text()}") from None
        live_rate = next(s for s in LIVE if s.name == "live_rate").default
    sim, planner = node_settings("joint_sim_node"), node_settings("planner_node")
    overrides = {"planner_node": {}, "dynamics_node": {}, "joint_sim_node": {
        "mode": _checked("mode", arg["mode"], sim["mode"]),
        "wait_for_subscribers": bringup.observers(bool(record))}}
    if foxglove is not None:
        overrides["joint_sim_node"].update(bringup.live_overrides(foxglove, live_rate))
    if arg["plan_file"]:
        from fivebar_bringup.cli.common import spec_from_plan_file
        try:
            spec = spec_from_plan_file(arg["plan_file"],
                                       arg["case"] if arg["case"] != "D" else None)
        except (ValueError, TypeError) as e:
            raise RunFailed(f"launch argument plan_file:={arg['plan_file']}: {e}") from None
        for n, v in bringup.plan_parameters(spec).items():
            overrides[n].update(v)
    else:
        overrides["planner_node"]["case"] = _checked("case", arg["case"], planner["case"])
    if arg["rate"]:
        try:
            rate = float(arg["rate"])
        except ValueError:
            rate = arg["rate"]
        rate = _checked("rate", rate, sim["rate"])
        for n in overrides:
            overrides[n]["rate"] = rate
    from fivebar_bringup.cli.domains import SERIAL_BLAS, missing_profile
    profile = missing_profile(os.environ)
    out = [SetEnvironmentVariable(*profile)] if profile else []
    if SERIAL_BLAS[0] not in os.environ:
        out.append(SetEnvironmentVariable(*SERIAL_BLAS))
    for package, executable, _ in bringup.NODES:
        if executable == "joint_sim_node":
            overrides[executable]["autostart"] = False
            node = LifecycleNode(package=package, executable=executable, name=executable,
                                 namespace=ns, output="screen", remappings=bringup.remaps(ns),
                                 parameters=files + [overrides[executable]])
            out += _managed(node)
        else:
            node = Node(package=package, executable=executable, name=executable, namespace=ns,
                        output="screen", remappings=bringup.remaps(ns),
                        parameters=files + [overrides[executable]])
        out += [node, _end_on_exit(node, only_failure=False)]
    if record:
        rec = ExecuteProcess(cmd=bringup.recorder_command(record, False, ns), name="recorder",
                             output="screen")
        out += [rec, _end_on_exit(rec, only_failure=True)]
    watch = ExecuteProcess(cmd=bringup.watch_command(ns, timeout, foxglove), name="watch",
                           output="screen")
    out += [watch, _end_on_exit(watch, only_failure=False)]
    return out


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("case", default_value="D", description="A1, A2, B, C, D or custom"),
        DeclareLaunchArgument("plan_file", default_value="",
                              description="a plan file (as `fivebar plan --plan-file`)"),
        DeclareLaunchArgument("mode", default_value="lockstep",
                              description="lockstep or realtime"),
        DeclareLaunchArgument("rate", default_value="", description="control rate, Hz "
                              "(default: the parameter files, 1000)"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="more parameter files, space- or comma-separated, "
                              "loaded after config/fivebar.yaml and config/suite.yaml"),
        DeclareLaunchArgument("namespace", default_value="", description="e.g. robot1"),
        DeclareLaunchArgument("record", default_value="",
                              description="record every topic to this .mcap file"),
        DeclareLaunchArgument("timeout", default_value="300.0", description="wall-clock limit, s"),
        DeclareLaunchArgument("foxglove", default_value="",
                              description="serve the robot live to Foxglove on this WebSocket "
                              "port (and the live page on the next); default: no live view"),
        OpaqueFunction(function=_actions),
    ])
