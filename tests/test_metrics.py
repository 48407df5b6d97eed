"""Trajectory metrics against hand-computed cases, direct numpy formulas and shapely."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest
import shapely
from conftest import BATTLEFIELD
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon

from secnav import metrics
from secnav.description.scenario import Circle, Hazard, SafePath, load_scenario
from secnav.guidance.safe_path import build_safe_path
from secnav.metrics import (
    STANFORD_BINS,
    STANFORD_TOP,
    ApeStats,
    IntegrityStats,
    PathMetrics,
    ade_m,
    ape,
    fde_m,
    hazard_intrusions,
    inside_fraction,
    integrity_stats,
    length_error_pct,
    min_margin_m,
    path_metrics,
    path_metrics_many,
    path_metrics_packed,
    reached_goal,
    reference_clearance,
    resample_by_arc_length,
    stanford_histogram,
    stanford_normalised,
    trajectory_length,
)

FAST = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(BATTLEFIELD)


@pytest.fixture(scope="module")
def battlefield_path(scenario):
    path = scenario.path("pc1-p3")
    return path, build_safe_path(path)


def _straight(margin: float = 2.0):
    path = SafePath(id="s", path_class=1, points=((0.0, 0.0), (30.0, 0.0)), margin_m=margin, segment_length_m=10.0)
    return build_safe_path(path)


# Polylines of small integer coordinates: repeated points, reversals and collinear runs come up often.
coords = st.integers(-50, 50).map(float)
polylines = st.lists(st.tuples(coords, coords), min_size=1, max_size=15).map(lambda p: np.array(p, dtype=float))


# --------------------------------------------------------------------------------------------- shape


def test_trajectory_length_hand_cases():
    assert trajectory_length([(0, 0), (3, 4), (3, 0)]) == 9.0
    assert trajectory_length([(2, 2)]) == 0.0
    assert trajectory_length([(1, 1), (1, 1), (4, 5)]) == 5.0


def test_resample_hand_cases():
    np.testing.assert_allclose(resample_by_arc_length([(0, 0), (10, 0)], 3), [(0, 0), (5, 0), (10, 0)])
    # An L of 10 + 10 m: the midpoint is the corner.
    np.testing.assert_allclose(resample_by_arc_length([(0, 0), (10, 0), (10, 10)], 5)[2], (10, 0))
    np.testing.assert_array_equal(resample_by_arc_length([(3, 4)], 4), [(3, 4)] * 4)
    np.testing.assert_array_equal(resample_by_arc_length([(3, 4), (3, 4)], 2), [(3, 4)] * 2)
    np.testing.assert_array_equal(resample_by_arc_length([(3, 4), (5, 6)], 1), [(3, 4)])
    for bad in (0, -2, 2.5, True):
        with pytest.raises(ValueError, match="n must"):
            resample_by_arc_length([(0, 0), (1, 0)], bad)


@FAST
@given(pts=polylines, n=st.integers(2, 40))
def test_resample_keeps_endpoints_and_equal_arc_spacing(pts, n):
    out = resample_by_arc_length(pts, n)
    assert out.shape == (n, 2)
    np.testing.assert_array_equal(out[0], pts[0])
    np.testing.assert_array_equal(out[-1], pts[-1])
    total = trajectory_length(pts)
    if total == 0:
        np.testing.assert_array_equal(out, np.repeat(pts[:1], n, axis=0))
        return
    # shapely's interpolate walks the same polyline by arc length: an independent oracle.
    line = LineString(pts)
    for k, p in enumerate(out):
        q = line.interpolate(k * total / (n - 1))
        np.testing.assert_allclose(p, (q.x, q.y), atol=1e-9)
    # Chords never exceed the arcs they cut.
    assert trajectory_length(out) <= total + 1e-9


@FAST
@given(pts=st.lists(st.tuples(coords, coords), min_size=2, max_size=8), n=st.integers(2, 30))
def test_resample_of_a_straight_line_is_evenly_spaced(pts, n):
    # Points on one ray, in increasing order along it: the resampled points are equally far apart.
    t = np.sort(np.abs(np.array(pts)[:, 0]))
    assume(t[-1] > t[0])
    direction = np.array([0.6, 0.8])
    line = t[:, None] * direction
    out = resample_by_arc_length(line, n)
    gaps = np.hypot(*np.diff(out, axis=0).T)
    np.testing.assert_allclose(gaps, (t[-1] - t[0]) / (n - 1), atol=1e-9)


def test_length_error_pct_hand_cases():
    assert length_error_pct([(0, 0), (110, 0)], [(0, 0), (100, 0)]) == pytest.approx(10.0)
    assert length_error_pct([(0, 0), (90, 0)], [(0, 0), (50, 0), (100, 0)]) == pytest.approx(10.0)
    assert length_error_pct([(0, 0), (3, 4)], [(0, 0), (5, 0)]) == 0.0
    with pytest.raises(ValueError, match="reference must have a positive length"):
        length_error_pct([(0, 0), (1, 0)], [(2, 2), (2, 2)])


def test_ade_and_fde_hand_cases():
    ref = [(0.0, 0.0), (100.0, 0.0)]
    offset = np.column_stack([np.linspace(0, 100, 11), np.full(11, 3.0)])
    assert ade_m(offset, ref) == pytest.approx(3.0, abs=1e-12)
    assert fde_m(offset, ref) == pytest.approx(3.0, abs=1e-12)
    assert ade_m(ref, ref) == 0.0
    assert fde_m(ref, ref) == 0.0
    # Same geometry at an uneven pace (points bunched at the start): the shape matches exactly.
    uneven = np.column_stack([np.array([0, 1, 2, 3, 50, 100.0]), np.zeros(6)])
    assert ade_m(uneven, ref) == pytest.approx(0.0, abs=1e-12)
    # Half as long, n = 3: resampled to 0, 5, 10 against 0, 10, 20 -> distances 0, 5, 10.
    assert ade_m([(0, 0), (10, 0)], [(0, 0), (20, 0)], n=3) == pytest.approx(5.0)
    assert fde_m([(0, 0), (10, 0)], [(0, 0), (20, 0)]) == 10.0
    # Reversed direction: the k-th points pair start with end.
    assert ade_m([(10, 0), (0, 0)], [(0, 0), (10, 0)], n=2) == 10.0


@FAST
@given(a=polylines, b=polylines, n=st.one_of(st.none(), st.integers(1, 30)))
def test_ade_is_symmetric_and_bounded(a, b, n):
    forward = ade_m(a, b, n)
    assert forward == pytest.approx(ade_m(b, a, n), abs=1e-12)
    assert forward >= 0.0
    assert ade_m(a, a, n) == 0.0
    # A rigid shift moves every resampled point by the same vector.
    assert ade_m(a + np.array([3.0, -4.0]), a, n) == pytest.approx(5.0, abs=1e-9)


# --------------------------------------------------------------------------------------------- APE


def test_ape_hand_case():
    truth = np.array([(0.0, 0.0), (1.0, 1.0), (2.0, 0.0), (5.0, 5.0)])
    estimate = truth + np.array([(3.0, 0.0), (0.0, 4.0), (0.0, 0.0), (3.0, -4.0)])  # errors 3, 4, 0, 5
    s = ape(estimate, truth)
    assert s.n == 4
    assert s.rmse_m == pytest.approx(math.sqrt(50 / 4))
    assert s.mean_m == pytest.approx(3.0)
    assert s.median_m == pytest.approx(3.5)
    assert s.max_m == pytest.approx(5.0)
    assert s.std_m == pytest.approx(math.sqrt((0 + 1 + 9 + 4) / 4))  # population std, as evo
    json.dumps(s.to_dict())


@FAST
@given(
    data=st.lists(
        st.tuples(*[st.floats(-1e3, 1e3, allow_nan=False)] * 4),
        min_size=1,
        max_size=40,
    )
)
def test_ape_matches_direct_formulas(data):
    arr = np.array(data)
    est, truth = arr[:, :2], arr[:, 2:]
    err = np.sqrt(((est - truth) ** 2).sum(axis=1))
    s = ape(est, truth)
    assert s.n == len(arr)
    assert s.rmse_m == pytest.approx(np.sqrt((err**2).mean()), rel=1e-12, abs=1e-12)
    assert s.mean_m == pytest.approx(err.mean(), rel=1e-12, abs=1e-12)
    assert s.median_m == pytest.approx(np.median(err), rel=1e-12, abs=1e-12)
    assert s.max_m == pytest.approx(err.max(), rel=1e-12, abs=1e-12)
    assert s.std_m == pytest.approx(err.std(), rel=1e-9, abs=1e-9)
    assert s.mean_m <= s.rmse_m + 1e-9 <= s.max_m + 2e-9


def test_ape_matches_evo():
    evo_metrics = pytest.importorskip("evo.core.metrics")
    from evo.core.trajectory import PosePath3D

    rng = np.random.default_rng(3)
    truth = rng.uniform(0, 100, (50, 2))
    est = truth + rng.normal(0, 2, (50, 2))

    def path(xy):
        xyz = np.column_stack([xy, np.zeros(len(xy))])
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(xy), 1))
        return PosePath3D(positions_xyz=xyz, orientations_quat_wxyz=quat)

    m = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    m.process_data((path(truth), path(est)))
    ref = m.get_all_statistics()
    s = ape(est, truth)
    for ours, theirs in ((s.rmse_m, "rmse"), (s.mean_m, "mean"), (s.median_m, "median"), (s.max_m, "max")):
        assert ours == pytest.approx(ref[theirs], rel=1e-9)
    assert s.std_m == pytest.approx(ref["std"], rel=1e-9)


def test_ape_requires_equal_lengths():
    with pytest.raises(ValueError, match=r"same number of points.*3 and 2"):
        ape(np.zeros((3, 2)), np.zeros((2, 2)))


# --------------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((3, 3)), r"traj must have shape \(n, 2\)"),
        (np.zeros(2), r"traj must have shape \(n, 2\)"),
        (np.zeros((0, 2)), r"traj must have at least 1 point"),
        ([(0.0, 0.0), (math.inf, 1.0)], "traj must be finite"),
        ([(0.0, 0.0), (math.nan, 1.0)], "traj must be finite"),
        ([("a", "b")], "traj must be an"),
    ],
)
def test_bad_trajectories_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        fde_m(bad, [(0, 0), (1, 1)])


def test_bad_arguments_are_named():
    ok = [(0.0, 0.0), (1.0, 0.0)]
    with pytest.raises(ValueError, match="reference must"):
        ade_m(ok, [(0.0, math.nan)])
    with pytest.raises(ValueError, match="estimate must"):
        ape(np.zeros((2, 3)), ok)
    with pytest.raises(ValueError, match="truth must"):
        ape(ok, [(0, 0), (math.nan, 0)])
    with pytest.raises(ValueError, match="goal_radius_m"):
        reached_goal(ok, _straight(), 0.0)
    with pytest.raises(ValueError, match="estimate_xy and truth_xy"):
        path_metrics(ok, ok[:1], _straight(), (), 1.0)
    with pytest.raises(ValueError, match="truth_xy must"):
        path_metrics(np.zeros((2, 3)), ok, _straight(), (), 1.0)


# --------------------------------------------------------------------------------------------- safety

SQUARE = Hazard(id="sq", kind="minefield", polygon=((10.0, -1.0), (12.0, -1.0), (12.0, 1.0), (10.0, 1.0)))
DISC = Hazard(id="disc", kind="crater", circle=Circle(center=(20.0, 0.0), radius=1.0))


def test_hazard_intrusions_hand_cases():
    xs = np.array([8.0, 10.5, 11.0, 13.0, 11.5, 14.0])  # out, in, in, out, in, out: two entries into the square
    traj = np.column_stack([xs, np.zeros_like(xs)])
    assert hazard_intrusions(traj, [SQUARE]) == 2
    assert hazard_intrusions(traj, [DISC]) == 0
    assert hazard_intrusions(traj, []) == 0
    assert hazard_intrusions([(11.0, 0.0), (15.0, 0.0)], [SQUARE]) == 1  # starts inside
    assert hazard_intrusions([(11.0, 0.0)], [SQUARE]) == 1
    assert hazard_intrusions([(10.0, 0.0), (9.0, 0.0)], [SQUARE]) == 1  # the edge counts as inside
    line = np.column_stack([np.linspace(0, 30, 61), np.zeros(61)])  # through both, 0.5 m steps
    assert hazard_intrusions(line, [SQUARE, DISC]) == 2
    # Overlapping hazards: entering both at once is an intrusion into each.
    assert hazard_intrusions([(0.0, 0.0), (11.0, 0.0)], [SQUARE, dataclasses.replace(SQUARE, id="sq2")]) == 2


def _runs_inside(traj: np.ndarray, poly: Polygon) -> int:
    flags = [poly.covers(Point(*p)) for p in traj]
    return sum(1 for inside, _ in itertools.groupby(flags) if inside)


@FAST
@given(data=st.data())
def test_hazard_intrusions_match_shapely(scenario, data):
    hazards = scenario.hazards
    hz = [hazards[i] for i in data.draw(st.lists(st.integers(0, len(hazards) - 1), max_size=4, unique=True))]
    # A walk that starts in or near a hazard and wanders through it with steps of about its size.
    anchor = np.array(
        shapely.Polygon(hazards[data.draw(st.integers(0, len(hazards) - 1))].outline()).centroid.coords[0]
    )
    steps = np.array(
        data.draw(st.lists(st.tuples(st.floats(-4, 4), st.floats(-4, 4)), min_size=1, max_size=40)), dtype=float
    )
    traj = anchor + np.cumsum(steps, axis=0)
    expected = sum(_runs_inside(traj, Polygon(h.outline())) for h in hz)
    assert hazard_intrusions(traj, hz) == expected


@FAST
@given(data=st.data())
def test_inside_fraction_and_margin_match_shapely(battlefield_path, data):
    path, geo = battlefield_path
    xs, ys = np.asarray(path.points).T
    pts = np.array(
        data.draw(
            st.lists(
                st.tuples(st.floats(xs.min() - 8, xs.max() + 8), st.floats(ys.min() - 8, ys.max() + 8)),
                min_size=1,
                max_size=30,
            )
        )
    )
    corridor = LineString(path.points).buffer(path.margin_m)
    covered = [corridor.covers(Point(*p)) for p in pts]
    assert inside_fraction(pts, geo) == pytest.approx(np.mean(covered), abs=1e-12)
    signed = [corridor.boundary.distance(Point(*p)) * (1 if c else -1) for p, c in zip(pts, covered, strict=True)]
    assert min_margin_m(pts, geo) == pytest.approx(min(signed), abs=1e-9)


def test_safety_hand_cases():
    geo = _straight(margin=2.0)
    traj = [(1.0, 0.0), (5.0, 1.0), (10.0, 3.0), (15.0, -2.0)]
    assert inside_fraction(traj, geo) == 0.75
    assert min_margin_m(traj, geo) == pytest.approx(-1.0)
    assert min_margin_m(traj[:2], geo) == pytest.approx(1.0)
    assert reached_goal([(0, 0), (29.0, 0.5)], geo, 1.5) is True
    assert reached_goal([(0, 0), (29.0, 1.5)], geo, 1.5) is False


# --------------------------------------------------------------------------------------------- summary


def test_path_metrics_on_a_perfect_run(scenario, battlefield_path):
    path, geo = battlefield_path
    truth = np.asarray(shapely.segmentize(LineString(geo.reference), 0.5).coords)  # the reference, vertices kept
    estimate = truth + np.array([0.3, 0.4])
    pm = path_metrics(truth, estimate, geo, scenario.hazards, goal_radius_m=2.0)
    assert pm.reached_goal is True
    assert pm.inside_fraction == 1.0
    assert pm.min_margin_m == pytest.approx(path.margin_m, abs=0.01)
    assert pm.hazard_intrusions == 0
    assert pm.ade_m == pytest.approx(0.0, abs=1e-9)
    assert pm.fde_m == 0.0
    assert pm.length_error_pct == pytest.approx(0.0, abs=1e-9)
    assert (pm.ape_rmse_m, pm.ape_mean_m, pm.ape_max_m) == pytest.approx((0.5, 0.5, 0.5))


def test_path_metrics_to_dict_is_plain_json(scenario, battlefield_path):
    _, geo = battlefield_path
    rng = np.random.default_rng(7)
    truth = resample_by_arc_length(geo.reference, 300) + rng.normal(0, 1.5, (300, 2))
    estimate = truth + rng.normal(0, 0.5, (300, 2))
    pm = path_metrics(truth, estimate, geo, scenario.hazards, goal_radius_m=3.0)
    d = pm.to_dict()
    assert list(d) == [
        "reached_goal",
        "inside_fraction",
        "min_margin_m",
        "hazard_intrusions",
        "ade_m",
        "fde_m",
        "length_error_pct",
        "ape_rmse_m",
        "ape_mean_m",
        "ape_max_m",
    ]
    assert [f.name for f in dataclasses.fields(PathMetrics)] == list(d)
    assert type(d["reached_goal"]) is bool
    assert type(d["hazard_intrusions"]) is int
    assert all(type(d[k]) is float for k in d if k not in ("reached_goal", "hazard_intrusions"))
    assert json.loads(json.dumps(d)) == d
    # Each field is the standalone function's answer.
    assert d["ade_m"] == ade_m(truth, geo.reference)
    assert d["ape_rmse_m"] == ape(estimate, truth).rmse_m
    assert d["min_margin_m"] == min_margin_m(truth, geo)
    assert isinstance(ape(estimate, truth), ApeStats)


def test_public_api_is_listed():
    for name in metrics.__all__:
        assert callable(getattr(metrics, name))


# --------------------------------------------------------------------------------------------- mutation-found gaps
# Each test below kills mutants that the tests above let through (docs/mutation.md); each checks behaviour against
# a hand-computed value or an independent reference, never the implementation's own formula.

# An L of 20 + 10 m against a straight 30 m reference: at equal arc-length fractions k/3 the pairs coincide but the
# last, (20, 10) against (30, 0), sqrt(200) m apart.
L_TRAJ = [(0.0, 0.0), (20.0, 0.0), (20.0, 10.0)]
STRAIGHT_30 = [(0.0, 0.0), (30.0, 0.0)]


def test_ade_is_the_mean_of_the_pair_distances_not_another_statistic():
    # n = 4: distances 0, 0, 0, sqrt(200) -> mean sqrt(200) / 4 (median 0, RMS sqrt(200) / 2, max sqrt(200)).
    assert ade_m(L_TRAJ, STRAIGHT_30, n=4) == pytest.approx(math.sqrt(200) / 4, abs=1e-12)
    # The default n is the larger point count, 3: distances 0, 0, sqrt(200) (the resampled L's middle is (15, 0)).
    assert ade_m(L_TRAJ, STRAIGHT_30) == pytest.approx(math.sqrt(200) / 3, abs=1e-12)


@FAST
@given(a=polylines, b=polylines, n=st.integers(2, 25))
def test_ade_matches_a_shapely_reference(a, b, n):
    """Mean over k of |a(k / (n-1)) - b(k / (n-1))|, each point found by shapely's normalised interpolation."""
    assume(trajectory_length(a) > 0 and trajectory_length(b) > 0)
    la, lb = LineString(a), LineString(b)
    d = [
        la.interpolate(k / (n - 1), normalized=True).distance(lb.interpolate(k / (n - 1), normalized=True))
        for k in range(n)
    ]
    assert ade_m(a, b, n) == pytest.approx(sum(d) / n, abs=1e-9)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda bad: trajectory_length(bad), "xy"),
        (lambda bad: resample_by_arc_length(bad, 3), "xy"),
        (lambda bad: length_error_pct(bad, STRAIGHT_30), "traj"),
        (lambda bad: length_error_pct(STRAIGHT_30, bad), "reference"),
        (lambda bad: ade_m(bad, STRAIGHT_30), "traj"),
        (lambda bad: ade_m(STRAIGHT_30, bad), "reference"),
        (lambda bad: fde_m(bad, STRAIGHT_30), "traj"),
        (lambda bad: fde_m(STRAIGHT_30, bad), "reference"),
        (lambda bad: inside_fraction(bad, _straight()), "traj"),
        (lambda bad: min_margin_m(bad, _straight()), "traj"),
        (lambda bad: hazard_intrusions(bad, [SQUARE]), "traj"),
        (lambda bad: reached_goal(bad, _straight(), 1.0), "traj"),
        (lambda bad: path_metrics(STRAIGHT_30, bad, _straight(), (), 1.0), "estimate_xy"),
    ],
)
def test_every_array_argument_is_named_in_its_error(call, name):
    with pytest.raises(ValueError, match=rf"^{name} must be finite"):
        call([(0.0, 0.0), (math.nan, 1.0)])


