"""Convex hulls of path-segment point clusters and the point-in-hull safety test.

The paper computes one convex hull per safe-path segment with Chan's algorithm (its Algorithm 1), which uses
Graham's scan (its Algorithm 2) on small groups, and checks the EKF's predicted position against the hulls with
the even-odd (ray crossing) test. This module implements the three, on plain ``(n, 2)`` float arrays.

Output convention (both hull functions, so they can be compared vertex for vertex):

* vertices counter-clockwise, starting at the *pivot*: the lowest point, the leftmost of those on a tie;
* no duplicates and no vertex that lies on the straight segment between its neighbours;
* a float ``(h, 2)`` array; its rows are input points (bit for bit), never computed ones.

Degenerate inputs are answered explicitly rather than left to the general code path:

* 0 points: an empty ``(0, 2)`` array;
* 1 point, or all points identical: that one point, ``(1, 2)``;
* all points collinear: the two extreme points, ``(2, 2)``, the lower (then leftmost) first;
* duplicates anywhere: removed first (exact equality; ``-0.0`` and ``0.0`` are the same point).

Orientation predicate and its tolerance
---------------------------------------
Every decision goes through the sign of ``cross(a - o, b - o) = dl - dr`` with ``dl = (ax-ox)(by-oy)`` and
``dr = (ay-oy)(bx-ox)``. A non-zero sign is returned only when ``|dl - dr| > RTOL * (|dl| + |dr|)``, with
``RTOL = 1e-12``. Shewchuk's forward error bound for this very expression (including the rounding of the
differences) is about ``3.3e-16 * (|dl| + |dr|)``, so a reported left or right turn is always the true turn of the
input floats, never a rounding artefact. Triples within the tolerance count as collinear: that is what makes
``0.1 * k``-style coordinates (collinear on paper, not quite in binary) come out collinear, as Qhull's own
merging does, and the tolerance is relative, so it behaves the same at 1e-6 m and at 1e6 m. The one exception is
the pivot: it is an exact extreme point of the set and is always kept, even if it is within the tolerance of the
line through its neighbours.
Coordinates must be finite and below about 1e150 in magnitude, so that the products cannot overflow.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

RTOL = 1e-12  # relative tolerance of the orientation predicate; see the module docstring
PIP_RTOL = 1e-12  # boundary band of the point-in-polygon tests, relative to the coordinates' magnitude

Pt = tuple[float, float]

__all__ = [
    "PIP_RTOL",
    "RTOL",
    "chan",
    "graham_scan",
    "orientation",
    "point_in_convex_polygon",
    "points_in_convex_polygon",
    "polygon_area",
]


# --------------------------------------------------------------------------------------------- predicates


def _orient(o: Pt, a: Pt, b: Pt) -> int:
    """+1 if o -> a -> b turns left (counter-clockwise), -1 if right, 0 if collinear within RTOL."""
    dl = (a[0] - o[0]) * (b[1] - o[1])
    dr = (a[1] - o[1]) * (b[0] - o[0])
    det = dl - dr
    tol = RTOL * (abs(dl) + abs(dr))
    if det > tol:
        return 1
    if det < -tol:
        return -1
    return 0


def orientation(o: ArrayLike, a: ArrayLike, b: ArrayLike) -> int:
    """Orientation of the triple ``o, a, b``: +1 left turn (ccw), -1 right turn (cw), 0 collinear.

    Collinear means within the relative tolerance ``RTOL`` described in the module docstring; a non-zero answer
    is exact for the given floats.
    """
    o_, a_, b_ = (np.asarray(p, dtype=float).reshape(2) for p in (o, a, b))
    return _orient((float(o_[0]), float(o_[1])), (float(a_[0]), float(a_[1])), (float(b_[0]), float(b_[1])))


def _orient_many(o: np.ndarray, a: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Vectorised ``_orient(o, a, p)`` for every row p of ``pts``."""
    dl = (a[0] - o[0]) * (pts[:, 1] - o[1])
    dr = (a[1] - o[1]) * (pts[:, 0] - o[0])
    det = dl - dr
    tol = RTOL * (np.abs(dl) + np.abs(dr))
    return np.where(det > tol, 1, np.where(det < -tol, -1, 0))


