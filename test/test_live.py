"""The live view (`fivebar watch --foxglove`, fivebar_bringup.live): the derived series against
the kinematics, the shipped Foxglove layout against its generator, and one realtime case D run
watched by a protocol-level client and by our page in headless Chromium."""
import json
import math
import os
import re
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from fivebar_bringup.live_series import LiveSeries
from fivebar_dynamics.plan_document import plan_document
from fivebar_planner.plan import build_plan, case_spec

from browser import ensure as ensure_browser

HERE = os.path.dirname(os.path.abspath(__file__))


@pytest.fixture(scope="module")
def doc_d():
    return json.loads(json.dumps(plan_document(build_plan(case_spec("D")), 0.0, 1000.0)))


def test_series_follows_the_plan_and_the_linkage(doc_d, paper):
    """Before a plan: C only. On the plan's own path: zero error, kappa_2 changes sign through 0
    at the crossing t_s (case D: left to right), and the joints A..E have the bars' lengths."""
    ls = LiveSeries()
    s = ls.sample(5_000_000, 0.1, 0.345)
    assert s["C"] == [0.1, 0.345] and s["error"] is s["kappa2"] is s["points"] is None
    ls.set_plan(doc_d)
    traj = ls.traj
    ts = traj.crossings[0].t_s
    k2 = []
    for t in (0.0, 0.5, ts - 0.01, ts + 0.01, 1.5, 2.0):
        c = traj.c_jet(traj.plan_time(t), 0)
        x, y = float(c[0][0]), float(c[1][0])
        s = ls.sample(int(round(t * 1e9)), x, y)
        assert s["error"] == pytest.approx(0.0, abs=1e-12)
        A, B, C, D, E = (np.array(q) for q in s["points"])
        for (u, v), L in zip(((A, B), (B, C), (E, D), (D, C)),
                             (paper.L1, paper.L2, paper.L4, paper.L3)):
            assert np.linalg.norm(v - u) == pytest.approx(L, abs=1e-12)
        k2.append(s["kappa2"])
    assert k2[0] > 0 and k2[2] > 0 > k2[3] and k2[-1] < 0
    c = traj.c_jet(traj.plan_time(ts), 0)
    assert abs(ls.sample(int(round(ts * 1e9)), float(c[0][0]), float(c[1][0]))["kappa2"]) < 1e-6
    s = ls.sample(int(1e9), 0.0, 0.25)
    cp = s["C_plan"]
    assert s["error"] == pytest.approx(math.hypot(cp[0], 0.25 - cp[1]), rel=1e-12)


def test_series_takes_c_from_the_joint_states_through_the_crossing(doc_d, paper):
    """Joint states along the plan (link angles and passive joints of the IK of C_plan): C by leg
    1's chain to 1e-12 m; without the passive joints, by the assembly mode nearest the
    extrapolation of the last two C's, which follows C through the type 2 crossing (left to
    right) to 1e-9 m; the torques from the efforts."""
    from fivebar_dynamics.kinematics import base_points, leg_point
    (ax, ay), (ex, ey) = base_points(paper)
    with_b, without_b = LiveSeries(), LiveSeries()
    for ls in (with_b, without_b):
        ls.set_plan(doc_d)
    traj = with_b.traj
    for k in range(0, 2001, 20):
        c = traj.c_jet(traj.plan_time(k * 1e-3), 0)
        x, y = float(c[0][0]), float(c[1][0])
        (bx, by), (dx, dy) = leg_point(paper, 1, x, y), leg_point(paper, 2, x, y)
        qa, qe = math.atan2(by - ay, bx - ax), math.atan2(dy - ey, dx - ex)
        jb = math.atan2(y - by, x - bx) - qa
        s = with_b.from_joint_state(k * 1_000_000, ["motor_1", "motor_2", "joint_a", "joint_b"],
                                    [0.0, 0.0, qa, jb], [1.5, -2.5, 0.0, 0.0])
        assert np.hypot(s["C"][0] - x, s["C"][1] - y) < 1e-12 and s["tau"] == [1.5, -2.5]
        s = without_b.from_joint_state(k * 1_000_000, ["joint_a", "joint_e"], [qa, qe], [])
        assert np.hypot(s["C"][0] - x, s["C"][1] - y) < 1e-9, k
    assert without_b.last_c[0] == pytest.approx(-0.1, abs=1e-9)


