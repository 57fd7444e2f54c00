"""Helpers for tests that run real nodes on real DDS in a domain of their own."""
import itertools
import os
import signal
import subprocess
import sys
import time

_counter = itertools.count()
BIN = os.path.dirname(sys.executable)


def _test_domains():
    """The domains this pytest session may take: FIVEBAR_TEST_DOMAINS 'lo-hi' (scripts/test.sh
    gives the lanes that run at the same time disjoint ranges), else 1-99 (the CLI's own runs
    pick from 100-232)."""
    lo, hi = (int(x) for x in os.environ.get("FIVEBAR_TEST_DOMAINS", "1-99").split("-"))
    return range(lo, hi + 1)


TEST_DOMAINS = _test_domains()


def domain_id():
    """A ROS_DOMAIN_ID for one test. Each pytest-xdist worker takes its own residue class of
    TEST_DOMAINS, so parallel workers never share a domain, and a worker reuses one only after
    len(TEST_DOMAINS) / workers calls (a node that outlives its test cannot cross-talk with the
    next one). Of that class, the next one that no participant on this host is in (an earlier
    lane's node still shutting down, seen once in a CI: the next lane's run in its domain found
    it and refused to start)."""
    from fivebar_bringup.cli.domains import domain_in_use
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
    per = len(TEST_DOMAINS) // workers
    k = (os.getpid() + next(_counter)) % per
    for i in range(per):
        d = TEST_DOMAINS[worker + workers * ((k + i) % per)]
        if not domain_in_use(d):
            return d
    raise RuntimeError(f"every test domain of this worker is in use: {list(TEST_DOMAINS)}")


def env(domain):
    """The environment of a test's processes: fivebar run's (NODE_ENV, the discovery profile)
    in the test's domain."""
    from fivebar_bringup.cli.domains import NODE_ENV, with_discovery_profile
    e = dict(os.environ)
    e.update(NODE_ENV, ROS_DOMAIN_ID=str(domain))
    e["AMENT_PREFIX_PATH"] = sys.prefix
    return with_discovery_profile(e)


def fivebar_cmd(*args):
    """argv of the installed `fivebar` command."""
    return [os.path.join(BIN, "fivebar"), *args]


RUN_TIMEOUT = 150      # s: a test's `fivebar run` gives up on its own well before the test's limit


def fivebar(*args, domain=None, timeout=240):
    """`fivebar ARGS` in a domain of its own; a run gets --timeout RUN_TIMEOUT unless it has one,
    so that a run that never ends reports why (its stderr) instead of being killed mute."""
    d = domain if domain is not None else domain_id()
    extra = ["--domain-id", str(d)] if args[0] == "run" else []
    if args[0] == "run" and "--timeout" not in args:
        extra += ["--timeout", str(RUN_TIMEOUT)]
    try:
        return subprocess.run([os.path.join(BIN, "fivebar"), *args, *extra],
                              capture_output=True, text=True, timeout=timeout, env=env(d))
    except subprocess.TimeoutExpired as e:
        err = e.stderr.decode(errors="replace") if isinstance(e.stderr,
                                                              bytes) else (e.stderr or "")
        raise AssertionError(f"fivebar {' '.join(args)} still running after "
                             f"{timeout} s; its stderr:\n{err[-4000:]}") from None


class Proc:
    """A node process started by the test and ended by it (SIGINT, then SIGKILL)."""

    def __init__(self, args, domain, log=None):
        """log: a file for the output (read with output() while it runs), else a pipe."""
        self.log = log
        out = open(log, "w") if log is not None else subprocess.PIPE
        self.p = subprocess.Popen(args, env=env(domain), stdout=out,
                                  stderr=subprocess.STDOUT, text=True, start_new_session=True)
        if log is not None:
            out.close()

    def output(self):
        with open(self.log) as f:
            return f.read()

    def stop(self, timeout=10):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        return self.p.stdout.read() if self.log is None else self.output()


def node(executable, *ros_args, domain, log=None):
    cfg = os.path.join(os.path.dirname(__file__), "..", "config")
    return Proc([os.path.join(BIN, executable), "--ros-args",
                 "--params-file", os.path.join(cfg, "fivebar.yaml"),
                 "--params-file", os.path.join(cfg, "suite.yaml"), *ros_args], domain, log)


def wait_for(pred, timeout=20.0, step=0.05, spin=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if spin is not None:
            spin()
        if pred():
            return True
        time.sleep(0 if spin else step)
    return False


class Result:
    """What a command gave: returncode, stdout, stderr (as subprocess.run's result)."""

    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def fivebar_in_process(*args):
    """`fivebar ARGS` through cli.main in this process (no interpreter start, no imports paid
    again): its exit status and what it printed."""
    import contextlib
    import io

    from fivebar_bringup.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as e:         # argparse's own errors
            code = e.code if isinstance(e.code, int) else 2
    return Result(code, out.getvalue(), err.getvalue())


def children(pid):
    """PIDs of the processes whose parent is `pid` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""
