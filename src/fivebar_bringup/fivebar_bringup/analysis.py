"""Offline analysis of a recorded run: any rosbag2 MCAP with the suite's topics, or a bag from
hardware that holds only `joint_states` (C then comes from the link encoders by forward
kinematics, the plan from the bag or from `--plan`, the time origin from the plan or
`--t-start`). The result says which source each figure came from (`sources`)."""
from __future__ import annotations

import contextlib

import hashlib
import json
import math
from collections import defaultdict

import numpy as np

from fivebar_common import cdr
from fivebar_common.ros_interface import (AFTER_PLAN_KEYS, DRIVES_STATUS, stamp_to_ns,
                                          status_namespace, status_report, window_stamps)
from fivebar_dynamics.kinematics import KinematicsError, type1_measures, type2_measure
from fivebar_dynamics.plan_document import robot_from_document, trajectory_from_document
from fivebar_sim import metrics

SUITE = ("fivebar/end_effector", "joint_states", "fivebar/joint_command", "fivebar/plan")


class AnalysisError(ValueError):
    pass


def joint_states_digest(raw, end_ns):
    """SHA-256 of the serialized joint states stamped up to end_ns, in stamp order (one per
    stamp, the last received): equal for two runs exactly when they published the same states.
    Returns (hex digest, count)."""
    by_stamp = {cdr.Reader(b).time(): bytes(b) for b in raw}
    keys = sorted(k for k in by_stamp if k <= end_ns)
    h = hashlib.sha256()
    for k in keys:
        h.update(by_stamp[k])
    return h.hexdigest(), len(keys)


def _suffix(topics, name, namespace=None):
    """The recorded topic that is `name` in some namespace (/name or /ns/name), or in the given
    one; AnalysisError when several robots' are recorded and none is given."""
    if name in ("diagnostics", "clock") and f"/{name}" in topics and namespace is None:
        return f"/{name}"
    if namespace is not None:
        ns = namespace.strip("/")
        want = f"/{ns}/{name}" if ns else f"/{name}"
        if name == "diagnostics" and want not in topics:
            want = "/diagnostics"
        return want if want in topics else None
    cands = [t for t in topics if t == "/" + name or t.endswith("/" + name)]
    if len(cands) > 1 and name in SUITE:
        spaces = sorted({c[: -len(name) - 1] or "/" for c in cands})
        raise AnalysisError(f"the recording holds {name} of several robots (namespaces "
                            f"{', '.join(spaces)}): choose one with --namespace")
    return sorted(cands, key=len)[0] if cands else None


@contextlib.contextmanager
def open_recording(path):
    """(mcap reader, its summary or None) of an MCAP file or a bag directory's file, open for
    the block; AnalysisError naming the file where it cannot be read."""
    from mcap.reader import make_reader

    from .mcap_io import resolve_mcap
    path = resolve_mcap(path)
    try:
        f = open(path, "rb")
    except OSError as e:
        raise AnalysisError(f"cannot read {path}: {e.strerror}") from None
    with f:
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
        except Exception as e:  # noqa: BLE001 - any reader failure is a bad file for the user
            raise AnalysisError(f"{path} is not a readable MCAP file ({e}); for a killed "
                                f"recording try `fivebar mcap recover`") from None
        yield reader, summary


def load(path, progress=None, namespace=None):
    """Decode the suite's topics of an MCAP file into arrays; stats for every topic. namespace:
    the robot's, where the file holds several."""
    from mcap_ros2.decoder import DecoderFactory

    with open_recording(path) as (reader, summary):
        topics = {c.topic: c for c in summary.channels.values()} if summary else {}
        names = {n: _suffix(topics, n, namespace) for n in SUITE + ("fivebar/feedforward",
                                                                    "diagnostics", "clock")}
        if names["fivebar/end_effector"] is None and names["joint_states"] is None:
            raise AnalysisError(f"{path} holds none of the suite's topics ({', '.join(SUITE)}); "
                                f"it has: {', '.join(sorted(topics)) or 'no topics'}")
        stats = defaultdict(list)
        data = defaultdict(list)
        want = {v: k for k, v in names.items() if v}
        factory = DecoderFactory()
        decoders = {}
        n = 0
        times = defaultdict(list)
        # in the file's order, then each stream put in log-time order (ties in the file's order,
        # as the reader's own merge would put them: its heap took a third of the time)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            stats[channel.topic].append(message.log_time)
            key = want.get(channel.topic)
            if key is not None:
                dec = decoders.get(channel.id)
                if dec is None:
                    dec = decoders[channel.id] = _decoder(factory, channel, schema)
                data[key].append(dec(message.data))
                times[key].append(message.log_time)
                if key == "joint_states":
                    data["joint_states_raw"].append(message.data)
            n += 1
            if progress and n % 200_000 == 0:
                progress(n)
        for key, t in times.items():
            order = _log_time_order(t)
            if order is not None:
                data[key] = [data[key][i] for i in order]
                if key == "joint_states":
                    data["joint_states_raw"] = [data["joint_states_raw"][i] for i in order]
        for t in stats.values():
            t.sort()                # linear where already in order (a run)
        counts = (summary.statistics.channel_message_counts if summary and summary.statistics
                  else {})
        all_counts = {c.topic: counts.get(cid, 0) for cid,
                      c in summary.channels.items()} if summary else {}
    return names, data, stats, all_counts