def test_scalar_arguments_are_named_in_their_errors():
    with pytest.raises(ValueError, match=r"^n must be a positive integer, got 0$"):
        ade_m(STRAIGHT_30, STRAIGHT_30, n=0)
    with pytest.raises(ValueError, match=r"^goal_radius_m must be a positive finite number"):
        reached_goal(STRAIGHT_30, _straight(), -1.0)
    with pytest.raises(ValueError, match=r"^reference must have a positive length$"):
        length_error_pct(STRAIGHT_30, [(1.0, 1.0)])


def test_short_polylines_and_small_radii_are_ordinary_input():
    # Nothing in the definitions singles out lengths or radii below 1 m.
    np.testing.assert_allclose(resample_by_arc_length([(0, 0), (0.5, 0)], 3), [(0, 0), (0.25, 0), (0.5, 0)])
    assert length_error_pct([(0, 0), (0.75, 0)], [(0, 0), (0.5, 0)]) == pytest.approx(50.0)
    assert reached_goal([(0, 0), (30.0, 0.25)], _straight(), 0.5) is True


def test_reached_goal_counts_the_circle_itself():
    # The goal is the reference's end (30, 0); (27, 4) is exactly 5 m from it.
    assert reached_goal([(0, 0), (27.0, 4.0)], _straight(), 5.0) is True
    assert reached_goal([(0, 0), (27.0, 4.0)], _straight(), 4.999) is False


