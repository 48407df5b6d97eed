"""Scenario -> MuJoCo world: terrain, landmarks, hazards, rover, stereo rig.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, and without it tries GLFW, which
fails on a headless machine. Every MuJoCo-using module of secnav lives in this package, so the
default is set here, before any of them imports mujoco; a value the user set is kept.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
