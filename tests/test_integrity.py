"""Protection level and the integrity fail-safe (secnav.estimation.integrity, the navigator's use of it)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import BATTLEFIELD

from secnav.defences import DefenceConfig
from secnav.description.scenario import load_scenario
from secnav.estimation.ekf import ExtendedKalmanFilter
from secnav.estimation.estimators import EstimatorConfig
from secnav.estimation.integrity import (
    FaultBias,
    IntegrityConfig,
    IntegrityGuard,
    k_factor,
    protection_level,
    sigma_major,
)
from secnav.estimation.motion import MotionLimits, ProcessNoise, sample
from secnav.guidance.safe_path import build_safe_path
from secnav.metrics import integrity_stats
from secnav.navigator import Navigator, NavigatorConfig


def test_k_factor_and_the_rayleigh_bound():
    assert k_factor(1e-7) == pytest.approx(5.678, abs=1e-3)
    # P(|e| > k sigma_major) <= exp(-k^2/2) for any 2-D Gaussian: exact when circular, below when elongated.
    rng = np.random.default_rng(0)
    k = 2.0
    for P in (np.eye(2), np.array([[4.0, 1.0], [1.0, 0.5]])):
        e = rng.multivariate_normal([0, 0], P, size=200_000)
        share = float(np.mean(np.hypot(e[:, 0], e[:, 1]) > k * sigma_major(P)))
        assert share <= math.exp(-k * k / 2) + 0.003
    assert sigma_major(np.diag([4.0, 1.0])) == pytest.approx(2.0)
    assert protection_level(np.diag([4.0, 1.0]), 3.0, 0.5) == pytest.approx(6.5)


def _filter_monte_carlo(runs: int, ticks: int, k: float) -> tuple[np.ndarray, np.ndarray]:
    """The EKF on the motion model, the truth drawn from the same model (the nominal case): fixes every second
    for 10 s, then none. Returns every epoch's HPL and true horizontal error."""
    rng = np.random.default_rng(42)
    limits = MotionLimits(1.5, 0.5, 1.0, 0.5)
    noise = ProcessNoise(0.05, 0.05, 0.01, 0.05)
    R = np.diag([0.3**2, 0.3**2])
    dt, u = 0.1, np.array([1.2, 0.002])
    hpl, err = [], []
    for _ in range(runs):
        P0 = np.diag([0.5**2, 0.5**2, 0.05**2, 0.05**2])
        truth = rng.multivariate_normal([0.0, 0.0, 0.3, 1.2], P0)
        ekf = ExtendedKalmanFilter([0.0, 0.0, 0.3, 1.2], P0, limits, noise, gate_probability=None)
        for i in range(ticks):
            truth = sample(truth, u, limits, dt, noise, 1.0, rng)
            ekf.predict(u, dt)
            if i % 10 == 0 and i < 100:
                ekf.update(truth[:2] + rng.multivariate_normal([0, 0], R), R)
            hpl.append(protection_level(ekf.P[:2, :2], k))
            err.append(math.hypot(*(ekf.x[:2] - truth[:2])))
    return np.array(hpl), np.array(err)


def test_hpl_bounds_the_error_of_the_nominal_filter():
    hpl, err = _filter_monte_carlo(runs=60, ticks=400, k=k_factor(1e-7))
    assert int(np.sum(err > hpl)) == 0  # 24 000 epochs, none misleading
    # Not a vacuous bound: at k = 1 the error exceeds it about as often as a Gaussian does (exp(-1/2) at most).
    share = float(np.mean(err > hpl / k_factor(1e-7)))
    assert 0.2 < share < math.exp(-0.5) + 0.05


def test_integrity_stats_regions():
    hpl = np.array([1.0, 1.0, 1.0, 5.0, 5.0, np.nan])
    err = np.array([0.5, 1.5, 4.0, 1.0, 6.0, 1.0])
    al = np.array([3.0, 3.0, 3.0, 3.0, 3.0, 3.0])
    s = integrity_stats(hpl, err, al)
    assert (s.epochs, s.available, s.misleading, s.hazardous, s.unavailable_mi) == (5, 3, 2, 1, 1)
    assert s.availability == pytest.approx(0.6)


