"""Corner tracking: which vertices are corners, the controller alone at sharp corners, and the closed loop on them.

References: the rounding arc is built here from shapely's offset lines (not from the module's formula) and its
deviation measured with shapely; the closed loop is checked against the scene's own corridor and reference.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from secnav.description.resources import PROJECT_ROOT as ROOT
from secnav.description.scenario import SafePath, load_scenario
from secnav.episode import EpisodeConfig, run_episode
from secnav.estimation import motion
from secnav.estimation.motion import MotionLimits
from secnav.guidance.controller import Guidance, GuidanceConfig, path_corners
from secnav.guidance.corners import Corner, CornerAdvice, CornerTracker, find_corners
from secnav.guidance.safe_path import build_safe_path

CORNERS = load_scenario(ROOT / "sim/scenes/corners.yaml")
BATTLEFIELD = load_scenario(ROOT / "sim/scenes/battlefield.yaml")
LIMITS = MotionLimits.from_limits(CORNERS.rover.limits)
DT = CORNERS.timing.control_dt
CFG = GuidanceConfig()
CRUISE = CFG.cruise_fraction * LIMITS.v_max


def turn_path(turn_deg: float, edge: float = 20.0) -> np.ndarray:
    """East for ``edge`` metres, then turn left by ``turn_deg`` and go on for ``edge``."""
    a = math.radians(turn_deg)
    return np.array([[0.0, 0.0], [edge, 0.0], [edge + edge * math.cos(a), edge * math.sin(a)]])


def corners_of(ref: np.ndarray, **kw):
    args = dict(tolerance_m=0.1, max_rate=LIMITS.m, rate_fraction=0.8, cruise=CRUISE, pivot_below=0.25 * CRUISE)
    return find_corners(ref, **(args | kw))


def shapely_arc_gap(ref: np.ndarray, radius: float) -> float:
    """How near the vertex the arc of ``radius`` tangent to both edges passes (the arc built with shapely)."""
    centre = np.asarray(
        LineString(ref[:2]).offset_curve(radius).intersection(LineString(ref[1:]).offset_curve(radius)).coords[0]
    )  # left turns: the centre lies left of both edges
    feet = [np.asarray(e.interpolate(e.project(Point(centre))).coords[0]) for e in map(LineString, (ref[:2], ref[1:]))]
    a0, a1 = (math.atan2(*(f - centre)[::-1]) for f in feet)
    angles = np.linspace(a0, a0 + (a1 - a0) % (2 * math.pi), 2001)
    arc = LineString(centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1))
    assert arc.distance(LineString(ref)) < 1e-9  # tangent: it touches both edges
    return Point(ref[1]).distance(arc)


@pytest.mark.parametrize("turn_deg", [45.0, 55.0, 65.0])
def test_rounding_arc_swings_exactly_the_tolerance(turn_deg):
    (c,) = corners_of(turn_path(turn_deg))
    assert not c.pivot
    assert shapely_arc_gap(turn_path(turn_deg), c.radius_m) == pytest.approx(0.1, rel=1e-4)
    assert c.speed == pytest.approx(0.8 * LIMITS.m * c.radius_m)
    assert c.turn_rad == pytest.approx(math.radians(turn_deg))


def test_which_vertices_are_corners_and_which_are_pivoted():
    # 30 degrees rounds within 0.1 m at cruise (R 2.9 m, 1.8 m/s): no corner; 60 is rounded slower (R 0.65 m,
    # 0.41 m/s); 90 and 135 would need less than the slowest turning speed (0.3 m/s): pivoted.
    assert corners_of(turn_path(30.0)) == ()
    assert [c.pivot for c in corners_of(turn_path(60.0))] == [False]
    assert [c.pivot for c in corners_of(turn_path(90.0))] == [True]
    assert [c.pivot for c in corners_of(turn_path(135.0))] == [True]
    right = turn_path(90.0) * np.array([1.0, -1.0])
    assert corners_of(right)[0].turn_rad == pytest.approx(-math.pi / 2)


def test_dense_curve_is_slowed_to_its_curvature():
    # A 1 m-radius quarter circle drawn with 40 short edges: each vertex turns 2.25 degrees, harmless alone, but
    # the arcs may not overlap, so the radius is the curve's own and the speed the turn-rate bound 0.8 m rho.
    rho = 1.0
    a = np.linspace(0.0, math.pi / 2, 41)
    ref = np.concatenate([[[-5.0, -rho]], np.stack([rho * np.sin(a), -rho * np.cos(a)], axis=1), [[rho, 5.0]]])
    inner = corners_of(ref)
    # the two tangent points turn by half as much, next to 5 m edges: rounded at cruise, no corners
    assert [c.vertex for c in inner] == list(range(2, 41))
    for c in inner:
        assert c.radius_m == pytest.approx(rho, rel=1e-3)
        assert not c.pivot and c.speed == pytest.approx(0.8 * LIMITS.m * rho, rel=1e-3)


def test_battlefield_paths_have_no_corners():
    # The generated paths are rounded: guidance (and so every battlefield episode) is exactly as before.
    limits = MotionLimits.from_limits(BATTLEFIELD.rover.limits)
    for p in BATTLEFIELD.safe_paths:
        assert path_corners(np.asarray(p.points, dtype=float), limits, CFG) == (), p.id


def drive(path: SafePath, config: GuidanceConfig | None = None, max_steps: int = 5000):
    """The controller alone on the motion model with a perfect state."""
    geo = build_safe_path(path)
    guidance = Guidance(geo, LIMITS, DT, config)
    x0, y0, th0 = path.start_pose
    state = np.array([x0, y0, th0, 0.0])
    traj, modes = [state.copy()], []
    for _ in range(max_steps):
        cmd = guidance(state)
        modes.append(cmd.mode)
        if cmd.done:
            break
        state = motion.step(state, (cmd.v_desired, cmd.dtheta), LIMITS, DT)
        traj.append(state.copy())
    return geo, np.array(traj), modes, cmd


@pytest.mark.parametrize("path_id", [p.id for p in CORNERS.safe_paths])
def test_controller_alone_tracks_sharp_corners(path_id):
    path = CORNERS.path(path_id)
    geo, traj, modes, last = drive(path)
    assert last.done
    line = LineString(geo.reference)
    off = np.array([line.distance(Point(p)) for p in traj[:, :2]])  # shapely, independent of guidance
    assert off.max() < 0.1, f"swung {off.max():.2f} m off the reference"
    assert shapely.contains_xy(geo.corridor, traj[:, 0], traj[:, 1]).all()
    # Every corner of these paths is sharp: the rover pivots at each vertex, on the spot.
    n_vertices = len(path.points) - 2
    pivots = [i for i, m in enumerate(modes) if m == "pivot"]
    runs = 1 + sum(1 for a, b in itertools.pairwise(pivots) if b != a + 1)
    assert runs == n_vertices
    for v in np.asarray(path.points[1:-1]):
        at = traj[[i for i in pivots if np.hypot(*(traj[i, :2] - v)) < 0.5], :2]
        assert len(at) > 5 and np.ptp(at, axis=0).max() < 0.1  # turned in place, within 0.5 m of the vertex


def test_without_corner_tracking_pure_pursuit_cuts_the_corner():
    # The reference for the test above: the same 90-degree path with corner tracking switched off (a tolerance so
    # large that no vertex is a corner) cuts it by more than half a metre.
    loose = GuidanceConfig(corner_tolerance_m=1e6)
    geo, traj, modes, _ = drive(CORNERS.path("c90"), loose)
    line = LineString(geo.reference)
    assert "pivot" not in modes
    assert max(line.distance(Point(p)) for p in traj[:, :2]) > 0.5


def test_rounded_corner_slows_down_and_stays_within_tolerance():
    path = SafePath("r60", 1, tuple(map(tuple, turn_path(60.0))), 2.0, 10.0)
    geo, traj, modes, last = drive(path)
    assert last.done and "pivot" not in modes
    (c,) = corners_of(geo.reference)
    near = np.hypot(*(traj[:, :2] - c.point).T) < c.tangent_m
    assert traj[near, 3].max() <= c.speed + 0.05  # at the corner's speed through the arc
    line = LineString(geo.reference)
    assert max(line.distance(Point(p)) for p in traj[:, :2]) < 0.15


@pytest.mark.parametrize("path_id", [pytest.param("c90", marks=pytest.mark.slow), "narrow"])
def test_closed_loop_stays_inside_the_safe_path_at_the_corners(path_id):
    """Model perception, full episode: the rover's true track stays inside the corridor, close at every corner."""
    res = run_episode(CORNERS, EpisodeConfig(path_id=path_id, perception="model", seed=0))
    s = res.summary
    assert s.status == "goal" and s.metrics.inside_fraction == 1.0 and s.metrics.min_margin_m > 0
    path = CORNERS.path(path_id)
    geo = build_safe_path(path)
    line = LineString(geo.reference)
    for v in np.asarray(path.points[1:-1]):
        near = np.hypot(*(res.truth[:, :2] - v).T) < 3.0
        assert near.any()
        assert shapely.contains_xy(geo.corridor, res.truth[near, 0], res.truth[near, 1]).all()
        off = max(line.distance(Point(p)) for p in res.truth[near, :2])
        assert off < 0.5 * geo.margin_m, f"{off:.2f} m off the reference at the corner {v}"
    assert s.metrics.ade_m <= 0.3


