"""PNG figures shared by the command-line tools (matplotlib, Agg backend)."""
from __future__ import annotations

import numpy as np

from fivebar_dynamics.kinematics import (KinematicsError, joint_positions, type1_measures,
                                         type2_measure)


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def singular_loci(ax, p, xlim, ylim, n=300):
    """Draw the type 2 (red) and type 1 (grey) loci of the working mode over a box."""
    xs = np.linspace(*xlim, n)
    ys = np.linspace(*ylim, n)
    X, Y = np.meshgrid(xs, ys)
    k2 = np.full(X.shape, np.nan)
    k1 = np.full(X.shape, np.nan)
    for i in range(n):
        try:
            k2[i] = type2_measure(p, X[i], Y[i])
            a, b = type1_measures(p, X[i], Y[i])
            k1[i] = np.minimum(np.abs(a), np.abs(b))
        except KinematicsError:
            for j in range(n):
                try:
                    k2[i, j] = type2_measure(p, X[i, j], Y[i, j])
                    a, b = type1_measures(p, X[i, j], Y[i, j])
                    k1[i, j] = min(abs(a), abs(b))
                except KinematicsError:
                    pass
    ax.contour(X, Y, k2, levels=[0.0], colors="r", linewidths=1.2)
    ax.contour(X, Y, k1, levels=[0.02], colors="grey", linewidths=0.8, linestyles="--")
    ax.plot([], [], "r-", label="type 2 singularity")
    ax.plot([], [], "--", color="grey", label="near type 1 (|kappa_1| = 0.02)")


def draw_linkage(ax, p, x, y, **kw):
    A, B, C, D, E = joint_positions(p, x, y)
    xs = [A[0], B[0], C[0], D[0], E[0]]
    ys = [A[1], B[1], C[1], D[1], E[1]]
    ax.plot(xs, ys, "-o", ms=4, **kw)