def test_guard_slows_then_stops_before_the_limit_and_resumes():
    guard = IntegrityGuard(IntegrityConfig(rate_time_constant_s=0.5))
    al, modes = 3.0, []
    for i in range(600):  # the HPL grows by 0.05 m/s while the rover drives at 1 m/s
        t = i * 0.1
        d = guard(t, 0.5 + 0.05 * t, al, 0.0 if modes and modes[-1] == "stop" else 1.0, 1.0)
        modes.append(d.mode)
        if d.mode == "stop":
            assert d.hpl_m < al  # the stop is commanded while the bound still fits
            break
    assert "slow" in modes and modes[-1] == "stop"
    assert guard.slowdowns == 1 and guard.stops == 1
    assert guard(80.0, 1.0, al, 0.0, 1.0).mode == "nominal" and guard.resumes == 1


def test_guard_extrapolates_the_trend_not_a_step_of_the_fault_bias():
    # A refused fix adds its innovation to the HPL in one tick. Extrapolating that 0.1 s jump over the braking time
    # (as if the HPL kept growing at 21 m/s) stopped clean runs on a single refused fix; the covariance's part has
    # no trend, so the rover only slows down.
    def last_mode(trend: bool) -> str:
        guard = IntegrityGuard(IntegrityConfig())
        for i in range(50):
            guard(i * 0.1, 0.4, 3.6, 1.2, 1.0, 0.4 if trend else None)
        return guard(5.0, 2.5, 3.6, 1.2, 1.0, 0.4 if trend else None).mode

    assert last_mode(trend=True) == "slow"
    assert last_mode(trend=False) == "stop"


# ---------------------------------------------------------------------------------------------------------------
# The navigator's fail-safe in a closed loop on a kinematic rover (pure: no physics, a known nominal model)


class KinematicRover:
    """A unicycle driven by the navigator's wheel speeds, with a heading and position random walk the gyro and the
    encoders do not see (the odometry drift), and LanBLoc-like fixes from its true position while ``fixes(t)``."""

    def __init__(self, scenario, sigma_xy, sigma_theta, fixes, seed=0, fix_offset=None):
        self.fix_offset = fix_offset or (lambda t: np.zeros(2))  # a fault of every fix (a common-mode bias), m
        self.rng = np.random.default_rng(seed)
        self.x = np.array(scenario.safe_paths[0].start_pose, dtype=float)
        self.r, self.track = scenario.rover.wheel_radius_m, scenario.rover.track_m
        self.dt = scenario.timing.control_dt
        self.angles = np.zeros(2)
        self.sigma_xy, self.sigma_theta, self.fixes = sigma_xy, sigma_theta, fixes
        self.n = len(scenario.landmarks)
        self.t, self.omega = 0.0, 0.0

    def observation(self, capture: bool) -> dict:
        ok = capture and self.fixes(self.t)
        R = np.diag([0.2**2, 0.2**2])
        xy = (
            self.x[:2] + self.fix_offset(self.t) + self.rng.multivariate_normal([0, 0], R) if ok else np.full(2, np.nan)
        )
        pad = np.full(self.n, np.nan)
        return {
            "time": self.t,
            "wheel_angles": self.angles.copy(),
            "gyro_z": self.omega,
            "capture": capture,
            "fix_ok": ok,
            "fix_xy": xy,
            "fix_cov": R if ok else np.full((2, 2), np.nan),
            "fix_heading": self.x[2] + self.rng.normal(0, 0.005) if ok else np.nan,
            "fix_heading_sigma": 0.005 if ok else np.nan,
            "lm_count": 0,
            "lm_ranged": 0,
            "lm_index": np.full(self.n, -1),
            "lm_range_m": pad,
            "lm_bearing_rad": pad,
            "lm_sigma_m": pad,
            "fix_raim": 0,
            "fix_raim_excluded": -1,
            "fix_raim_chi2": np.nan,
            "fix_raim_dof": np.nan,
            "fix_raim_threshold": np.nan,
        }

    def step(self, wheels: np.ndarray) -> None:
        wl, wr = (float(w) for w in wheels)
        v, self.omega = self.r * (wl + wr) / 2, self.r * (wr - wl) / self.track
        dt = self.dt
        self.angles += np.array([wl, wr]) * dt
        self.x[2] += self.omega * dt + self.sigma_theta * math.sqrt(dt) * self.rng.standard_normal()
        self.x[:2] += v * dt * np.array([math.cos(self.x[2]), math.sin(self.x[2])])
        self.x[:2] += self.sigma_xy * math.sqrt(dt) * self.rng.standard_normal(2)
        self.t += dt


