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


# --------------------------------------------------------------------------------------------- mutation-found gaps
# (docs/mutation.md) The settings' bounds and whole messages, the fit's sigmas against the documented rule and
# finite differences, its heading and bearing wraps, one Gauss-Newton step against one computed here, the window's
# statistics and the declaration rule by hand.


def _model_residual(q, landmarks, cam, config):
    """The weighted residual of the module docstring's model, written from it: the camera-frame point, its
    distance times e^λ and bearing, against the camera distance and bearing of each reported range and bearing;
    sigmas by the documented rule (the range's floored, the bearing's by range, both times sigma_scale)."""
    x, y, th, lam = q
    c, s = math.cos(th), math.sin(th)
    res_r, res_b = [], []
    for lm in landmarks:
        dx, dy = lm.position[0] - x, lm.position[1] - y
        qx, qy = c * dx + s * dy - cam[0], -s * dx + c * dy - cam[1]
        mx, my = lm.range_m * math.cos(lm.bearing_rad) - cam[0], lm.range_m * math.sin(lm.bearing_rad) - cam[1]
        s_r = config.sigma_scale * max(lm.sigma_m, config.range_sigma_floor_m)
        near = lm.range_m < config.far_range_m
        s_b = config.sigma_scale * (config.bearing_sigma_rad if near else config.far_bearing_sigma_rad)
        res_r.append((math.hypot(mx, my) - math.exp(lam) * math.hypot(qx, qy)) / s_r)
        res_b.append(math.remainder(math.atan2(my, mx) - math.atan2(qy, qx), 2 * math.pi) / s_b)
    return np.array(res_r + res_b)


