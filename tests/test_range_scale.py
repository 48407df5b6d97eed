"""The range-scale monitor (secnav.estimation.range_scale) against independent references: measurements built
from the geometry with RangeBearing.from_body_origin (the pipeline's own camera-to-body step), central finite
differences, scipy's least_squares and normal quantile, and Monte Carlo for the reported sigma."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares
from scipy.special import chdtri
from scipy.stats import norm

from secnav.estimation.landmark_monitor import MonitoredLandmark
from secnav.estimation.range_scale import (
    RangeScaleConfig,
    RangeScaleMonitor,
    camera_measurements,
    predict,
    scale_fit,
)
from secnav.perception.stereo import RangeBearing

CAM = (0.12, 0.15)  # the default rig's left camera on the body
LANDMARKS = np.array([[30.0, 5.0], [25.0, -12.0], [40.0, 20.0], [35.0, -3.0], [22.0, 14.0]])
POSE = (2.0, 1.0, 0.1)


def _seen(pose, positions, k, sigma_rel=0.0, bearing_sigma=0.0, rng=None, cam=CAM):
    """What a rig whose every camera distance is k times the truth reports, from the reference point: the camera
    distance and bearing from the geometry, then the pipeline's own body-origin step."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    cam_w = np.array([x + c * cam[0] - s * cam[1], y + s * cam[0] + c * cam[1]])
    out = []
    for i, (lx, ly) in enumerate(positions):
        d = math.hypot(lx - cam_w[0], ly - cam_w[1])
        b = math.remainder(math.atan2(ly - cam_w[1], lx - cam_w[0]) - th, 2 * math.pi)
        if rng is not None:
            d *= 1.0 + sigma_rel * rng.standard_normal()
            b += bearing_sigma * rng.standard_normal()
        rb = RangeBearing(k * d, b, k * d, 100, max(sigma_rel * k * d, 1e-3)).from_body_origin(cam)
        out.append(MonitoredLandmark(f"L{i}", (float(lx), float(ly)), rb.range_m, rb.bearing_rad, rb.sigma_m))
    return out


def test_noiseless_measurements_give_the_pose_and_the_scale_back():
    for k in (0.9, 1.0, 1.05, 1 / 1.1):
        fit = scale_fit(_seen(POSE, LANDMARKS, k), (POSE[0] + 0.7, POSE[1] - 0.5, POSE[2] + 0.02), CAM)
        assert fit is not None
        assert fit.log_scale == pytest.approx(math.log(k), abs=1e-9)
        np.testing.assert_allclose(fit.pose, POSE, atol=1e-7)
        assert fit.chi2 == pytest.approx(0.0, abs=1e-9) and fit.dof == 2 * len(LANDMARKS) - 4


def test_three_landmarks_suffice_and_two_do_not():
    fit = scale_fit(_seen(POSE, LANDMARKS[:3], 0.95), POSE, CAM)
    assert fit is not None and fit.log_scale == pytest.approx(math.log(0.95), abs=1e-9) and fit.dof == 2
    assert scale_fit(_seen(POSE, LANDMARKS[:2], 0.95), POSE, CAM) is None


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-5, 5),
    y=st.floats(-5, 5),
    th=st.floats(-math.pi, math.pi),
    lam=st.floats(-0.2, 0.2),
    cx=st.floats(-0.3, 0.3),
    cy=st.floats(-0.3, 0.3),
)
def test_the_jacobian_matches_central_differences(x, y, th, lam, cx, cy):
    q = np.array([x, y, th, lam])
    _, _, J = predict(q, LANDMARKS, (cx, cy))
    h = 1e-6
    num = np.zeros_like(J)
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        rp, bp, _ = predict(q + e, LANDMARKS, (cx, cy))
        rm, bm, _ = predict(q - e, LANDMARKS, (cx, cy))
        num[:, j] = np.concatenate([(rp - rm), np.arctan2(np.sin(bp - bm), np.cos(bp - bm))]) / (2 * h)
    np.testing.assert_allclose(J, num, rtol=1e-6, atol=1e-7)


