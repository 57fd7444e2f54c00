"""The `fivebar` console script: a Ctrl-C (or SIGTERM) while the command is still loading its
modules ends it quietly with 130 (143), as it would once running."""
import signal
import sys


def main():
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(128 + signal.SIGTERM))
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        sys.exit(128 + signal.SIGINT)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    sys.exit(cli_main())
