"""secnav: a physics-simulated UGV testbed for GPS-denied, landmark-based navigation.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, and without it tries GLFW, which fails on a
headless machine. This is the one place secnav sets it (default ``egl``; a value the user set is kept):
every module that imports MuJoCo lives in this package, so the default is in place before any of them runs.
Scripts and tests that import MuJoCo themselves import secnav first (``tests/conftest.py`` does).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