def _dist(a: Pt, b: Pt) -> float:
    return math.hypot(b[0] - a[0], b[1] - a[1])


# --------------------------------------------------------------------------------------------- preparation


def _prepare(points: ArrayLike) -> np.ndarray:
    """Validate and deduplicate: a float ``(n, 2)`` array of distinct finite points."""
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return np.empty((0, 2))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (n, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    # + 0.0 turns -0.0 into 0.0, so the two zeros are one point, as they are for every comparison.
    return np.unique(pts + 0.0, axis=0)


def _pivot_index(pts: np.ndarray) -> int:
    """Index of the lowest point, the leftmost of those on a tie (the paper's p0)."""
    return int(np.lexsort((pts[:, 0], pts[:, 1]))[0])


def _lower_first(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The two points as a (2, 2) array, the lower (then leftmost) first: the pivot convention."""
    return np.array([a, b]) if (a[1], a[0]) < (b[1], b[0]) else np.array([b, a])


def _degenerate_hull(pts: np.ndarray) -> np.ndarray | None:
    """The hull of a set of at most two distinct points or of collinear points; None for a general set.

    The extreme points of a collinear set are the first and last along its direction. Ordering by the coordinate
    of the bounding box's longer side gives them: along a line at most 45 degrees from that axis the order is
    monotone (ties broken by the other coordinate).
    """
    n = len(pts)
    if n <= 1:
        return pts.copy()
    span = np.ptp(pts, axis=0)
    major, minor = (0, 1) if span[0] >= span[1] else (1, 0)
    order = np.lexsort((pts[:, minor], pts[:, major]))
    a, b = pts[order[0]], pts[order[-1]]
    if n == 2 or np.all(_orient_many(a, b, pts) == 0):
        return _lower_first(a, b)
    return None


# --------------------------------------------------------------------------------------------- Graham


def _graham_core(pts: np.ndarray) -> list[Pt]:
    """Graham's scan (the paper's Algorithm 2) of distinct, not-all-collinear points; ccw from the pivot."""
    i0 = _pivot_index(pts)
    p0 = pts[i0]
    rest = np.delete(pts, i0, axis=0)
    d = rest - p0
    # Every other point is above the pivot, or level with it and to its right, so the polar angles lie in
    # [0, pi): atan2 orders them without a wrap-around. Ties (and near-ties that atan2 cannot resolve) are put
    # nearest first and then collapsed below with the orientation predicate.
    angle = np.arctan2(d[:, 1], d[:, 0])
    dist = np.hypot(d[:, 0], d[:, 1])
    order = np.lexsort((dist, angle))
    o: Pt = (float(p0[0]), float(p0[1]))

    # Points on one ray from the pivot: only the farthest can be a vertex (the others lie on the segment from
    # the pivot to it), as in CLRS's statement of the algorithm. Rays are grouped with the orientation
    # predicate against the group's first point, in the same direction (so two points on opposite sides of the
    # pivot are never merged).
    rays: list[Pt] = []
    first: Pt | None = None
    far = -1.0
    for k in order:
        p: Pt = (float(rest[k, 0]), float(rest[k, 1]))
        same_ray = (
            first is not None
            and _orient(o, first, p) == 0
            and (first[0] - o[0]) * (p[0] - o[0]) + (first[1] - o[1]) * (p[1] - o[1]) > 0
        )
        if same_ray:
            if dist[k] > far:
                rays[-1], far = p, float(dist[k])
        else:
            rays.append(p)
            first, far = p, float(dist[k])

    # The stack: push p0 and p1, then for each point pop while next-to-top, top, p is not a left turn. (The
    # paper pushes p0, p1, p2 before the loop; after the collapse above p0, p1, p2 always turn left, so this is
    # the same scan, and it also copes with a single ray.)
    stack: list[Pt] = [o, rays[0]]
    for p in rays[1:]:
        while len(stack) >= 2 and _orient(stack[-2], stack[-1], p) <= 0:
            stack.pop()
        stack.append(p)
    # Closing the polygon: a last vertex within the tolerance of the segment back to p0 is dropped too.
    while len(stack) >= 3 and _orient(stack[-2], stack[-1], stack[0]) <= 0:
        stack.pop()
    return stack


def graham_scan(points: ArrayLike) -> np.ndarray:
    """Convex hull by Graham's scan (the paper's Algorithm 2), O(n log n).

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Any points, duplicates and collinear points allowed; must be finite.

    Returns
    -------
    numpy.ndarray, shape (h, 2)
        Hull vertices counter-clockwise from the pivot (lowest, then leftmost point), without duplicates or
        collinear points; the degenerate cases (0, 1, identical, collinear points) are listed in the module
        docstring.
    """
    pts = _prepare(points)
    degenerate = _degenerate_hull(pts)
    if degenerate is not None:
        return degenerate
    return np.array(_graham_core(pts), dtype=float)


# --------------------------------------------------------------------------------------------- Chan


def _better(p: Pt, best: Pt | None, q: Pt) -> Pt:
    """The next Jarvis-march vertex from ``p`` of the two candidates: the more clockwise; the farther if collinear."""
    if best is None:
        return q
    o = _orient(p, best, q)
    if o < 0 or (o == 0 and _dist(p, q) > _dist(p, best)):
        return q
    return best


def _tangent(hull: Sequence[Pt], p: Pt) -> Pt:
    """The vertex of a convex ccw polygon through which the right tangent from an outside point ``p`` passes.

    That is the vertex q with the whole polygon left of (or on) the ray p -> q, the farthest of two on a tie: the
    next vertex of a counter-clockwise Jarvis march from p, restricted to this polygon. Found by binary search in
    O(log k) for k >= 3 vertices.

    Why the search works: call edge c (vertices c -> c+1) *visible* when p is right of or on its line,
    ``vis(c) = orient(H[c], H[c+1], p) <= 0``. For p outside a strictly convex polygon the visible edges form one
    cyclic run [A, B) and the wanted vertex is B, the first vertex after the run (the "on the line" case makes the
    run reach the farther vertex of a collinear pair). As seen from p, the polar angle of H[c] rises strictly from
    B to A along the invisible chain and falls from A back to B along the visible one. Let ``cw(c)`` mean H[c]
    is clockwise of H[0] as seen from p, or on the same ray and nearer to p. Then the predicate ``c >= B`` over
    c in [1, k) is monotone and equals ``not vis(c) or not cw(c)`` if edge 0 is visible and
    ``not vis(c) and cw(c)`` otherwise. The nearer-on-the-same-ray rule settles the only two equal angles that
    matter: an edge 0 or an edge k-1 that points at p, whose two ends have the same angle.
    """
    k = len(hull)
    if k == 1:
        return hull[0]
    if k == 2:
        return _better(p, hull[0], hull[1])

    def vis(c: int) -> bool:
        return _orient(hull[c], hull[(c + 1) % k], p) <= 0

    def cw(c: int) -> bool:
        o = _orient(p, hull[0], hull[c])
        return o < 0 or (o == 0 and _dist(p, hull[c]) < _dist(p, hull[0]))

    if vis(0):

        def past_b(c: int) -> bool:
            return not vis(c) or not cw(c)

    else:

        def past_b(c: int) -> bool:
            return not vis(c) and cw(c)

    lo, hi = 1, k
    while lo < hi:
        mid = (lo + hi) // 2
        if past_b(mid):
            hi = mid
        else:
            lo = mid + 1
    return hull[lo % k]


def chan(points: ArrayLike, m0: int = 4) -> np.ndarray:
    """Convex hull by Chan's algorithm (the paper's Algorithm 1), O(n log h).

    Each round splits the points into groups of at most m, computes every group's hull with Graham's scan, then
    wraps the whole set with a Jarvis march of at most m steps, taking in each step the tangent point of every
    group hull by binary search (O(log m) per group). If the march has not closed after m steps, m is squared
    and the round repeats.

    Interpretations of the paper's pseudocode: the march starts at the pivot (lowest, then leftmost point) rather
    than at the leftmost point, so both hull functions start at the same vertex; m is squared, not doubled, as
    in Chan (1996): squaring is what gives the O(n log h) bound the paper quotes (doubling gives
    O(n log^2 h)). The output is the same either way. m is capped at n; with one group the march walks that
    group's Graham hull, so the loop always ends.

    Parameters
    ----------
    points : array_like, shape (n, 2)
        Any finite points.
    m0 : int
        Initial guess for the number of hull vertices (group size of the first round), at least 1.

    Returns
    -------
    numpy.ndarray, shape (h, 2)
        As :func:`graham_scan`: counter-clockwise from the pivot, no duplicates, no collinear vertices.
    """
    if int(m0) != m0 or m0 < 1:
        raise ValueError(f"m0 must be a positive integer, got {m0!r}")
    pts = _prepare(points)
    degenerate = _degenerate_hull(pts)
    if degenerate is not None:
        return degenerate
    n = len(pts)
    i0 = _pivot_index(pts)
    p0: Pt = (float(pts[i0, 0]), float(pts[i0, 1]))
    m = min(int(m0), n)
    while True:
        hulls: list[list[Pt]] = []
        for start in range(0, n, m):
            group = pts[start : start + m]
            small = _degenerate_hull(group)
            if small is not None:
                hulls.append([(float(x), float(y)) for x, y in small])
            else:
                hulls.append(_graham_core(group))
        # Where each group-hull vertex sits, so that from a vertex of group j the march takes the next vertex of
        # hull j (the tangent from one of its own vertices) instead of searching.
        where = {q: (j, i) for j, hull in enumerate(hulls) for i, q in enumerate(hull)}

        result: list[Pt] = [p0]
        seen = {p0}
        current = p0
        closed = False
        for _ in range(m):
            own = where.get(current)
            best: Pt | None = None
            for j, hull in enumerate(hulls):
                if own is not None and own[0] == j:
                    if len(hull) == 1:
                        continue
                    q = hull[(own[1] + 1) % len(hull)]
                else:
                    q = _tangent(hull, current)
                best = _better(current, best, q)
            assert best is not None  # some hull other than a lone `current` exists: n >= 3 distinct points
            if best == p0:
                closed = True
                break
            if best in seen:  # only possible through the tolerance; a bigger m settles it
                break
            result.append(best)
            seen.add(best)
            current = best
        if closed:
            return np.array(result, dtype=float)
        m = min(max(m * m, m + 1), n)


# --------------------------------------------------------------------------------------------- point in polygon


def polygon_area(polygon: ArrayLike) -> float:
    """Signed area (shoelace): positive for a counter-clockwise polygon, 0 for fewer than 3 vertices."""
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(poly) < 3:
        return 0.0
    # Relative to the first vertex: keeps the products small for polygons far from the origin.
    d = poly - poly[0]
    x, y = d[:, 0], d[:, 1]
    return 0.5 * float(np.sum(x * _next(y) - _next(x) * y))


def _next(a: np.ndarray) -> np.ndarray:
    """``np.roll(a, -1, axis=0)``: each vertex's successor (a plain concatenation: roll costs ~5x more)."""
    return np.concatenate((a[1:], a[:1]))