def test_to_dict_gives_plain_types_with_the_same_values():
    s = ape([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], [(0.0, 0.5), (1.0, 0.0), (2.0, 0.0)])
    d = s.to_dict()
    assert type(d["n"]) is int and d["n"] == 3
    assert all(type(d[k]) is float for k in d if k != "n")
    assert d == {"rmse_m": s.rmse_m, "mean_m": s.mean_m, "median_m": 0.0, "max_m": 0.5, "std_m": s.std_m, "n": 3}
    geo = _straight()
    ref = np.asarray(geo.reference)
    pm = path_metrics(ref, ref, geo, (), goal_radius_m=1.0).to_dict()
    assert pm["reached_goal"] is True and pm["hazard_intrusions"] == 0


# --------------------------------------------------------------------------------------------- many runs at once
# path_metrics_many against path_metrics run by run (corridor="polygon" promises exactly its numbers) and, for
# corridor="buffer", against shapely's distance to the reference. The runs are made to hit each of its shortcuts:
# points in the band where the chorded polygon and the round buffer differ, points exactly on the edge, a run whose
# least clearance to the reference is not its least margin (the inner side of a bend), hazard entries at a run's
# first point and on a hazard's bounding box, runs longer and shorter than the reference.

L_PATH = SafePath(id="L", path_class=1, points=((0.0, 0.0), (20.0, 0.0), (20.0, 20.0)), margin_m=2.0,
                  segment_length_m=10.0)  # fmt: skip