def _fd_jacobian(q, landmarks, cam, config, h=1e-6):
    q = np.asarray(q, dtype=float)
    J = np.zeros((2 * len(landmarks), 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        J[:, j] = (_model_residual(q + e, landmarks, cam, config) - _model_residual(q - e, landmarks, cam, config)) / (
            2 * h
        )
    return J


def _at(range_m, bearing, sigma, name):
    """A landmark seen from the pose (0, 0, 0) at exactly this reference-point range and bearing."""
    return MonitoredLandmark(name, (range_m * math.cos(bearing), range_m * math.sin(bearing)), range_m, bearing, sigma)


def test_settings_at_their_bounds_are_accepted_and_every_message_is_whole():
    RangeScaleConfig(min_landmarks=3, window=2, min_frames=2)
    RangeScaleConfig(window=7, min_frames=7, probability=1e-300, agree_probability=1 - 1e-16)
    tiny = dict.fromkeys(
        ("min_error", "sigma_scale", "bearing_sigma_rad", "far_bearing_sigma_rad", "range_sigma_floor_m"), 1e-300
    )
    RangeScaleConfig(**tiny)
    cases = [
        ({"min_landmarks": 2}, r"RangeScaleConfig\.min_landmarks must be >= 3 \(2n - 4 >= 2\), got 2"),
        ({"min_frames": 1}, r"RangeScaleConfig: need 2 <= min_frames <= window, got 1, 25"),
        ({"min_frames": 26}, r"RangeScaleConfig: need 2 <= min_frames <= window, got 26, 25"),
        ({"window": 0, "min_frames": 2}, r"RangeScaleConfig: need 2 <= min_frames <= window, got 2, 0"),
        ({"probability": 0.0}, r"RangeScaleConfig\.probability must be in \(0, 1\), got 0\.0"),
        ({"probability": 1.0}, r"RangeScaleConfig\.probability must be in \(0, 1\), got 1\.0"),
        ({"agree_probability": 1.0}, r"RangeScaleConfig\.agree_probability must be in \(0, 1\), got 1\.0"),
    ]
    for name in tiny:
        cases += [({name: 0.0}, rf"RangeScaleConfig\.{name} must be > 0, got 0\.0")]
        cases += [({name: -2.5}, rf"RangeScaleConfig\.{name} must be > 0, got -2\.5")]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=rf"^{message}$"):
            RangeScaleConfig(**kwargs)


def test_the_fits_sigma_and_chi2_follow_the_documented_sigmas():
    # Landmarks exactly at far_range_m (the far bearing sigma), just inside it, beyond it and near, with reported
    # range sigmas below the floor and above it; a rig at k = 0.9. The fit's sigma of ln k is the information
    # matrix's of the documented model (its Jacobian by central differences), its chi2 that model's.
    cam = (0.12, 0.15)
    truth = [
        _at(20.0, 0.3, 0.01, "A"),
        _at(19.999, -0.4, 0.2, "B"),
        _at(35.0, 0.1, 0.5, "C"),
        _at(8.0, -0.9, 0.02, "D"),
        _at(12.0, 1.1, 0.3, "E"),
    ]
    for config in (RangeScaleConfig(), RangeScaleConfig(sigma_scale=0.7, range_sigma_floor_m=0.1, far_range_m=15.0)):
        fit = scale_fit(truth, (0.3, -0.2, 0.05), cam, config)
        q = [*fit.pose, fit.log_scale]
        np.testing.assert_allclose(q, [0.0, 0.0, 0.0, 0.0], atol=1e-9)
        J = _fd_jacobian(q, truth, cam, config)
        sigma = math.sqrt(np.linalg.inv(J.T @ J)[3, 3])
        assert fit.log_scale_sigma == pytest.approx(sigma, rel=1e-6)
    # With a scale error and noise: the chi2 at the fit's optimum is the model's there.
    rng = np.random.default_rng(3)
    seen = _seen(POSE, LANDMARKS, 0.9, 0.01, 0.004, rng)
    for config in (RangeScaleConfig(), RangeScaleConfig(far_range_m=31.0, bearing_sigma_rad=0.01)):
        fit = scale_fit(seen, POSE, CAM, config)
        q = [*fit.pose, fit.log_scale]
        r = _model_residual(q, seen, CAM, config)
        assert fit.chi2 == pytest.approx(float(r @ r), rel=1e-9)
        J = _fd_jacobian(q, seen, CAM, config)
        assert np.abs(J.T @ r).max() < 1e-6 * np.abs(J).max()  # the optimum: the gradient vanishes
        assert fit.log_scale_sigma == pytest.approx(math.sqrt(np.linalg.inv(J.T @ J)[3, 3]), rel=1e-6)


def _gauss_newton_step(q, landmarks, config):
    """q + (JᵀJ)⁻¹ Jᵀ r, J the prediction's Jacobian (the residual is measurement minus prediction)."""
    J = -_fd_jacobian(q, landmarks, CAM, config)
    r = _model_residual(q, landmarks, CAM, config)
    return q + np.linalg.solve(J.T @ J, J.T @ r)


def test_one_gauss_newton_step_is_the_documented_one():
    # iterations=0: one step from the start pose and ln k = 0, J from central differences of the model.
    config = RangeScaleConfig()
    seen = _seen(POSE, LANDMARKS, 0.93)
    start = (POSE[0] + 1.5, POSE[1] - 1.0, POSE[2] + 0.05)
    q0 = np.array([*start, 0.0])
    q1 = _gauss_newton_step(q0, seen, config)
    fit = scale_fit(seen, start, CAM, config, iterations=0)
    np.testing.assert_allclose([*fit.pose, fit.log_scale], q1, rtol=0, atol=1e-7)
    assert abs(fit.log_scale - math.log(0.93)) > 1e-4  # one step is not yet the answer
    fit = scale_fit(seen, start, CAM, config, iterations=1)
    np.testing.assert_allclose([*fit.pose, fit.log_scale], _gauss_newton_step(q1, seen, config), rtol=0, atol=1e-7)
    # The default converges: to the truth, exactly.
    fit = scale_fit(seen, start, CAM, config)
    assert fit.log_scale == pytest.approx(math.log(0.93), abs=1e-12)


def test_the_fitted_heading_is_wrapped_and_a_bearing_across_pi_is_one_residual():
    # A start heading a turn away converges a turn away: the fit reports it in (-pi, pi].
    for th in (-3.0, 0.4, 3.0):
        pose = (1.0, -2.0, th)
        seen = _seen(pose, LANDMARKS + np.array([[1.0, -2.0]]), 0.95)
        for turn in (-2 * math.pi, 2 * math.pi):
            fit = scale_fit(seen, (pose[0] + 0.3, pose[1], th + turn + 0.01), CAM)
            assert fit.pose[2] == pytest.approx(th, abs=1e-9) and -math.pi < fit.pose[2] <= math.pi
            assert fit.log_scale == pytest.approx(math.log(0.95), abs=1e-9)
    # A landmark right behind the camera (bearing pi - 0.001): a start heading 0.02 off in either direction puts
    # its predicted bearing on the other side of +-pi from the measured one; the residual is the small angle.
    pose = (0.0, 0.0, 0.1)
    c, s = math.cos(0.1), math.sin(0.1)
    cam_w = np.array([c * CAM[0] - s * CAM[1], s * CAM[0] + c * CAM[1]])
    behind = cam_w + 10.0 * np.array([math.cos(0.1 + math.pi - 0.001), math.sin(0.1 + math.pi - 0.001)])
    positions = np.vstack([LANDMARKS[:3], behind])
    seen = _seen(pose, positions, 1.04)
    for off in (-0.02, 0.02):
        fit = scale_fit(seen, (0.0, 0.0, 0.1 + off), CAM)
        np.testing.assert_allclose(fit.pose, pose, atol=1e-9)
        assert fit.log_scale == pytest.approx(math.log(1.04), abs=1e-9) and fit.chi2 < 1e-12


def test_predict_at_a_landmark_near_and_on_the_camera():
    q = np.array([1.0, 2.0, 0.3, 0.05])
    c, s = math.cos(0.3), math.sin(0.3)
    cam_w = np.array([1.0 + c * CAM[0] - s * CAM[1], 2.0 + s * CAM[0] + c * CAM[1]])
    near = cam_w + 0.5 * np.array([math.cos(0.3 + 0.2), math.sin(0.3 + 0.2)])  # 0.5 m away, 0.2 rad left
    rho, beta, J = predict(q, np.vstack([near, cam_w]), CAM)
    assert rho[0] == pytest.approx(math.exp(0.05) * 0.5, rel=1e-12) and beta[0] == pytest.approx(0.2, abs=1e-12)
    # On the camera: the distance floored at 1e-9 m (times k), no NaN anywhere.
    assert rho[1] == pytest.approx(math.exp(0.05) * 1e-9, rel=1e-6) and np.isfinite(J).all()


def test_a_frame_with_too_few_landmarks_is_not_counted():
    m = RangeScaleMonitor(CAM, RangeScaleConfig(min_landmarks=4))
    assert scale_fit(_seen(POSE, LANDMARKS[:3], 0.9), POSE, CAM, m.config) is None
    assert scale_fit(_seen(POSE, LANDMARKS[:4], 0.9), POSE, CAM, m.config) is not None
    for i in range(10):
        assert m.update(0.2 * i, POSE, _seen(POSE, LANDMARKS[:3], 0.9)) is None
    assert (m.frames_used, m.frames_rejected, m.estimate()[2]) == (0, 0, 0)
    lam, se, n = m.estimate()
    assert math.isnan(lam) and math.isnan(se) and n == 0


def test_three_landmark_frames_have_their_two_landmark_fits_and_a_state_with_its_speed_starts_them():
    # Without one of three landmarks the fit is exact (4 measurements, 4 unknowns): each counts. The prior state
    # the navigator passes has a fourth entry, the speed, which the fit does not use.
    k = 1 / 1.08
    m = RangeScaleMonitor(CAM)
    for i in range(8):
        m.update(0.2 * i, (*POSE, 1.3), _seen(POSE, LANDMARKS[:3], k))
    assert m.frames_used == 8
    for without in (None, "L0", "L1", "L2", "L9"):  # L9 is in no frame: every frame's all-landmark fit
        lam, _, n = m.estimate(without)
        assert n == 8 and lam == pytest.approx(math.log(k), abs=1e-9)
    assert m.declared is not None and m.declared.frames == RangeScaleConfig().min_frames


def _frames(monitor, rows):
    from secnav.estimation.range_scale import _Frame

    for ids, fits in rows:
        monitor._frames.append(_Frame(frozenset(ids), fits))


def test_the_window_statistics_by_hand():
    m = RangeScaleMonitor(CAM)
    # Three frames, the information-weighted mean (weights 1e4, 2500, 1e4) and the modelled SE 22500^-1/2
    # (their weighted scatter, 1/22500 * 3/2 over sqrt(3)... smaller).
    _frames(
        m,
        [
            ({"A", "B"}, {None: (0.01, 0.01), "A": (0.11, 0.01)}),
            ({"A", "B"}, {None: (0.03, 0.02), "A": (0.13, 0.02)}),
            ({"A", "B"}, {None: (0.02, 0.01)}),  # the fit without A was singular: left out of A's estimate
        ],
    )
    lam, se, n = m.estimate()
    assert n == 3 and lam == pytest.approx(375.0 / 22500.0, rel=1e-12) and se == pytest.approx(1 / 150.0, rel=1e-12)
    lam, se, n = m.estimate("A")
    assert n == 2 and lam == pytest.approx((1e4 * 0.11 + 2500 * 0.13) / 12500, rel=1e-12)
    assert se == pytest.approx(12500**-0.5, rel=1e-12)
    assert m.estimate("C") == m.estimate()  # C is in no frame: the all-landmark fits
    lam, se, n = m.estimate("B")  # every frame has B and none a fit without it: none counts
    assert n == 0 and math.isnan(lam) and math.isnan(se)
    # Two frames far apart: the scatter (weighted variance 0.0025, times m/(m-1) = 2, over m = 2) wins over the
    # modelled 2e4^-1/2.
    m = RangeScaleMonitor(CAM)
    _frames(m, [({"A"}, {None: (0.0, 0.01)}), ({"A"}, {None: (0.1, 0.01)})])
    lam, se, n = m.estimate()
    assert n == 2 and lam == pytest.approx(0.05, rel=1e-12) and se == pytest.approx(0.05, rel=1e-12)
    # One frame: its own sigma.
    m = RangeScaleMonitor(CAM)
    _frames(m, [({"A"}, {None: (0.3, 0.04)})])
    assert m.estimate() == pytest.approx((0.3, 0.04, 1), rel=1e-12)


def test_the_declaration_rule_at_its_bounds():
    # ln k exactly min_error (both powers of two, so the weighted mean is exact), its SE far below it: declared
    # at exactly min_frames frames, not one before; just below min_error, never.
    c = RangeScaleConfig(min_error=2.0**-5, min_frames=4)
    for lam, fails in ((2.0**-5, True), (-(2.0**-5), True), (2.0**-5 * (1 - 2**-40), False)):
        m = RangeScaleMonitor(CAM, c)
        for i in range(1, 6):
            _frames(m, [({"A"}, {None: (lam, 2.0**-10), "A": (lam, 2.0**-10)})])
            assert m._fails(None) == (fails and i >= 4) == m._fails("A")
    # |ln k| above min_error but within z SE: not declared; the SE the declaration reports is the window's.
    m = RangeScaleMonitor(CAM, c)
    _frames(m, [({"A"}, {None: (0.1, 0.1 * 2 / c.z)})] * 4)  # SE = sigma / 2 = 0.1 / z
    assert m._fails(None)  # exactly z SE: declared (>=)
    m = RangeScaleMonitor(CAM, c)
    _frames(m, [({"A"}, {None: (0.1, 0.1 * 2 / c.z * (1 + 1e-9))})] * 4)
    assert not m._fails(None)


def test_the_declaration_reports_the_windows_scale_and_standard_error_and_the_largest_error_seen_before_it():
    c = RangeScaleConfig()
    k = math.exp(-1.1 * c.min_error)
    m = RangeScaleMonitor(CAM, c)
    seen = _seen(POSE, LANDMARKS[:4], k, 0.008, 0.003)  # the same frame each time: no scatter
    sigma = scale_fit(seen, POSE, CAM, c).log_scale_sigma
    largest = []
    for i in range(60):
        d = m.update(0.2 * i, POSE, seen)
        lam, _, n = m.estimate()
        if n < c.min_frames:
            assert m.max_abs_log_scale == 0.0
        if d is not None:
            break
        if n >= c.min_frames:
            largest.append(abs(lam))
            assert m.max_abs_log_scale == max(largest)
    assert d.frames == n and d.t == pytest.approx(0.2 * i) and d.scale == pytest.approx(math.exp(lam), rel=1e-12)
    assert d.log_scale_se == pytest.approx(sigma / math.sqrt(n), rel=1e-9)
    assert m.max_abs_log_scale == pytest.approx(1.1 * c.min_error, rel=1e-6)  # the frames before the declaration
    held = m.max_abs_log_scale
    for j in range(10):  # after the declaration: no new declaration, the largest error is no longer tracked
        assert m.update(20.0 + 0.2 * j, POSE, _seen(POSE, LANDMARKS[:4], 0.7, 0.008, 0.003)) is None
    assert m.max_abs_log_scale == held and m.declared is d
    assert m.scale == pytest.approx(math.exp(m.estimate()[0]), rel=1e-12) and m.scale < k  # the window moved on


def test_the_window_forgets_frames_older_than_its_length():
    c = RangeScaleConfig(window=6, min_frames=3)
    m = RangeScaleMonitor(CAM, c)
    for i in range(6):
        m.update(0.2 * i, POSE, _seen(POSE, LANDMARKS[:4], 0.9))
    for i in range(4):
        m.update(1.2 + 0.2 * i, POSE, _seen(POSE, LANDMARKS[:4], 0.8))
    # The last six frames: two at 0.9, four at 0.8, each weighted by its fit's information.
    w9, w8 = (scale_fit(_seen(POSE, LANDMARKS[:4], k), POSE, CAM, c).log_scale_sigma ** -2 for k in (0.9, 0.8))
    lam, _, n = m.estimate()
    assert n == 6 and lam == pytest.approx((2 * w9 * math.log(0.9) + 4 * w8 * math.log(0.8)) / (2 * w9 + 4 * w8))
    for i in range(2):
        m.update(2.0 + 0.2 * i, POSE, _seen(POSE, LANDMARKS[:4], 0.8))
    assert m.estimate()[0] == pytest.approx(math.log(0.8), abs=1e-9) and m.scale == pytest.approx(0.8, rel=1e-9)
    assert m.frames_used == 12 and m.declared.scale == pytest.approx(0.9, rel=1e-9)