def test_the_shipped_layout_is_the_generated_one():
    """config/foxglove_layout.json is live_layout's output, and each topic it shows is one the
    suite publishes (or the live view's /fivebar/live)."""
    from fivebar_bringup.live_layout import layout_json
    with open(os.path.join(HERE, "..", "config", "foxglove_layout.json")) as f:
        shipped = f.read()
    assert shipped == layout_json(), "regenerate: python -m fivebar_bringup.live_layout"
    topics = set(re.findall(r'"(/[a-z_/]+)(?:\.|")', shipped))
    assert topics == {"/fivebar/markers", "/diagnostics", "/joint_states", "/fivebar/live",
                      "/fivebar/planner_status"}
    assert '"/robot1/joint_states.effort[0]"' in layout_json("robot1")


class Client(threading.Thread):
    """A Foxglove WebSocket client (subprotocol foxglove.sdk.v1) that subscribes to every channel
    it is offered and keeps (log time, payload) per topic until the server closes."""

    def __init__(self, url):
        super().__init__(daemon=True)
        self.url, self.got, self.channels, self.error = url, {}, {}, None

    def run(self):
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect
        subs = {}
        try:
            with connect(self.url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
                while True:
                    try:
                        m = ws.recv(timeout=1.0)
                    except TimeoutError:
                        continue
                    except ConnectionClosed:
                        return
                    if isinstance(m, str):
                        d = json.loads(m)
                        if d["op"] == "advertise":
                            new = [c for c in d["channels"] if c["id"] not in self.channels]
                            for c in new:
                                self.channels[c["id"]] = c
                                subs[len(subs) + 1] = c["topic"]
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": sid, "channelId": c["id"]} for sid, c in
                                zip(range(len(subs) - len(new) + 1, len(subs) + 1), new)]}))
                    elif m[0] == 1:             # message data: op, subscription, log time
                        sid, t = struct.unpack_from("<IQ", m, 1)
                        self.got.setdefault(subs[sid], []).append((t, bytes(m[13:])))
        except Exception as e:  # noqa: BLE001 - reported by the test
            self.error = e


def _recorded(path, topic):
    """The payloads of a topic in an MCAP recording, in log order."""
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return [m.data for _, ch, m in make_reader(f).iter_messages(log_time_order=True)
                if ch.topic == topic]


def _joints_from_states(p, q):
    """A..E from one joint state (link encoders joint_a, joint_e; passive joints joint_b,
    joint_d relative to them): the forward chain, independent of the page's IK of C."""
    a = np.array([-p.a, 0.0])
    e = np.array([p.a, 0.0])
    u = lambda t: np.array([math.cos(t), math.sin(t)])  # noqa: E731
    qa, qe, jb, jd = q["joint_a"], q["joint_e"], q["joint_b"], q["joint_d"]
    b = a + p.L1 * u(qa)
    d = e + p.L4 * u(qe)
    c1, c2 = b + p.L2 * u(qa + jb), d + p.L3 * u(qe + jd)
    assert np.linalg.norm(c1 - c2) < 1e-6            # the chain closes
    return [a, b, c1, d, e]


def _two_free_ports():
    """A port p such that p and p + 1 are free on loopback (the live view and its page)."""
    import socket
    for _ in range(50):
        with socket.socket() as a:
            a.bind(("127.0.0.1", 0))
            p = a.getsockname()[1]
            with socket.socket() as b:
                try:
                    b.bind(("127.0.0.1", p + 1))
                except OSError:
                    continue
        return p
    raise RuntimeError("no two adjacent free ports")