def _log_time_order(t):
    """Indices that put log times t in order, ties kept in place; None when t is in order."""
    a = np.asarray(t, dtype=np.int64)
    if len(a) < 2 or bool(np.all(a[1:] >= a[:-1])):
        return None
    return np.argsort(a, kind="stable").tolist()


def _decoder(factory, channel, schema):
    """The channel's decoder: for the per-period types in CDR, fivebar_common.cdr's (the same
    values, a tenth of the time), falling back per message to mcap_ros2's generic one, whose
    verdict on bytes that are not the type's stands."""
    generic = factory.decoder_for(channel.message_encoding, schema)
    fast = (cdr.VALUE_DECODERS.get(schema.name) if schema is not None
            and channel.message_encoding == "cdr" else None)
    if fast is None:
        return generic

    def decode(data):
        try:
            return fast(data)
        except cdr.CdrError:
            return generic(data)
    return decode


def topic_table(stats, all_counts):
    rows = []
    for topic in sorted(all_counts):
        t = np.array(stats.get(topic, []), dtype=np.int64)
        row = {"topic": topic, "count": all_counts[topic]}
        if len(t) > 1:
            d = np.diff(t) * 1e-9
            span = (t[-1] - t[0]) * 1e-9
            row.update(rate_hz=(len(t) - 1) / span if span > 0 else None, max_gap_s=float(d.max()))
        rows.append(row)
    return rows


def analyze_data(plan_doc, ee, cmd, js=None, diag=None, drive=None):
    """The run summary from decoded streams: ee/cmd {stamp_ns: ...}, js {stamp_ns: (p, v, e)};
    drive: the harmonic drives' description (None: the paper's linear springs), for the motor
    angle error and the springs' energy."""
    out = {}
    if plan_doc is None:
        raise AnalysisError("the recording holds no fivebar/plan: nothing to compare with")
    p = robot_from_document(plan_doc)
    traj, t_start, rate, plan_id = trajectory_from_document(plan_doc, p)
    out.update(robot=p.to_dict(), plan_id=plan_id, case=plan_doc["spec"]["case"],
               model=plan_doc["spec"]["model"],
               degree=plan_doc["degree"], t_start=t_start, duration=traj.T,
               crossings=[{"t_s": c.t_s + t_start,
                           "condition_met": c.condition_met} for c in traj.crossings])
    if not ee:
        raise AnalysisError("the recording holds no fivebar/end_effector messages")
    keys = sorted(ee)
    t_all = np.array(keys) * 1e-9
    C_all = np.array([ee[k] for k in keys])
    during = metrics.plan_mask(t_all, t_start, traj.T)
    if not during.any():
        raise AnalysisError(f"no fivebar/end_effector message within the plan (t "
                            f"= {t_start:.3f} .. {t_start + traj.T:.3f} s; the "
                            f"samples span {t_all[0]:.3f} .. {t_all[-1]:.3f} s)")
    t, C = t_all[during], C_all[during]
    c = traj.c_jet(traj.plan_time(t - t_start), 0)
    Cp = np.column_stack([c[0][0], c[1][0]])
    k2 = type2_measure(p, C[:, 0], C[:, 1])
    try:
        k11, k12 = type1_measures(p, C[:, 0], C[:, 1])
        k1 = np.minimum(np.abs(k11), np.abs(k12))
    except KinematicsError:
        k1 = np.full(len(t), np.nan)
    ts = traj.crossings[0].t_s + t_start if traj.crossings else None
    out.update(samples=len(t), t_first=float(t[0]), t_last=float(t[-1]))
    out.update(metrics.tracking(t, C, Cp, plan_doc["spec"]["goal"], ts))
    cov = metrics.coverage(t, t_start, traj.T)
    out["coverage"] = cov
    if not cov["complete"]:
        # no verdict from data that did not arrive: the goal is judged by the drives' report
        out["reached_goal"] = None
        out["incomplete"] = (f"the end-effector samples cover t = {t[0]:.3f} .. {t[-1]:.3f} s of "
                             f"the plan's {t_start:.3f} .. {t_start + traj.T:.3f} s: "
                             f"{cov['samples_missing']} of {cov['samples_expected']} missing")
    out.update(metrics.assembly(k2), time_near_type2_s=metrics.time_near(t, k2),
               time_near_type1_s=metrics.time_near(t, k1))
    later = metrics.after_mask(t_all, t_start, traj.T)
    out.update(metrics.after_plan(t_all[later], C_all[later], C[-1]))
    if traj.crossings:
        out["crossing_condition_met"] = all(c.condition_met for c in traj.crossings)
    out["series"] = {"t": t, "C": C, "C_plan": Cp, "error": np.hypot(*(C - Cp).T), "kappa2": k2}
    if cmd:
        out.update(_command_metrics(cmd, traj, t_start, out["series"]))
    if js:
        out.update(_joint_metrics(p, traj, t_start, js, cmd, dict(zip(keys, C_all)), drive))
    if diag:
        out["sim"] = diag
    return out


