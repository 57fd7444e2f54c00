"""The three nodes of the suite in one process, on one EventsExecutor (`fivebar run --composed`).

    python -m fivebar_sim.composed --ros-args --params-file ... [-p name:=value ...]

In one process /clock is read once: the planner's subscription also feeds the sim-time clocks of
the two other nodes (each still runs with use_sim_time).
"""
import sys

from fivebar_dynamics.dynamics_node import DynamicsNode
from fivebar_dynamics.ros_node import main_for
from fivebar_planner.planner_node import PlannerNode

from .joint_sim_node import JointSimNode


def main(args=None):
    built = []

    def make(cls):
        def build():
            node = cls()
            built.append(node)
            if isinstance(node, PlannerNode):
                for other in built[:-1]:
                    node.share_clock_of(other)
            return node
        return build

    sys.exit(main_for([make(JointSimNode), make(DynamicsNode), make(PlannerNode)], args))


if __name__ == "__main__":
    main()
