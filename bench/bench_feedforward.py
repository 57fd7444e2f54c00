"""Feedforward speed for case D: batch throughput and single-instant latency, each beside a
naive baseline measured in the same run (central finite differences of the same model:
positions of C only, accelerations by a 5-point stencil, motor acceleration by a 3-point
stencil of q_a). Accuracy is printed beside speed.

    .venv/bin/python bench/bench_feedforward.py [--n 200000]
"""
import argparse
import time

import numpy as np

from fivebar_dynamics.dynamics import bar_ratios, link_torque, wrench_jets
from fivebar_dynamics.feedforward import FeedforwardEvaluator, feedforward
from fivebar_dynamics.kinematics import leg_jets
from fivebar_dynamics.params import RobotParams
from fivebar_planner.plan import build_plan, case_spec


def fd_tau(p, plan, t, h=1e-3):
    """Baseline: C(t) by position only; derivatives by central differences."""
    def c_at(tt):
        x, y = plan.point(plan.law(tt))
        return x, y

    def W_at(tt):
        pts = [c_at(tt + k * h) for k in (-2, -1, 0, 1, 2)]
        jets = []
        for i in range(2):
            v = [pt[i] for pt in pts]
            d1 = (v[0] - 8 * v[1] + 8 * v[3] - v[4]) / (12 * h)
            d2 = (-v[0] + 16 * v[1] - 30 * v[2] + 16 * v[3] - v[4]) / (12 * h * h)
            jets.append([v[2], d1, d2 / 2])
        lj = leg_jets(p, (jets[0], jets[1]))
        w = wrench_jets(p, lj)
        W = link_torque(w, bar_ratios(w))
        return np.array([W[0][0], W[1][0]]), np.array([lj.q1[0], lj.q2[0]])

    def qa_at(tt):
        W, q = W_at(tt)
        return -p.n / p.k * W - p.n * q, W

    qm, _ = qa_at(t - h)
    q0, W0 = qa_at(t)
    qp, _ = qa_at(t + h)
    return p.I_a * (qp - 2 * q0 + qm) / (h * h) - W0 / p.n


def timed(fn, repeat=3):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200_000, help="instants in the batch")
    ap.add_argument("--single", type=int, default=2000, help="instants for the latency")
    a = ap.parse_args()
    p = RobotParams()
    plan = build_plan(case_spec("D"), p)
    t = np.linspace(0.0, 2.0, a.n)
    dt_ours, ff = timed(lambda: feedforward(p, plan, t))
    dt_fd, tau_fd = timed(lambda: fd_tau(p, plan, t))
    scale = np.max(np.abs(ff.tau[0]))
    err_fd = np.max(np.abs(tau_fd - ff.tau[0])) / scale
    print(f"batch, case D, {a.n} instants:")
    print(f"  exact jets        {a.n / dt_ours:12,.0f} instants/s   (target >= 100,000)")
    print(f"  finite diff.      {a.n / dt_fd:12,.0f} instants/s "
          f"  ratio exact/FD = {dt_fd / dt_ours:.2f}x")
    print(f"  FD differs from exact by {err_fd:.2e} of the peak torque {scale:.3f} N m")

    ev = FeedforwardEvaluator(p, plan)
    ts = np.linspace(0.0, 2.0, a.single).tolist()
    dt_single, _ = timed(lambda: [ev(x) for x in ts])
    dt_fd1, _ = timed(lambda: [fd_tau(p, plan, x) for x in ts[:: max(1, a.single // 500)]])
    n_fd1 = len(ts[:: max(1, a.single // 500)])
    us = dt_single / len(ts) * 1e6
    us_fd = dt_fd1 / n_fd1 * 1e6
    print("single instant (FeedforwardEvaluator, floats):")
    print(f"  exact jets        {us:10.1f} us per instant   (target <= 100 us)")
    print(f"  finite diff.      {us_fd:10.1f} us per instant   ratio FD/exact = {us_fd / us:.2f}x")
    ts_ = plan.crossings[0].t_s
    near = np.array([ts_ - 1e-6, ts_, ts_ + 1e-6])
    exact = feedforward(p, plan, near).tau[0]
    fdn = fd_tau(p, plan, near)
    print(f"  at the crossing t_s = {ts_:g} s: exact tau1 = {exact[0, 1]:.9f} N m, FD tau1 = "
          f"{fdn[0, 1]:.3e} N m (FD divides 0/0 there)")


if __name__ == "__main__":
    main()