def _command_metrics(cmd, traj, t_start, series) -> dict:
    """Peak commands within the plan and their times (series t_cmd, tau: the plan's commands, as
    the other series); the peak near the crossing against the peak elsewhere in the plan.
    `commands` counts every command received."""
    ck = sorted(cmd)
    tc_all = np.array(ck) * 1e-9
    tau_all = np.array([cmd[k][:2] for k in ck], dtype=float)
    during = metrics.plan_mask(tc_all, t_start, traj.T)
    out = {"commands": len(ck)}
    if not during.any():
        return out
    tc, tau = tc_all[during], tau_all[during]
    series.update(t_cmd=tc, tau=tau)
    peak_i = np.argmax(np.abs(tau), axis=0)
    out["peak_command"] = np.max(np.abs(tau), axis=0).tolist()
    out["peak_command_time"] = [float(tc[j]) for j in peak_i]
    if traj.crossings:
        near = np.abs(tc - (traj.crossings[0].t_s + t_start)) < 0.05
        if near.any() and (~near).any():
            out["torque_ratio_near_crossing"] = float(np.max(np.abs(tau[near])) /
                                                      max(np.max(np.abs(tau[~near])), 1e-12))
    return out


def _joint_metrics(p, traj, t_start, js, cmd, ee, drive=None) -> dict:
    """From joint states within the plan: peak applied torque, the periods whose applied torque
    is not the commanded feedforward (the drives' feedback or a torque limit: a recording does
    not say which), link and motor errors against the feedforward's (through `drive`), and the
    energy balance (flexible joints; the springs' energy from `drive`'s curve)."""
    keys = np.array(sorted(js), dtype=np.int64)
    jk = keys[metrics.plan_mask(keys * 1e-9, t_start, traj.T)].tolist()
    if not jk:
        return {}
    pos, vel, eff = (np.array([js[k][i] for k in jk], dtype=float) for i in range(3))
    tj = np.array(jk) * 1e-9
    out = {"peak_applied": np.max(np.abs(eff[:, :2]), axis=0).tolist()}
    ck = np.array(sorted(cmd), dtype=np.int64) if cmd else np.zeros(0, dtype=np.int64)
    if len(ck) > 1:
        # a joint state at t carries the torque applied over the period that ends at t
        period = int(np.min(np.diff(ck)))
        demand = np.array([cmd.get(k - period, (np.nan, np.nan))[:2] for k in jk[1:]],
                          dtype=float).reshape(-1, 2)
        sat = np.abs(demand - eff[1:, :2]) > 1e-9 * np.maximum(1.0, np.abs(demand))
        out["off_command_periods"] = int(np.sum(np.any(sat & np.isfinite(demand), axis=1)))
    try:
        from fivebar_dynamics.feedforward import feedforward
        ffp = feedforward(p, traj, traj.plan_time(tj - t_start), drive=drive)
        out["link_error_max"] = float(np.max(np.abs(pos[:, 2:4] - ffp.q[0].T)))
        fin = np.isfinite(ffp.qa[0]).all(axis=0)
        if fin.any():
            out["motor_error_max"] = float(np.max(np.abs(pos[fin, 0:2] - ffp.qa[0].T[fin])))
    except (KinematicsError, ValueError):
        pass
    both = [j for j, k in enumerate(jk) if k in ee]
    if not p.rigid and len(both) > 3:
        out["energy_balance_rel"] = _energy_balance(p, tj[both],
                                                    np.array([ee[jk[j]] for j in both]),
                                                    pos[both], vel[both], eff[both], drive)
        out["energy_note"] = ("from sampled states: link velocity by finite "
                              "differences, work by the trapezoid rule "
                              "(discretisation error of order the period squared)")
        if drive is not None and any(x > 0 for x in drive.coulomb + drive.stribeck
                                     + drive.viscous + drive.hysteresis):
            out["energy_note"] += ("; the drives' friction and hysteresis dissipate: the "
                                   "residual is then mostly their losses, not recorded")
    return out


