"""Pinhole geometry of the rig's cameras, from MuJoCo's ``fovy``: focal length, intrinsics, fields of view.

MuJoCo renders square pixels with the principal point at the image centre and ``f = (H / 2) / tan(fovy / 2)``;
every layer (the world, LanBLoc, the sensor model, the dataset labeller, the battlefield generator) derives
its numbers here, so a camera is described once.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

RANGE_BINS_M: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0, 60.0)
"""Edges of the range bins in which stereo and sensor-model errors are fitted and reported (the detection
range is 60 m by default)."""


def range_bins(edges: tuple[float, ...] = RANGE_BINS_M) -> tuple[tuple[float, float], ...]:
    """Consecutive ``(lo, hi)`` pairs of bin edges."""
    return tuple(itertools.pairwise(edges))


def focal_length_px(height_px: int | float, fovy_deg: float) -> float:
    """Focal length in pixels of a camera ``height_px`` tall with vertical field of view ``fovy_deg``."""
    return (height_px / 2) / math.tan(math.radians(fovy_deg) / 2)


def intrinsics(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """3x3 camera matrix of a MuJoCo camera rendered at width x height."""
    f = focal_length_px(height, fovy_deg)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def horizontal_fov_rad(width: int, height: int, fovy_deg: float) -> float:
    """Full horizontal field of view in radians: ``2 atan(tan(fovy / 2) W / H)``."""
    return 2 * math.atan(math.tan(math.radians(fovy_deg) / 2) * width / height)


def horizontal_fov_from_focal(width: int | float, focal_px: float) -> float:
    """Full horizontal field of view in radians of an image ``width`` wide with focal length ``focal_px``."""
    return 2.0 * math.atan((width / 2) / float(focal_px))
