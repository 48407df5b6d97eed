"""``python -m secnav.cli``: the ``secnav`` command."""

import sys

from secnav.cli import main

sys.exit(main())
