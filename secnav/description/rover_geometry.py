"""The rover's body and the stereo rig's place on it, in the body frame (x forward, y left, z up, metres).

The body origin is the midpoint of the wheel axle. The left camera is the rig's fixed reference (the depth
map is registered to it); the right camera sits ``baseline`` metres along the body's -y, on a bar that slides
as the paper's adjustable rig does. The world builder makes the MuJoCo bodies from these numbers, LanBLoc
moves its ranges from the camera to the body origin with them, and the recording draws the rover with them.
"""

from __future__ import annotations

import numpy as np

CHASSIS_HALF: tuple[float, float, float] = (0.45, 0.22, 0.09)
"""Half extents of the chassis box (the wheels sit outside it)."""
CHASSIS_OFFSET: tuple[float, float, float] = (-0.04, 0.0, 0.02)
"""The chassis box's centre relative to the axle midpoint (its mass a little behind the axle)."""

CAMERA_X = 0.12
"""Both cameras sit this far ahead of the axle (slightly ahead of the mast)."""
LEFT_CAMERA_Y = 0.15
"""The left camera's lateral offset: half the default 0.30 m baseline, so the default rig is symmetric."""

BODY_FROM_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""Rotation taking OpenCV camera axes (x right, y down, z forward) to the body frame: the rig looks along +x."""


def right_camera_y(baseline_m: float) -> float:
    """The right camera's lateral offset for a rig of ``baseline_m``."""
    return LEFT_CAMERA_Y - baseline_m


def left_camera_xy() -> tuple[float, float]:
    """The left camera's (x, y) on the body: where LanBLoc's ranges start."""
    return (CAMERA_X, LEFT_CAMERA_Y)
