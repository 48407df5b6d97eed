"""The battlefield motion model: each branch, closed-form rollouts, Jacobians, noise statistics."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from secnav.estimation.motion import (
    MotionLimits,
    ProcessNoise,
    jacobian_control,
    jacobian_state,
    sample,
    step,
    wrap_angle,
)

LIM = MotionLimits(v_max=3.0, a=1.0, d=2.0, m=0.5)
DT = 0.1


def v_next(v, v_des, tau=1.0):
    return step([0.0, 0.0, 0.0, v], [v_des, 0.0], LIM, DT, terrain_factor=tau)[3]


# ------------------------------------------------------------------------------------------ velocity update


@pytest.mark.parametrize(
    ("v", "v_des", "tau", "expected", "branch"),
    [
        (1.0, 2.0, 1.0, 1.1, "accelerate: v + a dt"),
        (1.95, 2.0, 1.0, 2.0, "accelerate, capped by v_desired"),
        (2.95, 5.0, 1.0, 3.0, "accelerate, capped by v_max"),
        (2.0, 1.0, 1.0, 1.8, "decelerate: v - d dt"),
        (1.1, 1.0, 1.0, 1.0, "decelerate, floored at v_desired"),
        (0.1, -1.0, 1.0, 0.0, "decelerate, floored at 0"),
        (0.1, 0.0, 1.0, 0.0, "stop command"),
        (1.5, 1.5, 1.0, 1.5, "v_desired == v keeps v"),
        (0.0, 0.0, 1.0, 0.0, "at rest stays at rest"),
        (1.0, 2.0, 0.5, 1.05, "terrain halves the acceleration"),
        (1.45, 3.0, 0.5, 1.5, "terrain caps the top speed at tau v_max"),
        (2.0, 3.0, 0.5, 1.8, "faster than the terrain's top speed: brakes at d"),
        (1.6, 3.0, 0.5, 1.5, "... down to tau v_max, not below"),
        (2.0, 1.0, 0.5, 1.8, "terrain does not scale the deceleration"),
    ],
)
def test_velocity_branches(v, v_des, tau, expected, branch):
    assert v_next(v, v_des, tau) == pytest.approx(expected, abs=1e-15), branch


def test_velocity_matches_paper_equation_on_the_reachable_domain():
    """For tau = 1 and 0 <= v <= v_max the rule is exactly eq. vel_update."""
    rng = np.random.default_rng(0)
    for v, v_des in zip(rng.uniform(0, LIM.v_max, 2000), rng.uniform(-1, 5, 2000), strict=True):
        paper = min(v + LIM.a * DT, v_des, LIM.v_max) if v_des > v else max(v - LIM.d * DT, v_des, 0.0)
        assert v_next(v, v_des) == paper


# ------------------------------------------------------------------------------------------ heading, position


@pytest.mark.parametrize(
    ("dtheta", "applied"), [(0.03, 0.03), (-0.03, -0.03), (0.2, 0.05), (-0.2, -0.05), (0.05, 0.05), (0.0, 0.0)]
)
def test_heading_change_is_clipped_to_m_dt(dtheta, applied):
    s = step([0.0, 0.0, 0.3, 0.0], [0.0, dtheta], LIM, DT)
    assert s[2] == pytest.approx(0.3 + applied, abs=1e-15)


def test_heading_wraps_across_the_seam():
    s = step([0.0, 0.0, math.pi - 0.01, 1.0], [1.0, 0.03], LIM, DT)
    assert s[2] == pytest.approx(-math.pi + 0.02, abs=1e-12)
    s = step([0.0, 0.0, -math.pi + 0.01, 1.0], [1.0, -0.03], LIM, DT)
    assert s[2] == pytest.approx(math.pi - 0.02, abs=1e-12)


def test_position_uses_the_new_speed_and_heading():
    s0 = np.array([1.0, -2.0, 0.4, 1.0])
    s1 = step(s0, [2.0, 0.2], LIM, DT)  # v: 1 -> 1.1, theta: 0.4 -> 0.45
    assert s1[3] == pytest.approx(1.1) and s1[2] == pytest.approx(0.45)
    assert s1[0] == pytest.approx(1.0 + 1.1 * DT * math.cos(0.45), abs=1e-15)
    assert s1[1] == pytest.approx(-2.0 + 1.1 * DT * math.sin(0.45), abs=1e-15)


def test_straight_rollout_matches_closed_form():
    """From rest, v_des = 2: v_k = 0.1 k until k = 20, then 2; x is the running sum of v_k dt."""
    theta = 0.7
    s = np.array([5.0, 6.0, theta, 0.0])
    for k in range(1, 301):
        s = step(s, [2.0, 0.0], LIM, DT)
        dist = 0.01 * k * (k + 1) / 2 if k <= 20 else 0.01 * 20 * 21 / 2 + (k - 20) * 2.0 * DT
        assert s[3] == pytest.approx(min(0.1 * k, 2.0), abs=1e-12)
        np.testing.assert_allclose(s[:2], [5.0 + dist * math.cos(theta), 6.0 + dist * math.sin(theta)], atol=1e-9)


def test_turning_rollout_matches_closed_form():
    """Constant speed and turn: theta_k = theta_0 + k delta, and the positions are sums of a geometric series.

    sum_{i=1..k} cos(theta_0 + i delta) = sin(k delta / 2) / sin(delta / 2) * cos(theta_0 + (k + 1) delta / 2).
    3000 steps go around several times, so theta crosses the +-pi seam repeatedly.
    """
    v, delta, th0 = 2.0, 0.04, -2.5
    s = np.array([0.0, 0.0, th0, v])
    for k in range(1, 3001):
        s = step(s, [v, delta], LIM, DT)
        if k % 37 == 0 or k == 3000:
            g = math.sin(k * delta / 2) / math.sin(delta / 2)
            mid = th0 + (k + 1) * delta / 2
            np.testing.assert_allclose(s[:2], [v * DT * g * math.cos(mid), v * DT * g * math.sin(mid)], atol=1e-9)
            assert wrap_angle(s[2] - (th0 + k * delta)) == pytest.approx(0.0, abs=1e-9)
            assert -math.pi < s[2] <= math.pi


def test_wrap_angle():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-1e-20) == -1e-20
    assert wrap_angle(2 * math.pi + 0.5) == pytest.approx(0.5)
    a = wrap_angle(np.linspace(-50, 50, 10001))
    assert isinstance(a, np.ndarray) and np.all(a > -math.pi) and np.all(a <= math.pi)
    assert np.allclose(np.cos(a), np.cos(np.linspace(-50, 50, 10001)))


def test_config_is_frozen_and_validated():
    with pytest.raises(AttributeError):
        LIM.v_max = 1.0  # type: ignore[misc]
    for bad in ({"v_max": 0.0}, {"a": -1.0}, {"d": math.nan}, {"m": math.inf}):
        with pytest.raises(ValueError):
            MotionLimits(**{"v_max": 1.0, "a": 1.0, "d": 1.0, "m": 1.0, **bad})
    with pytest.raises(ValueError):
        ProcessNoise(0.1, -0.1, 0.1, 0.1)
    assert MotionLimits.from_limits(SimpleNamespace(v_max=2, a=1, d=1.5, m=0.8)) == MotionLimits(2.0, 1.0, 1.5, 0.8)
    with pytest.raises(ValueError):
        step([0, 0, 0], [1, 0], LIM, DT)
    with pytest.raises(ValueError):
        step([0, 0, 0, 0], [1, 0], LIM, 0.0)
    with pytest.raises(ValueError):
        step([0, 0, 0, 0], [1, 0], LIM, DT, terrain_factor=0.0)


# ------------------------------------------------------------------------------------------ Jacobians


def _margins(state, control, lim, dt, tau):
    """Distances of every min/max/clip argument from its switching point (kinks of the piecewise model)."""
    v, (v_des, dtheta) = state[3], control
    cap = tau * lim.v_max
    target = min(v_des, cap)
    out = [abs(v_des - cap), abs(target - v), abs(abs(dtheta) - lim.m * dt)]
    if target > v:
        out.append(abs(v + tau * lim.a * dt - target))
    else:
        out += [abs(target), abs(v - lim.d * dt - max(target, 0.0))]
    return out


def _fd(fn, x0, h=1e-6):
    cols = []
    for i in range(len(x0)):
        e = np.zeros(len(x0))
        e[i] = h
        diff = fn(x0 + e) - fn(x0 - e)
        diff[2] = wrap_angle(diff[2])  # theta is periodic; the difference is small, not ~2 pi
        cols.append(diff / (2 * h))
    return np.stack(cols, axis=1)


limits_st = st.builds(
    MotionLimits,
    v_max=st.floats(0.5, 15.0),
    a=st.floats(0.1, 5.0),
    d=st.floats(0.1, 8.0),
    m=st.floats(0.1, 3.0),
)


@settings(max_examples=300, deadline=None)
@given(
    lim=limits_st,
    dt=st.floats(0.01, 0.5),
    tau=st.floats(0.2, 1.0),
    xy=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    theta=st.floats(-math.pi, math.pi),
    v_frac=st.floats(0.0, 1.2),
    vdes_frac=st.floats(-0.3, 1.4),
    turn_frac=st.floats(-2.0, 2.0),
)
def test_jacobians_match_central_differences(lim, dt, tau, xy, theta, v_frac, vdes_frac, turn_frac):
    state = np.array([xy[0], xy[1], theta, v_frac * lim.v_max])
    control = np.array([vdes_frac * lim.v_max, turn_frac * lim.m * dt])
    if min(_margins(state, control, lim, dt, tau)) < 1e-4:
        return  # at or near a kink the one-sided derivatives differ; the convention is tested separately

    def f_state(s):
        return step(s, control, lim, dt, terrain_factor=tau)

    def f_control(u):
        return step(state, u, lim, dt, terrain_factor=tau)

    F = jacobian_state(state, control, lim, dt, terrain_factor=tau)
    B = jacobian_control(state, control, lim, dt, terrain_factor=tau)
    np.testing.assert_allclose(F, _fd(f_state, state), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(B, _fd(f_control, control), rtol=1e-6, atol=1e-8)


def test_jacobian_branch_convention_at_kinks():
    """At an exact tie the bound is the active branch: derivative 0 in v (and 1 in v_desired where it binds)."""
    lim = MotionLimits(v_max=3.0, a=1.0, d=2.0, m=0.5)
    # v + a dt == v_des exactly (0.5 + 0.5 = 1.0 in binary): v_desired binds.
    F = jacobian_state([0, 0, 0, 0.5], [1.0, 0.0], lim, 0.5)
    B = jacobian_control([0, 0, 0, 0.5], [1.0, 0.0], lim, 0.5)
    assert F[3, 3] == 0.0 and B[3, 0] == 1.0
    # v_des == v: the decelerate case with v_desired binding.
    assert jacobian_state([0, 0, 0, 1.0], [1.0, 0.0], lim, 0.1)[3, 3] == 0.0
    # Heading change exactly at m dt: the clip binds.
    assert jacobian_control([0, 0, 0, 1.0], [1.0, 0.25], lim, 0.5)[2, 1] == 0.0
    # Strictly inside every bound: the rate terms are active.
    assert jacobian_state([0, 0, 0, 1.0], [2.0, 0.0], lim, 0.1)[3, 3] == 1.0
    assert jacobian_control([0, 0, 0, 1.0], [1.0, 0.01], lim, 0.1)[2, 1] == 1.0
    # Capped by v_max: nothing in v or v_desired moves v_{t+1}.
    assert jacobian_state([0, 0, 0, 2.95], [5.0, 0.0], lim, 0.1)[3, 3] == 0.0
    assert jacobian_control([0, 0, 0, 2.95], [5.0, 0.0], lim, 0.1)[3, 0] == 0.0


# ------------------------------------------------------------------------------------------ noise


NOISE = ProcessNoise(sigma_x=0.3, sigma_y=0.2, sigma_theta=0.05, sigma_v=0.1)


def test_Q_is_diagonal_and_scales_with_dt():
    np.testing.assert_allclose(NOISE.Q(0.1), np.diag([0.09, 0.04, 0.0025, 0.01]) * 0.1, rtol=1e-15)
    np.testing.assert_allclose(NOISE.Q(0.2), 2 * NOISE.Q(0.1), rtol=1e-15)


def test_sample_statistics_match_step_and_Q():
    rng = np.random.default_rng(12345)
    state, control, dt = np.array([3.0, -1.0, 0.8, 1.5]), np.array([2.0, 0.02]), 0.1
    n = 20000
    draws = np.array([sample(state, control, LIM, dt, NOISE, 1.0, rng) for _ in range(n)])
    mean = step(state, control, LIM, dt)
    Q = NOISE.Q(dt)
    sd = np.sqrt(np.diag(Q))
    # Mean: within 4 standard errors per component.
    assert np.all(np.abs(draws.mean(axis=0) - mean) < 4 * sd / math.sqrt(n))
    # Covariance: each variance within the chi-square 99.9 % interval, correlations within 4 / sqrt(n).
    cov = np.cov(draws, rowvar=False)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n - 1) / (n - 1)
    assert np.all((np.diag(cov) / np.diag(Q) > lo) & (np.diag(cov) / np.diag(Q) < hi))
    corr = cov / np.outer(np.sqrt(np.diag(cov)), np.sqrt(np.diag(cov)))
    assert np.all(np.abs(corr - np.eye(4)) < 4 / math.sqrt(n))


def test_sample_with_terrain_uses_the_terrain_step():
    rng = np.random.default_rng(7)
    zero = ProcessNoise(0.0, 0.0, 0.0, 0.0)
    s = sample([0, 0, 0, 1.0], [3.0, 0.0], LIM, 0.1, zero, 0.4, rng)
    np.testing.assert_array_equal(s, step([0, 0, 0, 1.0], [3.0, 0.0], LIM, 0.1, terrain_factor=0.4))
    assert s[3] == pytest.approx(1.04)


def test_same_seed_same_samples():
    def run(seed):
        rng = np.random.default_rng(seed)
        s = np.array([0.0, 0.0, 0.0, 0.0])
        out = []
        for k in range(200):
            s = sample(s, [2.0, 0.05 * math.sin(k / 10)], LIM, DT, NOISE, 0.8, rng)
            out.append(s)
        return np.array(out)

    np.testing.assert_array_equal(run(42), run(42))
    assert not np.array_equal(run(42), run(43))


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_scalar_fast_path_equals_the_array_path(x):
    assert wrap_angle(x) == float(wrap_angle(np.array([x]))[0])


def test_bad_limits_and_noise_are_named_with_their_bound():
    # (docs/mutation.md) The message names class, field, the bound that applies and the value.
    with pytest.raises(ValueError, match=r"^MotionLimits\.d must be finite and > 0, got 0\.0$"):
        MotionLimits(v_max=1.0, a=1.0, d=0.0, m=1.0)
    with pytest.raises(ValueError, match=r"^ProcessNoise\.sigma_y must be finite and >= 0, got -0\.1$"):
        ProcessNoise(0.1, -0.1, 0.1, 0.1)


def test_sample_is_the_step_plus_the_documented_draw():
    # The docstring's contract: step(...) + [sx, sy, st, sv] sqrt(dt) * rng.standard_normal(4), theta wrapped.
    x, u, noise = np.array([1.0, 2.0, 3.1, 1.0]), np.array([1.5, 0.05]), ProcessNoise(0.3, 0.2, 0.5, 0.1)
    eps = np.random.default_rng(3).standard_normal(4)
    expected = step(x, u, LIM, 0.1, terrain_factor=0.8) + np.array([0.3, 0.2, 0.5, 0.1]) * math.sqrt(0.1) * eps
    expected[2] = wrap_angle(expected[2])
    got = sample(x, u, LIM, 0.1, noise, 0.8, np.random.default_rng(3))
    np.testing.assert_allclose(got, expected, atol=1e-12)


# The docstring's tie rule: at an exact tie of a rate and a limit, the limit is the active branch, so the derivative
# is the limit's. Each case below is an exact tie in binary floating point.
TIE = MotionLimits(v_max=3.0, a=0.5, d=2.0, m=0.5)


def test_at_a_tie_the_limit_is_the_active_branch():
    dt = 0.125
    # Cap: v_des == v_max and v within a dt of it: d v1 / d v_des = 0 (the cap does not move with v_des).
    assert jacobian_control([0, 0, 0, 2.95], [3.0, 0.0], TIE, dt)[3, 0] == 0.0
    # Braking onto the target exactly (1.25 - 2 * 0.125 = 1): d v1 / d v = 0, d v1 / d v_des = 1.
    assert jacobian_state([0, 0, 0, 1.25], [1.0, 0.0], TIE, dt)[3, 3] == 0.0
    assert jacobian_control([0, 0, 0, 1.25], [1.0, 0.0], TIE, dt)[3, 0] == 1.0
    # Target 0: the no-reversing floor and the target tie; the floor is the limit, d v1 / d v_des = 0.
    assert jacobian_control([0, 0, 0, 0.1], [0.0, 0.0], TIE, dt)[3, 0] == 0.0
    assert jacobian_control([0, 0, 0, 0.0], [0.0, 0.0], TIE, dt)[3, 0] == 0.0  # at rest, asked to stay
    # Turning exactly at +-m dt: the clip is active, d dtheta_applied / d dtheta = 0.
    for sign in (1.0, -1.0):
        assert jacobian_control([0, 0, 0, 1.0], [1.0, sign * 0.0625], TIE, dt)[2, 1] == 0.0


def test_acceleration_is_tau_a_dt_per_step():
    # a = 0.5, tau = 0.8: from rest 0.8 * 0.5 * 0.1 = 0.04 m/s in one step.
    assert step([0.0, 0.0, 0.0, 0.0], [1.0, 0.0], TIE, 0.1, terrain_factor=0.8)[3] == pytest.approx(0.04, rel=1e-12)


def test_bad_steps_are_named_with_the_allowed_range():
    with pytest.raises(ValueError, match=r"^dt must be finite and > 0, got 0\.0$"):
        step([0, 0, 0, 0], [1, 0], TIE, 0.0)
    with pytest.raises(ValueError, match=r"^state must be \[x, y, theta, v\], got shape \(3,\)$"):
        step([0, 0, 0], [1, 0], TIE, 0.1)
    with pytest.raises(ValueError, match=r"^control must be \[v_desired, dtheta\], got shape \(3,\)$"):
        step([0, 0, 0, 0], [1, 0, 0], TIE, 0.1)
    for tau in (0.0, 1.5):
        with pytest.raises(ValueError, match=rf"^terrain_factor must be in \(0, 1\], got {tau!r}$"):
            step([0, 0, 0, 0], [1, 0], TIE, 0.1, terrain_factor=tau)
    # Integer input is ordinary input.
    np.testing.assert_array_equal(
        step([0, 0, 3, 1], [2, 0], TIE, 0.1), step([0.0, 0.0, 3.0, 1.0], [2.0, 0.0], TIE, 0.1)
    )
