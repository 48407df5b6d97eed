"""``python -m secnav.battlefield [--seed N] [--out FILE]``: the same as ``secnav battlefield``."""

import sys

from secnav.cli import main

sys.exit(main(["battlefield", *sys.argv[1:]]))
