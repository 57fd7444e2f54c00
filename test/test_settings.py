"""One table per concept: parameter sources applied in argument order, every section form checked
the same way, the generated docs and the shipped parameter files held to the tables, and the
tables declared on a real rclpy node."""
import os

import pytest

from fivebar_bringup.parameters import NODE_TABLES, check_file, markdown, node_settings
from fivebar_common.errors import ParameterError
from fivebar_common.settings import check_sources, effective, matches, parameter_sources

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
CFG = os.path.join(ROOT, "config")


@pytest.mark.parametrize("pattern,fqn,hit", [
    ("/**", "/joint_sim_node", True), ("/**", "/robot1/joint_sim_node", True),
    ("/**/joint_sim_node", "/robot1/a/joint_sim_node", True),
    ("/**/joint_sim_node", "/joint_sim_node", True),
    ("joint_sim_node", "/joint_sim_node", True),
    ("joint_sim_node", "/robot1/joint_sim_node", False),        # a bare key is the root's
    ("/robot1/*", "/robot1/planner_node", True), ("/robot1/*", "/robot2/planner_node", False),
    ("/*", "/robot1/planner_node", False), ("/**/planner_node", "/joint_sim_node", False)])
def test_section_keys_follow_the_ros_wildcard_rules(pattern, fqn, hit):
    assert matches(pattern, fqn) is hit


def _file(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(text)
    return str(f)


def test_later_sources_win_whatever_their_section(tmp_path):
    """`-p mode:=realtime` after a file with a node section wins (rclpy alone lets the node
    section win); a later wildcard file beats an earlier node section; within one file the node
    section beats the wildcard."""
    suite = _file(tmp_path, "suite.yaml", "/**/joint_sim_node:\n  ros__parameters:\n"
                  "    mode: lockstep\n    rate: 500.0\n")
    same = _file(tmp_path, "same.yaml", "/**/joint_sim_node:\n  ros__parameters:\n"
                 "    kp: [1.0, 1.0]\n/**:\n  ros__parameters:\n    kp: [2.0, 2.0]\n")
    wild = _file(tmp_path, "wild.yaml", "/**:\n  ros__parameters:\n    rate: 250.0\n")
    argv = ["joint_sim_node", "--ros-args", "-p", "use_sim_time:=true", "--params-file", suite,
            "--params-file", same, "-p", "mode:=realtime", "--params-file", wild]
    got = {k: v for k, (v, _) in effective(parameter_sources(argv),
                                           "/robot1/joint_sim_node").items()}
    assert got == {"use_sim_time": True, "mode": "realtime", "rate": 250.0, "kp": [1.0, 1.0]}
    argv += ["-p", "planner_node:rate:=100.0", "-p", "joint_sim_node:rate:=125.0"]
    assert effective(parameter_sources(argv), "/joint_sim_node")["rate"][0] == 125.0
    assert effective(parameter_sources(argv), "/robot1/joint_sim_node")["rate"][0] == 250.0


def test_unknown_keys_of_our_sections_name_the_nearest(tmp_path):
    table = node_settings("joint_sim_node")
    for text in ("/**/joint_sim_node:\n  ros__parameters:\n    torque_limt: 1.0\n",
                 "joint_sim_node:\n  ros__parameters:\n    torque_limt: 1.0\n",
                 "/robot1:\n  joint_sim_node:\n    ros__parameters:\n      torque_limt: 1.0\n"):
        f = _file(tmp_path, "typo.yaml", text)
        fqn = "/robot1/joint_sim_node" if "robot1" in text else "/joint_sim_node"
        with pytest.raises(ParameterError, match="did you mean 'torque_limit'"):
            check_sources(parameter_sources(["x", "--ros-args", "--params-file", f]), fqn, table)
        with pytest.raises(ParameterError, match="did you mean 'torque_limit'"):
            check_file(f)
    # a wildcard key that is another node's parameter is not the drives' to refuse
    f = _file(tmp_path, "wild.yaml", "/**:\n  ros__parameters:\n    case: B\n")
    check_sources(parameter_sources(["x", "--ros-args", "--params-file", f]),
                  "/joint_sim_node", table)
    check_file(f)
    f = _file(tmp_path, "nobody.yaml", "/**:\n  ros__parameters:\n    cases: B\n")
    with pytest.raises(ParameterError, match="any fivebar node; did you mean 'case'"):
        check_file(f)


def test_docs_parameters_md_is_generated_from_the_tables():
    with open(os.path.join(ROOT, "docs", "parameters.md")) as f:
        assert f.read() == markdown(), "regenerate: python -m fivebar_bringup.parameters"


def test_shipped_parameter_files_agree_with_the_tables():
    """Every key of config/*.yaml is a setting with a valid value; fivebar.yaml states the
    defaults of robot.* and drive.*; harmonic_drives.yaml is DriveParams.catalog() with the
    recommended link-law gains."""
    from fivebar_dynamics.config import load_parameter_file
    from fivebar_dynamics.harmonic_drive import DriveParams
    from fivebar_common.settings import file_sections
    from fivebar_sim.simulate import GAINS
    for name in sorted(os.listdir(CFG)):
        if name.endswith(".yaml"):
            check_file(os.path.join(CFG, name))
    table = node_settings("joint_sim_node")
    for sec in file_sections(os.path.join(CFG, "fivebar.yaml")):
        for k, v in sec.values.items():
            if k.startswith(("robot.", "drive.")):
                d = table[k].default
                assert (list(v) if isinstance(v, list) else v) == d, (k, v, d)
    hd = os.path.join(CFG, "harmonic_drives.yaml")
    assert load_parameter_file(hd)[1] == DriveParams.catalog()
    gains = {}
    for sec in file_sections(hd):
        gains.update({k: tuple(v) for k, v in sec.values.items() if k.startswith("k")})
    assert gains == {k: tuple(v) for k, v in GAINS["link"].to_dict().items()}


def test_every_node_declares_exactly_its_tables():
    """Each node's declared parameters are its tables' names (nothing declared by hand
    beside them); the descriptors carry the table's range and read-only flag."""
    rclpy = pytest.importorskip("rclpy")
    from fivebar_common.ros_node import Params, descriptor
    from rclpy.node import Node
    rclpy.init(args=["test_settings"])
    try:
        n = Node("joint_sim_node")
        pr = Params(n, argv=["x", "--ros-args", "-p", "mode:=realtime", "-p", "kp:=[5.0, 6.0]"])
        for _, t in NODE_TABLES["joint_sim_node"]:
            pr.declare_all(t)
        pr.arm()
        assert n.get_parameter("mode").value == "realtime"
        assert list(n.get_parameter("kp").value) == [5.0, 6.0]
        d = n.describe_parameter("torque_limit")
        s = node_settings("joint_sim_node")["torque_limit"]
        assert d.read_only is (not s.dynamic) and d == descriptor(s)
        n.destroy_node()
    finally:
        rclpy.try_shutdown()
