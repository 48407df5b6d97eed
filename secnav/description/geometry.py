"""Plane geometry shared by the layers: angle wrapping, distances to segments, 2-D line of sight.

Line of sight is planar: footprints block a sight line whatever their height. Blockers are discs (landmark
footprints, cylinders) and polygon edges (boxes); a landmark's own disc never hides it. The battlefield
generator counts what each path point sees with it, the sensor model decides what the camera sees, the
perception survey which landmarks to score: one rule for all three.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

Point = tuple[float, float]


def wrap_angle(angle: ArrayLike) -> float | np.ndarray:
    """Wrap angles to (-pi, pi]; a float for a scalar input, an array otherwise.

    Angles already in range are returned unchanged, bit for bit (the modulo would round tiny ones).
    """
    if isinstance(angle, float | int) and not isinstance(angle, bool):
        # Scalar fast path (the EKF and guidance call this per step): same rule as the array path below.
        x = float(angle)
        if -math.pi < x <= math.pi:
            return x
        if not math.isfinite(x):
            return math.nan  # as np.mod gives for inf and nan
        w = math.pi - (math.pi - x) % (2.0 * math.pi)
        return w + 2.0 * math.pi if w <= -math.pi else w
    a = np.asarray(angle, dtype=float)
    if a.ndim and a.size and a.min() > -np.pi and a.max() <= np.pi:
        # Every angle already in range (the usual case for a batch of headings): the rule below returns them as
        # they are, so skip it (a NaN fails both tests and takes the general path).
        return a.copy()
    w = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    # mod can round up to exactly 2 pi for a tiny negative argument, which would give -pi.
    w = np.where(w <= -np.pi, w + 2.0 * np.pi, w)
    w = np.where((a > -np.pi) & (a <= np.pi), a, w)
    return float(w) if w.ndim == 0 else w


def wrap_angle_mod(angle: ArrayLike) -> float | np.ndarray:
    """Wrap angles to [-pi, pi) with one modulo, ``(a + pi) mod 2 pi - pi``; a float for a Python scalar.

    Cheaper than :func:`wrap_angle`, but it rounds angles already in range in their last bits. The sensor model
    (its bearings) and the dataset generator (its view headings) wrap with it so that a seed still gives the
    draws and images it always gave.
    """
    if isinstance(angle, float | int) and not isinstance(angle, bool):
        return (angle + math.pi) % (2 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def angle_off(bearing: ArrayLike, heading: ArrayLike) -> np.ndarray:
    """|bearing - heading| wrapped to [0, pi]: how far a direction lies off an axis."""
    return np.abs(wrap_angle_mod(np.asarray(bearing) - heading))


def segment_point_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to segments ``a``-``b`` (broadcast; last axis is x, y)."""
    ax, ay = a[..., 0], a[..., 1]
    abx, aby = b[..., 0] - ax, b[..., 1] - ay
    acx, acy = c[..., 0] - ax, c[..., 1] - ay
    t = np.clip((acx * abx + acy * aby) / np.maximum(abx * abx + aby * aby, 1e-18), 0.0, 1.0)
    return np.hypot(acx - t * abx, acy - t * aby)


def disc_cuts_sight(cx: np.ndarray, cy: np.ndarray, vx: np.ndarray, vy: np.ndarray, r2: ArrayLike) -> np.ndarray:
    """Whether a disc cuts a sight line (broadcast).

    ``(cx, cy)``: the disc's centre relative to the line's start; ``(vx, vy)``: the line (start to end);
    ``r2``: the disc's squared radius. True where the closest point of the segment lies strictly inside.
    """
    t = np.clip((cx * vx + cy * vy) / np.maximum(vx * vx + vy * vy, 1e-18), 0.0, 1.0)
    ex, ey = cx - t * vx, cy - t * vy
    return ex * ex + ey * ey < r2


