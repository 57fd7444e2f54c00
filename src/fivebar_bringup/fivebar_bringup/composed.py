"""The three nodes of the suite in one process, on one EventsExecutor (`fivebar run --composed`).

    python -m fivebar_bringup.composed --ros-args --params-file ... [-p name:=value ...]

Each node keeps use_sim_time; as in separate processes the sim feeds its own clock, the dynamics
node follows its setpoints' stamps, and only the planner reads /clock.
"""
import sys

from fivebar_dynamics.dynamics_node import DynamicsNode
from fivebar_common.ros_node import main_for
from fivebar_planner.planner_node import PlannerNode

from fivebar_sim.joint_sim_node import JointSimNode


def main(args=None):
    sys.exit(main_for([JointSimNode, DynamicsNode, PlannerNode], args))


if __name__ == "__main__":
    main()