def _drive(sigma_xy, sigma_theta, fixes, integrity=None, seconds=120.0, seed=0):
    scenario = load_scenario(BATTLEFIELD)
    path = scenario.safe_paths[0]
    geometry = build_safe_path(path)
    est = dataclasses.replace(EstimatorConfig(), process_sigma_xy=sigma_xy, process_sigma_theta=sigma_theta)
    defences = DefenceConfig(integrity=True, gate=True, integrity_config=integrity or IntegrityConfig())
    nav = Navigator(scenario, geometry, path.start_pose, None, NavigatorConfig(estimator=est, defences=defences))
    rover = KinematicRover(scenario, sigma_xy, sigma_theta, fixes, seed)
    truth, every = [], scenario.capture_every
    for tick in range(int(seconds / rover.dt)):
        wheels = nav.act(rover.observation(tick % every == 0))
        truth.append(rover.x[:2].copy())
        if nav.done:
            break
        rover.step(wheels)
    return nav, geometry, np.array(truth)


def test_failsafe_stops_inside_the_corridor_when_fixes_vanish_and_odometry_drifts():
    # Fixes for 5 s, then none; odometry drifts at 0.02 rad/sqrt(s) of heading and 0.05 m/sqrt(s), the filter told so.
    for seed in range(3):
        nav, geometry, truth = _drive(0.05, 0.02, lambda t: t < 5.0, IntegrityConfig(stop_wait_s=3.0), seed=seed)
        assert nav.status == "safe_stop" and nav.defences.guard.stops >= 1
        assert bool(np.all(geometry.contains(truth)))  # never outside, stopped inside
        assert geometry.project(truth[-1])[0] < geometry.length_m - 5.0  # it stopped well before the goal


def test_failsafe_drives_through_a_gap_when_odometry_is_good():
    # A 12 s gap in the fixes (t 8..20 s) with the battlefield's own noise levels: no stop, goal reached.
    nav, geometry, truth = _drive(0.01, 0.001, lambda t: not 8.0 <= t < 20.0)
    assert nav.status == "goal" and nav.defences.guard.stops == 0
    assert bool(np.all(geometry.contains(truth)))


def test_stanford_diagram_is_drawn(tmp_path):
    from secnav.plots import stanford_diagram

    rng = np.random.default_rng(0)
    hpl = rng.uniform(0.5, 4.0, 5000)
    err = np.abs(rng.normal(0, 0.3, 5000))
    out = stanford_diagram(hpl, err, np.full(5000, 3.0), tmp_path / "s.png", title="test")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _drive_faulted(fix_offset=None, kidnap=None, integrity=None, seconds=60.0, seed=0):
    """The battlefield's noise levels, fixes throughout; ``fix_offset(t)``: every fix's fault; ``kidnap``:
    ``(t, metres)``, the rover carried that far along its heading just before the capture at ``t``. Returns the
    navigator, whether every tick was inside the corridor, and the Stanford regions of every epoch."""
    scenario = load_scenario(BATTLEFIELD)
    path = scenario.safe_paths[0]
    geometry = build_safe_path(path)
    est = dataclasses.replace(EstimatorConfig(), process_sigma_xy=0.01, process_sigma_theta=0.001)
    defences = DefenceConfig(integrity=True, gate=True, integrity_config=integrity or IntegrityConfig())
    nav = Navigator(scenario, geometry, path.start_pose, None, NavigatorConfig(estimator=est, defences=defences))
    rover = KinematicRover(scenario, 0.01, 0.001, lambda t: True, seed, fix_offset)
    every = scenario.capture_every
    hpl, err, al, truth = [], [], [], []
    for tick in range(int(seconds / rover.dt)):
        if kidnap is not None and tick == round(kidnap[0] / rover.dt):
            assert tick % every == 0  # a capture tick: the first chance any sensor has to see it
            rover.x[:2] += kidnap[1] * np.array([math.cos(rover.x[2]), math.sin(rover.x[2])])
        wheels = nav.act(rover.observation(tick % every == 0))
        hpl.append(nav.last.hpl)
        al.append(nav.last.alert_limit)
        err.append(math.hypot(*(nav.estimate[:2] - rover.x[:2])))
        truth.append(rover.x[:2].copy())
        if nav.done:
            break
        rover.step(wheels)
    inside = bool(np.all(geometry.contains(np.array(truth))))
    return nav, inside, integrity_stats(np.array(hpl), np.array(err), np.array(al))