def plot_feedforward(plan, ff, path):
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    tau = np.where(ff.unbounded, np.nan, ff.tau[0])
    p = plan.params
    for i in range(2):
        ax[0].plot(ff.t, tau[i], label=f"actuator {i + 1}")
        if not ff.rigid:
            ax[1].plot(ff.t, -p.spring_deflection(ff.q[0, i], ff.qa[0, i]), label=f"joint {i + 1}")
    ax[0].set_ylabel("motor torque tau [N m]")
    ax[1].set_ylabel("spring deflection\n-(q_d + q_a/n) [rad]")
    ax[2].plot(ff.t, ff.kappa2, color="k")
    ax[2].axhline(0, color="grey", lw=0.5)
    ax[2].set_ylabel("type 2 measure kappa_2")
    ax[2].set_xlabel("t [s]")
    for c in plan.crossings:
        for a in ax:
            a.axvline(c.t_s, color="r", ls=":", lw=1)
    for a in ax[:2]:
        a.legend(loc="best")
        a.grid(alpha=0.3)
    title = f"case {plan.spec.case}: {plan.spec.model} model, degree {plan.law.degree}"
    if ff.unbounded.any():
        title += " (torques unbounded at the crossing: not drawn there)"
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_optimum(path, p, plan, baseline, torque_limit=None, drive=None):
    """Motor torques over time of an optimised law and of the paper's law, s(t), and the path
    with the singular loci and its crossing points."""
    from fivebar_dynamics.feedforward import torque_along
    plt = _plt()
    fig = plt.figure(figsize=(13, 7))
    ax = [fig.add_subplot(2, 2, 1)]
    ax.append(fig.add_subplot(2, 2, 3, sharex=ax[0]))
    ax_path = fig.add_subplot(1, 2, 2)
    s = np.linspace(0.0, 1.0, 400)
    x, y = plan.point(s)
    singular_loci(ax_path, p, (x.min() - 0.07, x.max() + 0.07), (y.min() - 0.07, y.max() + 0.07),
                  n=200)
    ax_path.plot(x, y, "k-", lw=2, label="path")
    ax_path.plot([c.point[0] for c in plan.crossings], [c.point[1] for c in plan.crossings], "o",
                 mfc="none", mec="r", ms=9, label="type 2 crossings")
    ax_path.set_aspect("equal")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.legend(fontsize=8)
    for pl, name, ls in ((plan, "optimised", "-"), (baseline, "paper's law", "--")):
        t = np.linspace(0.0, pl.T, max(2, int(pl.T * 2000) + 1))
        tau = torque_along(p, pl, t, drive=drive)
        for i in range(2):
            ax[0].plot(t, tau[:, i], ls=ls, label=f"{name}, actuator {i + 1} "
                       f"(T = {pl.T:.4g} s, peak {np.max(np.abs(tau)):.4g} N m)")
        ax[1].plot(t, pl.law(t), ls=ls, label=f"{name}, degree {pl.law.degree}")
        for c in pl.crossings:
            for a in ax:
                a.axvline(c.t_s, color="r", ls=":", lw=1)
    if torque_limit:
        for v in (-torque_limit, torque_limit):
            ax[0].axhline(v, color="k", lw=0.8)
    ax[0].set_ylabel("motor torque tau [N m]")
    ax[1].set_ylabel("path parameter s")
    ax[1].set_xlabel("t [s] (red: type 2 crossings)")
    for a in ax:
        a.legend(loc="best", fontsize=8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_simulation(p, plan, res, path):
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(12, 8))
    t = res.t
    a = ax[0, 0]
    tt = t[:-1] + res.config.period / 2
    servo = res.config.gains.servo and res.motor_torque is not None
    for i in range(2):
        a.plot(tt, res.tau[:, i], "--" if servo else "-", lw=0.8 if servo else 1.5,
               label=f"actuator {i + 1}" + (" feedforward" if servo else ""))
        if servo:
            a.plot(tt, res.motor_torque[:, i], label=f"actuator {i + 1} with the drive's feedback")
    if res.config.torque_limit:
        for sgn in (1, -1):
            a.axhline(sgn * res.config.torque_limit, color="k", ls="--", lw=0.8)
        a.set_ylim(-1.5 * res.config.torque_limit, 1.5 * res.config.torque_limit)
    a.set_ylabel("motor torque, period mean [N m]" if servo else "commanded torque [N m]")
    a.set_xlabel("t [s]")
    a.legend()
    a.grid(alpha=0.3)
    a = ax[0, 1]
    if res.C_plan is not None:
        e = np.hypot(res.y[:, 0] - res.C_plan[:, 0], res.y[:, 1] - res.C_plan[:, 1])
        a.semilogy(t, np.maximum(e, 1e-16))
    a.set_ylabel("end-effector error |C - C_plan| [m]")
    a.set_xlabel("t [s]")
    a.grid(alpha=0.3, which="both")
    a = ax[1, 0]
    xs = np.concatenate([res.y[:, 0], [plan.spec.goal[0]]])
    ys = np.concatenate([res.y[:, 1], [plan.spec.goal[1]]])
    pad = 0.06
    singular_loci(a, p, (xs.min() - pad, xs.max() + pad), (ys.min() - pad, ys.max() + pad))
    if res.C_plan is not None:
        a.plot(res.C_plan[:, 0], res.C_plan[:, 1], "k-", lw=3, alpha=0.3, label="planned")
    a.plot(res.y[:, 0], res.y[:, 1], "b-", lw=1, label="simulated")
    a.set_aspect("equal")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.legend(fontsize=8, loc="best")
    a = ax[1, 1]
    a.plot(t, res.column("kappa2"), "k")
    a.axhline(0, color="r", lw=0.8)
    a.set_ylabel("type 2 measure kappa_2 (sign = assembly mode)")
    a.set_xlabel("t [s]")
    a.grid(alpha=0.3)
    s = res.summary
    fig.suptitle(f"case {plan.spec.case}: {res.config.hold}, period {res.config.period * 1e3:g} "
                 f"ms, assembly {s['assembly_before']} -> {s['assembly_after']}, max error "
                 f"{s.get('ee_error_max', float('nan')):.3g} m")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_analysis(p, res, out_dir, title=""):
    """The figures of a recorded run (torques, path, error, linkage); the files written."""
    import os

    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    s = res["series"]
    cr = [c["t_s"] for c in res.get("crossings", [])]
    files = []
    figures = ([("torques.png", _torques_figure)] if "tau" in s else []) + [
        ("path.png", _path_figure), ("error.png", _error_figure), ("linkage.png", _linkage_figure)]
    for name, draw in figures:
        fig, ax = plt.subplots(figsize=(8, 4) if name in ("torques.png", "error.png") else (7, 6))
        draw(ax, p, s, cr, title)
        path = os.path.join(out_dir, name)
        fig.tight_layout()
        fig.savefig(path, dpi=100)
        plt.close(fig)
        files.append(path)
    return files


def _mark_crossings(ax, cr):
    for t in cr:
        ax.axvline(t, color="r", ls=":", lw=1)


def _torques_figure(ax, p, s, cr, title):
    for i in range(2):
        ax.plot(s["t_cmd"], s["tau"][:, i], label=f"actuator {i + 1}")
    _mark_crossings(ax, cr)
    if np.max(np.abs(s["tau"])) > 100:
        ax.set_yscale("symlog", linthresh=10)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("commanded motor torque [N m]")
    ax.set_title(f"{title} motor torques")
    ax.legend()
    ax.grid(alpha=0.3)


def _path_figure(ax, p, s, cr, title):
    C, Cp = s["C"], s["C_plan"]
    pad = 0.07
    xs = np.concatenate([C[:, 0], Cp[:, 0]])
    ys = np.concatenate([C[:, 1], Cp[:, 1]])
    singular_loci(ax, p, (xs.min() - pad, xs.max() + pad), (ys.min() - pad, ys.max() + pad),
                  n=200)
    ax.plot(Cp[:, 0], Cp[:, 1], "k-", lw=4, alpha=0.25, label="planned")
    ax.plot(C[:, 0], C[:, 1], "b-", lw=1, label="measured")
    if cr:
        i = [int(np.argmin(np.abs(s["t"] - tc))) for tc in cr]
        ax.plot(Cp[i, 0], Cp[i, 1], "o", mfc="none", mec="r", ms=9,
                label="planned type 2 crossings")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{title} end-effector path")
    ax.legend(fontsize=8)