def cross2(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of (a - o) x (b - o), broadcast: > 0 when o -> a -> b turns left."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Whether segments p1-p2 and q1-q2 properly intersect (broadcast; touching does not count)."""
    d1, d2 = cross2(q1, q2, p1), cross2(q1, q2, p2)
    d3, d4 = cross2(p1, p2, q1), cross2(p1, p2, q2)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def rectangle(centre: Point, length: float, width: float, yaw: float) -> tuple[Point, ...]:
    """Corners of a ``length`` x ``width`` rectangle at ``centre`` turned by ``yaw``, counter-clockwise."""
    x, y = centre
    hl, hw = length / 2, width / 2
    c, s = math.cos(yaw), math.sin(yaw)
    return tuple((x + c * u - s * v, y + s * u + c * v) for u, v in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)))


def regular_polygon(centre: Point, radius: float, segments: int) -> tuple[Point, ...]:
    """A circle as a regular ``segments``-gon, counter-clockwise from +x."""
    cx, cy = centre
    return tuple(
        (cx + radius * math.cos(2 * math.pi * k / segments), cy + radius * math.sin(2 * math.pi * k / segments))
        for k in range(segments)
    )


@dataclass(frozen=True, eq=False)
class Blockers:
    """2-D footprints that block sight lines: discs (landmarks, cylinders) and polygons (boxes).

    ``disc_xy`` (C, 2) and ``disc_r`` (C,); ``disc_owner`` the landmark id of each disc ("" for an obstacle):
    a landmark's own disc does not hide it. ``polygons``: (k, 2) vertex arrays; their edges are stacked in
    ``edge_a``/``edge_b`` (E, 2).
    """

    disc_xy: np.ndarray
    disc_r: np.ndarray
    disc_owner: tuple[str, ...]
    polygons: tuple[np.ndarray, ...] = ()
    edge_a: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    edge_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @classmethod
    def build(
        cls,
        discs: Sequence[tuple[Point, float, str]] = (),
        polygons: Sequence[Sequence[Point]] = (),
    ) -> Blockers:
        """From ``(centre, radius, owner id or "")`` discs and polygon vertex lists."""
        xy = np.array([d[0] for d in discs], dtype=float).reshape(-1, 2)
        r = np.array([d[1] for d in discs], dtype=float)
        owner = tuple(str(d[2]) for d in discs)
        polys = tuple(np.array(p, dtype=float).reshape(-1, 2) for p in polygons)
        edge_a = np.concatenate(polys) if polys else np.zeros((0, 2))
        edge_b = np.concatenate([np.roll(p, -1, axis=0) for p in polys]) if polys else np.zeros((0, 2))
        return cls(xy, r, owner, polys, edge_a, edge_b)

    def radius_of(self, owner: str) -> float:
        """A landmark's own disc radius (0 if it has none here)."""
        for o, r in zip(self.disc_owner, self.disc_r, strict=True):
            if o == owner:
                return float(r)
        return 0.0

    def own_discs(self, owners: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """For each id in ``owners``: its own disc's radius (0 if none) and index (-1 if none)."""
        col = {o: k for k, o in enumerate(self.disc_owner) if o}
        own = np.array([col.get(o, -1) for o in owners], dtype=int)
        radius = np.where(own >= 0, self.disc_r[np.maximum(own, 0)] if len(self.disc_r) else 0.0, 0.0)
        return radius.astype(float), own


def clear_sight(origin: np.ndarray, targets: np.ndarray, blockers: Blockers, own: np.ndarray) -> np.ndarray:
    """Which targets (k, 2) ``origin`` (2,) sees: no disc but the target's own (index ``own``, -1: none) cuts
    the sight line, and no polygon edge properly crosses it."""
    clear = np.ones(len(targets), dtype=bool)
    if len(targets) and len(blockers.disc_r):
        v = targets - origin  # (k, 2)
        w = blockers.disc_xy - origin  # (C, 2)
        hit = disc_cuts_sight(w[None, :, 0], w[None, :, 1], v[:, None, 0], v[:, None, 1], blockers.disc_r[None, :] ** 2)
        hit &= np.arange(len(blockers.disc_r))[None, :] != np.asarray(own)[:, None]
        clear &= ~hit.any(axis=1)
    if len(targets) and len(blockers.edge_a):
        crossed = segments_cross(
            origin[None, None, :], targets[:, None, :], blockers.edge_a[None], blockers.edge_b[None]
        )
        clear &= ~crossed.any(axis=1)
    return clear
