"""Rigid-link inverse dynamics of the 5R through the point-mass model, eqs. (9)-(20).

With the lumped masses of params.PointMasses the link kinetic energy is
  T = 1/2 m_B1 |V_B|^2 + m_C1 V_B.V_C + 1/2 m_C2 |V_C|^2 + m_C3 V_D.V_C + 1/2 m_D2 |V_D|^2
and Lagrange's equations give (Gamma = accelerations of B, C, D)
  F_B = m_B1 Gamma_B + m_C1 Gamma_C,  F_D = m_D2 Gamma_D + m_C3 Gamma_C            (15)
  W_b* = (perp(P).F_B, perp(Q).F_D) = (P x F_B, Q x F_D)                          (13)-(14)
  W_p = m_C1 Gamma_B + m_C2 Gamma_C + m_C3 Gamma_D                                 (19)
The link torque W = W_b* + J^T W_p (J = A^-1 B) is the torque the actuated links need; the
springs supply it: W = -k (q_d + q_a/n). Solving A^T lambda = W_p with A = 2 [R^T; S^T]:
  J^T W_p = (P x R) nu_1, (Q x S) nu_2),  nu_1 = (W_p x S)/(R x S),  nu_2 = (R x W_p)/(R x S)
(2 lambda_1 R is the force carried by bar BC). R x S vanishes at a type 2 singularity; there
the numerators vanish too iff t_s . W_p = (R x W_p)/L2 = 0, eq. (7): a removable 0/0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import jet
from .kinematics import LegJets
from .params import RobotParams


@dataclass
class WrenchJets:
    """Jets of the wrench terms for one jet of C (orders: two less than the position jets)."""

    F_B: tuple
    F_D: tuple
    W_p: tuple
    Wb_star: tuple
    N1: list
    N2: list
    Dn: list
    PxR: list
    QxS: list


def wrench_jets(p: RobotParams, lj: LegJets) -> WrenchJets:
    m = p.masses
    G_B = jet.vderiv(jet.vderiv(lj.P))
    G_C = jet.vderiv(jet.vderiv(lj.C))
    G_D = jet.vderiv(jet.vderiv(lj.Q))
    F_B = jet.vlin((m.m_B1, G_B), (m.m_C1, G_C))
    F_D = jet.vlin((m.m_D2, G_D), (m.m_C3, G_C))
    W_p = jet.vlin((m.m_C1, G_B), (m.m_C2, G_C), (m.m_C3, G_D))
    return WrenchJets(
        F_B=F_B, F_D=F_D, W_p=W_p,
        Wb_star=(jet.vcross(lj.P, F_B), jet.vcross(lj.Q, F_D)),
        N1=jet.vcross(W_p, lj.S), N2=jet.vcross(lj.R, W_p), Dn=jet.vcross(lj.R, lj.S),
        PxR=jet.vcross(lj.P, lj.R), QxS=jet.vcross(lj.Q, lj.S))


def bar_ratios(w: WrenchJets):
    """(nu_1, nu_2) by plain series division: valid away from type 2 singularities."""
    return jet.div(w.N1, w.Dn), jet.div(w.N2, w.Dn)


def bar_ratios_limit(w: WrenchJets):
    """(nu_1, nu_2) as the limit of the removable 0/0 at a type 2 singularity (one order less)."""
    return jet.div_removable(w.N1, w.Dn), jet.div_removable(w.N2, w.Dn)


def link_torque(w: WrenchJets, nu=None):
    """W = W_b* + J^T W_p as a pair of jets; nu overrides the bar ratios (crossing limit)."""
    nu1, nu2 = bar_ratios(w) if nu is None else nu
    return (jet.add(w.Wb_star[0], jet.mul(w.PxR, nu1)), jet.add(w.Wb_star[1], jet.mul(w.QxS, nu2)))


def link_kinetic_energy(p: RobotParams, VB, VC, VD):
    """T of the links (point-mass model) from the velocities of B, C, D (pairs)."""
    m = p.masses
    dot = lambda u, v: u[0] * v[0] + u[1] * v[1]  # noqa: E731
    return (0.5 * m.m_B1 * dot(VB, VB) + m.m_C1 * dot(VB, VC) + 0.5 * m.m_C2 * dot(VC, VC)
            + m.m_C3 * dot(VD, VC) + 0.5 * m.m_D2 * dot(VD, VD))


def crossing_residual(p: RobotParams, w: WrenchJets):
    """t_s . W_p (N) at the jet's instant, and the same relative to |W_p| (dimensionless)."""
    ts_wp = w.N2[0] / p.L2
    wp = np.hypot(w.W_p[0][0], w.W_p[1][0])
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(wp > 0, ts_wp / np.where(wp > 0, wp, 1.0), 0.0)
    return ts_wp, (float(rel) if np.ndim(rel) == 0 else rel)