def test_a_kidnap_is_bounded_from_the_first_refused_fix():
    # Carried 5 m along the path at a capture: the first fix is refused with a ~5 m innovation, and that innovation
    # is in the HPL at once. Counting it only after a streak of 3 refusals (the first version) left the 0.3 m HPL
    # of the undisturbed filter against a 5 m error for 0.4 s: 4 hazardously misleading epochs.
    for seed in range(3):
        nav, inside, s = _drive_faulted(kidnap=(10.0, 5.0), seed=seed)
        assert s.hazardous == 0 and s.misleading == 0
        assert inside and nav.defences.counts["gate_faults"] >= 1
        assert nav.defences.guard.stops >= 1  # the fail-safe reacted, it did not drive on


def test_a_reinitialisation_onto_faulty_fixes_keeps_its_separation_in_the_bound():
    # Every fix 4 m off (across the path) from t = 10 s: a common-mode fault no snapshot test sees. The filter
    # refuses the fixes, stops, and after 10 agreeing refusals re-initialises onto them: its estimate is now 4 m off
    # with the fix's covariance. The separation (about 4 m) stays in the HPL: the rover stays stopped, no
    # epoch is hazardously misleading. Trusting the re-initialised estimate (the first version) resumes driving
    # on it: hazardously misleading epochs.
    def offset(t: float) -> np.ndarray:
        return np.array([0.0, 4.0]) if t >= 10.0 else np.zeros(2)

    for seed in range(2):
        nav, inside, s = _drive_faulted(fix_offset=offset, seed=seed)
        assert nav.estimator.reinitialisations >= 1
        assert s.hazardous == 0 and inside
        assert nav.status == "safe_stop"
        _, _, trusted = _drive_faulted(fix_offset=offset, integrity=IntegrityConfig(reinit_separation=False), seed=seed)
        assert trusted.hazardous > 0


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md): the validation's boundaries and messages, the guard's arithmetic by hand


def test_k_factor_accepts_exactly_the_open_unit_interval():
    assert k_factor(0.5) == pytest.approx(math.sqrt(2.0 * math.log(2.0)))
    for bad in (0.0, 1.0, 1.5, -0.1):
        with pytest.raises(ValueError, match=rf"^integrity_risk must be in \(0, 1\), got {bad}$"):
            k_factor(bad)