def spring_energy(p, q_d, q_a, drive=None):
    """Both springs' stored energy (J) at link angles q_d and motor angles q_a (N, 2): the
    paper's k e^2 / 2, or the drives' curve V(e) with e = q_d + q_a / n - eps(q_a)."""
    if drive is None or drive.linear:
        return p.spring_energy(q_d[:, 0], q_a[:, 0]) + p.spring_energy(q_d[:, 1], q_a[:, 1])
    from fivebar_dynamics.harmonic_drive import curve_torque
    total = np.zeros(len(q_d))
    for i in range(2):
        A, ph = drive.kinematic_error[i], drive.kinematic_error_phase[i]
        e = q_d[:, i] + q_a[:, i] / p.n - A * np.sin(2.0 * q_a[:, i] + ph)
        k0, b, dk, w = drive.curve(p.k, i)
        total += np.array([curve_torque(k0, b, dk, w, x)[1] for x in e])
    return total


def _energy_balance(p, t, C, pos, vel, eff, drive=None) -> float:
    """Links + motors + springs against the work of the applied motor torques."""
    from fivebar_dynamics.dynamics import link_kinetic_energy
    from fivebar_dynamics.kinematics import leg_jets
    vC = np.gradient(C, t, axis=0)
    lj = leg_jets(p, ([C[:, 0], vC[:, 0]], [C[:, 1], vC[:, 1]]))
    T = link_kinetic_energy(p, (lj.P[0][1], lj.P[1][1]), (vC[:, 0], vC[:, 1]), (lj.Q[0][1],
                                                                                lj.Q[1][1]))
    Tm = 0.5 * p.I_a * (vel[:, 0] ** 2 + vel[:, 1] ** 2)
    Vs = spring_energy(p, pos[:, 2:4], pos[:, 0:2], drive)
    power = (eff[1:, 0] * 0.5 * (vel[1:, 0] + vel[:-1, 0])
             + eff[1:, 1] * 0.5 * (vel[1:, 1] + vel[:-1, 1]))
    W = np.concatenate([[0.0], np.cumsum(power * np.diff(t))])
    return metrics.energy_balance(T + Tm + Vs, W)


def interleaved(stamped) -> dict:
    """Signs of a second source in one stream, from (stamp_ns, payload) in arrival order: a
    stamp published twice with different content, or stamps that go back. One source of ours
    publishes each stamp once, in order."""
    seen, conflicts, back, last = {}, 0, 0, None
    for k, body in stamped:
        if k in seen:
            conflicts += seen[k] != body
        elif last is not None and k < last:
            back += 1
        seen.setdefault(k, body)
        last = k if last is None else max(last, k)
    return {"conflicting_stamps": conflicts, "stamps_back": back}


def _start_mode(p, doc) -> str:
    """The assembly mode at the plan's start C0 ('left' or 'right')."""
    from fivebar_dynamics.kinematics import mode_of
    x, y = doc["spec"]["start"]
    return mode_of(float(type2_measure(p, float(x), float(y))))


