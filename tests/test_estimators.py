"""The two approaches' estimators: EKF fusion and re-initialisation, and approach 1's fix replacement."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats

from secnav.estimation.estimators import (
    APPROACHES,
    DeadReckoningEstimator,
    EkfEstimator,
    EstimatorConfig,
    FixEstimator,
    LandmarkEkfEstimator,
    make_estimator,
)
from secnav.estimation.landmark_model import LandmarkMeasurement, landmark_h, landmark_jacobian, range_bearing_residual
from secnav.estimation.motion import MotionLimits, step, wrap_angle

LIMITS = MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.8)


def drive(est, seconds: float, v: float = 1.0) -> None:
    for _ in range(round(seconds / 0.1)):
        est.predict(v, 0.0, 0.1, v)


def test_ekf_averages_noisy_fixes_better_than_taking_the_latest():
    rng = np.random.default_rng(0)
    truth = np.array([0.0, 0.0])
    ekf = EkfEstimator((0.0, 0.0, 0.0), LIMITS, EstimatorConfig())
    fix = FixEstimator((0.0, 0.0, 0.0), LIMITS, EstimatorConfig())
    errs = {"ekf": [], "lanbloc": []}
    cov = np.eye(2) * 0.3**2
    for _ in range(100):
        for est in (ekf, fix):
            drive(est, 0.2)
        truth = truth + np.array([0.2, 0.0])
        z = truth + rng.normal(0.0, 0.3, 2)
        for name, est in (("ekf", ekf), ("lanbloc", fix)):
            est.correct(tuple(z), cov, 0.0, 0.01)
            errs[name].append(float(np.hypot(*(est.state[:2] - truth))))
    assert np.mean(errs["ekf"][20:]) < 0.5 * np.mean(errs["lanbloc"][20:])
    # Approach 1 takes the fix outright.
    assert fix.state[:2] == pytest.approx(z)


def turn_on_the_spot(est, rad: float = 0.06) -> None:
    """One tick turning in place: a new view (EstimatorConfig.reinit_new_view_rad 0.05) at the same position."""
    est.predict(0.0, rad, 0.1, 0.0)


def refuse_from_new_views(est, z, cov, times: int) -> list:
    out = []
    for _ in range(times):
        turn_on_the_spot(est)
        out.append(est.correct(z, cov, None, None))
    return out


def test_ekf_reinitialises_after_consecutive_rejected_fixes():
    cfg = EstimatorConfig(max_consecutive_rejections=3)
    ekf = EkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg)
    cov = np.eye(2) * 0.05**2
    for _ in range(20):  # converge tightly at the origin
        ekf.correct((0.0, 0.0), cov, None, None)
    far = (8.0, -3.0)  # the rover was really somewhere else (a slip the model did not know)
    results = refuse_from_new_views(ekf, far, cov, 4)
    assert [r.accepted for r in results] == [False, False, False, True]
    assert ekf.reinitialisations == 1
    assert ekf.state[:2] == pytest.approx(far)
    assert ekf.covariance[:2, :2] == pytest.approx(cov)
    assert math.isclose(ekf.covariance[0, 2], 0.0) and ekf.rejected_in_a_row == 0
    # And it tracks from there: the next consistent fix is accepted by the gate.
    assert ekf.correct((8.05, -3.0), cov, None, None).accepted


def test_rebase_adopts_the_fix_without_the_gate_and_without_counting_a_reinitialisation():
    # The range-scale defence found that the fixes fused so far were scaled wrong: the next fix replaces the
    # position whatever the gate would say, and the refusals so far are forgotten.
    cfg = EstimatorConfig(max_consecutive_rejections=3)
    est = EkfEstimator((0.0, 0.0, 0.3), LIMITS, cfg)
    cov = np.eye(2) * 0.05**2
    for _ in range(20):
        est.correct((0.0, 0.0), cov, None, None)
    assert not est.correct((2.0, 1.0), cov, None, None).accepted and est.rejected_in_a_row == 1
    before = est.covariance
    fix_cov = np.array([[0.04, 0.01], [0.01, 0.09]])
    res = est.rebase((1.5, -0.5), fix_cov)
    assert res.accepted and math.isnan(res.nis) and res.gate == pytest.approx(stats.chi2.ppf(cfg.gate_probability, 2))
    assert est.state[:2] == pytest.approx([1.5, -0.5]) and est.state[2] == pytest.approx(0.3, abs=1e-3)
    P = est.covariance
    assert P[:2, :2] == pytest.approx(fix_cov) and np.all(P[:2, 2:] == 0.0) and np.all(P[2:, :2] == 0.0)
    assert P[2:, 2:] == pytest.approx(before[2:, 2:])
    assert est.reinitialisations == 0 and est.rejected_in_a_row == 0
    tight = LandmarkEkfEstimator((0.0, 0.0, 0.3), LIMITS, cfg)  # the same EKF, updated per landmark
    assert tight.rebase((1.5, -0.5), np.eye(2) * 0.04).accepted and tight.state[:2] == pytest.approx([1.5, -0.5])
    fix = FixEstimator((0.0, 0.0, 0.3), LIMITS, cfg)
    assert fix.rebase((1.5, -0.5), np.eye(2) * 0.04).accepted and fix.state[:2] == pytest.approx([1.5, -0.5])
    # (docs/mutation.md, fifth round) Approach 1's covariance is the fix's after a rebase, as after any fix, with
    # and without the propagated covariance (whose heading and speed parts it keeps).
    for propagate in (False, True):
        fix = FixEstimator((0.0, 0.0, 0.3), LIMITS, cfg, propagate_covariance=propagate)
        fix.predict(1.0, 0.05, 0.1, 0.4)
        before = fix.covariance
        fix.rebase((1.5, -0.5), fix_cov)
        P = fix.covariance
        np.testing.assert_array_equal(P[:2, :2], fix_cov)
        assert np.all(P[:2, 2:] == 0.0) and np.all(P[2:, :2] == 0.0)
        np.testing.assert_array_equal(P[2:, 2:], before[2:, 2:])


def test_scattered_outliers_never_reinitialise():
    cfg = EstimatorConfig(max_consecutive_rejections=3)
    ekf = EkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg)
    cov = np.eye(2) * 0.05**2
    for _ in range(20):
        ekf.correct((0.0, 0.0), cov, None, None)
    rng = np.random.default_rng(1)
    for _ in range(30):  # far off and all over the place: bad fixes, not a drifted filter
        z = tuple(rng.uniform(-20, 20, 2) + np.sign(rng.uniform(-1, 1, 2)) * 10)
        assert not ekf.correct(z, cov, None, None).accepted
    assert ekf.reinitialisations == 0 and np.hypot(*ekf.state[:2]) < 0.1


def test_heading_fusion_pulls_theta():
    # 1 sigma of the start heading off: the heading measurement (sigma 0.005 rad) pulls theta to it.
    ekf = EkfEstimator((0.0, 0.0, 0.05), LIMITS, EstimatorConfig())
    ekf.correct((0.0, 0.0), np.eye(2) * 0.01, 0.0, 0.005)
    assert abs(ekf.state[2]) < 0.005
    off = EkfEstimator((0.0, 0.0, 0.05), LIMITS, EstimatorConfig(fuse_heading=False))
    off.correct((0.0, 0.0), np.eye(2) * 0.01, 0.0, 0.005)
    assert off.state[2] == pytest.approx(0.05)


def test_make_estimator_picks_the_approach():
    assert isinstance(make_estimator("ekf", (0, 0, 0), LIMITS), EkfEstimator)
    assert isinstance(make_estimator("lanbloc", (0, 0, 0), LIMITS), FixEstimator)
    with pytest.raises(ValueError, match="approach"):
        make_estimator("kalman", (0, 0, 0), LIMITS)


# --------------------------------------------------------------------------------------------- mutation-found gaps
# (docs/mutation.md) What each estimator starts from, hands to the filter and returns, against hand-computed values,
# scipy's chi-square quantiles, the motion model itself and the scalar Kalman update.

CFG = EstimatorConfig(init_sigma_xy_m=0.7, init_sigma_theta_rad=0.09, init_sigma_v=0.2)


@pytest.mark.parametrize("approach", ["ekf", "ekf-landmarks"])
def test_the_filters_start_at_the_start_pose_with_the_configured_sigmas(approach):
    est = make_estimator(approach, (1.0, -2.0, 0.3), LIMITS, CFG)
    np.testing.assert_array_equal(est.state, [1.0, -2.0, 0.3, 0.0])
    np.testing.assert_allclose(est.covariance, np.diag([0.49, 0.49, 0.0081, 0.04]), rtol=1e-12)
    assert est.rejected_in_a_row == 0 and est.reinitialisations == 0


def test_approach_1_starts_at_the_start_pose_with_the_configured_sigma():
    est = make_estimator("lanbloc", (1.0, -2.0, 0.3), LIMITS, CFG)
    np.testing.assert_array_equal(est.state, [1.0, -2.0, 0.3, 0.0])
    np.testing.assert_allclose(est.covariance, np.diag([0.49, 0.49, 0.0, 0.0]), rtol=1e-12)


@pytest.mark.parametrize("approach", ["ekf", "lanbloc", "ekf-landmarks"])
def test_prediction_is_the_motion_model_with_the_given_limits(approach):
    est = make_estimator(approach, (1.0, -2.0, 0.3), LIMITS)
    est.predict(9.0, 0.02, 0.1, None)  # far above v_max: the limits' acceleration bounds the change
    np.testing.assert_allclose(est.state, step([1.0, -2.0, 0.3, 0.0], [9.0, 0.02], LIMITS, 0.1), atol=1e-12)


def test_odometry_speed_is_fused_ungated_with_its_sigma():
    """The scalar Kalman update of v: gain P_vv / (P_vv + sigma^2), however far the measurement."""
    est = EkfEstimator((0.0, 0.0, 0.0), LIMITS, CFG)
    est.predict(1.0, 0.0, 0.1, None)
    prior_x, prior_P = est.state, est.covariance
    fused = EkfEstimator((0.0, 0.0, 0.0), LIMITS, CFG)
    far = prior_x[3] + 50 * math.sqrt(prior_P[3, 3])  # far beyond any gate
    fused.predict(1.0, 0.0, 0.1, far)
    gain = prior_P[:, 3] / (prior_P[3, 3] + CFG.odometry_speed_sigma**2)
    np.testing.assert_allclose(fused.state, prior_x + gain * (far - prior_x[3]), rtol=1e-9, atol=1e-12)


def test_approach_1_takes_the_odometry_speed_and_the_fix_outright():
    est = FixEstimator((0.0, 0.0, 0.0), LIMITS, CFG)
    est.predict(1.0, 0.0, 0.1, 0.37)
    assert est.state[3] == 0.37
    cov = np.array([[0.3, 0.1], [0.1, 0.2]])
    res = est.correct((4.0, 5.0), cov, 3.5, 0.01)
    np.testing.assert_array_equal(est.state[:3], [4.0, 5.0, wrap_angle(3.5)])
    np.testing.assert_array_equal(est.covariance[:2, :2], cov)
    assert res.accepted is True and math.isnan(res.nis) and res.gate == math.inf
    est.correct((4.0, 5.0), cov, None, None)  # no heading: theta kept
    assert est.state[2] == wrap_angle(3.5)
    off = FixEstimator((0.0, 0.0, 0.2), LIMITS, EstimatorConfig(fuse_heading=False))
    off.correct((4.0, 5.0), cov, 1.0, 0.01)
    assert off.state[2] == 0.2


def test_the_gate_is_the_configured_probability():
    cfg = EstimatorConfig(gate_probability=0.5, init_sigma_xy_m=1.0)
    for approach in ("ekf", "ekf-landmarks"):
        res = make_estimator(approach, (0.0, 0.0, 0.0), LIMITS, cfg).correct(
            (0.1, 0.0), np.eye(2), None, None, [LandmarkMeasurement((10.0, 0.0), 10.0, 0.0, 0.1)]
        )
        assert res.gate == pytest.approx(stats.chi2.ppf(0.5, 2), rel=1e-12)
    # NIS between chi2.ppf(0.5, 2) and chi2.ppf(0.997, 2): rejected at 0.5 (S = 2 I: NIS = |y|^2 / 2).
    y = math.sqrt(2 * 3.0)
    assert stats.chi2.ppf(0.5, 2) < 3.0 < stats.chi2.ppf(0.997, 2)
    assert not EkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg).correct((y, 0.0), np.eye(2), None, None).accepted
    assert (
        EkfEstimator((0.0, 0.0, 0.0), LIMITS, EstimatorConfig(init_sigma_xy_m=1.0))
        .correct((y, 0.0), np.eye(2), None, None)
        .accepted
    )


@pytest.mark.parametrize(("sigma", "var"), [(0.05, 0.05**2), (None, 0.005**2), (0.001, 0.005**2)])
def test_heading_is_fused_with_its_sigma_floored(sigma, var):
    """Position and heading uncorrelated at the start: theta gets the scalar update, gain P_tt / (P_tt + var)."""
    est = EkfEstimator((0.0, 0.0, 0.1), LIMITS, CFG)
    est.correct((0.0, 0.0), np.eye(2) * 0.01, 0.0, sigma)
    p = CFG.init_sigma_theta_rad**2
    assert est.state[2] == pytest.approx(0.1 - p / (p + var) * 0.1, rel=1e-9)


def test_heading_is_fused_across_the_seam():
    # Prior pi - 0.01, heading -pi + 0.01 (0.02 rad further on), equal variances: the mean is pi itself.
    est = EkfEstimator((0.0, 0.0, math.pi - 0.01), LIMITS, EstimatorConfig(init_sigma_theta_rad=0.05))
    est.correct((0.0, 0.0), np.eye(2) * 0.01, -math.pi + 0.01, 0.05)
    assert abs(wrap_angle(est.state[2] - math.pi)) < 1e-9


def _converged_at_origin(cfg):
    ekf = EkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg)
    for _ in range(20):
        ekf.correct((0.0, 0.0), np.eye(2) * 0.05**2, None, None)
    return ekf


def test_reinitialisation_keeps_heading_and_speed_and_reports_the_gated_nis():
    cfg = EstimatorConfig(max_consecutive_rejections=2)
    ekf = _converged_at_origin(cfg)
    cov = np.array([[0.04, 0.01], [0.01, 0.09]])
    results = refuse_from_new_views(ekf, (8.0, -3.0), cov, 2)
    turn_on_the_spot(ekf)
    before = ekf.covariance
    results.append(ekf.correct((8.0, -3.0), cov, None, None))
    assert [r.accepted for r in results] == [False, False, True]
    expected = np.zeros((4, 4))
    expected[:2, :2], expected[2:, 2:] = cov, before[2:, 2:]
    np.testing.assert_array_equal(ekf.covariance, expected)
    # The NIS the gate refused it with (the turns in between grow P a little: not the first one exactly).
    assert results[2].nis == pytest.approx(results[0].nis, rel=0.01) and results[2].nis > results[2].gate
    assert results[2].gate == pytest.approx(stats.chi2.ppf(0.997, 2))
    for _ in range(5):  # the filter is tight again at (8, -3): a second drift, a second re-initialisation
        ekf.correct((8.0, -3.0), cov * 0.01, None, None)
    refuse_from_new_views(ekf, (-5.0, 4.0), cov, 3)
    assert ekf.reinitialisations == 2


def test_a_fresh_filter_counts_rejections_from_zero():
    ekf = EkfEstimator((0.0, 0.0, 0.0), LIMITS, EstimatorConfig(init_sigma_xy_m=0.05, max_consecutive_rejections=3))
    results = refuse_from_new_views(ekf, (8.0, -3.0), np.eye(2) * 0.01, 4)
    assert [r.accepted for r in results] == [False, False, False, True]


def test_a_spread_of_exactly_the_bound_does_not_reinitialise():
    # Innovations (10, 0) then (12, 0): variance 1 per axis, spread exactly reinit_spread_m = 1 ("below" is strict).
    ekf = _converged_at_origin(EstimatorConfig(max_consecutive_rejections=2, reinit_spread_m=1.0))
    for z in ((10.0, 0.0), (12.0, 0.0), (10.0, 0.0), (12.0, 0.0)):
        turn_on_the_spot(ekf)
        assert not ekf.correct(z, np.eye(2) * 0.01, None, None).accepted
    assert ekf.reinitialisations == 0 and ekf.rejected_in_a_row == 4  # every one counted, none agreed enough


def test_a_standing_rovers_repeated_view_counts_once_towards_a_reinitialisation():
    # Stopped, the rover sees one view frame after frame: fifty refusals of it agree only because they repeat one
    # error, and re-initialise nothing. From new views (turned 0.05 rad, or moved 0.05 m, each) they count.
    cfg = EstimatorConfig(max_consecutive_rejections=3)
    cov = np.eye(2) * 0.05**2
    standing = _converged_at_origin(cfg)
    for _ in range(50):
        assert not standing.correct((8.0, -3.0), cov, None, None).accepted
    assert standing.reinitialisations == 0 and standing.rejected_in_a_row == 1
    for rad, counts in ((0.049, False), (0.05, True)):  # the bound: a turn of exactly reinit_new_view_rad counts
        ekf = _converged_at_origin(cfg)
        ekf.correct((8.0, -3.0), cov, None, None)
        turn_on_the_spot(ekf, -rad)
        ekf.correct((8.0, -3.0), cov, None, None)
        assert ekf.rejected_in_a_row == (2 if counts else 1), rad
    # Moved: the estimate's position 0.05 m on (its heading unchanged) is a new view, 0.04 m is not.
    for dx, counts in ((0.04, False), (0.05, True)):
        ekf = _converged_at_origin(cfg)
        ekf.correct((8.0, -3.0), cov, None, None)
        ekf.filter.x[0] += dx
        ekf.correct((8.0, -3.0), cov, None, None)
        assert ekf.rejected_in_a_row == (2 if counts else 1), dx
    # And an accepted fix starts the run afresh: the view of the next refusal is the run's first, counted.
    ekf = _converged_at_origin(cfg)
    ekf.correct((8.0, -3.0), cov, None, None)
    assert ekf.correct((0.0, 0.0), cov, None, None).accepted
    ekf.correct((8.0, -3.0), cov, None, None)
    assert ekf.rejected_in_a_row == 1


# ---- ekf-landmarks


def test_landmark_frame_nis_is_the_mean_of_the_landmarks_with_the_floored_sigmas():
    cfg = EstimatorConfig(landmark_bearing_sigma_rad=0.03, landmark_range_sigma_floor_m=0.2)
    est = LandmarkEkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg)
    assert est.last_landmark_results == ()
    P = est.covariance
    lms = [LandmarkMeasurement((10.0, 2.0), 10.3, 0.21, 0.5), LandmarkMeasurement((-4.0, 9.0), 9.7, 1.98, 0.01)]
    res = est.correct((0.0, 0.0), np.eye(2), None, None, lms)
    # The first landmark meets the start state: S = H P0 H^T + diag(max(sigma, floor)^2, bearing sigma^2).
    x, first = np.zeros(4), lms[0]
    H = landmark_jacobian(x, first.position)
    S = H @ P @ H.T + np.diag([0.5**2, 0.03**2])
    y = range_bearing_residual(np.array([first.range_m, first.bearing_rad]), landmark_h(x, first.position))
    assert est.last_landmark_results[0].nis == pytest.approx(float(y @ np.linalg.solve(S, y)), rel=1e-9)
    assert len(est.last_landmark_results) == 2
    assert res.nis == pytest.approx(np.mean([r.nis for r in est.last_landmark_results]), rel=1e-12)
    assert res.gate == pytest.approx(stats.chi2.ppf(0.997, 2)) and res.accepted


def test_a_frame_without_landmarks_is_not_a_rejection():
    est = LandmarkEkfEstimator((0.0, 0.0, 0.0), LIMITS, EstimatorConfig(max_consecutive_rejections=0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no mean of an empty list on the way
        res = est.correct((5.0, 5.0), np.eye(2), None, None, [])
    assert not res.accepted and math.isnan(res.nis) and res.gate == pytest.approx(stats.chi2.ppf(0.997, 2))
    assert est.rejected_in_a_row == 0 and est.reinitialisations == 0
    # An accepted frame never re-initialises, even with no rejections allowed.
    lm = LandmarkMeasurement((10.0, 0.0), 10.0, 0.0, 0.1)
    assert est.correct((5.0, 5.0), np.eye(2), None, None, [lm]).accepted
    assert est.reinitialisations == 0


def test_landmark_filter_recovers_while_driving_when_every_landmark_disagrees():
    """The map is right but the filter has drifted 8 m: after the allowed rejections the fix re-initialises it."""
    cfg = EstimatorConfig(max_consecutive_rejections=4, init_sigma_xy_m=0.05)
    est = LandmarkEkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg)
    truth = np.array([8.0, -3.0, 0.0, 1.0])
    cov = np.eye(2) * 0.04
    accepted = []
    for _ in range(6):
        for _ in range(5):
            est.predict(1.0, 0.0, 0.1, 1.0)
            truth = truth + np.array([0.1, 0.0, 0.0, 0.0])
        meas = [LandmarkMeasurement(lm, *landmark_h(truth, lm), 0.05) for lm in ((40.0, 10.0), (30.0, -20.0))]
        accepted.append(est.correct(tuple(truth[:2]), cov, None, None, meas).accepted)
    assert accepted == [False, False, False, False, True, True]
    assert est.reinitialisations == 1
    assert np.hypot(*(est.state[:2] - truth[:2])) < 0.3


# ---- approach 1 with its covariance propagated (the integrity fail-safe's), and dead reckoning


def _finite_difference_jacobian(x: np.ndarray, u: list[float], dt: float) -> np.ndarray:
    F = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        F[:, j] = (step(x + e, u, LIMITS, dt) - step(x - e, u, LIMITS, dt)) / 2e-6
    return F


def test_approach_1_propagates_its_covariance_through_the_motion_model_when_asked():
    est = make_estimator("lanbloc", (1.0, -2.0, 0.3), LIMITS, CFG, propagate_covariance=True)
    plain = make_estimator("lanbloc", (1.0, -2.0, 0.3), LIMITS, CFG)
    np.testing.assert_allclose(est.covariance, np.diag([0.49, 0.49, 0.0081, 0.04]), rtol=1e-12)
    # Between fixes: P <- F P F^T + Q(dt), F the motion model's Jacobian at the estimate before the step.
    for v, dtheta, dt in ((1.2, 0.03, 0.1), (1.4, -0.05, 0.25), (0.3, 0.08, 0.1)):
        x, P = est.state, est.covariance
        F = _finite_difference_jacobian(x, [v, dtheta], dt)
        est.predict(v, dtheta, dt, None)
        plain.predict(v, dtheta, dt, None)
        np.testing.assert_allclose(est.covariance, F @ P @ F.T + CFG.noise().Q(dt), rtol=1e-7, atol=1e-10)
        np.testing.assert_array_equal(est.covariance, est.covariance.T)
        np.testing.assert_array_equal(est.state, plain.state)  # the trajectory is the same either way
    assert abs(est.covariance[2, 0]) > 1e-4 and abs(est.covariance[3, 0]) > 1e-4  # correlated by now
    # The encoder's speed replaces v: its row and column are its own variance only.
    x, P = est.state, est.covariance
    F = _finite_difference_jacobian(x, [1.0, 0.02], 0.1)
    est.predict(1.0, 0.02, 0.1, 0.8)
    want = F @ P @ F.T + CFG.noise().Q(0.1)
    want[3, :] = want[:, 3] = 0.0
    want[3, 3] = CFG.odometry_speed_sigma**2
    np.testing.assert_allclose(est.covariance, want, rtol=1e-7, atol=1e-10)
    assert est.state[3] == 0.8


def _propagated(config: EstimatorConfig = CFG):
    est = FixEstimator((0.0, 0.0, 0.2), LIMITS, config, propagate_covariance=True)
    for k in range(6):  # turning, without the encoder: position, heading and speed become correlated
        est.predict(1.5, 0.05 * (-1) ** k + 0.02, 0.1, None)
    return est


@pytest.mark.parametrize(("sigma", "var"), [(0.05, 0.05**2), (None, 0.005**2), (0.001, 0.005**2)])
def test_a_fix_with_a_heading_replaces_the_position_and_heading_rows_of_the_covariance(sigma, var):
    est = _propagated()
    before = est.covariance
    cov = np.array([[0.3, 0.1], [0.1, 0.2]])
    est.correct((4.0, 5.0), cov, 1.0, sigma)
    want = np.zeros((4, 4))
    want[:2, :2] = cov
    want[2, 2] = var  # the heading's sigma, floored at heading_sigma_floor_rad (0.005)
    want[3, 3] = before[3, 3]
    np.testing.assert_array_equal(est.covariance, want)


def test_a_fix_without_a_fused_heading_keeps_the_heading_rows_of_the_covariance():
    cov = np.array([[0.3, 0.1], [0.1, 0.2]])
    for est, heading in ((_propagated(), None), (_propagated(EstimatorConfig(fuse_heading=False)), 1.0)):
        before = est.covariance
        assert before[2, 2] > 2 * 0.01**2  # not what the heading's sigma would give
        est.correct((4.0, 5.0), cov, heading, 0.01)
        want = before.copy()
        want[:2, :] = want[:, :2] = 0.0
        want[:2, :2] = cov
        np.testing.assert_array_equal(est.covariance, want)


def test_dead_reckoning_predicts_as_approach_1_and_ignores_every_fix():
    est = make_estimator("dead-reckoning", (1.0, -2.0, 0.3), LIMITS, CFG)
    assert isinstance(est, DeadReckoningEstimator) and est.name == "dead-reckoning" and "dead-reckoning" in APPROACHES
    fix = make_estimator("lanbloc", (1.0, -2.0, 0.3), LIMITS, CFG)
    for k in range(5):
        for e in (est, fix):
            e.predict(1.2, 0.04, 0.1, 0.9 if k % 2 else None)
        np.testing.assert_array_equal(est.state, fix.state)
    state = est.state
    res = est.correct((40.0, 50.0), np.eye(2) * 0.01, 2.0, 0.01)
    assert res.accepted is True and math.isnan(res.nis) and res.gate == math.inf  # the safety stop must not fire
    np.testing.assert_array_equal(est.state, state)
    np.testing.assert_allclose(est.covariance, np.diag([0.49, 0.49, 0.0, 0.0]), rtol=1e-12)
    msg = r"^approach must be one of \('ekf', 'lanbloc', 'ekf-landmarks', 'dead-reckoning'\), got 'kalman'$"
    with pytest.raises(ValueError, match=msg):
        make_estimator("kalman", (0, 0, 0), LIMITS)