def test_sigma_major_reads_only_the_position_block_of_a_full_covariance():
    # The navigator's 4 x 4 state covariance: heading and speed variances larger than the position's must not count.
    P = np.diag([4.0, 1.0, 100.0, 50.0])
    P[0, 1] = P[1, 0] = 1.0
    # eigenvalues of [[4, 1], [1, 1]]: (5 ± sqrt(13)) / 2
    assert sigma_major(P) == pytest.approx(math.sqrt((5.0 + math.sqrt(13.0)) / 2.0))
    assert sigma_major(np.array([[1, 0], [0, 9]])) == pytest.approx(3.0)  # integers are numbers too


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("integrity_risk", 1.0, r"^integrity_risk must be in \(0, 1\), got 1.0$"),
        ("covariance_inflation", 0.99, r"^IntegrityConfig.covariance_inflation must be >= 1, got 0.99$"),
        ("slow_fraction", 0.0, r"^IntegrityConfig: need 0 < slow_fraction < stop_fraction <= 1$"),
        ("slow_fraction", 0.9, r"^IntegrityConfig: need 0 < slow_fraction < stop_fraction <= 1$"),  # = stop
        ("stop_fraction", 1.5, r"^IntegrityConfig: need 0 < slow_fraction < stop_fraction <= 1$"),
        ("resume_fraction", 0.0, r"^IntegrityConfig: need 0 < resume_fraction <= stop_fraction$"),
        ("resume_fraction", 0.95, r"^IntegrityConfig: need 0 < resume_fraction <= stop_fraction$"),
        ("min_speed_fraction", 0.0, r"^IntegrityConfig.min_speed_fraction must be in \(0, 1\], got 0.0$"),
        ("min_speed_fraction", 1.5, r"^IntegrityConfig.min_speed_fraction must be in \(0, 1\], got 1.5$"),
        ("half_width_m", -0.1, r"^IntegrityConfig.half_width_m must be >= 0, got -0.1$"),
        ("stop_wait_s", -1.0, r"^IntegrityConfig.stop_wait_s must be >= 0, got -1.0$"),
        ("rate_time_constant_s", float("nan"), r"^IntegrityConfig.rate_time_constant_s must be >= 0, got nan$"),
        ("gate_streak", 0, r"^IntegrityConfig.gate_streak must be >= 1, got 0$"),
        ("release_fixes", -1, r"^IntegrityConfig.release_fixes must be >= 0, got -1$"),
        ("release_landmarks", 3, r"^IntegrityConfig.release_landmarks must be >= 4 \(RAIM can exclude\), got 3$"),
    ],
)
def test_integrity_config_rejects_each_bad_field_naming_it(field, value, message):
    with pytest.raises(ValueError, match=message):
        IntegrityConfig(**{field: value})


def test_integrity_config_accepts_its_closed_bounds():
    # Each bound the docstring states as inclusive is accepted at equality.
    cfg = IntegrityConfig(
        covariance_inflation=1.0,
        stop_fraction=1.0,
        resume_fraction=1.0,
        min_speed_fraction=1.0,
        half_width_m=0.0,
        stop_wait_s=0.0,
        rate_time_constant_s=0.0,
        gate_streak=1,
        release_fixes=0,
        release_landmarks=4,
    )
    assert (cfg.stop_fraction, cfg.resume_fraction, cfg.gate_streak) == (1.0, 1.0, 1)
    assert (cfg.release_fixes, cfg.release_landmarks) == (0, 4)
    assert IntegrityConfig(resume_fraction=0.9).resume_fraction == 0.9  # = stop_fraction