def _previous(a: np.ndarray) -> np.ndarray:
    """``np.roll(a, 1, axis=0)``: each vertex's predecessor."""
    return np.concatenate((a[-1:], a[:-1]))


def _boundary_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each point (m, 2) to the closed polyline boundary of ``poly`` (k >= 1 vertices)."""
    a = poly
    b = _next(poly)
    e = b - a  # (k, 2); a zero edge for a single vertex
    e2 = np.einsum("ij,ij->i", e, e)
    rel = points[:, None, :] - a[None, :, :]  # (m, k, 2)
    dot = np.einsum("mki,ki->mk", rel, e)
    t = np.divide(dot, e2, out=np.zeros_like(dot), where=e2 > 0)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None, :, :] + t[:, :, None] * e[None, :, :]
    diff = points[:, None, :] - closest
    return np.min(np.hypot(diff[..., 0], diff[..., 1]), axis=1)


def _band(points: np.ndarray, poly: np.ndarray, rtol: float) -> float:
    """Absolute boundary tolerance: rtol times the coordinates' magnitude (which sets the rounding error)."""
    return rtol * float(max(np.max(np.abs(poly)), np.max(np.abs(points)) if points.size else 0.0))


def point_in_convex_polygon(point: ArrayLike, hull: ArrayLike, *, rtol: float = PIP_RTOL) -> bool:
    """Whether ``point`` lies in the polygon ``hull``, by the even-odd (ray crossing) rule the paper cites.

    A horizontal ray from the point crosses the boundary an odd number of times exactly when the point is
    inside. The rule holds for any simple polygon in either orientation, so ``hull`` need not be convex or ccw.

    Boundary points count as inside (a rover on the edge of the safe corridor is still in it): a point within
    ``rtol * max|coordinate|`` of an edge is inside. A degenerate hull (fewer than 3 vertices, as the hull
    functions return for collinear or single points) contains only the points on it, within that tolerance; an
    empty hull contains nothing.
    """
    p = np.asarray(point, dtype=float).reshape(1, 2)
    poly = np.asarray(hull, dtype=float).reshape(-1, 2)
    if len(poly) == 0:
        return False
    # Inside by the ray rule, or near the boundary: the ray test goes first, as it settles most calls (a rover
    # inside its corridor) without the boundary distance.
    if len(poly) >= 3:
        x, y = p[0]
        xi, yi = poly[:, 0], poly[:, 1]
        xj, yj = _previous(xi), _previous(yi)
        # An edge counts when its endpoints are on opposite sides of the ray's line (one strictly above, the other
        # on or below: the half-open rule counts a vertex on the line once); then it crosses the ray if the
        # crossing's x is right of the point. Only straddling edges are divided, so yj != yi there.
        straddles = (yi > y) != (yj > y)
        dy = yj[straddles] - yi[straddles]
        x_cross = xi[straddles] + (y - yi[straddles]) * (xj[straddles] - xi[straddles]) / dy
        if np.count_nonzero(x < x_cross) % 2 == 1:
            return True
    return bool(_boundary_distance(p, poly)[0] <= _band(p, poly, rtol))


