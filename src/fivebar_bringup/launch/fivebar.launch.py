"""ros2 launch fivebar_bringup fivebar.launch.py [case:=D] [mode:=lockstep] [namespace:=robot1]
    [record:=run.mcap] [timeout:=300.0]

The machine's nodes (fivebar_bringup.bringup.NODES, as `fivebar run` starts them) with
config/fivebar.yaml and config/suite.yaml (share/fivebar_bringup/config), the recorder when
record is given, and `fivebar watch`, which ends the launch when the plan is done (or the drives
fail), with the run's summary. A node or the recorder that fails ends it too.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, LogInfo,
                            OpaqueFunction, RegisterEventHandler)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from fivebar_bringup import bringup


def _end_on_exit(action, only_failure):
    def on_exit(event, context):
        if only_failure and event.returncode == 0:
            return None
        return [LogInfo(msg=f"{event.action.name} ended with status "
                        f"{event.returncode}: ending the launch"),
                EmitEvent(event=Shutdown(reason=f"{event.action.name} ended"))]
    return RegisterEventHandler(OnProcessExit(target_action=action, on_exit=on_exit))


def _actions(context):
    cfg = os.path.join(get_package_share_directory("fivebar_bringup"), "config")
    files = bringup.parameter_files(cfg)
    ns = LaunchConfiguration("namespace").perform(context).strip("/")
    record = LaunchConfiguration("record").perform(context)
    timeout = float(LaunchConfiguration("timeout").perform(context))
    overrides = {
        "planner_node": {"case": LaunchConfiguration("case").perform(context)},
        "joint_sim_node": {"mode": LaunchConfiguration("mode").perform(context),
                           "wait_for_subscribers": bringup.observers(bool(record))},
    }
    out = []
    for package, executable, _ in bringup.NODES:
        node = Node(package=package, executable=executable, name=executable, namespace=ns,
                    output="screen",
                    remappings=bringup.remaps(ns), parameters=files + [overrides.get(executable,
                                                                                     {})])
        out += [node, _end_on_exit(node, only_failure=False)]
    if record:
        rec = ExecuteProcess(cmd=bringup.recorder_command(record, False, ns), name="recorder",
                             output="screen")
        out += [rec, _end_on_exit(rec, only_failure=True)]
    watch = ExecuteProcess(cmd=bringup.watch_command(ns, timeout), name="watch", output="screen")
    out += [watch, _end_on_exit(watch, only_failure=False)]
    return out


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("case", default_value="D", description="A1, A2, B, C or D"),
        DeclareLaunchArgument("mode", default_value="lockstep",
                              description="lockstep or realtime"),
        DeclareLaunchArgument("namespace", default_value="", description="e.g. robot1"),
        DeclareLaunchArgument("record", default_value="",
                              description="record every topic to this .mcap file"),
        DeclareLaunchArgument("timeout", default_value="300.0", description="wall-clock limit, s"),
        OpaqueFunction(function=_actions),
    ])