def test_guard_hpl_growth_rate_is_a_first_order_filter_of_the_hpl_slope():
    # tau = 1 s. Times start at 10 s (not 0) and the HPLs differ from the times, so neither stands in for the other.
    guard = IntegrityGuard(IntegrityConfig(rate_time_constant_s=1.0, stop_wait_s=1e9))
    assert guard.mode == "nominal" and guard.config.rate_time_constant_s == 1.0
    speed, decel = 0.5, 0.5  # braking takes speed / decel = 1 s; decel below 1 m/s^2 on purpose
    d = guard(10.0, 2.0, 100.0, speed, decel)
    assert d.hpl_at_stop_m == 2.0  # no rate yet
    d = guard(11.0, 3.0, 100.0, speed, decel)  # slope 1 m/s, a = dt / (dt + tau) = 1/2
    rate = 0.5 * 1.0
    assert d.hpl_at_stop_m == pytest.approx(3.0 + rate * speed / decel)
    d = guard(13.0, 3.4, 100.0, speed, decel)  # slope 0.2 m/s over dt = 2 s, a = 2/3
    rate += 2.0 / 3.0 * (0.2 - rate)
    assert d.hpl_at_stop_m == pytest.approx(3.4 + rate * speed / decel)
    d = guard(13.0, 50.0, 100.0, speed, decel)  # the same time again: no slope to take, the rate is kept
    assert d.hpl_at_stop_m == pytest.approx(50.0 + rate * speed / decel)
    # A shrinking HPL, a negative speed: no credit for either (the bound never goes below the HPL itself).
    g2 = IntegrityGuard(IntegrityConfig(rate_time_constant_s=1.0))
    g2(0.0, 5.0, 100.0, 1.0, 0.5)
    assert g2(1.0, 4.0, 100.0, 1.0, 0.5).hpl_at_stop_m == 4.0
    g3 = IntegrityGuard(IntegrityConfig(rate_time_constant_s=1.0))
    g3(0.0, 1.0, 100.0, -1.0, 0.5)
    assert g3(1.0, 2.0, 100.0, -1.0, 0.5).hpl_at_stop_m == 2.0
    # rate 0.5 m/s, a slower rover (0.2 m/s) and a decel of 0 (clamped to 1e-6 m/s^2): 2.0 + 0.5 * 0.2 / 1e-6
    g4 = IntegrityGuard(IntegrityConfig(rate_time_constant_s=1.0))
    g4(0.0, 1.0, 1e9, 0.2, 0.0)
    assert g4(1.0, 2.0, 1e9, 0.2, 0.0).hpl_at_stop_m == pytest.approx(2.0 + 0.5 * 0.2 / 1e-6)


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_guard_rate_with_short_or_no_smoothing(tau):
    # tau = 0: the rate is the last slope (a = 1); tau = 0.5 s: a = dt / (dt + 0.5) = 2/3 for dt = 1 s.
    guard = IntegrityGuard(IntegrityConfig(rate_time_constant_s=tau))
    guard(0.0, 1.0, 100.0, 1.0, 1.0)
    a = 1.0 if tau == 0.0 else 2.0 / 3.0
    assert guard(1.0, 1.3, 100.0, 1.0, 1.0).hpl_at_stop_m == pytest.approx(1.3 + a * 0.3)


def test_guard_modes_and_speed_at_their_exact_thresholds():
    # Speed 0: the bound at the stop is the HPL itself, so each ratio HPL / AL is exact in binary.
    cfg = IntegrityConfig(slow_fraction=0.5, stop_fraction=1.0, resume_fraction=0.25, min_speed_fraction=0.25)
    guard, al = IntegrityGuard(cfg), 4.0
    d = guard(0.0, 1.0, al, 0.0, 1.0)  # ratio 0.25
    assert (d.mode, d.speed_scale, d.alert_limit_m, d.hpl_m) == ("nominal", 1.0, 4.0, 1.0)
    d = guard(1.0, 2.0, al, 0.0, 1.0)  # ratio 0.5 = slow_fraction: not above it, still nominal
    assert (d.mode, d.speed_scale) == ("nominal", 1.0)
    # Between slow and stop the speed falls linearly from 1 to min_speed_fraction: at the middle (1 + 0.25) / 2.
    d = guard(2.0, 3.0, al, 0.0, 1.0)  # ratio 0.75
    assert d.mode == "slow" and d.speed_scale == pytest.approx(0.625)
    d = guard(3.0, 3.96, al, 0.0, 1.0)  # ratio 0.99: nearly min_speed_fraction
    assert d.mode == "slow" and d.speed_scale == pytest.approx(1.0 - 0.98 * 0.75)
    assert guard.slowdowns == 1  # one slow-down, however many ticks it lasts
    d = guard(4.0, 4.0, al, 0.0, 1.0)  # ratio 1.0 = stop_fraction: stop
    assert (d.mode, d.speed_scale) == ("stop", 0.0) and guard.stops == 1 and guard.stopped_since == 4.0
    d = guard(5.0, 1.5, al, 0.0, 1.0)  # ratio 0.375: above resume_fraction, still stopped
    assert (d.mode, d.speed_scale) == ("stop", 0.0)
    d = guard(6.0, 1.0, al, 0.0, 1.0)  # ratio 0.25 = resume_fraction: resumes
    assert (d.mode, d.speed_scale) == ("nominal", 1.0) and guard.resumes == 1 and guard.stopped_since is None
    assert not guard.gave_up(1e6)
    guard(7.0, 4.0, al, 0.0, 1.0)
    guard(8.0, 0.5, al, 0.0, 1.0)
    assert (guard.stops, guard.resumes) == (2, 2)


