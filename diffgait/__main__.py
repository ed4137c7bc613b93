"""``python -m diffgait``: the command line."""

import sys

from diffgait.cli import main

sys.exit(main())