def test_tracker_pivots_once_and_skips_a_corner_the_estimate_jumped_past():
    geo = build_safe_path(CORNERS.path("c90"))
    first, second = (c.s for c in path_corners(geo.reference, LIMITS, CFG))
    g = Guidance(geo, LIMITS, DT)
    at_vertex = np.array([50.0 - 0.05, 10.0, 0.0, 0.0])  # on the first vertex, heading east; next edge is north
    cmd = g(at_vertex)
    assert cmd.mode == "pivot" and cmd.v_desired == 0.0 and cmd.dtheta > 0
    # A fix pulls the estimate 0.5 m back: still pivoting (the pivot ends on the heading, not on the position).
    assert g(np.array([49.5, 10.0, 0.3, 0.0])).mode == "pivot"
    assert g(np.array([49.5, 10.0, math.pi / 2, 0.0])).mode == "follow"  # aligned: carry on
    # An estimate that lands past the second vertex by more than the look-ahead does not turn back to pivot.
    beyond = geo.point_at(second + CFG.lookahead_m + 1.0)
    cmd = g(np.array([beyond[0], beyond[1], 0.0, 1.0]))
    assert cmd.mode != "pivot" and g.corners.next == 2 and first < second


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md): find_corners' radius rule by hand at each of its bounds, and the
# tracker's advice on hand-made corners at the exact arc lengths where it changes


