"""Resection (secnav.perception.resection): Jacobian, exactness, covariance consistency, outliers, integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from secnav.perception.identification import LanBLocConfig
from secnav.perception.resection import (
    DEFAULT_BEARING_SIGMA_RAD,
    RangeBearingMeasurement,
    ResectionFix,
    resect,
    residuals,
)
from secnav.perception.trilateration import Fix, NoFix, RangeMeasurement, trilaterate

MAP = (0.0, 0.0, 200.0, 200.0)
POSE = (100.0, 80.0, 0.6)


def measure(pose, landmarks, range_sigma=0.3, bearing_sigma=DEFAULT_BEARING_SIGMA_RAD, rng=None):
    """Ranges and bearings from ``pose`` to ``landmarks``, computed here from their definitions (noisy with rng)."""
    x, y, th = pose
    out = []
    for i, (lx, ly) in enumerate(np.asarray(landmarks, float)):
        r = math.hypot(lx - x, ly - y)
        b = math.atan2(ly - y, lx - x) - th
        if rng is not None:
            r = abs(r + rng.normal(0.0, range_sigma))
            b = b + rng.normal(0.0, bearing_sigma)
        rm = RangeMeasurement(f"L{i + 1}", (float(lx), float(ly)), r, range_sigma)
        out.append(RangeBearingMeasurement(rm, b, bearing_sigma))
    return out


def ahead(pose, ranges_bearings_deg):
    """Landmark positions at (range, bearing in degrees) from ``pose``."""
    x, y, th = pose
    return [
        (x + r * math.cos(th + math.radians(b)), y + r * math.sin(th + math.radians(b))) for r, b in ranges_bearings_deg
    ]


def arrays(meas):
    return (
        np.array([m.position for m in meas]),
        np.array([m.range.range_m for m in meas]),
        np.array([m.sigma_m for m in meas]),
        np.array([m.bearing_rad for m in meas]),
        np.array([np.nan if m.bearing_sigma_rad is None else m.bearing_sigma_rad for m in meas]),
    )


def angle_diff(a, b):
    return math.remainder(a - b, 2 * math.pi)


def _central_jacobian(q, a, h):
    """The residuals' Jacobian at ``q`` by central differences of step ``h`` (the reference for the analytic one)."""
    num = np.empty((len(residuals(q, *a)[0]), 3))
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        num[:, k] = (residuals(q + step, *a)[0] - residuals(q - step, *a)[0]) / (2 * h)
    return num


# --- Jacobian ---------------------------------------------------------------------------------------------


def test_jacobian_matches_central_differences():
    rng = np.random.default_rng(1)
    lms = rng.uniform(20, 180, size=(5, 2))
    meas = measure(POSE, lms, rng=rng)
    meas[2] = RangeBearingMeasurement(meas[2].range, meas[2].bearing_rad, None)  # a range-only row too
    a = arrays(meas)
    q = np.array([97.0, 83.0, 0.55])
    res, jac = residuals(q, *a)
    assert res.shape == (9,) and jac.shape == (9, 3)
    np.testing.assert_allclose(jac, _central_jacobian(q, a, 1e-6), rtol=1e-6, atol=1e-5)


# --- exactness --------------------------------------------------------------------------------------------

LAYOUTS = {
    "spread": ahead(POSE, [(30, -30), (45, 5), (25, 35), (55, -10)]),
    "three ahead": ahead(POSE, [(20, -35), (50, 0), (35, 30)]),
    "collinear": [(40.0, 150.0), (90.0, 150.0), (150.0, 150.0)],
    "near-collinear": [(40.0, 150.0), (90.0, 150.4), (150.0, 150.0), (180.0, 149.8)],
}


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_noiseless_measurements_give_the_pose(name):
    meas = measure(POSE, LAYOUTS[name])
    start = (POSE[0] + 3.0, POSE[1] - 2.0, POSE[2] + 0.05)
    fix = resect(meas, start, MAP)
    assert isinstance(fix, ResectionFix), fix
    assert fix.x == pytest.approx(POSE[0], abs=1e-6) and fix.y == pytest.approx(POSE[1], abs=1e-6)
    assert angle_diff(fix.heading, POSE[2]) == pytest.approx(0.0, abs=1e-8)
    assert fix.chi2 == pytest.approx(0.0, abs=1e-9) and fix.excluded is None
    assert isinstance(fix, Fix) and fix.covariance.shape == (2, 2) and fix.pose_covariance.shape == (3, 3)
    np.testing.assert_allclose(fix.covariance, fix.pose_covariance[:2, :2])
    assert fix.heading_sigma == pytest.approx(math.sqrt(fix.pose_covariance[2, 2]))


