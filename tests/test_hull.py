"""Convex hulls (Graham, Chan) and point-in-polygon, against scipy (Qhull) and shapely (GEOS)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from secnav.guidance import hull as hullmod
from secnav.guidance.hull import (
    chan,
    graham_scan,
    orientation,
    point_in_convex_polygon,
    points_in_convex_polygon,
    polygon_area,
)

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Not powers of two, so that scaled lattice points are no longer exactly collinear in binary.
SCALES = (1e-6, 1e-3, 0.1, 1.0, 7.3, 1e3, 1e6)


@st.composite
def lattice_sets(draw, min_size=0, max_size=60):
    """Integer lattice points times a scale: small ranges force duplicates and collinear triples.

    The largest range (2**16) keeps every non-collinear lattice triple more than ~3e-11 (relative) away from
    collinear, far outside the predicate's 1e-12 tolerance, so the integer hull is the unambiguous answer.
    """
    r = draw(st.sampled_from([2, 3, 6, 50, 2**16]))
    ints = draw(
        st.lists(st.tuples(st.integers(-r, r), st.integers(-r, r)), min_size=min_size, max_size=max_size).map(
            lambda pts: np.array(pts, dtype=np.int64).reshape(-1, 2)
        )
    )
    scale = draw(st.sampled_from(SCALES))
    return ints, scale


def _exactly_collinear(ints: np.ndarray) -> bool:
    u = np.unique(ints, axis=0)
    if len(u) < 3:
        return True
    d = u[1:] - u[0]
    return not np.any(d[:, 0][:, None] * d[:, 1][None, :] - d[:, 1][:, None] * d[:, 0][None, :])


def _exact_cross(o, a, b) -> Fraction:
    o, a, b = ([Fraction(float(c)) for c in p] for p in (o, a, b))
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _check_hull_shape(h: np.ndarray, pts: np.ndarray) -> None:
    """ccw, strictly convex (exact arithmetic on the returned floats), from the pivot, no duplicates."""
    assert h.ndim == 2 and h.shape[1] == 2
    assert len(np.unique(h, axis=0)) == len(h)
    pivot = pts[np.lexsort((pts[:, 0], pts[:, 1]))[0]]
    assert np.array_equal(h[0], pivot)
    k = len(h)
    for i in range(k):
        assert _exact_cross(h[i - 1], h[i], h[(i + 1) % k]) > 0, f"vertex {i} is not a strict left turn"


def _vertex_indices(h: np.ndarray, pts: np.ndarray) -> set[int]:
    where = {tuple(p): i for i, p in enumerate(pts)}
    return {where[tuple(p)] for p in h}


# ------------------------------------------------------------------------------------------ against scipy


@FAST
@given(lattice_sets(min_size=3), st.integers(1, 9))
def test_general_sets_match_qhull(data, m0):
    ints, scale = data
    assume(not _exactly_collinear(ints))
    u = np.unique(ints, axis=0)
    pts = u.astype(float) * scale
    ref = ConvexHull(pts)
    assert set(ref.vertices.tolist()) == set(ConvexHull(u.astype(float)).vertices.tolist())  # Qhull agrees too
    for h in (graham_scan(pts), chan(pts, m0=m0)):
        _check_hull_shape(h, pts)
        assert _vertex_indices(h, pts) == set(ref.vertices.tolist())
        assert polygon_area(h) == pytest.approx(ref.volume, rel=1e-9)


@FAST
@given(lattice_sets(min_size=0, max_size=80), st.integers(1, 12))
def test_graham_and_chan_agree(data, m0):
    ints, scale = data
    pts = np.repeat(ints.astype(float) * scale, 2, axis=0)  # every point twice, in the input order
    assert np.array_equal(graham_scan(pts), chan(pts, m0=m0))


@pytest.mark.parametrize("n", [3, 50, 3000])
@pytest.mark.parametrize("kind", ["gauss", "circle", "square_grid"])
def test_random_float_sets_match_qhull(n, kind):
    rng = np.random.default_rng(n)
    if kind == "gauss":
        pts = rng.normal(size=(n, 2)) * 37.0 + 1e3
    elif kind == "circle":  # every point a hull vertex: h = n
        t = rng.uniform(0, 2 * np.pi, n)
        pts = np.c_[np.cos(t), np.sin(t)] * 5.0
    else:  # many points on the hull's edges and many interior duplicates
        pts = rng.integers(0, int(np.sqrt(n)) + 2, size=(n, 2)) * 0.25
    u = np.unique(pts, axis=0)
    ref = ConvexHull(u)
    g, c = graham_scan(pts), chan(pts)
    assert np.array_equal(g, c)
    _check_hull_shape(g, u)
    assert _vertex_indices(g, u) == set(ref.vertices.tolist())
    assert polygon_area(g) == pytest.approx(ref.volume, rel=1e-12)


# ------------------------------------------------------------------------------------------ degenerate sets


def _shapely_hull_points(pts: np.ndarray) -> set[tuple[float, float]]:
    geom = shapely.MultiPoint(pts).convex_hull
    assert geom.geom_type in ("Point", "LineString")
    return {tuple(map(float, xy)) for xy in geom.coords}


@FAST
@given(
    st.tuples(st.integers(-5, 5), st.integers(-5, 5)),
    st.tuples(st.integers(-3, 3), st.integers(-3, 3)),
    st.lists(st.integers(-6, 6), min_size=1, max_size=30),
    st.sampled_from(SCALES),
)
def test_collinear_sets_give_the_extreme_points(base, direction, steps, scale):
    ints = np.array([[base[0] + k * direction[0], base[1] + k * direction[1]] for k in steps], dtype=float)
    pts = ints * scale
    # GEOS's predicates are exact, and 0.1 * k is not exactly collinear in binary, so GEOS judges the integer
    # points; ours must give the same points at every scale (the relative tolerance's job).
    expected = {(x * scale, y * scale) for x, y in _shapely_hull_points(ints)}
    for h in (graham_scan(pts), chan(pts, m0=2)):
        assert {tuple(p) for p in h} == expected
        assert len(h) == len(expected)  # 1 (a single or repeated point) or 2 (the two ends)
        pivot = pts[np.lexsort((pts[:, 0], pts[:, 1]))[0]]
        assert np.array_equal(h[0], pivot)


def test_degenerate_cases_explicitly():
    for fn in (graham_scan, chan):
        assert fn([]).shape == (0, 2)
        assert fn(np.empty((0, 2))).shape == (0, 2)
        assert np.array_equal(fn([[1.5, -2.0]]), [[1.5, -2.0]])
        assert np.array_equal(fn([[3.0, 4.0]] * 7), [[3.0, 4.0]])
        assert np.array_equal(fn([[0.0, 0.0], [-0.0, -0.0]]), [[0.0, 0.0]])
        assert np.array_equal(fn([[2, 2], [0, 0], [1, 1], [1, 1], [2, 2]]), [[0, 0], [2, 2]])
        assert np.array_equal(fn([[0, 5], [0, -1], [0, 2]]), [[0, -1], [0, 5]])  # vertical
        assert np.array_equal(fn([[4, 1], [-3, 1], [0, 1]]), [[-3, 1], [4, 1]])  # horizontal
        assert np.array_equal(fn([[1, 0], [0, 1]]), [[1, 0], [0, 1]])
        # A square with points on every edge, duplicated corners and an interior point.
        sq = [[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 2], [0, 2], [0, 1], [1, 1], [2, 2], [0, 0]]
        assert np.array_equal(fn(sq), [[0, 0], [2, 0], [2, 2], [0, 2]])
        with pytest.raises(ValueError):
            fn([[0.0, np.nan], [1.0, 1.0], [2.0, 0.0]])
        with pytest.raises(ValueError):
            fn([[0.0, 1.0, 2.0]])
    with pytest.raises(ValueError):
        chan([[0, 0]], m0=0)


def test_orientation_predicate():
    assert orientation([0, 0], [1, 0], [0, 1]) == 1
    assert orientation([0, 0], [0, 1], [1, 0]) == -1
    assert orientation([0, 0], [1, 1], [2, 2]) == 0
    # Collinear on paper, not in binary: within the relative tolerance at every scale.
    for s in (1e-300, 1e-6, 0.1, 1e6, 1e300):
        assert orientation([0.1 * s, 0.2 * s], [0.2 * s, 0.4 * s], [0.3 * s, 0.6 * s]) == 0
    # A genuinely thin triangle is still a turn.
    assert orientation([0, 0], [1, 0], [2, 1e-9]) == 1


@FAST
@given(lattice_sets(min_size=3, max_size=40), st.tuples(st.integers(-(2**17), 2**17), st.integers(-(2**17), 2**17)))
def test_tangent_binary_search_matches_brute_force(data, p):
    ints, scale = data
    assume(not _exactly_collinear(ints))
    pts = np.unique(ints, axis=0).astype(float) * scale
    poly = hullmod._graham_core(pts)
    q = (p[0] * scale / 2**15, p[1] * scale / 2**15)  # near and far, on and off the polygon's edge lines
    assume(not point_in_convex_polygon(q, poly))
    best = None
    for v in poly:
        best = hullmod._better(q, best, v)
    assert hullmod._tangent(poly, q) == best


# ------------------------------------------------------------------------------------------ point in polygon


@FAST
@given(
    lattice_sets(min_size=3, max_size=30), st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)), max_size=20)
)
def test_point_in_polygon_matches_shapely(data, probes):
    ints, scale = data
    assume(not _exactly_collinear(ints))
    r = max(1, int(np.max(np.abs(ints))))
    h = graham_scan(ints.astype(float) * scale)
    poly = shapely.Polygon(h)
    pts = np.array(probes, dtype=float).reshape(-1, 2) * r * scale
    fast = points_in_convex_polygon(pts, h)
    fast_cw = points_in_convex_polygon(pts, h[::-1])
    for p, f, fcw in zip(pts, fast, fast_cw, strict=True):
        pt = shapely.Point(p)
        if poly.exterior.distance(pt) <= 1e-9 * r * scale:
            continue  # too close to the boundary for an exact comparison
        expected = poly.covers(pt)
        assert point_in_convex_polygon(p, h) == expected
        assert point_in_convex_polygon(p, h[::-1]) == expected  # even-odd does not care about orientation
        assert f == expected and fcw == expected


@FAST
@given(lattice_sets(min_size=3, max_size=30), st.floats(0.0, 1.0))
def test_vertices_and_edges_count_as_inside(data, t):
    ints, scale = data
    assume(not _exactly_collinear(ints))
    h = graham_scan(ints.astype(float) * scale)
    on_edges = (1 - t) * h + t * np.roll(h, -1, axis=0)
    for p in np.vstack([h, on_edges]):
        assert point_in_convex_polygon(p, h)
    assert np.all(points_in_convex_polygon(np.vstack([h, on_edges]), h))


def test_point_in_degenerate_hulls():
    assert not point_in_convex_polygon([0, 0], np.empty((0, 2)))
    assert not points_in_convex_polygon([[0, 0]], np.empty((0, 2))).any()
    single = [[1.0, 2.0]]
    assert point_in_convex_polygon([1.0, 2.0], single)
    assert not point_in_convex_polygon([1.0, 2.0 + 1e-6], single)
    seg = graham_scan([[0, 0], [4, 4], [2, 2]])
    assert point_in_convex_polygon([1.0, 1.0], seg) and point_in_convex_polygon([4.0, 4.0], seg)
    assert not point_in_convex_polygon([1.0, 1.1], seg)
    assert not point_in_convex_polygon([5.0, 5.0], seg)  # on the line, beyond the segment
    assert points_in_convex_polygon([[1.0, 1.0], [1.0, 1.1], [5.0, 5.0]], seg).tolist() == [True, False, False]


def test_point_in_polygon_ray_through_vertices():
    # The ray from the point passes exactly through vertices: the half-open rule counts each crossing once.
    diamond = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    assert point_in_convex_polygon([0.0, 0.0], diamond)
    assert not point_in_convex_polygon([-2.0, 0.0], diamond)
    assert not point_in_convex_polygon([2.0, 0.0], diamond)
    assert not point_in_convex_polygon([-2.0, 1.0], diamond)
    assert point_in_convex_polygon([0.5, 0.5], diamond)  # on an edge
    assert not point_in_convex_polygon([0.5, 0.5 + 1e-9], diamond)


def test_orientation_takes_any_array_of_two_numbers():
    # (docs/mutation.md) Rows and columns are points too.
    assert orientation([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 1.0]]) == 1
    assert orientation(np.zeros((2, 1)), np.array([[1.0], [0.0]]), np.array([[0.0], [-1.0]])) == -1


def test_points_in_convex_polygon_takes_integer_coordinates():
    square = [[0, 0], [2, 0], [2, 2], [0, 2]]
    np.testing.assert_array_equal(points_in_convex_polygon([[1, 1], [5, 5], [2, 1]], square), [True, False, True])
    np.testing.assert_array_equal(points_in_convex_polygon([[1.0, 1.0]], np.array(square, dtype=float)), [True])


def test_bad_input_is_named_with_what_was_expected():
    for build in (graham_scan, chan):
        with pytest.raises(ValueError, match=r"^points must have shape \(n, 2\), got \(2, 3\)$"):
            build(np.zeros((2, 3)))
        with pytest.raises(ValueError, match=r"^points must be finite \(no NaN or inf\)$"):
            build([(0.0, 0.0), (1.0, math.inf), (2.0, 0.0)])
    for m0 in (0, 1.5):
        with pytest.raises(ValueError, match=rf"^m0 must be a positive integer, got {m0!r}$"):
            chan([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)], m0=m0)


# ------------------------------------------------------------------------------------------ mutation-found gaps (5)
# (docs/mutation.md, fifth round) The half-plane test's exact boundary (rtol=0), hulls with a repeated vertex (a
# zero-length edge) and integer hulls too large for integer arithmetic, and the empty answer used as a mask.


def test_the_half_plane_and_ray_tests_count_the_exact_boundary_with_no_band():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    on = np.array([[1.0, 0.0], [2.0, 1.0], [1.0, 2.0], [0.0, 1.0], [0.0, 0.0], [2.0, 2.0]])
    out = on + np.array([[0.0, -1e-12], [1e-12, 0.0], [0.0, 1e-12], [-1e-12, 0.0], [-1e-12, 0.0], [0.0, 1e-12]])
    for poly in (square, square[::-1]):
        np.testing.assert_array_equal(points_in_convex_polygon(on, poly, rtol=0.0), np.ones(len(on), dtype=bool))
        np.testing.assert_array_equal(points_in_convex_polygon(out, poly, rtol=0.0), np.zeros(len(on), dtype=bool))
        assert all(point_in_convex_polygon(p, poly, rtol=0.0) for p in on)
        assert not any(point_in_convex_polygon(p, poly, rtol=0.0) for p in out)
    # A degenerate hull (a segment, a point) holds exactly its own points.
    seg = np.array([[0.0, 0.0], [2.0, 2.0]])
    np.testing.assert_array_equal(
        points_in_convex_polygon([[1.0, 1.0], [2.0, 2.0], [1.0, 1.0 + 1e-12]], seg, rtol=0.0), [True, True, False]
    )
    assert point_in_convex_polygon([1.0, 1.0], seg, rtol=0.0) and point_in_convex_polygon([3.0, 4.0], [[3, 4]], rtol=0)


def test_a_repeated_vertex_is_a_zero_length_edge_that_bounds_nothing():
    # shapely's covers as the reference; the repeated vertex leaves the polygon as it was.
    poly = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0], [0.0, 2.0]])
    probes = np.array([[1.0, 1.0], [2.9, 0.1], [3.0, 1.0], [2.99, 1.99], [3.1, 1.0], [-0.1, 1.0], [1.0, 2.1]])
    want = [shapely.Polygon(poly).covers(shapely.Point(p)) for p in probes]
    assert want == [True, True, True, True, False, False, False]
    for h in (poly, poly[::-1]):
        np.testing.assert_array_equal(points_in_convex_polygon(probes, h), want)
        assert [point_in_convex_polygon(p, h) for p in probes] == want


def test_integer_hulls_beyond_int64_products_are_tested_in_floats():
    # Coordinates of 4e9: the edge products reach 3e19, beyond int64; as floats they are exact enough.
    r = 4_000_000_000
    square = [[-r, -r], [r, -r], [r, r], [-r, r]]
    probes = [[0, 0], [r - 1000, r - 1000], [r + 1000, 0], [0, -r - 1000]]
    want = [True, True, False, False]
    np.testing.assert_array_equal(points_in_convex_polygon(probes, square), want)
    np.testing.assert_array_equal(points_in_convex_polygon(np.array(probes, dtype=float), square), want)
    assert [point_in_convex_polygon(p, square) for p in probes] == want


def test_no_hull_and_no_point_give_an_empty_boolean_mask():
    pts = np.array([[0.0, 0.0], [1.0, 1.0]])
    inside = points_in_convex_polygon(pts, np.empty((0, 2)))
    assert inside.dtype == bool and pts[inside].shape == (0, 2)  # usable as a mask, as every answer is
    none = points_in_convex_polygon(np.empty((0, 2)), [[0, 0], [1, 0], [0, 1]])
    assert none.dtype == bool and none.shape == (0,)


@pytest.mark.timeout(10)
def test_chan_ends_and_is_grahams_hull_for_every_group_size():
    """Chan's rounds end (the group size grows to n at most, where the march walks one Graham hull): sets that
    take milliseconds get seconds. A round that never closes would otherwise run until mutmut's time limit."""
    rng = np.random.default_rng(5)
    t = rng.uniform(0.0, 2 * np.pi, 30)
    sets = [
        rng.normal(size=(40, 2)) * 3.0 + 100.0,
        np.c_[np.cos(t), np.sin(t)],  # every point a vertex
        rng.integers(0, 4, size=(50, 2)).astype(float),  # points on the edges, duplicates
        np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
        np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5], [0.0, 0.0]]),
    ]
    for pts in sets:
        u = np.unique(pts, axis=0)
        want = graham_scan(pts)
        assert _vertex_indices(want, u) == set(ConvexHull(u).vertices.tolist())
        for m0 in (1, 2, 3, 4, 7, len(u) - 1, len(u), 10 * len(u)):
            assert np.array_equal(chan(pts, m0=m0), want), m0
