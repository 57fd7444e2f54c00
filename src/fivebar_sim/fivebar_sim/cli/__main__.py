"""python -m fivebar_sim.cli: the `fivebar` command."""
import sys

from . import main

sys.exit(main())
