"""The `fivebar` console script: a Ctrl-C (or SIGTERM) while the command is still loading its
modules and parsing its options ends it quietly with 130 (143), as it would once running.

While the modules load, both signals are only noted: raised as an exception inside an import,
KeyboardInterrupt can be turned into another error by the module being imported (measured:
inside numpy's, exit 1 with a traceback), and a run that once got its SIGINT while loading went
on to exit 0."""
import signal
import sys


def main():
    got = []
    old = {s: signal.signal(s, lambda signum, frame: got.append(signum))
           for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        from .cli import prepare
        job = prepare()     # the parser's options import what they need (lazily)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got:                 # noted before the old handlers were back
        sys.exit(128 + got[0])
    sys.exit(job())
