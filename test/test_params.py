"""Parameters: the paper's defaults, the point-mass split (closed forms) and validation."""
import math

import numpy as np
import pytest

from fivebar_dynamics import jet
from fivebar_dynamics.config import load_robot
from fivebar_dynamics.dynamics import link_kinetic_energy
from fivebar_dynamics.kinematics import leg_jets
from fivebar_dynamics.params import ParameterError, RobotParams


def test_defaults_are_the_paper_values(paper):
    assert (paper.L1, paper.L2, paper.L3, paper.L4, paper.a) == (0.25, 0.25, 0.25, 0.25, 0.2)
    assert (paper.m1, paper.m2, paper.I1, paper.I2, paper.I_a) == (2.81, 1.41, 0.02, 0.01, 0.067)
    assert (paper.k, paper.n) == (250.0, 50.0)


def test_config_file_equals_defaults():
    import pathlib
    cfg = pathlib.Path(__file__).resolve().parents[1] / "config" / "fivebar.yaml"
    assert load_robot(str(cfg)) == RobotParams()


def test_lumped_masses_closed_form(paper):
    # eq. (9): m_i1 = I/(r L^2), m_i3 = I/((1-r) L^2), m_i2 = m - m_i1 - m_i3; with r = 1/2:
    m11 = m13 = 0.02 / (0.5 * 0.0625)          # 0.64 kg
    m21 = m23 = 0.01 / (0.5 * 0.0625)          # 0.32 kg
    m12, m22 = 2.81 - 2 * m11, 1.41 - 2 * m21  # 1.53, 0.77 kg
    m = paper.masses
    assert m.m_C1 == pytest.approx(m22 * 0.25, rel=1e-14)              # 0.1925
    assert m.m_C3 == pytest.approx(m22 * 0.25, rel=1e-14)
    assert m.m_C2 == pytest.approx(m22 * 0.25 + 2 * m23 + m22 * 0.25, rel=1e-14)  # 1.025
    assert m.m_B1 == pytest.approx(m12 * 0.25 + m13 + m21 + m22 * 0.25, rel=1e-14)  # 1.535
    assert m.m_D2 == pytest.approx(m.m_B1, rel=1e-14)
    assert (m.m_C1, m.m_C2, m.m_B1) == pytest.approx((0.1925, 1.025, 1.535), rel=1e-12)


@pytest.mark.parametrize("geom", [
    {},
    dict(L1=0.22, L2=0.31, L3=0.27, L4=0.24, a=0.17, r1=0.3, r2=0.62, r3=0.41, r4=0.7,
         m1=2.0, m2=1.2, m3=1.7, m4=2.4, I1=0.011, I2=0.008, I3=0.009, I4=0.017),
])
def test_point_masses_equal_rigid_links(geom, rng):
    """Kinetic energy of the point-mass model = that of rigid bars (mass, COM, inertia)."""
    p = RobotParams(**geom)
    for _ in range(50):
        # a random reachable point near the middle of the workspace, random velocity
        x = rng.uniform(-0.04, 0.04)
        y = rng.uniform(0.28, 0.36) if not geom else rng.uniform(0.30, 0.40)
        vx, vy = rng.normal(size=2)
        lj = leg_jets(p, ([x, vx], [y, vy]))
        VB = (lj.P[0][1], lj.P[1][1])
        VD = (lj.Q[0][1], lj.Q[1][1])
        VC = (vx, vy)
        w1, w4 = lj.q1[1], lj.q2[1]
        w2, w3 = lj.psi1[1], lj.psi2[1]

        def body(m, I, vg, w):  # noqa: E741 (I: inertia, as in the paper)
            return 0.5 * m * (vg[0] ** 2 + vg[1] ** 2) + 0.5 * I * w * w

        def comb(a, u, b, v):
            return (a * u[0] + b * v[0], a * u[1] + b * v[1])

        T_rigid = (body(p.m1, p.I1, comb(p.r1, VB, 0, VB), w1)
                   + body(p.m2, p.I2, comb(1 - p.r2, VB, p.r2, VC), w2)
                   + body(p.m3, p.I3, comb(1 - p.r3, VD, p.r3, VC), w3)
                   + body(p.m4, p.I4, comb(p.r4, VD, 0, VD), w4))
        assert link_kinetic_energy(p, VB, VC, VD) == pytest.approx(T_rigid, rel=1e-12)


