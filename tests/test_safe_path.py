"""Safe-path geometry: segments, hulls (against Qhull and GEOS), corridor distance and projection."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely
from conftest import BATTLEFIELD
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull
from shapely.geometry import LineString, MultiLineString, MultiPoint, Point, Polygon

from secnav.description.scenario import SafePath, load_scenario
from secnav.guidance.hull import point_in_convex_polygon, polygon_area
from secnav.guidance.safe_path import SafePathGeometry, build_safe_path, segment_region_points

FAST = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
TOL = 1e-9


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(BATTLEFIELD)


@pytest.fixture(scope="module")
def geometries(scenario) -> list[tuple[SafePath, SafePathGeometry]]:
    return [(p, build_safe_path(p)) for p in scenario.safe_paths]


def _path(points, margin=2.0, seg=10.0, pid="t1") -> SafePath:
    return SafePath(id=pid, path_class=1, points=tuple(points), margin_m=margin, segment_length_m=seg)


def _vertex_s(points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


# --------------------------------------------------------------------------------------------- segments


def test_battlefield_has_all_paths(geometries):
    assert len(geometries) == 17


def test_segments_ordered_contiguous_and_cover_the_path(geometries):
    for path, geo in geometries:
        segs = geo.segments
        assert [s.index for s in segs] == list(range(len(segs)))
        assert segs[0].s_start == 0.0
        assert segs[-1].s_end == pytest.approx(path.length_m, abs=1e-9)
        assert geo.length_m == pytest.approx(path.length_m, abs=1e-9)
        np.testing.assert_array_equal(segs[0].start, path.points[0])
        np.testing.assert_array_equal(segs[-1].end, path.points[-1])
        np.testing.assert_array_equal(geo.goal, path.points[-1])
        for a, b in itertools.pairwise(segs):
            assert a.s_end == b.s_start  # contiguous, bit for bit
            np.testing.assert_array_equal(a.end, b.start)
        lengths = np.array([s.s_end - s.s_start for s in segs])
        assert np.all(lengths > 0)
        assert np.all(lengths <= path.segment_length_m + TOL), path.id
        assert lengths.sum() == pytest.approx(path.length_m, abs=1e-9)
        for s in segs:
            # The arc length matches the chord: each piece is straight and its ends are where the arc lengths say.
            assert math.dist(s.start, s.end) == pytest.approx(s.s_end - s.s_start, abs=1e-9)
            np.testing.assert_allclose(geo.point_at(s.s_start), s.start, atol=1e-9)
            np.testing.assert_allclose(geo.point_at(s.s_end), s.end, atol=1e-9)


def test_every_vertex_is_a_segment_break_and_pieces_are_even(geometries):
    for path, geo in geometries:
        breaks = np.array([geo.segments[0].s_start] + [s.s_end for s in geo.segments])
        vs = _vertex_s(path.points)
        for v in vs:
            assert np.min(np.abs(breaks - v)) < 1e-9, (path.id, v)
        # Pieces of one edge have equal lengths (no sliver next to a vertex).
        for e in range(len(vs) - 1):
            on_edge = [s.length_m for s in geo.segments if vs[e] - 1e-9 <= s.s_start < vs[e + 1] - 1e-9]
            assert len(on_edge) == max(1, math.ceil((vs[e + 1] - vs[e]) / path.segment_length_m - 1e-9))
            np.testing.assert_allclose(on_edge, on_edge[0], atol=1e-9)


def test_piece_counts_on_hand_made_path():
    geo = build_safe_path(_path([(0, 0), (25, 0), (25, 10), (25, 10.0000001 + 10)], seg=10.0))
    lengths = [round(s.length_m, 6) for s in geo.segments]
    assert lengths == [8.333333, 8.333333, 8.333333, 10.0, 5.0, 5.0]


# --------------------------------------------------------------------------------------------- hulls


def _same_vertex_set(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    if len(a) != len(b):
        return False
    return all(np.min(np.hypot(*(b - p).T)) <= atol for p in a)


def test_hulls_agree_with_qhull_and_geos(geometries):
    for path, geo in geometries:
        for s in geo.segments:
            pts = segment_region_points(s.start, s.end, path.margin_m)
            qh = ConvexHull(pts)
            assert polygon_area(s.hull) > 0  # counter-clockwise
            assert polygon_area(s.hull) == pytest.approx(qh.volume, rel=1e-9)
            assert _same_vertex_set(s.hull, pts[qh.vertices]), (path.id, s.index)
            geos = MultiPoint([tuple(p) for p in pts]).convex_hull
            assert Polygon(s.hull).symmetric_difference(geos).area < 1e-9
            # The hull of a straight piece is its 2*margin wide rectangle.
            assert len(s.hull) == 4
            assert polygon_area(s.hull) == pytest.approx(2 * path.margin_m * s.length_m, rel=1e-9)


def test_hull_centroid_is_the_area_centroid(geometries):
    for _, geo in geometries:
        for s in geo.segments:
            c = Polygon(s.hull).centroid
            np.testing.assert_allclose(s.centroid, (c.x, c.y), atol=1e-9)
            np.testing.assert_allclose(s.centroid, (s.start + s.end) / 2, atol=1e-9)  # rectangle: the midpoint


def test_hulls_lie_inside_the_corridor(geometries):
    for path, geo in geometries:
        corridor = LineString(path.points).buffer(path.margin_m)  # the scenario validator's polygon
        assert geo.corridor.symmetric_difference(corridor).area < 1e-9
        grown = corridor.buffer(1e-6)
        for s in geo.segments:
            assert Polygon(s.hull).within(grown), (path.id, s.index)
        union = shapely.union_all([Polygon(s.hull) for s in geo.segments])
        assert union.within(grown)
        # ... and leave uncovered only the round caps and the outer wedges at the bends, all at vertices.
        # (The discs get 1 cm more radius: GEOS draws their arcs and the corridor's with different chords.)
        uncovered = corridor.difference(union).difference(MultiPoint(path.points).buffer(path.margin_m + 0.01))
        assert uncovered.area < 1e-6, path.id


def test_reference_points_are_in_the_hull_of_their_segment(geometries):
    for _, geo in geometries:
        for s in geo.segments:
            for frac in np.linspace(0.0, 1.0, 7):
                arc = s.s_start + frac * (s.s_end - s.s_start)
                p = geo.point_at(arc)
                assert point_in_convex_polygon(p, s.hull), (geo.path_id, s.index, frac)
                assert geo.segment_at(p, hint=s.index) == s.index
                if frac < 1.0:
                    assert geo.segment_for_arc_length(arc) == s.index


def test_arrays_are_read_only(geometries):
    _, geo = geometries[1]
    s = geo.segments[0]
    for arr in (geo.reference, geo.goal, s.start, s.end, s.hull, s.centroid):
        with pytest.raises(ValueError):
            arr[0] = 0.0


# --------------------------------------------------------------------------------------------- queries


def test_segment_at_wedge_search_order_and_errors():
    # An L: east 20 m, then north 20 m; margin 2, segments of 10 m.
    geo = build_safe_path(_path([(0, 0), (20, 0), (20, 20)]))
    assert len(geo.segments) == 4
    wedge = (21.2, -1.2)  # outer side of the bend: in the corridor (round join), in no hull
    assert geo.contains(wedge)
    assert geo.segment_at(wedge) is None
    inner = (19.0, 1.0)  # inner side: in the last piece of each edge; the search from the hint wins
    assert geo.segment_at(inner, hint=0) == 1
    assert geo.segment_at(inner, hint=2) == 2
    assert geo.segment_at(inner, hint=3) == 2  # not found forward, then backward from hint - 1
    assert geo.segment_at((5.0, 0.5), hint=3) == 0
    assert geo.segment_at((100.0, 100.0)) is None
    for bad in (-1, 4, 1.5, True):
        with pytest.raises(ValueError, match="hint"):
            geo.segment_at((5.0, 0.0), hint=bad)
    assert geo.segment_for_arc_length(-3.0) == 0
    assert geo.segment_for_arc_length(10.0) == 1
    assert geo.segment_for_arc_length(40.0) == 3
    assert geo.segment_for_arc_length(1e9) == 3
    with pytest.raises(ValueError):
        geo.segment_for_arc_length(math.nan)


def test_signed_distance_on_a_straight_corridor():
    geo = build_safe_path(_path([(0, 0), (30, 0)]))
    np.testing.assert_allclose(geo.signed_distance([(5, 1), (5, 3), (5, -2), (10, 0)]), [1, -1, 0, 2], atol=1e-12)
    assert isinstance(geo.signed_distance((5.0, 1.0)), float)
    np.testing.assert_array_equal(geo.contains([(5, 1), (5, 3), (5, -2)]), [True, False, True])
    assert geo.contains((5.0, 1.0)) is True
    with pytest.raises(ValueError, match="points"):
        geo.signed_distance([(1.0, math.nan)])
    with pytest.raises(ValueError, match="shape"):
        geo.contains(np.zeros((3, 3)))


@FAST
@given(data=st.data())
def test_signed_distance_matches_shapely(geometries, data):
    path, geo = data.draw(st.sampled_from(geometries))
    xs, ys = np.asarray(path.points).T
    pts = np.array(
        data.draw(
            st.lists(
                st.tuples(
                    st.floats(xs.min() - 10, xs.max() + 10, allow_nan=False),
                    st.floats(ys.min() - 10, ys.max() + 10, allow_nan=False),
                ),
                min_size=1,
                max_size=20,
            )
        )
    )
    sd = geo.signed_distance(pts)
    assert sd.shape == (len(pts),)
    corridor = LineString(path.points).buffer(path.margin_m)
    line = LineString(path.points)
    for p, d in zip(pts, sd, strict=True):
        pt = Point(*p)
        expected = corridor.boundary.distance(pt) * (1 if corridor.covers(pt) else -1)
        assert d == pytest.approx(expected, abs=1e-9)
        # The ideal corridor: margin minus the distance to the reference (GEOS's arcs are chords, <= 5 mm in).
        assert d == pytest.approx(path.margin_m - line.distance(pt), abs=0.01)
        assert geo.signed_distance(p) == pytest.approx(d, abs=1e-12)
    np.testing.assert_array_equal(geo.contains(pts), sd >= 0)


@FAST
@given(data=st.data())
def test_project_recovers_arc_length_and_offset(geometries, data):
    path, geo = data.draw(st.sampled_from(geometries))
    ref = np.asarray(path.points, dtype=float)
    vs = _vertex_s(ref)
    e = data.draw(st.integers(0, len(ref) - 2))
    t = data.draw(st.floats(0.0, 1.0))
    lateral = data.draw(st.floats(-0.95 * path.margin_m, 0.95 * path.margin_m))
    a, b = ref[e], ref[e + 1]
    u = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-u[1], u[0]])  # left of the direction of travel
    p = a + t * (b - a) + lateral * normal
    others = [LineString([ref[i], ref[i + 1]]) for i in range(len(ref) - 1) if i != e]
    if others:
        assume(MultiLineString(others).distance(Point(*p)) > abs(lateral) + 1e-6)  # this edge is the nearest
    s, lat = geo.project(p)
    assert s == pytest.approx(vs[e] + t * (vs[e + 1] - vs[e]), abs=1e-9)
    assert lat == pytest.approx(lateral, abs=1e-9)


@FAST
@given(data=st.data())
def test_project_finds_the_nearest_reference_point(geometries, data):
    path, geo = data.draw(st.sampled_from(geometries))
    xs, ys = np.asarray(path.points).T
    pts = np.array(
        data.draw(
            st.lists(
                st.tuples(st.floats(xs.min() - 20, xs.max() + 20), st.floats(ys.min() - 20, ys.max() + 20)),
                min_size=1,
                max_size=10,
            )
        )
    )
    s, lat = geo.project(pts)
    line = LineString(path.points)
    for p, si, li in zip(pts, s, lat, strict=True):
        assert abs(li) == pytest.approx(line.distance(Point(*p)), abs=1e-9)
        assert math.dist(geo.point_at(si), p) == pytest.approx(abs(li), abs=1e-9)
        assert 0.0 <= si <= geo.length_m


def test_project_sign_and_ends():
    geo = build_safe_path(_path([(0, 0), (10, 0)]))
    assert geo.project((4.0, 1.5)) == pytest.approx((4.0, 1.5))
    assert geo.project((4.0, -1.5)) == pytest.approx((4.0, -1.5))
    assert geo.project((13.0, 4.0)) == pytest.approx((10.0, 5.0))  # beyond the goal: distance to it
    assert geo.project((-3.0, -4.0)) == pytest.approx((0.0, -5.0))


# --------------------------------------------------------------------------------------------- validation


def test_degenerate_paths_raise_naming_the_path():
    with pytest.raises(ValueError, match=r"'bad-1'.*fewer than 2 distinct"):
        build_safe_path(_path([(1.0, 1.0), (1.0, 1.0)], pid="bad-1"))
    with pytest.raises(ValueError, match=r"'bad-2'"):
        build_safe_path(_path([(1.0, 1.0)], pid="bad-2"))
    with pytest.raises(ValueError, match=r"'bad-3'.*margin_m"):
        build_safe_path(_path([(0, 0), (5, 0)], margin=0.0, pid="bad-3"))
    with pytest.raises(ValueError, match=r"'bad-4'.*segment_length_m"):
        build_safe_path(_path([(0, 0), (5, 0)], seg=math.inf, pid="bad-4"))
    with pytest.raises(ValueError, match=r"'bad-5'.*finite"):
        build_safe_path(_path([(0, 0), (math.nan, 0)], pid="bad-5"))


def test_repeated_points_are_dropped():
    geo = build_safe_path(_path([(0, 0), (0, 0), (10, 0), (10, 0), (10, 5)]))
    np.testing.assert_array_equal(geo.reference, [(0, 0), (10, 0), (10, 5)])
    assert [s.length_m for s in geo.segments] == [10.0, 5.0]


# --------------------------------------------------------------------------------------------- mutation-found gaps
# (docs/mutation.md) Clamping, the sign convention on the reference's own line, the hint's search order and the
# errors' wording, on a straight 30 m path of three 10 m segments whose hulls share the edges x = 10 and x = 20.

STRAIGHT = build_safe_path(_path([(0.0, 0.0), (30.0, 0.0)], margin=2.0, seg=10.0))


def test_point_at_clamps_to_the_path_and_keeps_the_shape():
    np.testing.assert_array_equal(STRAIGHT.point_at(-5.0), (0.0, 0.0))
    np.testing.assert_array_equal(STRAIGHT.point_at(35.0), (30.0, 0.0))
    np.testing.assert_array_equal(STRAIGHT.point_at([-1.0, 12.5, 99.0]), [(0.0, 0.0), (12.5, 0.0), (30.0, 0.0)])
    np.testing.assert_array_equal(STRAIGHT.point_at(np.array([[3.0, 4.0]])), [(3.0, 0.0), (4.0, 0.0)])
    with pytest.raises(ValueError, match=r"^s must be finite, got nan$"):
        STRAIGHT.point_at(math.nan)


def test_points_on_the_references_line_beyond_its_ends_count_as_left():
    assert STRAIGHT.project((35.0, 0.0)) == (30.0, 5.0)
    assert STRAIGHT.project((-2.0, 0.0)) == (0.0, 2.0)
    assert STRAIGHT.project((12.0, -1.5)) == (12.0, -1.5)


def test_segment_search_starts_at_the_hint_then_goes_back_one_by_one():
    on_edge = (10.0, 0.0)  # in the hulls of segments 0 and 1
    assert STRAIGHT.segment_at(on_edge) == 0  # the default hint is the first segment
    assert STRAIGHT.segment_at(on_edge, hint=1) == 1
    assert STRAIGHT.segment_at((5.0, 0.0), hint=2) == 0  # back from 2: 1, then 0
    assert STRAIGHT.segment_at((5.0, 9.0), hint=2) is None


def test_point_arguments_are_named_in_their_errors():
    with pytest.raises(ValueError, match=r"^point must have shape \(2,\), got \(2, 2\)$"):
        STRAIGHT.segment_at(np.zeros((2, 2)))
    for call in (STRAIGHT.segment_at, STRAIGHT.project):
        with pytest.raises(ValueError, match=r"^point must have shape \(2,\) or \(n, 2\), got \(3,\)$"):
            call(np.zeros(3))


def test_bad_paths_and_arguments_are_named_with_what_was_expected():
    with pytest.raises(
        ValueError, match=r"^safe path 'b1': points must be a list of \(x, y\) pairs, got shape \(2, 3\)$"
    ):
        build_safe_path(_path([(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)], pid="b1"))
    with pytest.raises(ValueError, match=r"^safe path 'b2': points must be finite \(no NaN or inf\)$"):
        build_safe_path(_path([(0.0, 0.0), (math.nan, 0.0)], pid="b2"))
    with pytest.raises(ValueError, match=r"^safe path 'b3': margin_m must be a positive finite number, got -1\.0$"):
        build_safe_path(_path([(0.0, 0.0), (5.0, 0.0)], margin=-1.0, pid="b3"))
    with pytest.raises(
        ValueError, match=r"^safe path 'b4': segment_length_m must be a positive finite number, got 0\.0$"
    ):
        build_safe_path(_path([(0.0, 0.0), (5.0, 0.0)], seg=0.0, pid="b4"))
    with pytest.raises(ValueError, match=r"^safe path 'b5': degenerate reference, fewer than 2 distinct points$"):
        build_safe_path(_path([(2.0, 2.0), (2.0, 2.0)], pid="b5"))
    with pytest.raises(ValueError, match=r"^points must be finite \(no NaN or inf\)$"):
        STRAIGHT.signed_distance([(1.0, math.nan)])
    with pytest.raises(ValueError, match=r"^points must have shape \(2,\) or \(n, 2\), got \(3, 3\)$"):
        STRAIGHT.contains(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"^hint must be a segment index in \[0, 3\), got 3$"):
        STRAIGHT.segment_at((5.0, 0.0), hint=3)
    with pytest.raises(ValueError, match=r"^s must be finite, got inf$"):
        STRAIGHT.segment_for_arc_length(math.inf)


def test_segments_start_and_end_on_the_reference_at_their_arc_lengths():
    bend = build_safe_path(_path([(0.0, 0.0), (15.0, 0.0), (15.0, 12.0)], margin=2.0, seg=10.0))
    for seg in (*STRAIGHT.segments, *bend.segments):
        geo = STRAIGHT if seg in STRAIGHT.segments else bend
        np.testing.assert_allclose(seg.start, geo.point_at(seg.s_start), atol=1e-12)
        np.testing.assert_allclose(seg.end, geo.point_at(seg.s_end), atol=1e-12)
    assert [tuple(s.start) for s in STRAIGHT.segments] == [(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)]