def points_in_convex_polygon(points: ArrayLike, hull: ArrayLike, *, rtol: float = PIP_RTOL) -> np.ndarray:
    """Vectorised half-plane test: which of ``points`` (m, 2) lie in the *convex* polygon ``hull``.

    A point is inside a convex polygon when it is left of (or on) every edge of the counter-clockwise boundary:
    O(k) numpy work per point, no branching, which suits checking a whole predicted trajectory at once. The
    hull may be given clockwise (it is reversed). Boundary and degenerate hulls as in
    :func:`point_in_convex_polygon`, whose answers this matches for convex polygons.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    poly = np.asarray(hull, dtype=float).reshape(-1, 2)
    if len(poly) == 0 or len(pts) == 0:
        return np.zeros(len(pts), dtype=bool)
    band = _band(pts, poly, rtol)
    if len(poly) < 3:
        return _boundary_distance(pts, poly) <= band
    if polygon_area(poly) < 0:
        poly = poly[::-1]
    a = poly
    e = _next(poly) - a
    length = np.hypot(e[:, 0], e[:, 1])
    # Signed distance of each point to each edge's line, positive on the inner (left) side.
    cross = e[None, :, 0] * (pts[:, None, 1] - a[None, :, 1]) - e[None, :, 1] * (pts[:, None, 0] - a[None, :, 0])
    signed = np.divide(cross, length[None, :], out=np.zeros_like(cross), where=length[None, :] > 0)
    return np.all(signed >= -band, axis=1)