def _watched_run(tmp, mode, page):
    """A case D run in mode, recorded, with its live view (`fivebar run --foxglove 0`), the
    protocol client and (page, where the browser can be had) our page connected to it."""
    from rosutil import Proc, domain_id, fivebar_cmd
    browser = ensure_browser() if page else (None, "no page asked for")
    d = domain_id()
    rec = tmp / "run.mcap"
    port, view = 0, None
    if browser[0] is not None:
        # the browser first, on a known port: the page is loaded as soon as it is served, before
        # the plan starts, however long the browser takes to come up
        port = _two_free_ports()
        e = dict(os.environ, CHROMIUM=browser[0], PLAYWRIGHT_CORE=browser[1])
        view = subprocess.Popen(["node", os.path.join(HERE, "live_page.js"),
                                 f"http://127.0.0.1:{port + 1}/", str(tmp / "live_page.png"),
                                 "2.0", "180000"], env=e,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert view.stdout.readline().strip() == "ready", view.communicate(timeout=60)
    run = Proc(fivebar_cmd("run", "--case", "D", "--mode", mode, "--record", str(rec),
                           "--foxglove", str(port), "--json", "--digest", "--domain-id",
                           str(d), "--timeout", "150"), d, log=str(tmp / "run.log"))
    found = {}

    def ready():
        m = re.search(r"live view on (ws://\S+) .* page (http://\S+)", run.output())
        if m:
            found["ws"], found["page"] = m.groups()
        return bool(m) or run.p.poll() is not None
    end = time.monotonic() + 60
    try:
        while not ready() and time.monotonic() < end:
            time.sleep(0.05)
        assert found, run.output()[-3000:]
        client = Client(found["ws"])
        client.start()
        run.p.wait(180)
    except BaseException:
        if view is not None:
            view.kill()
            view.communicate()
        raise
    finally:
        out = run.stop()
    client.join(30)
    shown = None
    if view is not None:
        so, se = view.communicate(timeout=200)
        assert view.returncode == 0, se[-3000:]
        shown = json.loads(so)
    summary, log = None, out
    if "\n{" in out:          # the summary, then the log goes on (the run's verdict)
        start = out.index("\n{") + 1
        summary, end = json.JSONDecoder().raw_decode(out, start)
        log = out[:start] + "<the run's JSON summary>" + out[end:]
    return dict(rc=run.p.returncode, log=log, summary=summary, client=client, rec=rec,
                shown=shown, browser=browser, shot=tmp / "live_page.png")


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """Realtime, with the page."""
    return _watched_run(tmp_path_factory.mktemp("live"), "realtime", True)


@pytest.mark.ros
@pytest.mark.realtime
def test_a_client_receives_every_joint_state_of_the_plan(live_run):
    """The protocol client gets 100 % of the plan's joint states at 1 kHz (stamps 0 .. 2 s on the
    1 ms grid, in order, the tick of t = 0 repeated before the start), byte for byte as the
    recorder took them; the run keeps 0 underruns and its exit status 0; /fivebar/live follows
    the plan within 10 um and crosses kappa_2 = 0."""
    assert live_run["rc"] == 0, live_run["log"][-6000:]
    s = live_run["summary"]
    assert s["sim"]["underruns"] == "0" and s["reached_goal"]
    c = live_run["client"]
    assert c.error is None, c.error
    schema = {ch["topic"]: (ch["schemaName"], ch["encoding"]) for ch in c.channels.values()}
    assert schema["/joint_states"] == ("sensor_msgs/msg/JointState", "cdr")
    from fivebar_common import cdr
    t0, T = s["t_start"], s["duration"]
    lo, hi = int(round(t0 * 1e9)), int(round((t0 + T) * 1e9))

    def in_plan(payloads):
        return [b for b in payloads if lo <= cdr.Reader(b).time() <= hi]
    got = in_plan([b for _, b in c.got["/joint_states"]])
    stamps = [cdr.Reader(b).time() for b in got]
    # every period of the plan, in order (the tick of t = 0 repeats while the drives wait)
    assert all(a <= b for a, b in zip(stamps, stamps[1:]))
    assert sorted(set(stamps)) == list(range(lo, hi + 1, 1_000_000))
    # byte for byte the recorder's, stamp by stamp (how often the waiting tick came before
    # each reader matched differs)

    def by_stamp(payloads):
        out = {}
        for b in payloads:
            out.setdefault(cdr.Reader(b).time(), set()).add(b)
        return out
    assert by_stamp(got) == by_stamp(in_plan(_recorded(live_run["rec"], "/joint_states")))
    # log time: the sim time of the drives' newest output, never behind a state's own stamp
    assert all(t >= cdr.Reader(b).time() for t, b in c.got["/joint_states"])
    live = [json.loads(b) for _, b in c.got["/fivebar/live"]]
    during = [x for x in live if x["plan_time"] is not None and 0 <= x["plan_time"] <= T]
    assert len(during) >= 0.9 * 50 * T
    assert max(x["error"] for x in during) <= 10e-6
    assert during[0]["kappa2"] > 0 > during[-1]["kappa2"]


@pytest.mark.ros
@pytest.mark.realtime
def test_the_page_draws_the_published_joint_positions(live_run, paper):
    """Our page in headless Chromium during the run: at six instants spread over the plan, the
    joints it drew (screen pixels) are within one pixel of those the published joint states give
    through the forward chain; its screenshot is kept."""
    if live_run["shown"] is None:
        pytest.skip(live_run["browser"][1])
    from fivebar_common import cdr
    shown = live_run["shown"]
    assert shown["topic"] == "/fivebar/live" and shown["samples"] > 50
    states = {}
    for b in _recorded(live_run["rec"], "/joint_states"):
        t, names, q, _, _ = cdr.decode_joint_state(b)
        states[t] = dict(zip(names, q))
    t0, T = live_run["summary"]["t_start"], live_run["summary"]["duration"]
    drawn = [f for f in shown["drawn"] if t0 <= f["t"] <= t0 + T]
    assert len(drawn) >= 20, (t0, T, shown["samples"], [f["t"] for f in shown["drawn"]])
    for f in (drawn[int(i)] for i in np.linspace(0, len(drawn) - 1, 6)):
        a, b, c, d, e, f_ = f["ctm"]
        want = [(a * x + c * y + e, b * x + d * y + f_)
                for x, y in _joints_from_states(paper, states[int(round(f["t"] * 1e9))])]
        assert np.max(np.abs(np.array(f["px"]) - np.array(want))) <= 1.0, (f, want)
    shot = live_run["shot"]
    assert shot.stat().st_size > 10_000
    print(f"screenshot: {shot}")


@pytest.mark.ros
def test_in_lockstep_the_view_takes_the_drives_sample_and_changes_nothing(tmp_path,
                                                                          case_d_recording):
    """Lockstep with a client on every channel: the run is the recorded case D run bit for bit
    (its digest); the client's joint states are the drives' sample (fivebar/joint_states_sampled,
    which the recording leaves out): in order, every 20 ms of sim time once it is followed (here
    from 0.5 s, the view discovering it takes up to 0.25 s of wall time), each byte for byte the
    recorded one of its stamp; log times are the drives' sim time, never behind a joint state's
    stamp; /fivebar/live within 10 um, in the plan's assembly mode on each side of the crossing."""
    from fivebar_common import cdr
    from mcap.reader import make_reader
    r = _watched_run(tmp_path, "lockstep", False)
    assert r["rc"] == 0, r["log"][-6000:]
    s = r["summary"]
    assert s["joint_states_digest"] == case_d_recording[1]["joint_states_digest"]
    assert s["reached_goal"]
    c = r["client"]
    assert c.error is None, c.error
    got = c.got["/joint_states"]
    stamps = [cdr.Reader(b).time() for _, b in got]
    assert all(a <= b for a, b in zip(stamps, stamps[1:]))     # the tick of t = 0 repeats
    late = sorted({t for t in stamps if 500_000_000 <= t <= 2_000_000_000})
    assert late == list(range(500_000_000, 2_000_000_001, 20_000_000))
    recorded = {cdr.Reader(b).time(): b for b in _recorded(r["rec"], "/joint_states")}
    assert all(recorded[cdr.Reader(b).time()] == b for _, b in got)
    assert all(t >= stamp for (t, _), stamp in zip(got, stamps))
    for topic, msgs in c.got.items():
        assert all(a[0] <= b[0] for a, b in zip(msgs, msgs[1:])), topic
    with open(r["rec"], "rb") as f:
        topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    assert "/joint_states" in topics and "/fivebar/joint_states_sampled" not in topics
    live = [json.loads(b) for _, b in c.got["/fivebar/live"]]
    during = [x for x in live if x["plan_time"] is not None and 0 <= x["plan_time"] <= 2.0]
    assert during and max(x["error"] for x in during) <= 10e-6
    # the assembly mode on each side of the crossing (lockstep outruns the client's discovery
    # by a varying part of the plan: a loaded CI once saw its first sample after t_s)
    t_s = s["crossings"][0]["t_s"] - s["t_start"]
    assert during[-1]["plan_time"] > t_s + 0.5
    assert all(x["kappa2"] > 0 if x["plan_time"] < t_s - 0.05 else x["kappa2"] < 0
               for x in during if abs(x["plan_time"] - t_s) > 0.05)


@pytest.mark.ros
def test_a_recording_gets_the_live_series_for_playback(tmp_path, case_d_recording):
    """`fivebar mcap live`: the copy holds every recorded message unchanged (topic, log and
    publish time, sequence, bytes) and /fivebar/live at 50 Hz of the joint states' stamps, the
    recorded plan from the first (its log time may follow the first states'), whose C is the
    drives' own fivebar/end_effector at the same stamp (1e-9 m), within 10 um of the plan,
    kappa_2 through 0 at the crossing; every topic of the shipped layout is in the copy."""
    from mcap.reader import make_reader

    from fivebar_bringup.live_layout import layout_json
    from fivebar_common import cdr
    rec, out = case_d_recording[0], tmp_path / "d.live.mcap"
    r = subprocess.run([os.path.join(sys.prefix, "bin", "fivebar"), "mcap", "live", str(rec),
                        "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]

    def messages(path):
        with open(path, "rb") as f:
            return [(ch.topic, ch.message_encoding, m.log_time, m.publish_time, m.sequence,
                     m.data) for _, ch, m in make_reader(f).iter_messages(log_time_order=True)]
    before, after = messages(rec), messages(out)
    assert [m for m in after if m[0] != "/fivebar/live"] == before
    live = [json.loads(m[5]) for m in after if m[0] == "/fivebar/live"]
    assert all(m[1] == "json" for m in after if m[0] == "/fivebar/live")
    ee = {cdr.Reader(m[5]).time(): m[5] for m in before if m[0] == "/fivebar/end_effector"}
    stamps = [int(round(x["t"] * 1e9)) for x in live]
    assert all(b - a == 20_000_000 for a, b in zip(stamps, stamps[1:]))
    assert stamps[0] == 0 and all(x["plan_time"] is not None for x in live)
    during = [x for x in live if 0 <= x["plan_time"] <= 2.0]
    assert len(during) == 101 and f"{len(live)} samples" in r.stdout
    for x, t in zip(live, stamps):
        if x["C"] is not None and t in ee:
            px, py = struct.unpack_from("<2d", ee[t], len(ee[t]) - 24)
            assert math.hypot(x["C"][0] - px, x["C"][1] - py) < 1e-9, x
    assert max(x["error"] for x in during) <= 10e-6
    assert during[0]["kappa2"] > 0 > during[-1]["kappa2"]
    shown = set(re.findall(r'"(/[a-z_/]+)(?:\.|")', layout_json()))
    assert shown <= {m[0] for m in after}, shown - {m[0] for m in after}


@pytest.mark.ros
def test_a_taken_port_is_bad_input_and_nothing_starts():
    """--foxglove on a port that is taken: status 2, the option and the port named, and no node
    started (the view's thread raises its server's error to the run before the nodes)."""
    import socket
    from rosutil import fivebar
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = fivebar("run", "--case", "D", "--foxglove", str(port), timeout=120)
    assert r.returncode == 2, r.stderr[-3000:]
    assert f"--foxglove {port} on 127.0.0.1: cannot serve" in r.stderr
    nodes = ("joint_sim_node", "dynamics_node", "planner_node")
    assert not any(f"[{n}]" in r.stderr for n in nodes), r.stderr[-3000:]
