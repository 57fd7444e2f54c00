"""The `fivebar` command line: the front door for offline work and for running the suite."""
from __future__ import annotations

import argparse
import errno
import os
import re
import sys

from fivebar_dynamics.kinematics import KinematicsError
from fivebar_dynamics.params import ParameterError
from fivebar_planner.plan import PlanError
from fivebar_planner.polylaw import LawError

from . import drive, identify, offline, plan, records, ros, status, study
from .common import UsageError

EXPECTED = (UsageError, ParameterError, PlanError, LawError, KinematicsError)


class Parser(argparse.ArgumentParser):
    """argparse that takes a negative number in exponent form (-5.1e-05) as a value, as it does
    -0.5: the default matcher knows only plain decimals, so `--goal -5.1e-05 0.24` failed."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)


def _quiet_stdout():
    """After a broken pipe (`fivebar ... | head`): stdout goes to /dev/null, so that the
    interpreter's last flush at exit does not fail a second time."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def build_parser():
    ap = Parser(prog="fivebar", description="Planning, feedforward and simulation of a "
                "flexible-joint 5R parallel manipulator through type 2 singularities.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    plan.register(sub)
    drive.register(sub)
    offline.register(sub)
    ros.register(sub)
    records.register(sub)
    study.register(sub)
    identify.register(sub)
    return ap


def prepare(argv=None):
    """The command that argv names, parsed and ready to run (a callable giving the exit status).
    Everything that loads before the command starts happens here, so that entry.main can hold
    Ctrl-C over it (argparse's own exits, --help and usage errors, are SystemExit)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["record"]:          # every option belongs to the recorder node
        return lambda: records.record(argv[1:])
    args = build_parser().parse_args(argv)
    return lambda: run(args)


def run(args):
    """Run a parsed command; the error kinds that a user causes become a line and a status."""
    try:
        code = args.func(args) or status.OK
        sys.stdout.flush()
        return code
    except EXPECTED as e:
        print(f"fivebar {args.command}: error: {e}", file=sys.stderr)
        return status.USAGE
    except BrokenPipeError:         # the reader of our output (`| head`) has what it wanted
        _quiet_stdout()
        return status.OK
    except OSError as e:
        if e.errno is None or e.filename is None:
            raise
        print(f"fivebar {args.command}: error: {e.filename}: {e.strerror}", file=sys.stderr)
        return (status.FAILED if e.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT)
                else status.USAGE)
    except KeyboardInterrupt:
        return status.INTERRUPTED


def main(argv=None):
    return prepare(argv)()


if __name__ == "__main__":
    sys.exit(main())