def _error_figure(ax, p, s, cr, title):
    ax.semilogy(s["t"], np.maximum(s["error"], 1e-16))
    _mark_crossings(ax, cr)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("|C - C_plan| [m]")
    ax.set_title(f"{title} tracking error")
    ax.grid(alpha=0.3, which="both")


def _linkage_figure(ax, p, s, cr, title):
    t, C, Cp = s["t"], s["C"], s["C_plan"]
    picks = [("start", 0), ("end", len(t) - 1)]
    if cr:
        picks.insert(1, ("crossing", int(np.argmin(np.abs(t - cr[0])))))
    colors = {"start": "tab:blue", "crossing": "tab:red", "end": "tab:green"}
    for name, i in picks:
        try:
            draw_linkage(ax, p, float(C[i, 0]), float(C[i, 1]), color=colors[name],
                         label=f"{name} (t = {t[i]:.3f} s)")
        except KinematicsError:
            pass
    ax.plot(Cp[:, 0], Cp[:, 1], "k--", lw=1, alpha=0.5, label="planned path")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{title} initial, singular and final positions")


def plot_table1(rows, path):
    """Table 1 of the paper: a row per case, a column per actuator, torque over time."""
    plt = _plt()
    fig, ax = plt.subplots(len(rows), 2, figsize=(10, 2.2 * len(rows)), sharex=True, squeeze=False)
    for r, (case, t, tau, crossing, finite) in enumerate(rows):
        for i in range(2):
            a = ax[r, i]
            a.plot(t, tau[:, i], lw=1)
            if crossing is not None:
                a.axvline(crossing, color="r", ls=":", lw=1)
            if np.max(np.abs(tau[:, i])) > 100:
                a.set_yscale("symlog", linthresh=10)
            a.grid(alpha=0.3)
            if r == 0:
                a.set_title(f"Actuator {i + 1}")
            if i == 0:
                a.set_ylabel(f"Case ({case})\ntau [N m]")
    for i in range(2):
        ax[-1, i].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_robustness(results, names, rows, summary, sensitivity, out_dir):
    """The study's plots: error_distribution.png (per controller, the distribution of the max
    tracking error and of the distance to the goal) and sensitivity.png (Spearman rho of each
    drawn parameter with the error, per controller). Returns the paths."""
    import os
    plt = _plt()
    os.makedirs(out_dir, exist_ok=True)
    ctrl = list(summary)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for c in ctrl:
        for ax, key in zip(axes, ("error_max", "goal_distance")):
            v = np.sort([r[c][key] for r in results])
            v = np.where(np.isfinite(v), v, np.nan)
            ax.step(v * 1e3, np.arange(1, len(v) + 1) / len(v), where="post",
                    label=f"{c} (max {np.nanmax(v) * 1e3:.3g} mm)")
    axes[0].axvline(0.3, color="k", ls="--", lw=0.8)
    axes[0].axvline(0.1, color="k", ls=":", lw=0.8)
    axes[1].axvline(0.1, color="k", ls="--", lw=0.8)
    axes[0].set_xlabel("max tracking error |C - C_plan| (mm)")
    axes[1].set_xlabel("distance to the goal at T (mm)")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_ylabel("fraction of samples")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"robustness: {len(results)} plants, each controller on the same samples")
    fig.tight_layout()
    p1 = os.path.join(out_dir, "error_distribution.png")
    fig.savefig(p1, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    width = 0.8 / max(1, len(ctrl))
    x = np.arange(len(names))
    for j, c in enumerate(ctrl):
        rho = dict(sensitivity[c])
        ax.bar(x + j * width, [rho[n] for n in names], width, label=c)
    ax.set_xticks(x + 0.4 - width / 2, names, rotation=45, ha="right")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_ylabel("Spearman rho with the max tracking error")
    ax.set_title("which plant parameters matter (kinematic phases: cos of the phase)")
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    p2 = os.path.join(out_dir, "sensitivity.png")
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def plot_drive(d, path):
    """Torque-deflection curve, stiffness and motor friction of both joints."""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for i, j in enumerate(d["joints"], 1):
        ax[0].plot(d["e"] * 10800 / np.pi, j["T"], label=f"joint {i}")
        ax[1].plot(d["e"] * 10800 / np.pi, j["K"], label=f"joint {i}")
        ax[2].plot(d["w"], j["friction"], label=f"joint {i}")
    ax[0].set(xlabel="deflection (arcmin)", ylabel="T (N m)", title="torque-deflection")
    ax[1].set(xlabel="deflection (arcmin)", ylabel="dT/de (N m/rad)", title="stiffness")
    ax[2].set(xlabel="motor speed (rad/s)", ylabel="tau_f (N m)", title="motor friction")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
