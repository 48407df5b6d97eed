"""The tightly coupled EKF (``ekf-landmarks``): the range-bearing model, its update against filterpy, the gate,
convergence, and the per-landmark entries of the model sensor."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter as FilterpyEKF
from scipy import stats

from secnav.estimation.ekf import ExtendedKalmanFilter
from secnav.estimation.estimators import EstimatorConfig, LandmarkEkfEstimator, make_estimator
from secnav.estimation.landmark_model import (
    LandmarkMeasurement,
    landmark_h,
    landmark_jacobian,
    range_bearing_residual,
)
from secnav.estimation.motion import MotionLimits, ProcessNoise, wrap_angle

LIMITS = MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.8)
NOISE = ProcessNoise(0.01, 0.01, 0.001, 0.3)
LANDMARKS = [(20.0, 5.0), (15.0, -12.0), (-8.0, 18.0), (30.0, 25.0)]


def _numeric_jacobian(x, lm, eps=1e-6):
    J = np.zeros((2, 4))
    for k in range(4):
        d = np.zeros(4)
        d[k] = eps
        J[:, k] = range_bearing_residual(landmark_h(x + d, lm), landmark_h(x - d, lm)) / (2 * eps)
    return J


@pytest.mark.parametrize(
    "x, lm",
    [
        ([0.0, 0.0, 0.0, 1.0], (10.0, 3.0)),
        ([5.0, -2.0, 2.5, 0.3], (-7.0, 4.0)),
        ([1.0, 1.0, -3.1, 0.0], (-20.0, 0.5)),  # bearing near the +-pi seam
        ([-3.0, 8.0, 1.2, 1.4], (-3.5, 8.2)),  # a near landmark: large bearing derivatives
    ],
)
def test_jacobian_matches_finite_differences(x, lm):
    x = np.asarray(x)
    np.testing.assert_allclose(landmark_jacobian(x, lm), _numeric_jacobian(x, lm), rtol=1e-6, atol=1e-8)


def test_h_is_range_and_bearing_from_the_heading():
    r, b = landmark_h([1.0, 2.0, math.pi / 2, 0.0], (1.0, 5.0))  # straight ahead, 3 m
    assert r == pytest.approx(3.0) and b == pytest.approx(0.0)
    r, b = landmark_h([0.0, 0.0, 0.0, 0.0], (0.0, -4.0))  # on the right
    assert r == pytest.approx(4.0) and b == pytest.approx(-math.pi / 2)
    with pytest.raises(ValueError, match="coincides"):
        landmark_h([2.0, 3.0, 0.0, 0.0], (2.0, 3.0))


def test_landmark_update_matches_filterpy():
    """Our update against filterpy's ExtendedKalmanFilter.update with the same HJacobian/Hx and a wrapping
    residual, over a sequence of landmarks including bearings across the seam."""
    rng = np.random.default_rng(4)
    x0 = np.array([2.0, -1.0, 3.05, 0.8])
    P0 = np.diag([0.5, 0.4, 0.05, 0.1])
    P0[0, 1] = P0[1, 0] = 0.1
    ours = ExtendedKalmanFilter(x0, P0, LIMITS, NOISE, gate_probability=None)
    ref = FilterpyEKF(dim_x=4, dim_z=2)
    ref.x, ref.P = x0.copy(), P0.copy()
    R = np.diag([0.3**2, 0.02**2])
    for lm in [(-30.0, -0.5), (-25.0, 6.0), (10.0, 12.0), (-40.0, -3.0)] * 3:
        z = landmark_h(ref.x, lm) + rng.normal(0.0, [0.3, 0.02])
        z[1] = wrap_angle(z[1])
        res = ours.update_landmark(lm, z[0], z[1], R)
        ref.update(z, landmark_jacobian, landmark_h, R=R, args=(lm,), hx_args=(lm,), residual=range_bearing_residual)
        ref.x[2] = wrap_angle(ref.x[2])
        assert res.accepted
        np.testing.assert_allclose(ours.x, ref.x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-9, atol=1e-12)


def test_gate_accepts_exactly_the_nis_below_the_chi_square_threshold():
    """Innovations scaled to NIS values on both sides of chi2.ppf(p, 2): accepted iff NIS <= the threshold."""
    p = 0.997
    gate = stats.chi2.ppf(p, 2)
    x0, P0, R = np.array([0.0, 0.0, 0.0, 0.0]), np.diag([0.2, 0.2, 0.01, 0.1]), np.diag([0.25, 0.0004])
    lm = (12.0, 4.0)
    probe = ExtendedKalmanFilter(x0, P0, LIMITS, NOISE, gate_probability=p)
    S = landmark_jacobian(x0, lm) @ P0 @ landmark_jacobian(x0, lm).T + R
    direction = np.array([1.0, 0.5])
    unit = direction / math.sqrt(direction @ np.linalg.solve(S, direction))  # NIS of unit = 1
    hx = landmark_h(x0, lm)
    for nis in [0.1, 5.0, gate * 0.999, gate * 1.001, 20.0, 100.0]:
        f = ExtendedKalmanFilter(x0, P0, LIMITS, NOISE, gate_probability=p)
        z = hx + unit * math.sqrt(nis)
        res = f.update_landmark(lm, z[0], z[1], R)
        assert res.nis == pytest.approx(nis, rel=1e-9) and res.gate == pytest.approx(gate)
        assert res.accepted == (nis < gate)
        if not res.accepted:
            np.testing.assert_array_equal(f.x, x0)
            np.testing.assert_array_equal(f.P, P0)
    assert probe.gate(2) == pytest.approx(gate)


def _measure(truth, rng, sigma_r=0.1, sigma_b=0.005):
    out = []
    for lm in LANDMARKS:
        r, b = landmark_h(truth, lm)
        out.append(LandmarkMeasurement(lm, r + rng.normal(0, sigma_r), wrap_angle(b + rng.normal(0, sigma_b)), sigma_r))
    return out


def test_stationary_rover_converges_from_a_wrong_start():
    """Start 1 m and 0.05 rad off; range-bearing updates bring position and heading to the truth."""
    rng = np.random.default_rng(7)
    truth = np.array([3.0, 2.0, 0.4, 0.0])
    est = LandmarkEkfEstimator((4.0, 1.5, 0.45), LIMITS, EstimatorConfig())
    for _ in range(100):
        est.predict(0.0, 0.0, 0.1, 0.0)
        est.correct((4.0, 1.5), np.eye(2), None, None, _measure(truth, rng))
    assert np.hypot(*(est.state[:2] - truth[:2])) < 0.05
    assert abs(wrap_angle(est.state[2] - truth[2])) < 0.005
    # The covariance has shrunk from the initial 0.5 m to what the landmarks give.
    assert math.sqrt(est.covariance[0, 0]) < 0.05


def test_straight_drive_tracks_the_truth_and_rejects_a_misidentified_landmark():
    rng = np.random.default_rng(8)
    est = make_estimator("ekf-landmarks", (0.0, 0.0, 0.0), LIMITS)
    truth = np.array([0.0, 0.0, 0.0, 0.0])
    errs = []
    for k in range(150):
        for _ in range(2):  # 0.2 s between frames at 1 m/s
            truth = np.array([truth[0] + 0.1, 0.0, 0.0, 1.0])
            est.predict(1.0, 0.0, 0.1, 1.0)
        meas = _measure(truth, rng)
        if k % 10 == 5:  # a landmark given the wrong map position: 8 m off
            bad = meas[0]
            meas[0] = dataclasses.replace(bad, position=(bad.position[0] + 8.0, bad.position[1]))
        res = est.correct(tuple(truth[:2]), np.eye(2) * 0.01, None, None, meas)
        assert res.accepted
        if k % 10 == 5:
            assert not est.last_landmark_results[0].accepted
            assert all(r.accepted for r in est.last_landmark_results[1:])
        errs.append(float(np.hypot(*(est.state[:2] - truth[:2]))))
    assert np.mean(errs[20:]) < 0.1


def test_a_landmark_given_as_a_column_or_a_row_is_the_same_landmark():
    # (docs/mutation.md) Any array of two numbers is a position.
    x = np.array([1.0, 2.0, 0.3, 0.0])
    for shape in ((2, 1), (1, 2)):
        lm = np.array([10.0, -3.0]).reshape(shape)
        np.testing.assert_array_equal(landmark_h(x, lm), landmark_h(x, (10.0, -3.0)))
        np.testing.assert_array_equal(landmark_jacobian(x, lm), landmark_jacobian(x, (10.0, -3.0)))