def test_corner_directions_are_unit_and_a_pivot_reports_no_speed():
    # Edges of 20, 20 and 2 m: the first vertex's directions stay unit vectors whatever the edge lengths.
    ref = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [18.0, 20.0]])
    corners = corners_of(ref, tolerance_m=0.5)
    assert [c.vertex for c in corners] == [1, 2]
    for c in corners:
        assert np.hypot(*c.incoming) == pytest.approx(1.0) and np.hypot(*c.outgoing) == pytest.approx(1.0)
    # Vertex 1 (90 degrees): R = min(0.5 / (sqrt 2 - 1), 0.5 * 20 / tan 45) = 1.207 m, the tolerance's bound.
    assert corners[0].radius_m == pytest.approx(0.5 / (math.sqrt(2.0) - 1.0))
    # A pivot corner stops: its speed is 0, whatever rate_fraction * m * R would be.
    (p,) = corners_of(turn_path(90.0), pivot_below=CRUISE)
    assert p.pivot and p.speed == 0.0 and p.radius_m > 0.0


def test_a_straight_vertex_before_a_corner_does_not_hide_it():
    ref = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [20.0, 20.0]])  # vertex 1 is straight
    assert [c.vertex for c in corners_of(ref)] == [2]


def test_sharp_turns_radius_by_hand():
    # 150 degrees: half = 75 degrees, R = min(tol / (1 / cos 75 - 1), 0.5 * 20 / tan 75) = min(0.1746, 2.68).
    (c,) = corners_of(turn_path(150.0), tolerance_m=0.5)
    half = math.radians(75.0)
    assert c.radius_m == pytest.approx(min(0.5 / (1.0 / math.cos(half) - 1.0), 10.0 / math.tan(half)))
    # Same turn, a long tolerance: the edges bind, R = 0.5 * 2 / tan 75 with a 2 m edge.
    ref = np.array(
        [[0.0, 0.0], [2.0, 0.0], [2.0 + 2.0 * math.cos(math.radians(150)), 2.0 * math.sin(math.radians(150))]]
    )
    (c,) = corners_of(ref, tolerance_m=50.0)
    assert c.radius_m == pytest.approx(1.0 / math.tan(half))
    # A reversal (180 degrees) cannot be rounded at all.
    (u,) = corners_of(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 0.0]]))
    assert u.radius_m == 0.0 and u.pivot and abs(u.turn_rad) == pytest.approx(math.pi)


def test_cruise_and_pivot_thresholds_are_strict():
    # A corner whose speed equals the cruise speed is no corner; one whose speed equals pivot_below is rounded.
    (c,) = corners_of(turn_path(90.0), cruise=100.0, pivot_below=0.0)
    assert corners_of(turn_path(90.0), cruise=c.speed, pivot_below=0.0) == ()
    (same,) = corners_of(turn_path(90.0), cruise=100.0, pivot_below=c.speed)
    assert not same.pivot and same.speed == c.speed


