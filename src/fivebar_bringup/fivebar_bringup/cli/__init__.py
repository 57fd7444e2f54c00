"""The `fivebar` command line: the front door for offline work and for running the suite."""
from __future__ import annotations

import argparse
import errno
import sys

from fivebar_dynamics.kinematics import KinematicsError
from fivebar_dynamics.params import ParameterError
from fivebar_planner.plan import PlanError
from fivebar_planner.polylaw import LawError

from . import offline, records, ros, study
from .common import UsageError

EXPECTED = (UsageError, ParameterError, PlanError, LawError, KinematicsError)


def build_parser():
    ap = argparse.ArgumentParser(prog="fivebar",
                                 description="Planning, feedforward and simulation of "
                                 "a flexible-joint 5R parallel manipulator "
                                 "through type 2 singularities.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    offline.register(sub)
    ros.register(sub)
    records.register(sub)
    study.register(sub)
    return ap


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["record"]:          # every option belongs to the recorder node
        return records.record(argv[1:])
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args) or 0
    except EXPECTED as e:
        print(f"fivebar {args.command}: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        if e.errno is None or e.filename is None:
            raise
        print(f"fivebar {args.command}: error: {e.filename}: {e.strerror}", file=sys.stderr)
        return 1 if e.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT) else 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