def test_collinear_layout_that_trilateration_refuses_is_resected():
    ranges = [m.range for m in measure(POSE, LAYOUTS["collinear"])]
    tri = trilaterate(ranges, MAP)
    assert isinstance(tri, NoFix) and tri.code == "collinear"
    assert isinstance(resect(measure(POSE, LAYOUTS["collinear"]), POSE, MAP), ResectionFix)


def test_heading_wraps_and_start_far_off():
    pose = (60.0, 120.0, math.pi - 0.01)
    lms = ahead(pose, [(30, -25), (40, 10), (22, 30)])
    fix = resect(measure(pose, lms), (65.0, 116.0, -math.pi + 0.1), MAP)
    assert isinstance(fix, ResectionFix)
    assert -math.pi <= fix.heading <= math.pi and abs(angle_diff(fix.heading, pose[2])) < 1e-8


# --- covariance -------------------------------------------------------------------------------------------


def test_covariance_matches_the_spread_of_noisy_solutions():
    rng = np.random.default_rng(7)
    lms = LAYOUTS["three ahead"] + ahead(POSE, [(40, 20)])
    truth = np.array(POSE)
    errs, nees = [], []
    for _ in range(500):
        fix = resect(measure(POSE, lms, range_sigma=0.5, rng=rng), POSE, MAP, alpha=None)
        e = np.array([fix.x - truth[0], fix.y - truth[1], angle_diff(fix.heading, truth[2])])
        errs.append(e)
        nees.append(float(e @ np.linalg.solve(fix.pose_covariance, e)))
    errs = np.array(errs)
    model = fix.pose_covariance  # nearly the same at every draw: the geometry is fixed
    emp = np.cov(errs.T)
    # Per-axis variances within 15 % (500 draws: the sample variance's sd is ~6 %).
    np.testing.assert_allclose(np.diag(emp), np.diag(model), rtol=0.15)
    # The mean NEES of a consistent estimator is 3; 500 draws of chi2(3): 99.9 % interval.
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * 500) / 500
    assert lo < np.mean(nees) < hi
    assert abs(errs.mean(axis=0) / np.sqrt(np.diag(model))).max() < 0.2  # no bias beyond noise


def test_resection_beats_trilateration_on_landmarks_ahead():
    lms = LAYOUTS["three ahead"]
    fix = resect(measure(POSE, lms, range_sigma=0.5), POSE, MAP)
    tri = trilaterate([m.range for m in measure(POSE, lms, range_sigma=0.5)], MAP)
    assert np.trace(fix.covariance) < 0.5 * np.trace(tri.covariance)


# --- outliers ---------------------------------------------------------------------------------------------


def _corrupt(meas, k, d_range=0.0, d_bearing=0.0):
    m = meas[k]
    rm = RangeMeasurement(m.landmark_id, m.position, m.range.range_m + d_range, m.sigma_m)
    meas[k] = RangeBearingMeasurement(rm, m.bearing_rad + d_bearing, m.bearing_sigma_rad)
    return meas


@pytest.mark.parametrize("kind", ["range", "bearing"])
def test_one_gross_error_among_four_is_excluded(kind):
    rng = np.random.default_rng(11)
    lms = LAYOUTS["spread"]
    meas = measure(POSE, lms, rng=rng)
    meas = _corrupt(meas, 1, d_range=8.0) if kind == "range" else _corrupt(meas, 1, d_bearing=math.radians(5))
    fix = resect(meas, POSE, MAP)
    assert isinstance(fix, ResectionFix), fix
    assert fix.excluded == "L2" and fix.landmarks == ("L1", "L3", "L4")
    assert math.hypot(fix.x - POSE[0], fix.y - POSE[1]) < 1.0
    assert fix.chi2 < stats.chi2.isf(1e-3, fix.dof)