L_HAZARDS = (SQUARE, Hazard(id="disc2", kind="crater", circle=Circle(center=(20.0, 10.0), radius=1.0)))


def _cap_band(centre, margin: float, facing: float, n: int = 61) -> np.ndarray:
    """Points around a round end cap (the half circle facing ``facing`` rad) at radii just inside margin_m: within
    the chords' sagitta margin_m (1 - cos(pi / 64)) (shapely's 16 chords a quarter circle), some inside the
    polygon, some not."""
    sagitta = margin * (1.0 - math.cos(math.pi / 64.0))
    a = facing + np.linspace(-math.pi / 2, math.pi / 2, n)
    out = [np.column_stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)])
           for r in (margin - 0.3 * sagitta, margin - 0.7 * sagitta, margin - 1.2 * sagitta)]  # fmt: skip
    return np.concatenate(out)


def _l_runs() -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(11)
    band = _cap_band((0.0, 0.0), 2.0, math.pi)
    runs = [
        band,  # 183 points, more than the reference's 3
        np.array([(11.0, 0.0), (15.0, 2.0), (15.0, -2.0), (15.0, 2.5), (19.0, 0.5), (20.0, 18.5)]),  # starts in
        np.array([(19.5, 0.5), (5.0, 0.2)]),  # lowest clearance at the inner corner, lowest margin on the straight
        np.array([(10.0, 0.0), (9.0, 0.0), (12.0, 0.5), (13.0, 0.0), (20.0, 9.5)]),  # bounding-box edges; ends in
        np.array([(20.5, 10.0), (21.0, 15.0), (20.0, 21.0)]),  # starts in the disc the run before ends in
        np.array([(4.0, 0.0)]),  # one point
        np.column_stack([np.linspace(0.0, 20.0, 30), rng.normal(0.0, 1.5, 30)]),
        np.concatenate([_cap_band((20.0, 20.0), 2.0, math.pi / 2)[::3], [(20.0, 20.0 - 1.5)]]),  # goal at 1.5 m
    ]
    ests = [t + rng.normal(0.0, 0.4, t.shape) for t in runs]
    return runs, ests


