"""What the live view costs the drives: case D through `fivebar run --record` (three processes +
recorder), each mode --repeat times, in turn: without the live view; with it (`--foxglove 0`) and
no client; with one protocol client subscribed to the channels the shipped layout shows
(config/foxglove_layout.json: what a Foxglove user with our layout reads); with one subscribed to
every channel (the command windows and setpoints too: readers on lockstep's critical path).

Realtime at 1 kHz: underruns and the servo loop's period lateness p99 (us). Lockstep: the
real-time factor. Printed per run, then the medians and their ratio to the run without (the
issue's bar, with a client: p99 and the lockstep factor within 10 %, 0 underruns).

    .venv/bin/python bench/bench_live.py [--repeat 3] [--modes realtime,lockstep]
        [--variants "no view" "layout client"]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

BIN = os.path.dirname(sys.executable)


def layout_topics():
    """The topics config/foxglove_layout.json shows."""
    here = os.path.dirname(os.path.abspath(__file__))
    with open(os.path.join(here, "..", "config", "foxglove_layout.json")) as f:
        return set(re.findall(r'"(/[a-z_/]+)(?:\.|")', f.read()))


def client(url, stop, counts, topics):
    """Subscribe to the channels of topics (None: every channel); count the messages until the
    server closes."""
    import struct

    from websockets.sync.client import connect
    subs = {}
    with connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        while not stop.is_set():
            try:
                m = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception:  # noqa: BLE001 - the server closed: the run is over
                return
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "advertise":
                    new = [c for c in d["channels"] if c["id"] not in subs.values()
                           and (topics is None or c["topic"] in topics)]
                    ids = range(len(subs) + 1, len(subs) + 1 + len(new))
                    subs.update({i: c["id"] for i, c in zip(ids, new)})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": i, "channelId": c["id"]} for i, c in zip(ids, new)]}))
            elif m[0] == 1:
                sid = struct.unpack_from("<I", m, 1)[0]
                counts[sid] = counts.get(sid, 0) + 1


VARIANTS = ("no view", "view, no client", "layout client", "all-channel client")


def one(mode, variant, domain):
    """(underruns, lateness p99 us, real-time factor, live messages) of one run; None, its log's
    tail printed, if it failed."""
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "run.log")
        cmd = [os.path.join(BIN, "fivebar"), "run", "--case", "D", "--mode", mode, "--record",
               os.path.join(tmp, "run.mcap"), "--json", "--domain-id", str(domain)]
        if variant != "no view":
            cmd += ["--foxglove", "0"]
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        with open(log, "w") as f:
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=f, text=True, env=env)
        counts, stop, th = {}, threading.Event(), None
        if variant.endswith("client") and variant != "view, no client":
            topics = layout_topics() if variant == "layout client" else None
            end = time.monotonic() + 60
            while time.monotonic() < end:
                m = re.search(r"live view on (ws://\S+)", open(log).read())
                if m:
                    th = threading.Thread(target=client, args=(m.group(1), stop, counts,
                                                               topics), daemon=True)
                    th.start()
                    break
                time.sleep(0.05)
        out, _ = p.communicate(timeout=300)
        stop.set()
        if th is not None:
            th.join(10)
        if p.returncode != 0:
            print(f"run failed ({p.returncode}): {open(log).read()[-3000:]}", flush=True)
            return None
        s = json.loads(out)
        sim = s["sim"]
        p99 = float(sim.get("period_lateness_p99_us", "nan"))
        return int(sim["underruns"]), p99, s["real_time_factor"], sum(counts.values())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--domain-id", type=int, default=97)
    ap.add_argument("--modes", default="realtime,lockstep")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS),
                    help=f"some of {VARIANTS}, the first being the reference")
    a = ap.parse_args()
    modes, variants = a.modes.split(","), a.variants
    if not set(modes) <= {"realtime", "lockstep"} or not set(variants) <= set(VARIANTS):
        ap.error(f"--modes: realtime, lockstep; --variants: {', '.join(VARIANTS)}")
    rows, failed = {}, []
    for mode in modes:
        for k in range(a.repeat):
            for variant in variants:
                r = one(mode, variant, a.domain_id)
                if r is None:
                    failed.append((mode, variant, k + 1))
                    continue
                rows.setdefault((mode, variant), []).append(r)
                print(f"{mode:9s} {variant:18s} run {k + 1}: "
                      f"underruns {r[0]}, lateness p99 {r[1]:.0f} us, real-time factor "
                      f"{r[2]:.3f}, {r[3]} messages to the client", flush=True)
    for mode, col, what in (("realtime", 1, "lateness p99 (us)"),
                            ("lockstep", 2, "real-time factor")):
        if mode not in modes or (mode, variants[0]) not in rows:
            continue
        off = np.median([r[col] for r in rows[(mode, variants[0])]])
        for variant in [v for v in variants[1:] if (mode, v) in rows]:
            on = np.median([r[col] for r in rows[(mode, variant)]])
            under = sum(r[0] for r in rows[(mode, variant)])
            print(f"{mode}: {what} median {off:.3f} with {variants[0]}, {on:.3f} with {variant}: "
                  f"ratio {on / off:.3f}; underruns {under}")
    for mode, variant, k in failed:
        print(f"failed: {mode} {variant} run {k} (left out of the medians)")
    if failed:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
