"""Plant speed: case D, 2 s at a 1 kHz control period with the default substeps (RK4, 10 per
period), against scipy.integrate.solve_ivp (DOP853, rtol 1e-10, atol 1e-12) on the same
equations (the same compiled right-hand side), period by period with the same held torques.
Accuracy is printed beside speed: end-effector error against the plan for both.

    .venv/bin/python bench/bench_plant.py
"""
import time

import numpy as np
from scipy.integrate import solve_ivp

from fivebar_dynamics.params import RobotParams
from fivebar_planner.plan import build_plan, case_spec
from fivebar_sim.plant import Plant
from fivebar_sim.plant_kernels import N_INPUT, rhs
from fivebar_sim.simulate import period_commands, plan_torque


def main():
    p = RobotParams()
    plan = build_plan(case_spec("D"), p)
    period, n = 1e-3, 2000
    t = np.arange(n + 1) * period
    cmds = period_commands(lambda ts: plan_torque(p, plan, ts), t[:-1], period, "zoh")
    c = plan.c_jet(t, 0)
    C_plan = np.column_stack([c[0][0], c[1][0]])

    plant = Plant(p, period=period, substeps=10)
    plant.reset_at_rest(*plan.spec.start)
    plant.step(cmds[0])                     # compile / load the cached kernels
    best = float("inf")
    for _ in range(3):
        plant.reset_at_rest(*plan.spec.start)
        xs = np.empty((n + 1, 2))
        xs[0] = plant.y[:2]
        t0 = time.perf_counter()
        for k in range(n):
            plant.step(cmds[k])
            xs[k + 1] = plant.y[:2]
        best = min(best, time.perf_counter() - t0)
    err_rk4 = np.max(np.hypot(*(xs - C_plan).T))

    plant.reset_at_rest(*plan.spec.start)
    y = plant.y.copy()
    dy = np.empty_like(y)
    ys = np.empty((n + 1, 2))
    ys[0] = y[:2]
    nfev = 0
    t0 = time.perf_counter()
    for k in range(n):
        u = np.zeros(N_INPUT)
        u[:2] = cmds[k]

        def f(_t, yy, u=u):
            rhs(plant.prm, yy, u, dy, np.empty(3))
            return dy.copy()
        sol = solve_ivp(f, (t[k], t[k + 1]), y, method="DOP853", rtol=1e-10, atol=1e-12)
        nfev += sol.nfev
        y = sol.y[:, -1]
        ys[k + 1] = y[:2]
    dt_ivp = time.perf_counter() - t0
    err_ivp = np.max(np.hypot(*(ys - C_plan).T))
    diff = np.max(np.hypot(*(xs - ys).T))
    sim = n * period
    print(f"case D, {sim:g} s at {1 / period:g} Hz (zero-order hold of the period-mean torque):")
    print(f"  plant RK4, 10 substeps   {best * 1e3:8.1f} ms   {sim / best:8.1f}x real time "
          f"(target >= 20x)   max |C - C_plan| = {err_rk4:.3e} m")
    print(f"  solve_ivp DOP853 1e-10   {dt_ivp * 1e3:8.1f} ms   {sim / dt_ivp:8.1f}x real time"
          f"   max |C - C_plan| = {err_ivp:.3e} m   ({nfev} evaluations)")
    print(f"  plant is {dt_ivp / best:.1f}x faster; the two "
          f"trajectories differ by at most {diff:.2e} m")


if __name__ == "__main__":
    main()