def commands_of(windows) -> dict:
    """{stamp_ns: (tau_ff1, tau_ff2)} from command windows (the first one sent for each period)."""
    cmd = {}
    for m in windows:
        names = list(m.joint_names)
        try:
            i1, i2 = names.index("motor_1"), names.index("motor_2")
        except ValueError:
            continue
        for t, pt in zip(window_stamps(m), m.points):
            if len(pt.effort) == len(names):
                cmd.setdefault(t, (pt.effort[i1], pt.effort[i2]))
    return cmd


JOINTS4 = ("motor_1", "motor_2", "joint_a", "joint_e")
PASSIVE = ("joint_b", "joint_d")


def _values(seq, ix):
    """The entries of a JointState array at indices ix, NaN where the array is too short (ROS
    allows empty velocity and effort arrays)."""
    return [float(seq[i]) if i < len(seq) else math.nan for i in ix]


def joint_table(messages) -> tuple:
    """({stamp_ns: (positions, velocities, efforts)} of motor_1, motor_2, joint_a, joint_e,
    {stamp_ns: (psi_1 - q_1, psi_2 - q_2)} where joint_b, joint_d are recorded, and the set of
    the names seen). Channels a message lacks are NaN."""
    js, passive, seen = {}, {}, set()
    for m in messages:
        order = {n: i for i, n in enumerate(m.name)}
        seen.update(order)
        if "joint_a" not in order or "joint_e" not in order:
            continue
        ix = [order.get(n, 1 << 30) for n in JOINTS4]
        k = stamp_to_ns(m.header.stamp)
        js[k] = (_values(m.position, ix), _values(m.velocity, ix), _values(m.effort, ix))
        if all(n in order for n in PASSIVE):
            passive[k] = tuple(_values(m.position, [order[n] for n in PASSIVE]))
    return js, passive, seen


def end_effector_from_joints(p, js, passive, start_mode) -> tuple:
    """{stamp_ns: C} from the link encoders by forward kinematics, and how: with the passive
    joints C = B + L2 (cos psi_1, sin psi_1) exactly; without them, of the two assembly modes
    the one continuous with the last two samples (the first sample: `start_mode`), so that C is
    tracked through each type 2 crossing."""
    from fivebar_dynamics.kinematics import chain_c, continuing_mode, dk
    keys = sorted(js)
    q = np.array([js[k][0][2:4] for k in keys], dtype=float)
    if passive and all(k in passive for k in keys):
        C = np.column_stack(chain_c(p, q[:, 0], np.array([passive[k][0] for k in keys])))
        how = "joint_states: link encoders and passive joints (joint_a, joint_b), exact"
    else:
        try:
            branches = [np.column_stack(dk(p, q[:, 0], q[:, 1], m)) for m in ("left", "right")]
        except KinematicsError as e:
            raise AnalysisError(f"the link encoders (joint_a, joint_e) give no closed chain: "
                                f"{e}") from None
        C = np.empty_like(branches[0])
        cur = 0 if start_mode == "left" else 1
        for i in range(len(keys)):
            if i >= 2:
                cur = continuing_mode([b[i] for b in branches], C[i - 1], C[i - 2])
            C[i] = branches[cur][i]
        how = ("joint_states: link encoders (joint_a, joint_e) by forward kinematics, the "
               "assembly mode tracked by continuity")
    return {k: (float(c[0]), float(c[1])) for k, c in zip(keys, C)}, how