def test_the_noisy_fit_is_scipys_least_squares_on_the_same_model():
    rng = np.random.default_rng(4)
    seen = _seen(POSE, LANDMARKS, 0.97, sigma_rel=0.01, bearing_sigma=0.004, rng=rng)
    config = RangeScaleConfig()
    fit = scale_fit(seen, POSE, CAM, config)
    z_rho, z_beta = camera_measurements(seen, CAM)
    s_rho = config.sigma_scale * np.maximum([m.sigma_m for m in seen], config.range_sigma_floor_m)
    ranges = np.array([m.range_m for m in seen])
    s_beta = config.sigma_scale * np.where(ranges >= 20.0, 0.005, 0.021)

    def residual(q):
        x, y, th, lam = q
        c, s = math.cos(th), math.sin(th)
        cam = np.array([x + c * CAM[0] - s * CAM[1], y + s * CAM[0] + c * CAM[1]])
        d = LANDMARKS - cam
        rho = math.exp(lam) * np.hypot(d[:, 0], d[:, 1])
        beta = np.arctan2(d[:, 1], d[:, 0]) - th
        db = np.arctan2(np.sin(z_beta - beta), np.cos(z_beta - beta))
        return np.concatenate([(z_rho - rho) / s_rho, db / s_beta])

    ref = least_squares(residual, [*POSE, 0.0], xtol=1e-14, ftol=1e-14, gtol=1e-14)
    np.testing.assert_allclose([*fit.pose, fit.log_scale], ref.x, atol=1e-7)
    assert fit.chi2 == pytest.approx(float(ref.fun @ ref.fun), rel=1e-6)


def test_the_reported_sigma_is_the_spread_of_the_estimate():
    # With noise as the fit models it (sigma_scale 1, sigmas as reported), the scatter of ln k over many frames
    # is the reported sigma.
    config = RangeScaleConfig(sigma_scale=1.0, bearing_sigma_rad=0.004, far_bearing_sigma_rad=0.004)
    rng = np.random.default_rng(7)
    est, sig = [], []
    for _ in range(400):
        seen = _seen(POSE, LANDMARKS, 1.0, sigma_rel=0.01, bearing_sigma=0.004, rng=rng)
        fit = scale_fit(seen, POSE, CAM, config)
        est.append(fit.log_scale)
        sig.append(fit.log_scale_sigma)
    assert float(np.std(est)) == pytest.approx(float(np.mean(sig)), rel=0.12)
    assert abs(float(np.mean(est))) < 4 * float(np.mean(sig)) / math.sqrt(400)


def test_z_is_the_two_sided_normal_quantile():
    for p in (1e-3, 1e-7):
        assert RangeScaleConfig(probability=p).z == pytest.approx(norm.isf(p / 2), rel=1e-12)


def _feed(monitor, k, frames, rng=None, t0=0.0):
    out = []
    for i in range(frames):
        d = monitor.update(t0 + 0.2 * i, POSE, _seen(POSE, LANDMARKS[:4], k, 0.008, 0.003, rng))
        if d is not None:
            out.append(d)
    return out


def test_a_clean_rig_is_never_declared_and_a_wrong_one_is_at_once():
    rng = np.random.default_rng(0)
    clean = RangeScaleMonitor(CAM)
    assert _feed(clean, 1.0, 300, rng) == [] and clean.scale == 1.0 and clean.frames_used == 300
    wrong = RangeScaleMonitor(CAM)
    (d,) = _feed(wrong, 1 / 1.05, 50, rng)
    assert d.frames == RangeScaleConfig().min_frames and d.t == pytest.approx(0.2 * (d.frames - 1))
    assert d.scale == pytest.approx(1 / 1.05, rel=0.01)
    assert wrong.scale == pytest.approx(1 / 1.05, rel=0.003)  # the window keeps averaging after it


def test_a_scale_error_below_min_error_is_not_acted_on():
    c = RangeScaleConfig()
    below, above = RangeScaleMonitor(CAM, c), RangeScaleMonitor(CAM, c)
    assert _feed(below, math.exp(0.9 * c.min_error), 60) == []
    k = math.exp(-1.1 * c.min_error)
    (d,) = _feed(above, k, 60)
    # Noiseless frames, all alike: the standard error is one frame's sigma over sqrt(m), and the test fires at
    # the first m >= min_frames where 1.1 min_error >= z sigma / sqrt(m).
    # The rule holds for the fit with every landmark and for each fit without one: the widest sigma decides.
    seen = _seen(POSE, LANDMARKS[:4], k, 0.008, 0.003)
    subsets = [seen] + [seen[:j] + seen[j + 1 :] for j in range(4)]
    sigma = max(scale_fit(sub, POSE, CAM, c).log_scale_sigma for sub in subsets)
    first = next(m for m in range(c.min_frames, 60) if 1.1 * c.min_error >= c.z * sigma / math.sqrt(m))
    assert d.frames == first and math.log(d.scale) == pytest.approx(-1.1 * c.min_error, abs=1e-9)


