"""python -m fivebar_bringup.cli: the `fivebar` command."""
import sys

from . import main

sys.exit(main())
