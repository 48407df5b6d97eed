"""The per-landmark consistency monitor (secnav.estimation.landmark_monitor) on synthetic captures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from secnav.estimation.landmark_monitor import (
    LandmarkMonitor,
    MonitorConfig,
    MonitoredLandmark,
    landmark_innovation,
    landmark_nis,
    pose_from,
)

LANDMARKS = {f"L{i}": (40 * math.cos(a), 40 * math.sin(a)) for i, a in enumerate((0.2, 0.9, 1.7, -0.6, -1.3))}
P = np.diag([0.2**2, 0.2**2, 0.01**2, 0.05**2])
RATE_HZ = 5.0


def capture(rng, state, offsets=None, sigma_r=0.4, sigma_b=0.01):
    """Each landmark's range and bearing from a true pose drawn around ``state`` with covariance P (so the prior
    ``state`` is as wrong as P says), measured with noise; ``offsets`` moves landmarks (id -> (dx, dy))."""
    truth = rng.multivariate_normal(state, P)
    out = []
    for i, (lx, ly) in LANDMARKS.items():
        dx, dy = (offsets or {}).get(i, (0.0, 0.0))
        tx, ty = lx + dx - truth[0], ly + dy - truth[1]
        r = math.hypot(tx, ty) + rng.normal(0, sigma_r)
        b = math.atan2(ty, tx) - truth[2] + rng.normal(0, sigma_b)
        out.append(MonitoredLandmark(i, (lx, ly), r, b, sigma_r))
    return out


def config(**kw):
    # sigma_scale 1: the synthetic noise is exactly what is reported (the default 1.5 is for the fitted model).
    return MonitorConfig(sigma_scale=1.0, bearing_sigma_rad=0.01, far_bearing_sigma_rad=0.01, **kw)


def test_nis_is_chi2_2_for_consistent_measurements():
    rng = np.random.default_rng(0)
    state = np.array([0.0, 0.0, 0.1, 1.0])
    nis = [landmark_nis(state, P, m, config()) for _ in range(600) for m in capture(rng, state)]
    # Kolmogorov-Smirnov against chi2(2) (the per-capture draws of the pose correlate the five landmarks a little).
    assert stats.kstest(nis, stats.chi2(2).cdf).pvalue > 1e-3


def test_clean_noise_raises_no_alarm():
    rng = np.random.default_rng(1)
    mon = LandmarkMonitor(config())
    state = np.array([0.0, 0.0, 0.1, 1.0])
    for k in range(2000):  # 7 min at 5 Hz, five landmarks each capture
        assert mon.update(k / RATE_HZ, state, capture(rng, state)) == ()
    assert mon.excluded == frozenset()


@pytest.mark.parametrize("move", [(3.0, 0.0), (0.0, -3.0), (2.0, 2.0)])
def test_a_moved_landmark_is_declared_and_only_it(move):
    rng = np.random.default_rng(2)
    mon = LandmarkMonitor(config())
    state = np.array([0.0, 0.0, 0.1, 1.0])
    start = 50
    declared_at = None
    for k in range(start + 100):
        offsets = {"L2": move} if k >= start else None
        if mon.update(k / RATE_HZ, state, capture(rng, state, offsets)):
            declared_at = k
            break
    assert mon.excluded == frozenset({"L2"})
    assert declared_at is not None and (declared_at - start) / RATE_HZ <= 2.0  # within 2 s of the move


def test_a_creeping_landmark_is_declared_within_2_s_of_reaching_2_m():
    rng = np.random.default_rng(3)
    mon = LandmarkMonitor(config())
    state = np.array([0.0, 0.0, 0.1, 1.0])
    speed = 0.2  # m/s, radially away: the range grows
    direction = np.array(LANDMARKS["L1"]) / np.linalg.norm(LANDMARKS["L1"])
    for k in range(500):
        t = k / RATE_HZ
        off = tuple(direction * speed * t)
        if mon.update(t, state, capture(rng, state, {"L1": off})):
            break
    d = mon.declared["L1"]
    assert mon.excluded == frozenset({"L1"})
    assert d.t - 2.0 / speed <= 2.0  # detection delay from the moment the error reached 2 m


def test_when_all_disagree_the_estimate_is_off_and_no_landmark_is_declared():
    rng = np.random.default_rng(4)
    mon = LandmarkMonitor(config())
    prior = np.array([0.0, 0.0, 0.1, 1.0])
    for k in range(200):  # the rover is 4 m from where the prior says: every landmark's innovation is large
        ms = capture(rng, prior + np.array([4.0, 0.0, 0.0, 0.0]))
        assert mon.update(k / RATE_HZ, prior, ms) == ()


def test_raim_exclusions_count_as_evidence():
    rng = np.random.default_rng(5)
    mon = LandmarkMonitor(config())
    state = np.array([0.0, 0.0, 0.1, 1.0])
    for k in range(10):
        ms = [m for m in capture(rng, state) if m.id != "L4"]  # L4 excluded by the snapshot test every frame
        mon.update(k / RATE_HZ, state, ms, raim_excluded=("L4",))
    assert mon.excluded == frozenset({"L4"})
    assert mon.declared["L4"].frames == MonitorConfig().min_observations


def test_config_is_validated():
    with pytest.raises(ValueError, match="min_observations"):
        MonitorConfig(window=3, min_observations=4)
    with pytest.raises(ValueError, match="probability"):
        MonitorConfig(probability=0.0)


def _exact_capture(layout, pose, moved, offset, sigma_r=0.4):
    """Ranges and bearings without noise from ``pose`` (the map says ``layout``; ``moved`` is ``offset`` away)."""
    out = []
    for i, (lx, ly) in layout.items():
        dx, dy = offset if i == moved else (0.0, 0.0)
        tx, ty = lx + dx - pose[0], ly + dy - pose[1]
        out.append(MonitoredLandmark(i, (lx, ly), math.hypot(tx, ty), math.atan2(ty, tx) - pose[2], sigma_r))
    return out


def test_the_landmark_declared_is_the_one_whose_removal_leaves_a_consistent_fit():
    # Four landmarks in view, one already 2.5 m off when it comes into view (it crept while only three were, as on
    # pc3-p1 under spoof_ramp=0.5): the other landmarks' tests are inflated too, since it is among their references.
    # Without noise the fit without the moved one is exact, so whatever is declared must be the moved one. (Blaming
    # the frame's largest NIS has this property too; what separates the two rules needs noise and a real view:
    # tests/test_defences.py, test_a_ramped_spoof_seen_late_is_blamed_on_the_right_landmark.)
    rng = np.random.default_rng(7)
    pose = np.array([0.0, 0.0, 0.3, 1.0])
    declared = wrong = 0
    for _ in range(150):
        angles = rng.uniform(-0.9, 0.9, 4) + pose[2]  # inside a camera's field of view
        ranges = rng.uniform(15.0, 60.0, 4)
        layout = {
            f"L{k}": (r * math.cos(a), r * math.sin(a)) for k, (a, r) in enumerate(zip(angles, ranges, strict=True))
        }
        moved = f"L{int(rng.integers(4))}"
        d = rng.uniform(0, 2 * math.pi)
        mon = LandmarkMonitor(config())
        for k in range(12):
            out = mon.update(
                k / RATE_HZ, pose, _exact_capture(layout, pose, moved, (2.5 * math.cos(d), 2.5 * math.sin(d)))
            )
            if out:
                declared += 1
                wrong += int(out[0].id != moved)
                break
    assert declared >= 50  # not vacuous: most layouts see the move
    assert wrong == 0


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md): the NIS and the pose fit by hand, the windowed test at its bounds


def test_config_rejects_each_bad_field_naming_it():
    MonitorConfig(window=1, min_observations=1, min_agreeing=1)  # the bounds themselves are accepted
    for kw in ({"window": 0, "min_observations": 0}, {"min_observations": 0}, {"window": 3, "min_observations": 4}):
        with pytest.raises(ValueError, match=r"^MonitorConfig: need 1 <= min_observations <= window, got "):
            MonitorConfig(**kw)
    for name in ("probability", "agree_probability"):
        for bad in (0.0, 1.0):
            with pytest.raises(ValueError, match=rf"^MonitorConfig.{name} must be in \(0, 1\), got {bad}$"):
                MonitorConfig(**{name: bad})
    for name in ("sigma_scale", "bearing_sigma_rad", "far_bearing_sigma_rad", "range_sigma_floor_m", "raim_nis"):
        with pytest.raises(ValueError, match=rf"^MonitorConfig.{name} must be > 0, got 0.0$"):
            MonitorConfig(**{name: 0.0})
    with pytest.raises(ValueError, match=r"^MonitorConfig.min_agreeing must be >= 1, got 0$"):
        MonitorConfig(min_agreeing=0)


def _nis_by_hand(y_r, y_b, r_meas, p_diag, sigma_r, sigma_b, scale, floors=(0.05, 0.05, 0.005)):
    """NIS of a landmark 10 m ahead along +x from the pose (0, 0, 0): H = [[-1, 0, 0], [0, -1/10, -1]] in (x, y,
    theta), so with a diagonal prior S is diagonal: S_rr = P_xx + (s sigma_r)^2, S_bb = P_yy / 100 + P_tt +
    (s sigma_b)^2 (each prior variance floored)."""
    pxx, pyy, ptt = (max(p, f * f) for p, f in zip(p_diag, floors, strict=True))
    s_rr = pxx + (scale * sigma_r) ** 2
    s_bb = pyy / 100.0 + ptt + (scale * sigma_b) ** 2
    return y_r * y_r / s_rr + y_b * y_b / s_bb, math.hypot(y_r, y_b * r_meas)


@pytest.mark.parametrize("p_diag", [(0.0, 0.0, 0.0), (0.3**2, 0.2**2, 0.02**2)])
def test_nis_and_innovation_length_by_hand(p_diag):
    cfg = MonitorConfig(sigma_scale=1.5, bearing_sigma_rad=0.02, far_bearing_sigma_rad=0.004, far_range_m=10.6)
    state = (0.0, 0.0, 0.0, 1.0)
    P4 = np.diag([*p_diag, 0.7])
    near = MonitoredLandmark("a", (10.0, 0.0), 10.5, 0.03, 0.2)  # 10.5 m < far_range_m: the near bearing sigma
    want = _nis_by_hand(0.5, 0.03, 10.5, p_diag, 0.2, 0.02, 1.5)
    assert landmark_innovation(state, P4, near, cfg) == pytest.approx(want, rel=1e-12)
    assert landmark_nis(state, P4, near, cfg) == pytest.approx(want[0], rel=1e-12)
    far = MonitoredLandmark("a", (10.0, 0.0), 10.6, -0.03, 0.01)  # exactly far_range_m: far; sigma below the floor
    want = _nis_by_hand(0.6, -0.03, 10.6, p_diag, 0.05, 0.004, 1.5)
    assert landmark_innovation(state, P4, far, cfg) == pytest.approx(want, rel=1e-12)
    np.testing.assert_array_equal(P4, np.diag([*p_diag, 0.7]))  # the caller's covariance is not floored in place


def _truth_measurements(pose, positions, sigma=0.2, noise=None):
    out = []
    for k, (lx, ly) in enumerate(positions):
        dx, dy = lx - pose[0], ly - pose[1]
        r, b = math.hypot(dx, dy), math.atan2(dy, dx) - pose[2]
        if noise is not None:
            r, b = r + noise[k][0], b + noise[k][1]
        out.append(MonitoredLandmark(f"L{k}", (lx, ly), r, b, sigma))
    return out


def test_pose_from_recovers_the_pose_with_its_covariance_and_dof():
    cfg = config()
    pose = (3.0, -2.0, 0.4)
    positions = [(30.0, 5.0), (-10.0, 25.0), (5.0, -30.0), (20.0, 20.0)]
    fit = pose_from(_truth_measurements(pose, positions), (0.0, 0.0, 0.3, 1.7), cfg)
    assert fit is not None
    x, P4, chi2, dof = fit
    np.testing.assert_allclose(x, [*pose, 1.7], atol=1e-6)  # v is the start's
    assert chi2 == pytest.approx(0.0, abs=1e-8) and dof == 2 * 4 - 3

    # The covariance is (J^T J)^-1 of the normalised measurements, J here by central differences of their
    # definitions (sigma_r 0.2 m; the bearing sigma 0.01 rad of config()).
    def predicted(q):
        return np.concatenate(
            [
                [math.hypot(lx - q[0], ly - q[1]) / 0.2 for lx, ly in positions],
                [(math.atan2(ly - q[1], lx - q[0]) - q[2]) / 0.01 for lx, ly in positions],
            ]
        )

    J = np.empty((8, 3))
    for k in range(3):
        h = np.zeros(3)
        h[k] = 1e-6
        J[:, k] = (predicted(np.array(pose) + h) - predicted(np.array(pose) - h)) / 2e-6
    np.testing.assert_allclose(P4[:3, :3], np.linalg.inv(J.T @ J), rtol=1e-5)
    assert not np.any(P4[3]) and not np.any(P4[:, 3])
    # Noisy ranges: chi2 is the sum of the squared normalised residuals at the fitted pose.
    noise = [(0.3, 0.01), (-0.2, -0.005), (0.1, 0.0), (-0.25, 0.008)]
    x, _, chi2, _ = pose_from(_truth_measurements(pose, positions, noise=noise), (0.0, 0.0, 0.3, 0.0), cfg)
    meas = _truth_measurements(pose, positions, noise=noise)
    rr = [(m.range_m - math.hypot(m.position[0] - x[0], m.position[1] - x[1])) / 0.2 for m in meas]
    rb = [
        math.remainder(m.bearing_rad - (math.atan2(m.position[1] - x[1], m.position[0] - x[0]) - x[2]), 2 * math.pi)
        / 0.01
        for m in meas
    ]
    assert chi2 == pytest.approx(float(np.sum(np.square(rr)) + np.sum(np.square(rb))), rel=1e-6)


def test_pose_from_refuses_too_few_or_degenerate_landmarks():
    cfg = config()
    one = _truth_measurements((0.0, 0.0, 0.0), [(10.0, 0.0)])
    assert pose_from(one, (0.0, 0.0, 0.0, 0.0), cfg) is None
    same = _truth_measurements((0.0, 0.0, 0.0), [(10.0, 0.0), (10.0, 0.0)])  # one point twice: turns about it
    assert pose_from(same, (0.0, 0.0, 0.0, 0.0), cfg) is None
    two = _truth_measurements((0.0, 0.0, 0.0), [(10.0, 0.0), (0.0, 12.0)])  # two points: 4 measurements, 1 dof
    fit = pose_from(two, (0.5, -0.5, 0.05, 0.0), cfg)
    assert fit is not None and fit[3] == 1
    np.testing.assert_allclose(fit[0][:3], [0.0, 0.0, 0.0], atol=1e-6)


def test_windowed_threshold_is_chi2_of_twice_the_frames():
    mon = LandmarkMonitor(config(probability=1e-4))
    for frames in (1, 4, 10):
        assert mon.threshold(frames) == pytest.approx(stats.chi2.isf(1e-4, 2 * frames), rel=1e-10)


def test_raim_evidence_declares_when_the_sum_reaches_the_threshold():
    # Evidence from RAIM exclusions only: raim_nis each frame, so the sum after m frames is m raim_nis, declared
    # at the first m >= min_observations whose sum reaches chi2.ppf(1 - probability, 2 m).
    cfg = config(raim_nis=12.0, min_observations=2, window=6)
    mon = LandmarkMonitor(cfg)
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = [m for m in _truth_measurements(pose, list(LANDMARKS.values())) if m.id != "L4"]
    m_first = next(m for m in range(2, 7) if 12.0 * m >= stats.chi2.isf(cfg.probability, 2 * m))
    for k in range(1, 7):
        got = mon.update(0.5 * k, pose, ms, raim_excluded=("L4",))
        if k < m_first:
            assert got == () and mon.excluded == frozenset()
        else:
            break
    assert m_first > cfg.min_observations  # some frames had enough observations but too small a sum
    (d,) = got
    assert (d.id, d.t, d.frames) == ("L4", 0.5 * m_first, m_first)
    assert d.statistic == pytest.approx(12.0 * m_first) and d.threshold == pytest.approx(
        stats.chi2.isf(cfg.probability, 2 * m_first)
    )
    assert mon.declared == {"L4": d} and set(mon.last_nis) == {"L0", "L1", "L2", "L3"}
    # Declared landmarks are out for good: no more evidence, never declared twice.
    assert mon.update(10.0, pose, ms, raim_excluded=("L4",)) == ()


def test_raim_evidence_needs_enough_consistent_others():
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = [m for m in _truth_measurements(pose, list(LANDMARKS.values())) if m.id != "L4"]
    # Only two others in the frame, fewer than min_agreeing (3): no evidence at all.
    mon = LandmarkMonitor(config(min_observations=1, raim_nis=1e3))
    assert mon.update(0.0, pose, ms[:2], raim_excluded=("L4",)) == ()
    # The others inconsistent among themselves (L0's range 5 m off): no evidence on the excluded one, whose 1e3
    # would make it the frame's worst; L0 itself, tested against the three good ones, is declared instead.
    bad = [
        MonitoredLandmark(m.id, m.position, m.range_m + (5.0 if m.id == "L0" else 0.0), m.bearing_rad, m.sigma_m)
        for m in ms
    ]
    assert [d.id for d in mon.update(0.1, pose, bad, raim_excluded=("L4",))] == ["L0"]
    # Consistent others: declared at once (one frame of 1e3 is beyond chi2.ppf(1 - 1e-7, 2)).
    fresh = LandmarkMonitor(config(min_observations=1, raim_nis=1e3))
    assert [d.id for d in fresh.update(0.2, pose, ms, raim_excluded=("L4",))] == ["L4"]


def test_suspect_offset_is_the_mean_innovation_of_a_window_failing_the_looser_test():
    # Noise-free ranges, L2 1.2 m farther than the map says: the others fix the pose exactly, so L2's innovation
    # is its 1.2 m range error, frame after frame; its NIS sum fails chi2 at 1e-3 but not yet at 1e-7.
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = _truth_measurements(pose, list(LANDMARKS.values()), sigma=0.4)
    ms[2] = MonitoredLandmark("L2", ms[2].position, ms[2].range_m + 1.2, ms[2].bearing_rad, 0.4)
    mon = LandmarkMonitor(config())
    for k in range(3):
        assert mon.update(0.2 * k, pose, ms) == ()
        assert mon.suspect_offset_m() == 0.0  # fewer frames than min_observations
    assert mon.update(0.6, pose, ms) == ()
    total = 4 * mon.last_nis["L2"]
    assert stats.chi2.isf(1e-3, 8) <= total < stats.chi2.isf(1e-7, 8)  # the case this test is about
    assert mon.suspect_offset_m() == pytest.approx(1.2, abs=1e-6)
    assert mon.suspect_offset_m(probability=stats.chi2.sf(total, 8) / 2) == 0.0  # a test it still passes


def test_the_nis_does_not_depend_on_the_arrays_dtypes():
    # An integer state and covariance (all zeros: every variance at its floor) are numbers like any other.
    cfg = config()
    lm = MonitoredLandmark("a", (10.0, 0.0), 10.5, 0.03, 0.2)
    want = landmark_innovation((0.0, 0.0, 0.0, 1.0), np.zeros((4, 4)), lm, cfg)
    assert landmark_innovation((0, 0, 0, 1), np.zeros((4, 4), dtype=int), lm, cfg) == pytest.approx(want, rel=1e-12)
    assert LandmarkMonitor(cfg).last_nis == {}


def test_pose_from_weights_near_and_far_bearings_by_their_sigma():
    # Bearings beyond far_range_m (25 m here) have the far sigma (0.004 rad), nearer ones the near (0.01 rad).
    cfg = MonitorConfig(sigma_scale=1.0, bearing_sigma_rad=0.01, far_bearing_sigma_rad=0.004, far_range_m=25.0)
    pose = (1.0, 2.0, -0.3)
    positions = [(31.0, 2.0), (1.0, 14.0), (-9.0, -8.0), (21.0, 32.0)]  # 30, 12, 14.1 and 36.1 m away
    meas = _truth_measurements(pose, positions)
    sb = [0.004 if m.range_m >= 25.0 else 0.01 for m in meas]
    fit = pose_from(meas, (0, 0, 0, 1), cfg)  # an integer start is a start like any other
    np.testing.assert_allclose(fit[0], [*pose, 1.0], atol=1e-6)

    def predicted(q):
        return np.concatenate(
            [
                [math.hypot(lx - q[0], ly - q[1]) / 0.2 for lx, ly in positions],
                [(math.atan2(ly - q[1], lx - q[0]) - q[2]) / s for (lx, ly), s in zip(positions, sb, strict=True)],
            ]
        )

    J = np.empty((8, 3))
    for k in range(3):
        h = np.zeros(3)
        h[k] = 1e-6
        J[:, k] = (predicted(np.array(pose) + h) - predicted(np.array(pose) - h)) / 2e-6
    np.testing.assert_allclose(fit[1][:3, :3], np.linalg.inv(J.T @ J), rtol=1e-5)


def test_pose_from_with_a_landmark_closer_than_a_metre_and_bearings_a_turn_off():
    pose = (3.0, -2.0, 0.4)
    positions = [(3.6, -2.3), (-10.0, 25.0), (5.0, -30.0)]  # the first 0.67 m away
    fit = pose_from(_truth_measurements(pose, positions), (3.2, -2.1, 0.35, 0.0), config())
    np.testing.assert_allclose(fit[0][:3], pose, atol=1e-6)
    # A bearing given a full turn more or less is the same direction.
    turned = [
        MonitoredLandmark(m.id, m.position, m.range_m, m.bearing_rad + s * 2 * math.pi, m.sigma_m)
        for m, s in zip(_truth_measurements(pose, positions), (1, -1, 2), strict=True)
    ]
    np.testing.assert_allclose(pose_from(turned, (3.2, -2.1, 0.35, 0.0), config())[0][:3], pose, atol=1e-6)


def test_pose_from_refuses_nearly_coincident_landmarks_whatever_the_sigmas():
    # Two landmarks delta apart: the pose turns about them almost freely as delta -> 0. Whether the fit is refused
    # is a property of the geometry (the determinant against the trace cubed), not of the sigmas' scale.
    def refused(delta, scale):
        cfg = MonitorConfig(sigma_scale=scale, bearing_sigma_rad=0.01, far_bearing_sigma_rad=0.01)
        meas = _truth_measurements((0.0, 0.0, 0.0), [(10.0, 0.0), (10.0, delta)])
        return pose_from(meas, (0.0, 0.0, 0.0, 0.0), cfg) is None

    deltas = np.logspace(-7, 0, 22)
    decisions = [refused(d, 1.0) for d in deltas]
    assert decisions[0] and not decisions[-1]  # 0.1 um apart refused, 1 m apart fitted
    for scale in (1e-3, 1e3):
        assert [refused(d, scale) for d in deltas] == decisions


def test_a_landmark_is_tested_only_against_others_that_agree_and_fix_the_pose():
    pose = (0.0, 0.0, 0.1, 1.0)
    good = _truth_measurements(pose, [(30.0, 5.0), (-10.0, 25.0), (5.0, -30.0)])
    # C's range 5 m off: A's and B's others (B or A with C, one degree of freedom) disagree, so only C is tested.
    bad = [*good[:2], MonitoredLandmark("L2", good[2].position, good[2].range_m + 5.0, good[2].bearing_rad, 0.2)]
    mon = LandmarkMonitor(config(min_agreeing=1))
    mon.update(0.0, pose, bad)
    assert set(mon.last_nis) == {"L2"}
    # D and E at one point: the first landmark's others (D, E) cannot fix the pose; D's and E's can.
    same = _truth_measurements(pose, [(30.0, 5.0), (-10.0, 25.0), (-10.0, 25.0)])
    same = [
        same[0],
        *(
            MonitoredLandmark(i, m.position, m.range_m, m.bearing_rad, m.sigma_m)
            for i, m in zip(("D", "E"), same[1:], strict=True)
        ),
    ]
    mon.update(0.2, pose, same)
    assert set(mon.last_nis) == {"D", "E"}


def test_raim_evidence_at_exactly_min_agreeing_and_with_a_one_dof_fit():
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = [m for m in _truth_measurements(pose, list(LANDMARKS.values())) if m.id != "L4"]
    mon = LandmarkMonitor(config(min_observations=1, raim_nis=1e3))
    assert [d.id for d in mon.update(0.0, pose, ms[:3], raim_excluded=("L4",))] == ["L4"]  # 3 = min_agreeing
    # Two landmarks (a fit with one degree of freedom) that disagree: no evidence on the excluded one.
    two = [ms[0], MonitoredLandmark(ms[1].id, ms[1].position, ms[1].range_m + 5.0, ms[1].bearing_rad, ms[1].sigma_m)]
    mon2 = LandmarkMonitor(config(min_observations=1, raim_nis=1e3, min_agreeing=1))
    assert mon2.update(0.0, pose, two, raim_excluded=("L4",)) == ()


def test_the_window_forgets_old_frames():
    # L2 1.17 m off, NIS ~ 6.2 a frame: ten frames sum below chi2.ppf(1 - 1e-7, 20), twenty would pass theirs.
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = _truth_measurements(pose, list(LANDMARKS.values()), sigma=0.4)
    ms[2] = MonitoredLandmark("L2", ms[2].position, ms[2].range_m + 1.17, ms[2].bearing_rad, 0.4)
    mon = LandmarkMonitor(config(window=10))
    mon.update(0.0, pose, ms)
    nis = mon.last_nis["L2"]
    assert 10 * nis < mon.threshold(10) and 20 * nis >= mon.threshold(20)  # the case this test is about
    for k in range(1, 40):
        assert mon.update(0.2 * k, pose, ms) == ()


def test_suspects_skip_short_windows_and_declared_landmarks():
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = _truth_measurements(pose, list(LANDMARKS.values()), sigma=0.4)
    ms[2] = MonitoredLandmark("L2", ms[2].position, ms[2].range_m + 1.5, ms[2].bearing_rad, 0.4)
    mon = LandmarkMonitor(config())
    mon.update(0.0, pose, ms)  # L0's only frame: its window stays short, and it comes first
    for k in range(1, 4):  # then three frames without L0: L2 (1.5 m off) fails the 1e-3 test, not yet 1e-7
        assert mon.update(0.2 * k, pose, ms[1:]) == ()
    assert mon.suspect_offset_m() == pytest.approx(1.5, abs=1e-6)
    # Once L2 is declared it is no suspect any more.
    big = [*ms[:2], MonitoredLandmark("L2", ms[2].position, ms[2].range_m + 5.0, ms[2].bearing_rad, 0.4), *ms[3:]]
    for k in range(4, 20):
        if mon.update(0.2 * k, pose, big):
            break
    assert mon.excluded == frozenset({"L2"}) and mon.suspect_offset_m() == 0.0


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md, fourth round): the consistent-subset blame, the window rules at their bounds


def test_of_two_moved_landmarks_the_blame_skips_a_good_one_with_a_larger_nis():
    # Two landmarks moved (L1 by 1.4 m, L3 by 1.9 m), noise-free ranges and bearings from a pose that does not
    # move. Both pull the pose fit, so the good L2's NIS is the frame's largest: blaming the largest windowed sum
    # would declare it. The rule declares the landmark whose removal leaves the most consistent fit: L3.
    layout = {
        "L0": (21.832689, -5.836883),
        "L1": (53.514608, -3.610299),
        "L2": (41.7785, 2.783266),
        "L3": (26.15041, 27.419814),
        "L4": (19.493731, 8.364962),
    }
    moved = {"L1": (0.340657, -1.365311), "L3": (1.783461, -0.714099)}
    pose = (0.0, 0.0, 0.3, 1.0)
    frame = []
    for i, (lx, ly) in layout.items():
        dx, dy = moved.get(i, (0.0, 0.0))
        tx, ty = lx + dx - pose[0], ly + dy - pose[1]
        frame.append(MonitoredLandmark(i, (lx, ly), math.hypot(tx, ty), math.atan2(ty, tx) - pose[2], 0.4))
    mon = LandmarkMonitor(MonitorConfig(sigma_scale=1.0))
    for k in range(12):
        declared = mon.update(k / RATE_HZ, pose, frame)
        if declared:
            break
    assert [d.id for d in declared] == ["L3"]
    assert max(mon.last_nis, key=mon.last_nis.get) == "L2"  # the case this test is about


def test_a_tie_of_consistent_fits_goes_to_the_larger_windowed_sum():
    # X is excluded by RAIM every frame (evidence raim_nis, and no fit of its own: as consistent as can be); L2's
    # range is 1.8 m off and its others fit exactly (also fully consistent). Both windows fail at the fourth frame,
    # L2's sum (4 x 14.7) above X's (4 x 14.5): L2 is declared.
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = _truth_measurements(pose, list(LANDMARKS.values()), sigma=0.4)
    ms[2] = MonitoredLandmark("L2", ms[2].position, ms[2].range_m + 1.8, ms[2].bearing_rad, 0.4)
    mon = LandmarkMonitor(config(raim_nis=14.5))
    for k in range(3):
        assert mon.update(0.2 * k, pose, ms, raim_excluded=("X",)) == ()
    assert 14.5 < mon.last_nis["L2"] < 15.0  # the case this test is about
    assert [d.id for d in mon.update(0.6, pose, ms, raim_excluded=("X",))] == ["L2"]


def test_a_short_window_ahead_of_a_failing_one_does_not_stop_the_test():
    # X (excluded by RAIM, 1e3 a frame) fails as soon as its window holds min_observations (2) frames, not before,
    # and L0, new in the second frame (a window of 1) and tested before it, does not stop the search.
    pose = (0.0, 0.0, 0.1, 1.0)
    ms = _truth_measurements(pose, list(LANDMARKS.values()))
    mon = LandmarkMonitor(config(raim_nis=1e3, min_observations=2))
    assert mon.update(0.0, pose, ms[1:], raim_excluded=("X",)) == ()  # 1e3 > chi2.ppf(1 - 1e-7, 2), one frame
    assert next(iter(mon.last_nis)) == "L1"
    assert [d.id for d in mon.update(0.2, pose, ms, raim_excluded=("X",))] == ["X"]
    assert next(iter(mon.last_nis)) == "L0"


def test_a_windowed_sum_exactly_at_its_threshold_is_declared():
    cfg = config(min_observations=1)
    threshold = LandmarkMonitor(cfg).threshold(1)
    mon = LandmarkMonitor(config(min_observations=1, raim_nis=threshold))
    pose = (0.0, 0.0, 0.1, 1.0)
    (d,) = mon.update(0.0, pose, _truth_measurements(pose, list(LANDMARKS.values())), raim_excluded=("X",))
    assert (d.id, d.statistic, d.threshold) == ("X", threshold, threshold)


def test_the_suspect_offset_is_the_mean_over_the_window_only():
    # L2 0.9 m off for ten frames, then 1.17 m off for ten: the window (10 frames) holds only the later offset.
    pose = (0.0, 0.0, 0.1, 1.0)
    mon = LandmarkMonitor(config(window=10))
    for k in range(20):
        ms = _truth_measurements(pose, list(LANDMARKS.values()), sigma=0.4)
        off = 0.9 if k < 10 else 1.17
        ms[2] = MonitoredLandmark("L2", ms[2].position, ms[2].range_m + off, ms[2].bearing_rad, 0.4)
        assert mon.update(0.2 * k, pose, ms) == ()
    assert mon.suspect_offset_m() == pytest.approx(1.17, abs=1e-6)
