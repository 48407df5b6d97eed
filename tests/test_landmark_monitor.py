"""The per-landmark consistency monitor (secnav.estimation.landmark_monitor) on synthetic captures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from secnav.estimation.landmark_monitor import LandmarkMonitor, MonitorConfig, MonitoredLandmark, landmark_nis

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