def test_guard_without_an_alert_limit_stops():
    # AL <= 0: no room at all (the estimate is at or beyond the corridor's edge), whatever the HPL.
    for al in (0.0, -1.0):
        assert IntegrityGuard()(0.0, 0.01, al, 0.0, 1.0).mode == "stop"
    assert IntegrityGuard()(0.0, 0.01, 0.8, 0.0, 1.0).mode == "nominal"  # a small but positive AL is a ratio


def test_guard_gives_up_after_exactly_stop_wait_s():
    guard = IntegrityGuard(IntegrityConfig(stop_wait_s=20.0))
    assert not guard.gave_up(1e6)  # never stopped
    guard(10.0, 10.0, 1.0, 0.0, 1.0)
    assert guard.stopped_since == 10.0
    assert not guard.gave_up(25.0) and not guard.gave_up(29.999)
    assert guard.gave_up(30.0) and guard.gave_up(31.0)


def test_fault_bias_is_the_latest_refused_innovation_and_the_separation_after_a_reinitialisation():
    fb = FaultBias(gate_streak=3)
    origin = np.zeros(2)
    assert fb.bias_m(origin) == 0.0 and not fb.fault
    for k, x in enumerate((1.0, 7.0, np.float32(2.0)), start=1):
        fb.update(False, x)
        assert fb.bias_m(origin) == float(x) and isinstance(fb.bias_m(origin), float)  # from the first refusal
        assert fb.fault == (k >= 3)  # declared at exactly gate_streak refusals
    fb.update(True, 100.0)
    assert fb.bias_m(origin) == 0.0 and not fb.fault  # an accepted fix ends the streak
    # Re-initialised, leaving the estimate at (3, 4): the separation from it, carried by odometry, bounds the fault.
    fb.update(False, 2.0, reinitialised=True, prior_xy=np.array([3.0, 4.0, 0.1]))
    assert fb.bias_m(origin) == pytest.approx(5.0)
    fb.move(np.array([1.0, 0.0]))  # the abandoned estimate is now at (4, 4)
    assert fb.bias_m(np.array([4.0, 0.0])) == pytest.approx(4.0)
    fb.update(False, 9.0)  # a refusal larger than the separation
    assert fb.bias_m(np.array([4.0, 0.0])) == 9.0
    # Only the first re-initialisation sets the abandoned estimate; with reinit_separation off none does.
    fb.update(False, 1.0, reinitialised=True, prior_xy=np.array([100.0, 100.0]))
    assert fb.bias_m(np.array([4.0, 0.0])) == pytest.approx(4.0)
    off = FaultBias(gate_streak=3, reinit_separation=False)
    off.update(False, 2.0, reinitialised=True, prior_xy=np.array([3.0, 4.0]))
    assert off.bias_m(origin) == 0.0
    # Released (the faulty-fix hypothesis excluded): the separation is gone, odometry no longer carries it, a
    # refusal still counts, and the next re-initialisation keeps its own abandoned estimate.
    fb.update(True, 0.0)
    fb.release()
    assert fb.abandoned_xy is None and fb.bias_m(np.array([4.0, 0.0])) == 0.0
    fb.move(np.array([1.0, 0.0]))
    assert fb.abandoned_xy is None
    fb.update(False, 0.5)
    assert fb.bias_m(origin) == 0.5
    fb.update(False, 3.0, reinitialised=True, prior_xy=np.array([0.0, 6.0]))
    assert fb.bias_m(origin) == pytest.approx(6.0)