def test_path_metrics_many_gives_each_run_what_path_metrics_gives_it():
    geo = build_safe_path(L_PATH)
    runs, ests = _l_runs()
    band = runs[0]
    inside = geo.contains(band)
    assert 0 < inside.sum() < len(band)  # the band really straddles the chords
    assert geo.contains((15.0, 2.0)) and geo.signed_distance((15.0, 2.0)) == 0.0  # exactly on the edge
    got = path_metrics_many(runs, ests, geo, L_HAZARDS, goal_radius_m=1.5)
    want = [path_metrics(t, e, geo, L_HAZARDS, goal_radius_m=1.5) for t, e in zip(runs, ests, strict=True)]
    for i, (g, w) in enumerate(zip(got, want, strict=True)):
        assert g == w, f"run {i}: {g} != {w}"
    # Each run on its own: nothing depends on the other runs.
    for i in (1, 4, 7):
        assert path_metrics_many([runs[i]], [ests[i]], geo, L_HAZARDS, goal_radius_m=1.5) == [want[i]]
    # What the runs were built to show, as path_metrics counts it.
    assert [w.hazard_intrusions for w in want[1:5]] == [1, 0, 3, 1]
    assert want[2].min_margin_m == pytest.approx(1.8) and want[7].reached_goal is True
    assert path_metrics_many([], [], geo, L_HAZARDS, 1.5) == []


