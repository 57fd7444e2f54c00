"""From an identification's estimates to the model a plan and its feedforward use: the robot's
link masses and inertias and the drives' description."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .harmonic_drive import DriveParams
from .identify_model import MASSES
from .motion_signals import IdentificationError
from .params import RobotParams

if TYPE_CHECKING:
    from .identify import Fit


def fixed_parameters(drive: DriveParams) -> list:
    """What the fit keeps from the description (enters nonlinearly or is not separable)."""
    out = ["drive.curve_torques and curve_smoothing (the curve's breakpoints and bands)",
           "drive.stribeck_velocity, drive.friction_smoothing (the friction law's shape)",
           "c_motor (the same regressor as drive.viscous), c_link"]
    if any(x > 0 for x in drive.lost_motion):
        out.append("drive.lost_motion (the soft zone's width; its stiffness is fitted)")
    if any(x > 0 for x in drive.hysteresis):
        out.append("drive.hysteresis_stiffness (the Dahl loop's shape; its level is fitted)")
    return out


def identified_model(fit: Fit) -> tuple:
    """(RobotParams, DriveParams) of the estimates: the link masses m_i, inertias I_i (r_i and
    the geometry kept) that reproduce the point masses, I_a, and the drives; what was measured
    is marked known (kinematic_error_known, hysteresis_known), so the feedforward uses it."""
    lay = fit.layout
    p, dr = lay.p, lay.drive
    m_new = dict(zip(MASSES, (fit.value(x) for x in MASSES)))
    rp = robot_with_point_masses(p, m_new).replace(I_a=fit.value("I_a"))
    kw = {}
    scale, shapes, soft = [], [], []
    for i in range(2):
        j = i + 1
        top = fit.value(f"stiffness_{j}")
        scale.append(top / p.k)
        seg = sorted(n for n in fit.names if n.startswith(f"stiffness_{j}_segment_"))
        vals = [fit.value(n) for n in seg] + [top]
        if dr.lost_motion[i] > 0 and len(vals) >= 2:
            soft.append(vals[0] / vals[1])
            vals = vals[1:]
        shapes.append(np.array(vals) / top)
    kw["stiffness_scale"] = tuple(scale)
    if dr.stiffness_curve == "catalog":
        shape = np.mean(shapes, axis=0)
        k3 = dr.curve_stiffness[2]
        if len(shape) == 3 and 0 < shape[0] <= shape[1] <= 1.0:
            kw["curve_stiffness"] = (shape[0] * k3, shape[1] * k3, k3)
    if soft and 0 < np.mean(soft) <= 1.0:
        kw["lost_motion_stiffness"] = float(np.mean(soft))
    hyst = list(dr.hysteresis)
    for i in range(2):
        n = f"hysteresis_torque_{i + 1}"
        if n in fit.names:
            k0, b, dk, w = dr.replace(stiffness_scale=tuple(scale)).curve(p.k, i)
            k_first = k0 + (dk[0] if dr.lost_motion[i] > 0 else 0.0)
            hyst[i] = max(0.0, 2.0 * fit.value(n) / k_first)
    kw["hysteresis"] = tuple(hyst)
    fitted = [(dr.hysteresis[i] <= 0 or f"hysteresis_torque_{i + 1}" in fit.names)
              and (dr.lost_motion[i] <= 0 or bool(soft)) for i in range(2)]
    kw["hysteresis_known"] = (all(fitted)
                              and any(x > 0 for x in dr.hysteresis + dr.lost_motion))
    fc = tuple(max(0.0, fit.value(f"coulomb_{i + 1}")) for i in range(2))
    fs = tuple(fit.value(f"stribeck_{i + 1}") for i in range(2))
    kw["coulomb"] = fc
    kw["stribeck"] = tuple(x if x > c else 0.0 for x, c in zip(fs, fc))
    kw["viscous"] = tuple(max(0.0, fit.value(f"viscous_{i + 1}")) for i in range(2))
    if "kinematic_error_cos_1" in fit.names:
        amp, ph = [], []
        for i in range(2):
            a = fit.value(f"kinematic_error_cos_{i + 1}")
            b = fit.value(f"kinematic_error_sin_{i + 1}")
            amp.append(math.hypot(a, b))
            ph.append(math.atan2(b, a))
        kw["kinematic_error"] = tuple(amp)
        kw["kinematic_error_phase"] = tuple(ph)
        kw["kinematic_error_known"] = True
    return rp, dr.replace(**kw)


def robot_with_point_masses(p: RobotParams, m: dict) -> RobotParams:
    """Link masses and inertias (r_i and lengths kept) whose point masses are m. The five point
    masses fix five combinations of the eight m_i, I_i, so the written file takes the smallest
    change from the description that meets them: least squares on the point masses (relative)
    with a 1e-6 weight on the log-changes of m_i, I_i; an error when no valid split meets them
    to 1e-9."""
    from scipy.optimize import least_squares

    def masses_of(x):
        m1, m2, m3, m4, i1, i2, i3, i4 = x
        try:
            q = p.replace(m1=m1, m2=m2, m3=m3, m4=m4, I1=i1, I2=i2, I3=i3, I4=i4)
        except ValueError:
            return None
        pm = q.masses
        return np.array([pm.m_B1, pm.m_C1, pm.m_C2, pm.m_C3, pm.m_D2])

    want = np.array([m[x] for x in MASSES])
    x0 = np.array([p.m1, p.m2, p.m3, p.m4, p.I1, p.I2, p.I3, p.I4])

    def res(z):
        x = x0 * np.exp(z)
        got = masses_of(x)
        if got is None:
            return np.full(5 + 8, 1e3)
        return np.concatenate([(got - want) / want, 1e-6 * z])

    sol = least_squares(res, np.zeros(8), xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    x = x0 * np.exp(sol.x)
    out = p.replace(m1=x[0], m2=x[1], m3=x[2], m4=x[3], I1=x[4], I2=x[5], I3=x[6], I4=x[7])
    got = np.array([getattr(out.masses, n) for n in MASSES])
    if np.max(np.abs(got - want) / np.abs(want)) > 1e-9:
        raise IdentificationError(
            "no link masses and inertias (with the description's r_i and lengths) give the "
            "identified point masses " + ", ".join(f"{n} = {v:.6g} kg" for n, v in m.items()))
    return out