BAD = [
    ("L1", 0.0, "> 0"), ("L3", -0.1, "> 0"), ("a", 0.0, "> 0"), ("m2", -1.0, "> 0"),
    ("I4", 0.0, "> 0"), ("I_a", float("nan"), "> 0"), ("r2", 1.2, "[0, 1]"),
    ("r1", -0.1, "[0, 1]"),
    ("r3", 0.0, "(0, 1)"), ("k", 0.0, "> 0"), ("k", -5.0, "> 0"), ("n", 0.0, "> 0"),
    ("n", float("inf"), "> 0"), ("mode_1", "up", "one of"), ("a", 0.6, "cannot close"),
    ("I2", 0.05, "negative mass"),
]


@pytest.mark.parametrize("name,value,needle", BAD)
def test_bad_parameter_is_named(name, value, needle):
    with pytest.raises(ParameterError) as e:
        RobotParams(**{name: value})
    msg = str(e.value)
    assert f"'{name}'" in msg and needle in msg


def test_rigid_joints_accepted():
    assert RobotParams(k=math.inf).rigid
    assert RobotParams.from_dict({"k": ".inf"}).rigid


def test_unknown_parameter_is_named():
    with pytest.raises(ParameterError, match="unknown robot parameter 'L5'"):
        RobotParams.from_dict({"L5": 1.0})


def test_jet_arithmetic_against_closed_forms():
    t = 0.3
    e = jet.from_derivatives([math.exp(t)] * 6)          # exp
    s = jet.from_derivatives([math.sin(t), math.cos(t), -math.sin(t), -math.cos(t), math.sin(t),
                              math.cos(t)])
    # (e^t sin t)^(k) = 2^(k/2) e^t sin(t + k pi/4)
    prod = jet.to_derivatives(jet.mul(e, s))
    want = [2 ** (k / 2) * math.exp(t) * math.sin(t + k * math.pi / 4) for k in range(6)]
    assert np.allclose(prod, want, rtol=1e-13)
    # e^-t sin t: 2^(k/2) e^-t sin(t + 3k pi/4)
    quo = jet.to_derivatives(jet.div(s, e))
    want = [2 ** (k / 2) * math.exp(-t) * math.sin(t + 3 * k * math.pi / 4) for k in range(6)]
    assert np.allclose(quo, want, rtol=1e-12)
    r = jet.sqrt(jet.from_derivatives([1 + t, 1, 0, 0]))   # sqrt(1 + t)
    want = [(1 + t) ** 0.5, 0.5 * (1 + t) ** -0.5, -0.25 * (1 + t) ** -1.5,
            0.375 * (1 + t) ** -2.5]
    assert np.allclose(jet.to_derivatives(r), want, rtol=1e-13)
    # removable 0/0: sin(h)/h at 0 = 1 - h^2/6 + h^4/120
    sin0 = [0.0, 1.0, 0.0, -1 / 6, 0.0, 1 / 120]
    h = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    assert np.allclose(jet.div_removable(sin0, h), [1, 0, -1 / 6, 0, 1 / 120], rtol=1e-15)
    poly = [1.0, -2.0, 0.5, 3.0]
    assert np.allclose(jet.shift(poly, 0.7), jet.from_derivatives(
        [1 - 1.4 + 0.245 + 3 * 0.343, -2 + 0.7 + 9 * 0.49, 1 + 18 * 0.7, 18]), rtol=1e-13)
