"""``python -m secnav``: the ``secnav`` command."""

import sys

from secnav.cli import main

sys.exit(main())
