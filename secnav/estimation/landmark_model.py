"""The range-and-bearing measurement of a mapped landmark, for the tightly coupled EKF (``ekf-landmarks``).

A landmark at the known map position ``(l_x, l_y)`` seen from the state ``[x, y, theta, v]``::

    dx, dy = l_x - x, l_y - y
    h(x) = [ r, b ] = [ sqrt(dx^2 + dy^2), wrap(atan2(dy, dx) - theta) ]

the horizontal range from the rover's reference point (the point whose pose is estimated) and the bearing
counter-clockwise from the heading, as :class:`secnav.perception.stereo.RangeBearing` gives them after
``from_body_origin``. Its Jacobian, with ``q = r^2``::

    dr/dx = -dx / r    dr/dy = -dy / r    dr/dtheta = 0     dr/dv = 0
    db/dx =  dy / q    db/dy = -dx / q    db/dtheta = -1    db/dv = 0

Undefined at ``r = 0`` (the rover on the landmark's axis, which its footprint forbids): a ValueError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from secnav.estimation.motion import THETA, X, Y, wrap_angle

__all__ = ["LandmarkMeasurement", "landmark_h", "landmark_jacobian", "range_bearing_residual"]


@dataclass(frozen=True)
class LandmarkMeasurement:
    """One identified landmark: its map position, the measured range and bearing, and the range's sigma."""

    position: tuple[float, float]
    range_m: float
    bearing_rad: float
    sigma_m: float


def _offset(x: ArrayLike, landmark_xy: ArrayLike) -> tuple[float, float, float]:
    s = np.asarray(x, dtype=float)
    lx, ly = (float(v) for v in np.asarray(landmark_xy, dtype=float).reshape(2))
    dx, dy = lx - float(s[X]), ly - float(s[Y])
    r = math.hypot(dx, dy)
    if not r > 0.0:
        raise ValueError(f"the state's position coincides with the landmark at ({lx}, {ly}): no bearing")
    return dx, dy, r


def landmark_h(x: ArrayLike, landmark_xy: ArrayLike) -> np.ndarray:
    """``h(x) = [range, bearing]`` of the landmark at ``landmark_xy`` from the state ``x``; bearing in (-pi, pi]."""
    dx, dy, r = _offset(x, landmark_xy)
    return np.array([r, wrap_angle(math.atan2(dy, dx) - float(np.asarray(x, dtype=float)[THETA]))])


def landmark_jacobian(x: ArrayLike, landmark_xy: ArrayLike) -> np.ndarray:
    """``H = dh/dx`` (2 x 4) at ``x``, analytic (see the module docstring)."""
    dx, dy, r = _offset(x, landmark_xy)
    q = r * r
    H = np.zeros((2, 4))
    H[0, X], H[0, Y] = -dx / r, -dy / r
    H[1, X], H[1, Y], H[1, THETA] = dy / q, -dx / q, -1.0
    return H


def range_bearing_residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    """``z - h(x)`` with the bearing difference wrapped to (-pi, pi] (a bearing near +-pi must not jump 2 pi)."""
    return np.array([float(z[0] - hx[0]), float(wrap_angle(z[1] - hx[1]))])
