"""The three nodes of the suite in one process, on one EventsExecutor (`fivebar run --composed`).

    python -m fivebar_sim.composed --ros-args --params-file ... [-p name:=value ...]
"""
import sys

from fivebar_dynamics.dynamics_node import DynamicsNode
from fivebar_dynamics.ros_node import main_for
from fivebar_planner.planner_node import PlannerNode

from .joint_sim_node import JointSimNode


def main(args=None):
    sys.exit(main_for([JointSimNode, DynamicsNode, PlannerNode], args))


if __name__ == "__main__":
    main()
