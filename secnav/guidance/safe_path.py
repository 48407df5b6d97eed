"""Safe-path geometry: the corridor, its ordered segments and one convex hull per segment.

The paper receives a safe path as "a series of path segments", computes the convex hull of each segment's point
cluster with Chan's algorithm and checks the EKF's predicted position against the current and the next hull. It
does not say how a path is cut into segments nor which points form a segment's cluster; this module fixes both:

* **Pieces.** Every edge of the reference polyline is cut into ``ceil(edge / segment_length_m)`` pieces of equal
  length, so every piece is straight, at most ``segment_length_m`` long, and there are no slivers. (Cutting at
  every multiple of ``segment_length_m`` of arc length *and* at every vertex, the other obvious rule, leaves
  1-2 m slivers next to most vertices of the battlefield paths, whose edges are 11-13 m long with 10 m
  segments; folding a sliver into its neighbour would break the length bound.) A segment never spans a
  vertex: a hull around a bend would be the convex hull of an L shape and so cover ground outside the corridor
  on the inner side of the bend.
* **Clusters.** A piece's cluster is a sampling of the boundary of the piece buffered by ``margin_m`` with flat
  caps: a rectangle of width ``2 * margin_m`` around the piece. Its hull is that rectangle. Every point of it is
  within ``margin_m`` of the reference, so the union of the hulls lies inside the corridor; consecutive hulls
  share their cap edge on a straight run, and at a bend they overlap on the inner side and leave a wedge on the
  outer side. That wedge is still inside the corridor, because the corridor is the reference buffered with
  *round* joins (``LineString(reference).buffer(margin_m)``, the very polygon the scenario validator checks
  against hazards and obstacles), so a position in the wedge fails the hull test but is safe: the hull test is
  the paper's guidance decision, :meth:`SafePathGeometry.contains` / :meth:`SafePathGeometry.signed_distance`
  are the safety truth that the metrics use.

Everything here is plain 2-D geometry on numpy arrays and shapely polygons: no MuJoCo, no global state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import LineString, Polygon

from secnav.description.scenario import SafePath
from secnav.guidance.hull import chan, point_in_convex_polygon, polygon_area

__all__ = ["SafePathGeometry", "Segment", "build_safe_path", "segment_region_points"]

_DUPLICATE_M = 1e-9  # consecutive reference points closer than this are one point


def _frozen(a: ArrayLike) -> np.ndarray:
    """A read-only float copy: the geometry is shared by guidance, metrics and plots, none may edit it."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _hull_centroid(hull: np.ndarray) -> np.ndarray:
    """Area centroid of a ccw polygon (the mean of the vertices for a degenerate one)."""
    area = polygon_area(hull)
    if len(hull) < 3 or area <= 0.0:
        return hull.mean(axis=0)
    # Relative to the first vertex, as polygon_area does, so that coordinates far from the origin stay exact.
    o = hull[0]
    d = hull - o
    x, y = d[:, 0], d[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    cx = float(np.sum((x + xn) * cross)) / (6.0 * area)
    cy = float(np.sum((y + yn) * cross)) / (6.0 * area)
    return o + np.array([cx, cy])


def segment_region_points(start: ArrayLike, end: ArrayLike, margin_m: float) -> np.ndarray:
    """The point cluster of one straight piece: its flat-capped ``margin_m`` buffer's boundary, sampled.

    The boundary is densified to at most ``margin_m / 4`` between samples, so the cluster holds many collinear
    points, as a cluster of trajectory points would, and the hull algorithm has to discard them. Public so that
    tests can hand exactly the same points to an independent hull implementation.

    Returns
    -------
    numpy.ndarray, shape (k, 2)
        Boundary samples without the closing repeat of the first one.
    """
    piece = LineString([tuple(np.asarray(start, dtype=float)), tuple(np.asarray(end, dtype=float))])
    region = piece.buffer(float(margin_m), cap_style="flat")
    ring = shapely.segmentize(region.exterior, float(margin_m) / 4.0)
    return np.asarray(ring.coords, dtype=float)[:-1]


@dataclass(frozen=True, eq=False)
class Segment:
    """One guidance segment: a straight piece of the reference and the convex hull of its region.

    ``s_start`` and ``s_end`` are arc lengths along the reference (the next segment's ``s_start`` is this
    ``s_end``); ``hull`` holds the counter-clockwise hull vertices from :func:`~secnav.guidance.hull.chan`;
    ``centroid`` is the hull's area centroid, the point the paper steers to. Equality is identity (the fields
    are arrays).
    """

    index: int
    start: np.ndarray
    end: np.ndarray
    s_start: float
    s_end: float
    hull: np.ndarray
    centroid: np.ndarray

    @property
    def length_m(self) -> float:
        return self.s_end - self.s_start


def _as_points(points: ArrayLike, name: str = "points") -> tuple[np.ndarray, bool]:
    """``(m, 2)`` finite float array and whether the input was one point of shape (2,)."""
    pts = np.asarray(points, dtype=float)
    single = pts.shape == (2,)
    if single:
        pts = pts.reshape(1, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{name} must have shape (2,) or (n, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return pts, single


@dataclass(frozen=True, eq=False)
class SafePathGeometry:
    """A safe path ready for guidance and scoring: reference, corridor, ordered segments with their hulls.

    Build it with :func:`build_safe_path`. ``corridor`` is ``LineString(reference).buffer(margin_m)`` (round
    joins and caps), the polygon the scenario validator keeps hazards and obstacles out of. Equality is
    identity.
    """

    path_id: str
    reference: np.ndarray
    margin_m: float
    segments: tuple[Segment, ...]
    corridor: Polygon
    length_m: float
    goal: np.ndarray
    _vertex_s: np.ndarray = field(init=False, repr=False)
    _boundary: shapely.Geometry = field(init=False, repr=False)

    def __post_init__(self) -> None:
        edges = np.diff(self.reference, axis=0)
        object.__setattr__(self, "_vertex_s", _frozen(np.concatenate([[0.0], np.cumsum(np.hypot(*edges.T))])))
        boundary = self.corridor.boundary  # holes included: distance to the edge is distance to any ring
        shapely.prepare(boundary)
        shapely.prepare(self.corridor)
        object.__setattr__(self, "_boundary", boundary)

    # ------------------------------------------------------------------------------------------ corridor

    def signed_distance(self, points: ArrayLike) -> float | np.ndarray:
        """Distance to the corridor's edge: positive inside, negative outside, 0 on the edge.

        Vectorised: a point of shape (2,) gives a float, an ``(n, 2)`` array an ``(n,)`` array. This is the
        rover's safety margin, which :func:`secnav.metrics.min_margin_m` reports.
        """
        pts, single = _as_points(points)
        d = shapely.distance(self._boundary, shapely.points(pts))
        inside = shapely.intersects_xy(self.corridor, pts[:, 0], pts[:, 1])
        out = np.where(inside, d, -d)
        return float(out[0]) if single else out

    def contains(self, points: ArrayLike) -> bool | np.ndarray:
        """Whether the points lie inside the corridor or on its edge (bool, or an ``(n,)`` bool array)."""
        pts, single = _as_points(points)
        inside = shapely.intersects_xy(self.corridor, pts[:, 0], pts[:, 1])
        return bool(inside[0]) if single else np.asarray(inside, dtype=bool)

    # ------------------------------------------------------------------------------------------ reference

    def point_at(self, s: ArrayLike) -> np.ndarray:
        """The reference point at arc length ``s`` (clamped to [0, length_m]); (2,) or (n, 2) for an array."""
        s_arr = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(s_arr)):
            raise ValueError(f"s must be finite, got {s!r}")
        s_flat = np.clip(s_arr.reshape(-1), 0.0, self.length_m)
        x = np.interp(s_flat, self._vertex_s, self.reference[:, 0])
        y = np.interp(s_flat, self._vertex_s, self.reference[:, 1])
        out = np.stack([x, y], axis=1)
        return out[0] if s_arr.ndim == 0 else out

    def project(self, point: ArrayLike) -> tuple[float, float] | tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset of the nearest point of the reference.

        ``lateral`` is the distance to that nearest point, positive when the point is left of the direction of
        travel (so ``|lateral| <= margin_m`` exactly when the point is inside the ideal corridor). Where two
        edges are equally near (the outer side of a bend) the earlier wins; both give the same arc length.
        A point straight ahead of the goal or behind the start on the reference's line counts as left.

        Returns floats for a point of shape (2,), ``(n,)`` arrays for ``(n, 2)``.
        """
        pts, single = _as_points(point, "point")
        a = self.reference[:-1]
        d = np.diff(self.reference, axis=0)
        length = np.diff(self._vertex_s)
        u = d / length[:, None]
        rel = pts[:, None, :] - a[None, :, :]  # (m, E, 2)
        t = np.clip(np.einsum("mei,ei->me", rel, u), 0.0, length[None, :])
        gap = rel - t[:, :, None] * u[None, :, :]
        dist = np.hypot(gap[..., 0], gap[..., 1])
        k = np.argmin(dist, axis=1)
        rows = np.arange(len(pts))
        s = self._vertex_s[k] + t[rows, k]
        cross = u[k, 0] * rel[rows, k, 1] - u[k, 1] * rel[rows, k, 0]
        lateral = np.where(cross < 0.0, -dist[rows, k], dist[rows, k])
        if single:
            return float(s[0]), float(lateral[0])
        return s, lateral

    # ------------------------------------------------------------------------------------------ segments

    def segment_at(self, point: ArrayLike, hint: int = 0) -> int | None:
        """Index of a segment whose hull contains ``point`` (the paper's point-in-hull test), or None.

        Searches from ``hint`` (the segment the rover is in) forward to the goal, then backward from
        ``hint - 1``, so that on the overlap of two hulls at a bend the current or next segment wins over an
        earlier one, and an unrelated part of the path that passes nearby is only tried last.
        """
        pts, single = _as_points(point, "point")
        if not single:
            raise ValueError(f"point must have shape (2,), got {np.shape(point)}")
        n = len(self.segments)
        if isinstance(hint, bool) or int(hint) != hint or not 0 <= hint < n:
            raise ValueError(f"hint must be a segment index in [0, {n}), got {hint!r}")
        hint = int(hint)
        for i in (*range(hint, n), *range(hint - 1, -1, -1)):
            if point_in_convex_polygon(pts[0], self.segments[i].hull):
                return i
        return None

    def segment_for_arc_length(self, s: float) -> int:
        """Index of the segment with ``s_start <= s < s_end`` (``s`` clamped to the path; the goal is the last)."""
        s = float(s)
        if not math.isfinite(s):
            raise ValueError(f"s must be finite, got {s!r}")
        ends = np.array([seg.s_end for seg in self.segments])
        return int(min(np.searchsorted(ends, s, side="right"), len(self.segments) - 1))


def build_safe_path(path: SafePath) -> SafePathGeometry:
    """Cut a scenario's safe path into guidance segments and compute each segment's hull with Chan's algorithm.

    The construction (equal straight pieces of at most ``segment_length_m`` per edge, flat-capped rectangles as
    hulls) and why it suits the paper's hull test are described in the module docstring.

    Raises
    ------
    ValueError
        Naming the path id: fewer than 2 distinct reference points, non-finite points, or a margin or segment
        length that is not a positive finite number.
    """
    pid = path.id
    ref = np.asarray(path.points, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 2 or len(ref) == 0:
        raise ValueError(f"safe path {pid!r}: points must be a list of (x, y) pairs, got shape {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise ValueError(f"safe path {pid!r}: points must be finite (no NaN or inf)")
    margin = float(path.margin_m)
    seg_len = float(path.segment_length_m)
    if not (math.isfinite(margin) and margin > 0):
        raise ValueError(f"safe path {pid!r}: margin_m must be a positive finite number, got {path.margin_m!r}")
    if not (math.isfinite(seg_len) and seg_len > 0):
        raise ValueError(
            f"safe path {pid!r}: segment_length_m must be a positive finite number, got {path.segment_length_m!r}"
        )
    # Drop repeated points: a zero-length edge has no direction and would make a degenerate hull.
    keep = [0]
    for i in range(1, len(ref)):
        if math.dist(ref[i], ref[keep[-1]]) > _DUPLICATE_M:
            keep.append(i)
    ref = ref[keep]
    if len(ref) < 2:
        raise ValueError(f"safe path {pid!r}: degenerate reference, fewer than 2 distinct points")

    vertex_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ref, axis=0).T))])
    segments: list[Segment] = []
    for e in range(len(ref) - 1):
        a, b = ref[e], ref[e + 1]
        edge_len = vertex_s[e + 1] - vertex_s[e]
        pieces = max(1, math.ceil(edge_len / seg_len - 1e-9))
        # Break points computed once and shared, so that one segment's end is bit for bit the next one's start.
        fractions = np.arange(pieces + 1) / pieces
        pts = a + fractions[:, None] * (b - a)
        pts[-1] = b
        ss = vertex_s[e] + fractions * edge_len
        ss[-1] = vertex_s[e + 1]
        for j in range(pieces):
            hull = chan(segment_region_points(pts[j], pts[j + 1], margin))
            segments.append(
                Segment(
                    index=len(segments),
                    start=_frozen(pts[j]),
                    end=_frozen(pts[j + 1]),
                    s_start=float(ss[j]),
                    s_end=float(ss[j + 1]),
                    hull=_frozen(hull),
                    centroid=_frozen(_hull_centroid(hull)),
                )
            )
    reference = _frozen(ref)
    return SafePathGeometry(
        path_id=pid,
        reference=reference,
        margin_m=margin,
        segments=tuple(segments),
        corridor=LineString(ref).buffer(margin),
        length_m=float(vertex_s[-1]),
        goal=_frozen(ref[-1]),
    )