def test_with_three_landmarks_an_outlier_is_flagged_not_used():
    meas = _corrupt(measure(POSE, LAYOUTS["three ahead"]), 0, d_range=6.0)
    got = resect(meas, POSE, MAP)
    assert isinstance(got, NoFix) and got.code == "inconsistent"
    assert isinstance(resect(meas, POSE, MAP, alpha=None), ResectionFix)  # without the test it would be used


def test_consistent_noise_is_not_flagged_too_often():
    rng = np.random.default_rng(5)
    lms = LAYOUTS["spread"]
    flagged = sum(
        resect(measure(POSE, lms, rng=rng), POSE, MAP).excluded is not None  # type: ignore[union-attr]
        for _ in range(200)
    )
    assert flagged <= 5  # alpha 1e-3 per fix: 0.2 expected


def test_too_few_and_bad_arguments():
    meas = measure(POSE, LAYOUTS["spread"])
    assert resect(meas[:2], POSE, MAP).code == "too_few"
    with pytest.raises(ValueError, match="alpha"):
        resect(meas, POSE, MAP, alpha=1.5)
    with pytest.raises(ValueError, match="start"):
        resect(meas, (1.0, math.nan, 0.0), MAP)
    with pytest.raises(ValueError, match="bearing_sigma_rad"):
        RangeBearingMeasurement(meas[0].range, 0.1, -1.0)
    with pytest.raises(ValueError, match="fix_method"):
        LanBLocConfig(fix_method="magic")


# --- property ---------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(30, 170),
    y=st.floats(30, 170),
    th=st.floats(-math.pi, math.pi),
    n=st.integers(3, 6),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_noiseless_pose_is_recovered_from_a_nearby_start(x, y, th, n, seed):
    rng = np.random.default_rng(seed)
    pose = (x, y, th)
    polar = [(rng.uniform(15, 60), rng.uniform(-37, 37)) for _ in range(n)]
    lms = ahead(pose, polar)
    start = (x + rng.normal(0, 1.0), y + rng.normal(0, 1.0), th + rng.normal(0, 0.03))
    fix = resect(measure(pose, lms), start, None)
    assert isinstance(fix, ResectionFix)
    assert math.hypot(fix.x - x, fix.y - y) < 1e-5 and abs(angle_diff(fix.heading, th)) < 1e-7
    assert np.all(np.linalg.eigvalsh(fix.pose_covariance) > 0)


def test_fixes_compare_by_heading_too():
    meas = measure(POSE, LAYOUTS["spread"])
    a, b = resect(meas, POSE, MAP), resect(meas, POSE, MAP)
    assert a == b and hash(a) == hash(b)
    turned = [RangeBearingMeasurement(m.range, m.bearing_rad + 1e-3, m.bearing_sigma_rad) for m in meas]
    other = resect(turned, POSE, MAP)
    assert other != a


def test_two_gross_errors_among_four_are_refused_with_the_reason():
    # (docs/mutation.md) Dropping any one landmark leaves the other error: no single landmark explains it.
    meas = _corrupt(_corrupt(measure(POSE, LAYOUTS["spread"]), 0, d_range=8.0), 2, d_range=-9.0)
    got = resect(meas, POSE, MAP)
    assert isinstance(got, NoFix) and got.code == "inconsistent"
    assert got.landmarks == ("L1", "L2", "L3", "L4")
    assert got.reason.startswith("ranges and bearings are inconsistent (chi2 ")
    assert got.reason.endswith(" dof): no single landmark explains it")
    three = resect(_corrupt(measure(POSE, LAYOUTS["three ahead"]), 0, d_range=6.0), POSE, MAP)
    assert three.landmarks == ("L1", "L2", "L3")
    assert three.reason.endswith(" dof): too few landmarks to tell which is wrong")


# --------------------------------------------------------------------------------------------- mutation-found gaps
# (docs/mutation.md) The fix's bookkeeping fields against their definitions (trilateration.Fix's docstring), the
# singular case and the read-only covariance.


