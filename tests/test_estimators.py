"""The two approaches' estimators: EKF fusion and re-initialisation, and approach 1's fix replacement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from secnav.estimation.estimators import EkfEstimator, EstimatorConfig, FixEstimator, make_estimator
from secnav.estimation.motion import MotionLimits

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


def test_ekf_reinitialises_after_consecutive_rejected_fixes():
    cfg = EstimatorConfig(max_consecutive_rejections=3)
    ekf = EkfEstimator((0.0, 0.0, 0.0), LIMITS, cfg)
    cov = np.eye(2) * 0.05**2
    for _ in range(20):  # converge tightly at the origin
        ekf.correct((0.0, 0.0), cov, None, None)
    far = (8.0, -3.0)  # the rover was really somewhere else (a slip the model did not know)
    results = [ekf.correct(far, cov, None, None) for _ in range(4)]
    assert [r.accepted for r in results] == [False, False, False, True]
    assert ekf.reinitialisations == 1
    assert ekf.state[:2] == pytest.approx(far)
    assert ekf.covariance[:2, :2] == pytest.approx(cov)
    assert math.isclose(ekf.covariance[0, 2], 0.0) and ekf.rejected_in_a_row == 0
    # And it tracks from there: the next consistent fix is accepted by the gate.
    assert ekf.correct((8.05, -3.0), cov, None, None).accepted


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