def test_path_metrics_many_buffer_is_the_round_corridor_of_the_reference():
    """corridor="buffer": inside when the distance d to the reference is at most margin_m; margin margin_m - d."""
    geo = build_safe_path(L_PATH)
    runs, ests = _l_runs()
    line = LineString(geo.reference)
    got = path_metrics_many(runs, ests, geo, L_HAZARDS, goal_radius_m=1.5, corridor="buffer")
    polygon = path_metrics_many(runs, ests, geo, L_HAZARDS, goal_radius_m=1.5)
    for t, g, p in zip(runs, got, polygon, strict=True):
        d = shapely.distance(line, shapely.points(t))
        assert g.inside_fraction == np.mean(d <= geo.margin_m)
        assert g.min_margin_m == pytest.approx(geo.margin_m - d.max(), abs=1e-12)
        others = {k: v for k, v in g.to_dict().items() if k not in ("inside_fraction", "min_margin_m")}
        assert others == {k: v for k, v in p.to_dict().items() if k not in ("inside_fraction", "min_margin_m")}
    assert got[0].inside_fraction == 1.0 > polygon[0].inside_fraction  # the band is inside the round buffer
    assert got[1].inside_fraction == 5 / 6  # (15, 2) and (15, -2) are exactly margin_m away: inside