def test_the_fix_reports_its_start_method_iterations_and_range_residuals():
    rng = np.random.default_rng(3)
    lms = LAYOUTS["spread"]
    meas = measure(POSE, lms, rng=rng)
    start = (POSE[0] + 2.0, POSE[1] - 1.5, POSE[2] + 0.05)
    fix = resect(meas, start, MAP)
    assert isinstance(fix, ResectionFix)
    assert fix.method == "resection" and fix.initial == (start[0], start[1])
    assert isinstance(fix.iterations, int) and fix.iterations >= 1
    res = [math.hypot(lx - fix.x, ly - fix.y) - m.range.range_m for (lx, ly), m in zip(lms, meas, strict=True)]
    assert fix.residual_rms_m == pytest.approx(math.sqrt(np.mean(np.square(res))), rel=1e-9)
    assert fix.residual_rms_m > 0.01  # noisy: the test has something to compare


def test_landmarks_that_cannot_fix_a_pose_are_refused_with_the_reason():
    # Two ids at one place: a range and a bearing twice over from one point leave the pose a circle.
    meas = measure(POSE, [(120.0, 100.0), (120.0, 100.0)], range_sigma=0.3)
    got = resect(meas, POSE, MAP, min_landmarks=2, alpha=None)
    assert isinstance(got, NoFix)
    assert (got.code, got.landmarks) == ("ill_conditioned", ("L1", "L2"))
    assert got.reason == "the landmarks do not determine the pose (singular information matrix)"


def test_pose_covariance_is_a_read_only_float_copy():
    cov = np.diag([1, 2, 3])
    fix = ResectionFix(1.0, 2.0, np.eye(2), 0.1, ("a",), 1, "resection", (0.0, 0.0), 0.5, pose_covariance=cov)
    assert fix.pose_covariance.dtype == float and not fix.pose_covariance.flags.writeable
    cov[0, 0] = 9
    assert fix.pose_covariance[0, 0] == 1.0
    with pytest.raises(ValueError, match=r"^pose_covariance must be 3x3, got shape \(2, 2\)$"):
        ResectionFix(1.0, 2.0, np.eye(2), 0.1, ("a",), 1, "resection", (0.0, 0.0), 0.5, pose_covariance=np.eye(2))


@pytest.mark.parametrize(
    ("bounds", "check"),
    [
        ((0.0, 0.0, 95.0, 200.0), lambda f: f.x == pytest.approx(95.0, abs=1e-6)),
        ((105.0, 0.0, 200.0, 200.0), lambda f: f.x == pytest.approx(105.0, abs=1e-6)),
        ((0.0, 85.0, 200.0, 200.0), lambda f: f.y == pytest.approx(85.0, abs=1e-6)),
        ((0.0, 0.0, 200.0, 75.0), lambda f: f.y == pytest.approx(75.0, abs=1e-6)),
    ],
)
def test_the_fix_stays_in_the_bounds(bounds, check):
    # The rover is at (100, 80): each box leaves it out on one side, so the fix lies on that edge.
    fix = resect(measure(POSE, LAYOUTS["spread"]), POSE, bounds, alpha=None)
    assert isinstance(fix, ResectionFix)
    assert bounds[0] <= fix.x <= bounds[2] and bounds[1] <= fix.y <= bounds[3]
    assert check(fix)


@pytest.mark.parametrize("start", [(-50.0, 300.0, 0.6), (400.0, -20.0, 0.6)])
def test_a_start_outside_the_bounds_is_moved_inside(start):
    fix = resect(measure(POSE, LAYOUTS["spread"]), start, MAP)
    assert isinstance(fix, ResectionFix)
    assert (fix.x, fix.y) == pytest.approx(POSE[:2], abs=1e-6)


def test_bearings_are_angles_a_turn_more_changes_nothing():
    meas = measure(POSE, LAYOUTS["spread"], rng=np.random.default_rng(4))
    turned = [
        RangeBearingMeasurement(m.range, m.bearing_rad + 2 * math.pi * k, m.bearing_sigma_rad)
        for k, m in zip((1, -1, 2, -3), meas, strict=True)
    ]
    a, b = resect(meas, POSE, MAP), resect(turned, POSE, MAP)
    assert (b.x, b.y) == pytest.approx((a.x, a.y), abs=1e-7)
    assert angle_diff(b.heading, a.heading) == pytest.approx(0.0, abs=1e-9)