def hand_corner(pivot: bool, s: float = 10.0, radius: float = 2.0) -> Corner:
    """A left turn by 90 degrees at (10, 0), reached along +x at arc length ``s``, leaving along +y."""
    return Corner(
        vertex=1,
        s=s,
        point=np.array([10.0, 0.0]),
        turn_rad=math.pi / 2,
        radius_m=0.0 if pivot else radius,
        speed=0.0 if pivot else 1.0,
        pivot=pivot,
        incoming=np.array([1.0, 0.0]),
        outgoing=np.array([0.0, 1.0]),
    )


def tracker(*corners: Corner) -> CornerTracker:
    return CornerTracker(corners, lookahead_m=2.0, stop_decel=0.5, arrive_m=0.5, align_rad=0.25)


def test_tracker_advice_before_a_pivot_corner_by_hand():
    t = tracker(hand_corner(True))
    assert t.pivoting is False
    far = t(np.array([2.0, 0.0]), 0.0, 2.0)  # 8 m before the vertex: braking curve sqrt(0 + 2 * 0.5 * 8)
    assert far.target is None and far.speed_cap == pytest.approx(math.sqrt(8.0)) and far.stop_in_m == 8.0
    edge = t(np.array([8.0, 0.0]), 0.0, 8.0)  # the lookahead just reaches the vertex: still no target
    assert edge.target is None and edge.stop_in_m == 2.0
    near = t(np.array([9.0, 0.0]), 0.0, 9.0)  # on the way in: the incoming line, a lookahead ahead (past the vertex)
    np.testing.assert_allclose(near.target, [11.0, 0.0])
    assert near.speed_cap == pytest.approx(1.0) and near.stop_in_m == 1.0 and not t.pivoting
    arrived = t(np.array([9.5, 0.0]), 0.0, 9.5)  # arrive_m before the vertex: pivot
    assert arrived == CornerAdvice(None, 0.0, 0.0, pytest.approx(math.pi / 2)) and t.pivoting
    # Turned to within align_rad of the outgoing edge (exactly that, here): carry on, the corner is passed.
    heading = math.atan2(1.0, 0.0)
    assert t(np.array([10.0, 0.0]), heading - 0.375, 10.0).pivot_error == pytest.approx(0.375)
    assert t(np.array([10.0, 0.0]), heading - 0.25, 10.0) is None and t.pivoting is False and t.next == 1
    t.reset()
    assert (t.next, t.pivoting) == (0, False)


def test_tracker_skips_a_pivot_the_estimate_is_a_lookahead_past():
    t = tracker(hand_corner(True))
    assert t(np.array([10.0, 2.0]), 0.0, 12.0) is None and t.next == 1  # exactly a lookahead beyond the vertex
    t2 = tracker(hand_corner(True))
    assert t2(np.array([10.0, 1.9]), 0.0, 11.9).pivot_error is not None  # less than that: turn to it


def test_tracker_advice_on_a_rounded_corner_by_hand():
    c = hand_corner(False)  # R = 2 m: the arc runs from s = 10 - T to 10 + T, T = 2 tan 45 (= 2, to rounding)
    start, end = c.s - c.tangent_m, c.s + c.tangent_m
    t = tracker(c)
    before = t(np.array([5.0, 0.0]), 0.0, 5.0)  # the lookahead (7 m) short of the arc
    assert before.target is None and before.stop_in_m == math.inf
    assert before.speed_cap == pytest.approx(math.sqrt(1.0 + 2.0 * 0.5 * (start - 5.0)))
    way_in = t(np.array([7.0, 0.0]), 0.0, 7.0)  # lookahead inside the arc, rover before it: the incoming line
    np.testing.assert_allclose(way_in.target, [9.0, 0.0])
    assert way_in.stop_in_m == math.inf and way_in.speed_cap == pytest.approx(math.sqrt(1.0 + (start - 7.0)))
    at_start = t(np.array([start, 0.0]), 0.0, start)  # the arc's start: aim at the outgoing line
    np.testing.assert_allclose(at_start.target, [10.0, 2.0])  # foot point behind the vertex: from the vertex on
    assert at_start.speed_cap == pytest.approx(1.0)
    on_arc = t(np.array([9.6, 0.5]), 0.3, 10.0)  # foot point 0.5 m up the outgoing line
    np.testing.assert_allclose(on_arc.target, [10.0, 2.5])
    at_end = t(np.array([10.0, 2.0]), math.pi / 2, end)  # the arc's end: still this corner's advice
    assert at_end is not None and t.next == 0
    np.testing.assert_allclose(at_end.target, [10.0, 2.0 + 2.0])
    assert t(np.array([10.0, 2.1]), math.pi / 2, end + 0.1) is None and t.next == 1