def test_path_metrics_packed_is_path_metrics_many_of_the_runs_one_by_one():
    """The runs packed end to end (strided columns of one array, as the kinematic world passes them) give every
    run what path_metrics_many of the separate runs gives it, with either corridor."""
    geo = build_safe_path(L_PATH)
    runs, ests = _l_runs()
    packed = np.concatenate([np.concatenate([t, e], axis=1) for t, e in zip(runs, ests, strict=True)])
    counts = np.array([len(t) for t in runs])
    for corridor in ("polygon", "buffer"):
        want = path_metrics_many(runs, ests, geo, L_HAZARDS, goal_radius_m=1.5, corridor=corridor)
        got = path_metrics_packed(packed[:, 0:2], packed[:, 2:4], counts, geo, L_HAZARDS, 1.5, corridor=corridor)
        assert got == want
    assert path_metrics_packed(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=int), geo, (), 1.0) == []
    two = np.array([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)])
    with pytest.raises(ValueError, match=r"^counts must be a 1-D array of positive integers$"):
        path_metrics_packed(two, two, [3, 0], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^counts must be a 1-D array of positive integers$"):
        path_metrics_packed(two, two, [1.5, 1.5], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^truth_xy and estimate_xy must both hold sum\(counts\) points$"):
        path_metrics_packed(two, two, [1, 1], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^truth_xy and estimate_xy must both hold sum\(counts\) points$"):
        path_metrics_packed(two, two[:2], [3], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^estimate_xy must be finite"):
        path_metrics_packed(two, np.where(two > 1.5, np.nan, two), [3], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^truth_xy must be finite"):
        path_metrics_packed(np.where(two > 1.5, np.nan, two), two, [3], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^truth_xy must have shape \(n, 2\), got \(3, 3\)$"):
        path_metrics_packed(np.zeros((3, 3)), two, [3], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^estimate_xy must have shape \(n, 2\), got \(3,\)$"):
        path_metrics_packed(two, np.zeros(3), [3], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^corridor must be 'polygon' or 'buffer', got 'round'$"):
        path_metrics_packed(two, two, [3], geo, (), 1.0, corridor="round")


def test_path_metrics_many_names_its_bad_arguments():
    geo = build_safe_path(L_PATH)
    two = [np.array([(0.0, 0.0), (1.0, 0.0)])] * 2
    with pytest.raises(ValueError, match=r"^corridor must be 'polygon' or 'buffer', got 'round'$"):
        path_metrics_many(two, two, geo, (), 1.0, corridor="round")
    with pytest.raises(ValueError, match=r"^truth_xy\[1\] must be finite"):
        path_metrics_many([two[0], [(0.0, math.nan)]], two, geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^estimate_xy\[0\] must have shape \(n, 2\)"):
        path_metrics_many(two, [[0.0, 1.0], two[1]], geo, (), 1.0)
    same = r"^truth_xy and estimate_xy must hold the same runs with the same numbers of points$"
    with pytest.raises(ValueError, match=same):
        path_metrics_many(two, two[:1], geo, (), 1.0)
    with pytest.raises(ValueError, match=same):
        path_metrics_many(two, [two[0], two[1][:1]], geo, (), 1.0)
    with pytest.raises(ValueError, match=r"^goal_radius_m must be a positive finite number, got 0.0$"):
        path_metrics_many(two, two, geo, (), 0.0)


def test_reference_clearance_is_margin_minus_the_distance_to_the_reference():
    # Edges shorter than 1 m, and more points than one chunk of the distance computation holds.
    path = SafePath(id="short", path_class=1, points=((0.0, 0.0), (0.3, 0.0), (0.3, 0.4), (0.1, 0.9), (6.0, 1.0)),
                    margin_m=1.5, segment_length_m=1.0)  # fmt: skip
    geo = build_safe_path(path)
    pts = np.random.default_rng(5).uniform((-3.0, -3.0), (9.0, 4.0), (5000, 2))
    got = reference_clearance(pts, geo)
    # Computed after, and kept: a freed array of these distances could otherwise be the very memory np.empty hands
    # back, hiding a part of the output that is never written.
    d = shapely.distance(LineString(geo.reference), shapely.points(pts))
    np.testing.assert_allclose(got, geo.margin_m - d, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"^points must be finite"):
        reference_clearance([(0.0, math.inf)], geo)


# --------------------------------------------------------------------------------------------- integrity

# Per epoch (PL, e, AL) and the regions it belongs to, by the definitions (a bound is exceeded only when the error
# is strictly above it; available only when PL is strictly below AL). The last four are left out (not finite).
EPOCHS = [
    (1.0, 0.5, 2.0),  # available
    (1.0, 1.0, 2.0),  # available, e == PL: not misleading
    (1.0, 1.5, 2.0),  # available, misleading
    (1.0, 2.0, 2.0),  # available, misleading, e == AL: not hazardous
    (1.0, 3.0, 2.0),  # available, misleading, hazardous
    (2.0, 1.0, 2.0),  # PL == AL: not available
    (3.0, 3.0, 2.0),  # not available, e == PL: no unavailable MI
    (3.0, 4.0, 2.0),  # not available, unavailable MI
    (math.nan, 1.0, 2.0),
    (1.0, math.inf, 2.0),
    (1.0, 0.2, math.nan),
    (-math.inf, 0.2, 2.0),
]


def test_integrity_stats_counts_each_region_by_its_definition():
    pl, e, al = (np.array(c) for c in zip(*EPOCHS, strict=True))
    s = integrity_stats(pl, e, al)
    assert isinstance(s, IntegrityStats)
    assert (s.epochs, s.available, s.misleading, s.hazardous, s.unavailable_mi) == (8, 5, 3, 1, 1)
    assert (s.hpl_max_m, s.error_max_m) == (3.0, 4.0)  # of the finite epochs only
    assert (s.availability, s.mi_share, s.hmi_share) == (5 / 8, 3 / 8, 1 / 8)
    # Columns and lists are the same epochs.
    assert integrity_stats(pl[:, None], list(e), al.reshape(-1, 1)) == s
    # The epochs' order does not matter.
    order = np.random.default_rng(3).permutation(len(pl))
    assert integrity_stats(pl[order], e[order], al[order]) == s


def test_integrity_stats_without_finite_epochs_is_all_zero():
    for pl, e, al in (([], [], []), ([math.nan], [1.0], [2.0]), ([1.0, 2.0], [math.inf, 1.0], [2.0, math.nan])):
        s = integrity_stats(pl, e, al)
        assert (s.epochs, s.available, s.misleading, s.hazardous, s.unavailable_mi) == (0, 0, 0, 0, 0)
        assert (s.hpl_max_m, s.error_max_m, s.availability, s.mi_share, s.hmi_share) == (0.0,) * 5


def test_integrity_stats_refuses_epochs_of_different_lengths():
    for lengths in ((3, 3, 2), (2, 3, 3), (3, 2, 3)):
        pl, e, al = (np.ones(n) for n in lengths)
        msg = rf"^hpl, error and alert_limit must have the same length, got {', '.join(map(str, lengths))}$"
        with pytest.raises(ValueError, match=msg):
            integrity_stats(pl, e, al)


def test_integrity_stats_to_dict_is_plain_json_to_a_micrometre():
    s = integrity_stats([1.0, 3.0, 3.0], [1.5, 4.0, 1.0], [math.pi, 2.0, 2.0])  # available 1 of 3
    d = s.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d == {
        "epochs": 3,
        "availability": pytest.approx(1 / 3, abs=5e-7),
        "mi_epochs": 1,
        "hmi_epochs": 0,
        "unavailable_mi_epochs": 1,
        "hpl_max_m": 3.0,
        "error_max_m": 4.0,
    }
    assert d["availability"] == float(f"{1 / 3:.6f}")  # rounded to 6 decimals, not more
    assert integrity_stats([math.sqrt(2)], [math.e], [1.0]).to_dict()["hpl_max_m"] == 1.414214
    assert integrity_stats([math.sqrt(2)], [math.e], [1.0]).to_dict()["error_max_m"] == 2.718282


def test_stanford_normalised_keeps_the_finite_epochs_and_puts_al_0_at_the_top():
    pl = [1.0, 1.0, 6.0, 0.5, 1.0, 1.0, 1.0, 1.0, math.nan, 1.0]
    e = [0.5, 5.0, 1.0, 1.0, 1.0, 1.0, 1.0, -math.inf, 1.0, 0.0]
    al = [2.0, 2.0, 2.0, 0.0, -1.0, math.inf, math.nan, 2.0, 2.0, 0.5]
    x, y = stanford_normalised(pl, e, al)
    # e / AL and PL / AL clipped to [0, 2]; AL <= 0 at (2, 2); an epoch with anything non-finite left out.
    np.testing.assert_array_equal(x, [0.25, 2.0, 0.5, 2.0, 2.0, 0.0])
    np.testing.assert_array_equal(y, [0.5, 0.5, 2.0, 2.0, 2.0, 2.0])
    assert STANFORD_TOP == 2.0
    # Columns are epochs too; below 0 is clipped to 0 like above 2 to 2.
    x, y = stanford_normalised(np.array([[-1.0], [1.0]]), [1.0, -3.0], [[2.0, 4.0]])
    np.testing.assert_array_equal(x, [0.5, 0.0])
    np.testing.assert_array_equal(y, [0.0, 0.25])


def test_stanford_histogram_bins_each_finite_epoch_once():
    pl = [1.0, 1.0, 6.0, 0.5, 1.0, 1.0, 1.0]
    e = [0.5, 5.0, 1.0, 1.0, 1.0, 1.0, 0.0]
    al = [2.0, 2.0, 2.0, 0.0, math.nan, 2.0, 0.5]
    # (x, y) = (0.25, 0.5), (2, 0.5), (0.5, 2), (2, 2), left out, (0.5, 0.5), (0, 2); bins of 0.5, the top edge in
    # the last bin.
    want = np.zeros((4, 4), dtype=np.int64)
    for i, j in ((0, 1), (3, 1), (1, 3), (3, 3), (1, 1), (0, 3)):
        want[i, j] += 1
    h = stanford_histogram(pl, e, al, bins=4)
    assert h.dtype == np.int64
    np.testing.assert_array_equal(h, want)
    full = stanford_histogram(pl, e, al)
    assert full.shape == (STANFORD_BINS, STANFORD_BINS) and full.sum() == 6 and full[-1, -1] == 1


def test_path_metrics_many_finds_the_least_margin_where_the_clearance_misleads():
    """Near the inner side of a bend margin_m - d understates the margin: the least of it is not the least margin."""
    geo = build_safe_path(dataclasses.replace(L_PATH, margin_m=4.0))
    # (18, 2): 2 m from the reference, but 2.83 m from the corridor's inner corner (16, 4); (5, 1.2): 1.2 m from the
    # reference, 2.8 m from the edge y = 4 - the run's least margin, 0.03 m below the corner point's.
    runs = [np.array([(18.0, 2.0), (5.0, 1.2)]), np.array([(5.0, 1.2), (18.0, 2.0), (19.0, 0.5)])]
    got = path_metrics_many(runs, runs, geo, (), goal_radius_m=1.0)
    assert [g.min_margin_m for g in got] == [pytest.approx(2.8, abs=1e-12)] * 2
    assert got == [path_metrics(t, t, geo, (), goal_radius_m=1.0) for t in runs]


# mutation-found gaps after the speed-up merge (docs/mutation.md): a hazard's edge counts as inside, also where
# the bounding-box shortcuts meet it.

TALL = Hazard(id="tall", kind="minefield", polygon=((0.0, 5.0), (2.0, 5.0), (2.0, 7.0), (0.0, 7.0)))  # y-min > x-min


@pytest.mark.parametrize(
    "run",
    [
        [(5.0, 0.0), (10.0, 0.5)],  # the run's largest x is the square's left edge
        [(12.0, 0.5), (15.0, 0.0)],  # the run's smallest x is its right edge
        [(5.0, 0.0), (11.0, -1.0), (15.0, 0.0)],  # a point on its bottom edge
        [(5.0, 0.0), (11.0, 1.0), (15.0, 0.0)],  # on its top edge
        [(1.0, 8.0), (1.0, 6.0), (4.0, 6.0)],  # inside the tall box, at an x below its y-min
        [(3.0, 6.0), (2.0, 6.5), (1.0, 7.0)],  # its right edge, then its top edge: one entry
    ],
)
def test_path_metrics_many_counts_a_point_on_a_hazards_edge(run):
    geo = build_safe_path(L_PATH)
    t = np.array(run)
    want = path_metrics(t, t, geo, (SQUARE, TALL), goal_radius_m=1.0)
    assert want.hazard_intrusions == 1  # shapely: the boundary belongs to the polygon
    assert path_metrics_many([t], [t], geo, (SQUARE, TALL), goal_radius_m=1.0) == [want]
