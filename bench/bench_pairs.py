"""Two realtime robots side by side in one domain, started at once: how often both pass.

Each pair is robot1 (case D) and robot2 (case B), recorded, under their own namespaces, either
way a user starts them: `fivebar run --namespace` (`--way run`) or `ros2 launch fivebar_bringup
fivebar.launch.py namespace:=` (`--way launch`, with RMW_FASTRTPS_PUBLICATION_MODE as `fivebar
run` sets it). `--hogs N` adds N busy loops at normal priority for the whole pair: a host busier
than the test suite's `alone` lane, where the pair tests run. A pair passes when both runs exit
0, each recording analyses as its own case with the goal reached, 0 underruns and 0 late
commands, and robot1's max abs(C - C_plan) is case D's offline one (1e-9 m).

    .venv/bin/python bench/bench_pairs.py [--way run|launch|both] [--repeat 4] [--hogs 0]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

from fivebar_bringup.cli.domains import ros_env

BIN = os.path.dirname(sys.executable)
CASES = (("robot1", "D"), ("robot2", "B"))


def _start(way, ns, case, rec, domain, log):
    if way == "run":
        cmd = [os.path.join(BIN, "fivebar"), "run", "--case", case, "--namespace", ns, "--mode",
               "realtime", "--domain-id", str(domain), "--record", rec]
    else:
        cmd = [os.path.join(BIN, "ros2"), "launch", "fivebar_bringup", "fivebar.launch.py",
               f"case:={case}", f"namespace:={ns}", f"record:={rec}", "mode:=realtime"]
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=ros_env(domain),
                            start_new_session=True)


def pair(way, domain, tmp, alone):
    """{ns: (exit status, summary or None)} of one pair."""
    procs = {}
    for ns, case in CASES:
        log = open(os.path.join(tmp, f"{way}_{ns}.log"), "w")
        procs[ns] = (_start(way, ns, case, os.path.join(tmp, f"{way}_{ns}.mcap"), domain, log),
                     log)
    out = {}
    for ns, case in CASES:
        p, log = procs[ns]
        try:
            rc = p.wait(timeout=300)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, 9)
            rc = p.wait()
        log.close()
        a = subprocess.run([os.path.join(BIN, "fivebar"), "analyze",
                            os.path.join(tmp, f"{way}_{ns}.mcap"), "--json"],
                           capture_output=True, text=True, timeout=300)
        s = json.loads(a.stdout) if a.returncode in (0, 3) and a.stdout else None
        ok = (rc == 0 and s is not None and s["case"] == case and s["reached_goal"]
              and s["sim"]["underruns"] == "0" and s["sim"]["late_commands"] == "0"
              and (case != "D" or abs(s["ee_error_max"] - alone) <= 1e-9))
        out[ns] = (rc, s, ok)
        os.remove(os.path.join(tmp, f"{way}_{ns}.mcap"))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--way", choices=("run", "launch", "both"), default="both")
    ap.add_argument("--repeat", type=int, default=4)
    ap.add_argument("--hogs", type=int, default=0, help="busy loops beside each pair")
    ap.add_argument("--domain-id", type=int, default=151)
    ap.add_argument("--logs", help="keep each failed pair's logs in this directory")
    args = ap.parse_args()
    from fivebar_dynamics.params import RobotParams
    from fivebar_planner.plan import build_plan, case_spec
    from fivebar_sim.simulate import SimConfig, simulate
    paper = RobotParams()
    alone = simulate(paper, build_plan(case_spec("D"), paper), SimConfig()).summary[
        "ee_error_max"]
    ways = ("run", "launch") if args.way == "both" else (args.way,)
    passed = {w: 0 for w in ways}
    with tempfile.TemporaryDirectory(prefix="bench_pairs_") as tmp:
        for i in range(args.repeat):
            for way in ways:
                hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
                        for _ in range(args.hogs)]
                try:
                    r = pair(way, args.domain_id, tmp, alone)
                finally:
                    for h in hogs:
                        h.kill()
                        h.wait()
                passed[way] += all(ok for _, _, ok in r.values())
                if args.logs and not all(ok for _, _, ok in r.values()):
                    os.makedirs(args.logs, exist_ok=True)
                    for ns, _ in CASES:
                        os.replace(os.path.join(tmp, f"{way}_{ns}.log"),
                                   os.path.join(args.logs, f"{i + 1}_{way}_{ns}.log"))
                cells = []
                for ns, (rc, s, ok) in r.items():
                    if s is None:
                        cells.append(f"{ns}: exit {rc}, no summary")
                    else:
                        cells.append(f"{ns}: exit {rc}, {s['case']}, goal "
                                     f"{'reached' if s['reached_goal'] else 'missed'}, "
                                     f"underruns {s['sim']['underruns']}, late "
                                     f"{s['sim']['late_commands']}, max error "
                                     f"{s['ee_error_max']:.4e} m")
                verdict = "pass" if all(ok for *_, ok in r.values()) else "FAIL"
                print(f"pair {i + 1}/{args.repeat} {way:6s} {verdict}: " + "; ".join(cells),
                      flush=True)
    for way in ways:
        print(f"{way}: {passed[way]} of {args.repeat} pairs passed ({args.hogs} busy loop(s) "
              f"beside)")
    return 0 if all(passed[w] == args.repeat for w in ways) else 1


if __name__ == "__main__":
    sys.exit(main())