def test_fault_bias_reads_the_position_of_a_whole_state():
    # (docs/mutation.md, fourth round) Like update's prior_xy, move and bias_m take the first two entries of what
    # they are given, so a full state (x, y, theta, v) means its position.
    fb = FaultBias(gate_streak=3)
    fb.update(True, 0.5, reinitialised=True, prior_xy=np.array([3.0, 4.0, 0.1, 1.2]))
    fb.move(np.array([1.0, -1.0, 0.3, 0.0]))  # a state's change: the heading and speed parts are not a motion
    assert fb.bias_m(np.array([0.0, 0.0, 2.0, 1.0])) == pytest.approx(5.0)  # abandoned at (4, 3)
    assert fb.bias_m(np.array([4.0, 0.0, 2.0, 1.0])) == pytest.approx(3.0)


class OneBadViewRover(KinematicRover):
    """One fix 6 m off at ``t_bad``; then, while the rover stands within 1 m of where that was and looks the way
    it looked then (within 0.6 rad), no fix at all: a view whose three landmarks RAIM flags, as on pc2-p4
    rendered. Anywhere else, and facing elsewhere, the usual fixes."""

    def __init__(self, scenario, t_bad: float, seed: int = 0) -> None:
        super().__init__(scenario, 0.01, 0.001, self._fixes, seed, self._offset)
        self.t_bad, self.bad_pose = t_bad, None

    def _offset(self, t: float) -> np.ndarray:
        if self.bad_pose is None and t >= self.t_bad:
            self.bad_pose = self.x.copy()
            return np.array([0.0, 6.0])
        return np.zeros(2)

    def _fixes(self, t: float) -> bool:
        if self.bad_pose is None:
            return True
        near = float(np.hypot(*(self.x[:2] - self.bad_pose[:2]))) < 1.0
        facing = abs(math.remainder(self.x[2] - self.bad_pose[2], 2.0 * math.pi)) < 0.6
        return not (near and facing)


def _drive_bad_view(look_around: bool, seed: int):
    from secnav.guidance.look_around import LookAroundConfig

    scenario = load_scenario(BATTLEFIELD)
    path = scenario.safe_paths[0]
    geometry = build_safe_path(path)
    est = dataclasses.replace(EstimatorConfig(), process_sigma_xy=0.01, process_sigma_theta=0.001)
    defences = DefenceConfig(gate=True, integrity=True, look_around=LookAroundConfig(enabled=look_around))
    nav = Navigator(scenario, geometry, path.start_pose, None, NavigatorConfig(estimator=est, defences=defences))
    rover = OneBadViewRover(scenario, t_bad=10.0, seed=seed)
    truth, turning, every = [], [], scenario.capture_every
    for tick in range(int(150.0 / rover.dt)):
        wheels = nav.act(rover.observation(tick % every == 0))
        truth.append(rover.x[:2].copy())
        turning.append(nav.last.applied[0] == 0.0 and nav.last.applied[1] != 0.0)
        if nav.done:
            break
        rover.step(wheels)
    return nav, geometry, np.array(truth), np.array(turning)


def test_a_stopped_rover_looks_around_and_drives_on_when_its_one_view_gives_no_fix():
    # The refused 6 m fix's innovation enters the protection level (above the corridor's alert limit): stop. The
    # view it stopped with gives no fix, so standing still it never gets the accepted fix that clears it.
    for seed in (0, 1):
        stuck, geometry, truth, turning = _drive_bad_view(look_around=False, seed=seed)
        assert stuck.status == "safe_stop" and stuck.defences.counts["look_arounds"] == 0 and not turning.any()
        assert bool(np.all(geometry.contains(truth)))
        # Turning in place brings other views, their fixes are accepted, the protection level recovers.
        nav, geometry, truth, turning = _drive_bad_view(look_around=True, seed=seed)
        d = nav.defences
        assert nav.status == "goal", seed
        assert d.counts["look_arounds"] == 1 and d.guard.stops == 1 and d.guard.resumes == 1
        assert bool(np.all(geometry.contains(truth)))
        # Out and back, in place: beyond the 0.6 rad of the bad view (15 ticks at 0.04 rad), and the
        # rover did not drive while it turned.
        assert turning.sum() > 0.6 / 0.04
        spot = truth[turning]
        assert float(np.max(np.hypot(*(spot - spot.mean(axis=0)).T))) < 0.05  # the 0.01 m/sqrt(s) random walk
