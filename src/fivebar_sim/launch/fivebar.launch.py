"""ros2 launch fivebar_sim fivebar.launch.py [case:=D] [mode:=lockstep] [namespace:=robot1]

Starts planner_node, dynamics_node and joint_sim_node with config/fivebar.yaml and
config/suite.yaml (installed in share/fivebar_sim/config). With a namespace, /clock is remapped
into it too, so that two machines can run side by side.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    cfg = os.path.join(get_package_share_directory("fivebar_sim"), "config")
    files = [os.path.join(cfg, "fivebar.yaml"), os.path.join(cfg, "suite.yaml")]
    ns = LaunchConfiguration("namespace").perform(context).strip("/")
    case = LaunchConfiguration("case").perform(context)
    mode = LaunchConfiguration("mode").perform(context)
    remap = [("/clock", f"/{ns}/clock")] if ns else []
    common = dict(namespace=ns, output="screen", remappings=remap)
    return [
        Node(package="fivebar_sim", executable="joint_sim_node", name="joint_sim_node",
             parameters=files + [{"mode": mode}], **common),
        Node(package="fivebar_dynamics", executable="dynamics_node", name="dynamics_node",
             parameters=files, **common),
        Node(package="fivebar_planner", executable="planner_node", name="planner_node",
             parameters=files + [{"case": case}], **common),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("case", default_value="D", description="A1, A2, B, C or D"),
        DeclareLaunchArgument("mode", default_value="lockstep", description="lockstep or realtime"),
        DeclareLaunchArgument("namespace", default_value="", description="e.g. robot1"),
        OpaqueFunction(function=_nodes),
    ])