def test_the_test_waits_for_the_standard_error():
    # Frames that scatter widely (10 % range noise) are not enough at min_frames for a 3 % error: z SE is larger.
    c = RangeScaleConfig()
    rng = np.random.default_rng(1)
    m = RangeScaleMonitor(CAM, c)
    for i in range(c.min_frames):
        m.update(0.2 * i, POSE, _seen(POSE, LANDMARKS[:4], 0.97, 0.10, 0.003, rng))
    lam, se, n = m.estimate()
    assert n == c.min_frames and abs(lam) < c.z * se and m.declared is None


def test_a_landmark_moved_in_a_frame_makes_the_frame_say_nothing():
    m = RangeScaleMonitor(CAM)
    seen = _seen(POSE, LANDMARKS[:4], 1.0)
    moved = [
        MonitoredLandmark(s.id, (s.position[0] + 5.0, s.position[1]), s.range_m, s.bearing_rad, s.sigma_m)
        if s.id == "L1"
        else s
        for s in seen
    ]
    for i in range(20):
        assert m.update(0.2 * i, POSE, moved) is None
    assert m.frames_rejected == 20 and m.frames_used == 0 and m.estimate()[2] == 0


def test_a_landmark_moved_that_the_fit_absorbs_as_a_scale_is_not_declared():
    # L2 mapped 2 m east and 2 m north of where it stands: the fit with all four landmarks is consistent (its chi2
    # passes) and puts a scale error of ~5 % on the rig; the fit without L2 finds none, so nothing is declared.
    c = RangeScaleConfig()
    seen = _seen(POSE, LANDMARKS[:4], 1.0, 0.008, 0.003)
    moved = [
        MonitoredLandmark(s.id, (s.position[0] + 2.0, s.position[1] + 2.0), s.range_m, s.bearing_rad, s.sigma_m)
        if s.id == "L2"
        else s
        for s in seen
    ]
    fit = scale_fit(moved, POSE, CAM, c)
    assert fit.chi2 < chdtri(fit.dof, 1 - c.agree_probability) and abs(fit.log_scale) > 2 * c.min_error
    m = RangeScaleMonitor(CAM, c)
    for i in range(50):
        assert m.update(0.2 * i, POSE, moved) is None
    assert m.frames_used == 50 and abs(m.estimate()[0]) > 2 * c.min_error
    assert m.estimate("L2")[0] == pytest.approx(0.0, abs=1e-9) and m.declared is None


def test_correct_gives_the_true_range_and_bearing_from_the_reference_point():
    k = 1 / 1.1
    m = RangeScaleMonitor(CAM)
    _feed(m, k, 30)
    assert m.scale == pytest.approx(k, abs=1e-9)
    for truth, seen in zip(_seen(POSE, LANDMARKS, 1.0), _seen(POSE, LANDMARKS, k), strict=True):
        r, b = m.correct(seen.range_m, seen.bearing_rad)
        assert r == pytest.approx(truth.range_m, abs=1e-6) and b == pytest.approx(truth.bearing_rad, abs=1e-9)
    assert RangeScaleMonitor(CAM).correct(12.5, 0.3) == (12.5, 0.3)  # nothing declared: as measured


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"min_landmarks": 2}, "min_landmarks must be >= 3"),
        ({"min_frames": 1}, "2 <= min_frames <= window"),
        ({"min_frames": 30, "window": 25}, "2 <= min_frames <= window"),
        ({"probability": 1.0}, r"probability must be in \(0, 1\)"),
        ({"agree_probability": 0.0}, r"agree_probability must be in \(0, 1\)"),
        ({"min_error": 0.0}, "min_error must be > 0"),
        ({"sigma_scale": -1.0}, "sigma_scale must be > 0"),
    ],
)
def test_bad_settings_name_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RangeScaleConfig(**kwargs)