def test_residuals_at_a_landmark_are_finite():
    positions, ranges, sigmas, bearings, bearing_sigmas = arrays(measure(POSE, LAYOUTS["spread"]))
    r, j = residuals(np.array([*positions[0], 0.3]), positions, ranges, sigmas, bearings, bearing_sigmas)
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(j))


# --- mutation-found gaps (docs/mutation.md, second pass) ----------------------------------------------------


def test_bad_arguments_are_refused_naming_them_exactly():
    meas = measure(POSE, LAYOUTS["spread"])
    with pytest.raises(ValueError, match=r"^min_landmarks must be >= 2, got 1$"):
        resect(meas, POSE, MAP, min_landmarks=1)
    for alpha in (0.0, 1.0):
        with pytest.raises(ValueError, match=rf"^alpha must be in \(0, 1\), got {alpha}$"):
            resect(meas, POSE, MAP, alpha=alpha)
    with pytest.raises(ValueError, match=r"^landmark L1: bearing_rad must be finite, got inf$"):
        RangeBearingMeasurement(meas[0].range, math.inf)
    with pytest.raises(ValueError, match=r"^landmark L1: bearing_sigma_rad must be finite and > 0, got 0.0$"):
        RangeBearingMeasurement(meas[0].range, 0.1, 0.0)


def test_refusals_name_the_landmarks_and_the_degrees_of_freedom():
    meas = measure(POSE, LAYOUTS["spread"])
    few = resect(meas[:2], POSE, MAP)
    assert few == NoFix("need at least 3 landmarks, got 2 (L1, L2)", ("L1", "L2"), "too_few")
    three = resect(_corrupt(measure(POSE, LAYOUTS["three ahead"]), 0, d_range=6.0), POSE, MAP)
    assert "with 3 dof" in three.reason and "too few landmarks to tell which is wrong" in three.reason
    two_bad = _corrupt(_corrupt(measure(POSE, LAYOUTS["spread"]), 0, d_range=8.0), 2, d_range=-7.0)
    refused = resect(two_bad, POSE, MAP)
    assert "with 5 dof" in refused.reason and "no single landmark explains it" in refused.reason


def test_a_range_only_landmark_counts_one_measurement():
    meas = measure(POSE, LAYOUTS["spread"])
    meas[1] = RangeBearingMeasurement(meas[1].range, meas[1].bearing_rad, None)
    fix = resect(meas, (POSE[0] + 1.0, POSE[1] - 1.0, POSE[2]), MAP)
    assert isinstance(fix, ResectionFix) and fix.dof == 4 + 3 - 3
    assert math.hypot(fix.x - POSE[0], fix.y - POSE[1]) < 1e-6


def test_the_exclusion_search_counts_its_evaluations_and_keeps_the_bounds():
    lms = LAYOUTS["spread"]
    meas = _corrupt(measure(POSE, lms), 1, d_range=8.0)
    plain = resect(meas, POSE, MAP, alpha=None)  # the full set's solve alone
    excl = resect(meas, POSE, MAP)
    assert excl.excluded == "L2"
    # the full solve, then one solve per landmark left out (each at least one evaluation)
    assert excl.iterations >= plain.iterations + len(lms)
    # A map edge 0.1 m short of the true x: the fix after the exclusion stays inside it too.
    bounds = (0.0, 0.0, POSE[0] - 0.1, 200.0)
    inside = resect(meas, POSE, bounds)
    assert inside.excluded == "L2" and inside.x <= bounds[2]


def test_jacobian_near_a_landmark_matches_central_differences():
    # A landmark 0.5 m from the pose: the range and bearing rows there are steep but still differentiable.
    lms = np.array([[100.4, 80.3], [130.0, 60.0], [90.0, 120.0]])
    a = arrays(measure(POSE, lms))
    q = np.array(POSE)
    _, jac = residuals(q, *a)
    np.testing.assert_allclose(jac, _central_jacobian(q, a, 1e-7), rtol=1e-5, atol=1e-4)