def plan_from_file(path, robot=None) -> dict:
    """A plan document from `--plan`: a plan document (JSON or YAML, format fivebar.plan/1) or a
    plan file as `fivebar plan --plan-file` takes it (solved here, t_start 0, rate 1 kHz)."""
    import yaml

    from fivebar_dynamics.params import RobotParams
    from fivebar_dynamics.plan_document import plan_document
    from fivebar_planner.plan import PlanError, PlanSpec, build_plan, case_spec
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
    except OSError as e:
        raise AnalysisError(f"cannot read --plan {path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise AnalysisError(f"--plan {path} is neither JSON nor YAML: {e}") from None
    if not isinstance(doc, dict):
        raise AnalysisError(f"--plan {path} must hold a mapping (a plan file or a plan document)")
    if doc.get("format") == "fivebar.plan/1":
        return doc
    known = {f for f in PlanSpec.__dataclass_fields__}
    unknown = sorted(set(doc) - known)
    if unknown:
        raise AnalysisError(f"--plan {path}: unknown key(s) {unknown}; a plan file has "
                            f"{sorted(known - {'case'})} or case, a plan document format "
                            f"fivebar.plan/1")
    kw = {k: (tuple(tuple(v) if isinstance(v, list) else v for v in val)
              if isinstance(val, list) else val) for k, val in doc.items()}
    try:
        case = kw.pop("case", None)
        spec = case_spec(case, **kw) if case else PlanSpec(**kw)
        plan = build_plan(spec, robot or RobotParams())
    except (PlanError, TypeError, ValueError) as e:
        raise AnalysisError(f"--plan {path}: {e}") from None
    return plan_document(plan, 0.0, 1000.0)


def drives_at_end(reports, t_end):
    """The drives' report at the plan's end (the first whose sim_time is at or past t_end, s on
    the drives' clock; else their last) and their last one after it (None: there is none), as the
    run's observer keeps them, so that how long a run lingers after its plan changes neither."""
    def sim_time(r):
        try:
            return float(r.get("sim_time", "nan"))
        except ValueError:
            return math.nan             # a report that is not ours: not a clock
    at = next((r for r in reports if sim_time(r) >= t_end - 1e-9), None)
    if at is None:
        return (reports[-1] if reports else {}), None
    return at, (reports[-1] if reports[-1] is not at else None)


def _shift(table, by_ns):
    return {k - by_ns: v for k, v in table.items()} if by_ns else table


def seconds_to_ns(text) -> int:
    """Exact integer ns of a decimal time in s (a float has 0.2 us steps at wall-clock times)."""
    from decimal import Decimal, InvalidOperation
    try:
        v = Decimal(str(text))
    except InvalidOperation:
        raise ValueError(f"{text!r} is not a time in s") from None
    if not v.is_finite() or v < 0:
        raise ValueError(f"{text!r} is not a finite time >= 0 s")
    return int((v * 1_000_000_000).to_integral_value())


def analyze(path, progress=None, plan=None, t_start_ns=None, namespace=None,
            plan_id=None, drive=None) -> dict:
    """The run's summary from a recording. plan: a plan document to compare with (else the
    recording's fivebar/plan: the one of plan_id, else the one the dynamics node followed last);
    t_start_ns: the plan's start on the recording's stamps, integer ns (else the document's
    t_start: sim time of our own runs); namespace: the robot's, where the file holds several;
    drive: the harmonic drives' description (a recording does not hold it; None: the paper's
    linear springs)."""
    names, data, stats, all_counts = load(path, progress, namespace)
    base = "joint_states" if names.get("joint_states") else "fivebar/end_effector"
    robot_ns = (names.get(base) or "/" + base)[: -len(base) - 1]     # "" or "/robot1"
    plans = {}
    for m in data.get("fivebar/plan", []):
        try:
            doc = json.loads(m.data)
            plans.setdefault(str(doc["plan_id"]), doc)
        except (ValueError, TypeError, KeyError):
            continue
    ee = {stamp_to_ns(m.header.stamp): (m.point.x,
                                        m.point.y) for m in data.get("fivebar/end_effector", [])}
    cmd = commands_of(data.get("fivebar/joint_command", []))
    js, passive, seen = joint_table(data.get("joint_states", []))
    reports, followed = [], None
    for m in data.get("diagnostics", []):
        for st in m.status:
            if status_namespace(st.name) != robot_ns:
                continue            # another robot's node on the global /diagnostics
            if DRIVES_STATUS in st.name:
                reports.append(status_report(st))
            elif "feedforward" in st.name:
                followed = {kv.key: kv.value for kv in st.values}.get("plan_id", followed)
    sources = {}
    if plan is not None:
        plan_doc, sources["plan"] = plan, "--plan"
    elif plan_id is not None:
        if plan_id not in plans:
            raise AnalysisError(f"the recording holds no plan {plan_id!r}: it holds "
                                f"{', '.join(plans) or 'none'}")
        plan_doc, sources["plan"] = plans[plan_id], f"the recording's fivebar/plan {plan_id}"
    else:
        plan_doc = plans.get(followed, next(iter(plans.values()), None))
        sources["plan"] = "the recording's fivebar/plan"
    if plan_doc is None:
        raise AnalysisError("the recording holds no fivebar/plan: give the plan to compare with "
                            "as --plan FILE (a plan file or a plan document)")
    try:
        p = robot_from_document(plan_doc)
    except ValueError as e:
        raise AnalysisError(f"the plan: {e}") from None
    doc_start = plan_doc.get("t_start", 0.0)
    shift = 0
    if t_start_ns is not None:
        shift = t_start_ns - int(round(float(doc_start) * 1e9))
        sources["time origin"] = (f"--t-start {t_start_ns // 10**9}.{t_start_ns % 10**9:09d} s "
                                  f"on the recording's stamps")
    else:
        sources["time origin"] = f"the plan's t_start ({float(doc_start):g} s)"
    ee, cmd, js, passive = (_shift(x, shift) for x in (ee, cmd, js, passive))
    if ee:
        sources["C"] = "fivebar/end_effector"
    else:
        if not data.get("joint_states"):
            raise AnalysisError(f"{path} holds neither fivebar/end_effector nor joint_states")
        if not js:
            raise AnalysisError(f"the joint states have no link encoders (joint_a, joint_e): C "
                                f"cannot be computed; they name {sorted(seen)}")
        start_mode = _start_mode(p, plan_doc)
        ee, sources["C"] = end_effector_from_joints(p, js, passive, start_mode)
    efforts = np.array([v[2][:2] for v in js.values()], dtype=float).reshape(-1, 2)
    if js and not np.isfinite(efforts).any():
        sources["applied torque"] = ("not recorded: joint_states carry no effort of motor_1, "
                                     "motor_2")
        js_for_metrics = {}
    else:
        if js:
            sources["applied torque"] = "joint_states effort of motor_1, motor_2"
        js_for_metrics = js
    sources["commands"] = ("fivebar/joint_command" if cmd else
                           "not recorded (no fivebar/joint_command)")
    sources["drives"] = ("the paper's linear springs (give a harmonic drive's description as "
                         "--robot)" if drive is None or drive.linear else
                         "the drive.* of --robot")
    t_all = [t for v in stats.values() for t in v]
    try:
        out = analyze_data(plan_doc, ee, cmd, js_for_metrics, None, drive)
    except AnalysisError as e:
        if shift == 0 and ee and min(ee) > 1e17:     # stamps of 1973 or later: wall clock
            raise AnalysisError(f"{e}; the stamps look like wall-clock time: give the plan's "
                                f"start on them as --t-start") from None
        raise
    diag, after = drives_at_end(reports, out["t_start"] + out["duration"] + shift * 1e-9)
    if diag:
        out["sim"] = diag
    if after:
        out["sim_after_plan"] = {k: after.get(k) for k in AFTER_PLAN_KEYS}
    out["sources"] = sources
    out["plans"] = [{"plan_id": k, "t_start": doc.get("t_start"), "duration":
                     doc.get("spec", {}).get("duration"), "start": doc.get("spec", {}).get(
                         "start"), "goal": doc.get("spec", {}).get("goal")}
                    for k, doc in sorted(plans.items(), key=lambda kv: kv[1].get("t_start", 0))]
    out["time_shift_s"] = shift * 1e-9
    talk = []
    for name, stamped in (
            ("joint_states", ((cdr.Reader(b).time(), bytes(b))
                              for b in data.get("joint_states_raw", []))),
            ("fivebar/end_effector", ((stamp_to_ns(m.header.stamp), (m.point.x, m.point.y))
                                      for m in data.get("fivebar/end_effector", [])))):
        sig = interleaved(stamped)
        if sig["conflicting_stamps"] or sig["stamps_back"]:
            talk.append(f"{name}: {sig['conflicting_stamps']} stamp(s) published twice with "
                        f"other values, {sig['stamps_back']} going back: a second source")
    out["recording_cross_talk"] = talk
    if data.get("joint_states_raw") and shift == 0:
        end = int(round((out["t_start"] + out["duration"]) * 1e9))
        out["joint_states_digest"], out["joint_states_count"] = joint_states_digest(
            data["joint_states_raw"], end)
    out["file"] = str(path)
    out["topics"] = topic_table(stats, all_counts)
    out["messages"] = int(sum(all_counts.values()))
    out["recording_duration_s"] = (max(t_all) - min(t_all)) * 1e-9 if t_all else 0.0
    return out
