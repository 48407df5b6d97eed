"""The EKF: against filterpy on the same model and data, NIS consistency, gating, angle wrapping."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter as FilterpyEKF
from scipy import stats

from secnav.estimation.ekf import H_POSITION, ExtendedKalmanFilter, UpdateResult
from secnav.estimation.motion import MotionLimits, ProcessNoise, jacobian_state, sample, step, wrap_angle

LIM = MotionLimits(v_max=3.0, a=1.0, d=2.0, m=0.6)
NOISE = ProcessNoise(sigma_x=0.1, sigma_y=0.1, sigma_theta=0.02, sigma_v=0.05)
DT = 0.1
P0 = np.diag([0.5, 0.5, 0.05, 0.1])


class _FilterpyBattlefield(FilterpyEKF):
    """filterpy's EKF predicts linearly (x <- F x + B u); its documented hook for a nonlinear model is predict_x.

    Here predict_x sets F to the motion model's Jacobian at the current estimate and x to the model's step, and
    filterpy's predict then does P <- F P F^T + Q with that F, as ours does.
    """

    def predict_x(self, u=0):
        s = self.x.ravel()
        self.F = jacobian_state(s, u, LIM, DT)
        self.x = step(s, u, LIM, DT).reshape(4, 1)


def _scripted_run(n_steps=200, fix_every=5, seed=3):
    """A true trajectory from the noisy model, its controls, and noisy position fixes with varying R."""
    rng = np.random.default_rng(seed)
    truth = np.array([2.0, -1.0, 0.3, 0.0])
    steps = []
    for k in range(n_steps):
        v_des = 2.5 if k < 80 else (0.8 if k < 140 else 2.0)  # accelerate, brake, accelerate again
        u = np.array([v_des, 0.04 * math.sin(k / 12.0) + (0.2 if 100 <= k < 110 else 0.0)])  # some clipped
        truth = sample(truth, u, LIM, DT, NOISE, 1.0, rng)
        fix = None
        if (k + 1) % fix_every == 0:
            a = rng.uniform(0.1, 0.6)
            b = rng.uniform(0.1, 0.6)
            rot = rng.uniform(0, math.pi)
            c, s = math.cos(rot), math.sin(rot)
            Rot = np.array([[c, -s], [s, c]])
            R = Rot @ np.diag([a * a, b * b]) @ Rot.T
            fix = (truth[:2] + rng.multivariate_normal(np.zeros(2), R), R)
        steps.append((u, fix, truth.copy()))
    return steps


def test_matches_filterpy_on_the_same_model_and_data():
    x0 = np.array([2.3, -0.7, 0.25, 0.1])
    ours = ExtendedKalmanFilter(x0, P0, LIM, NOISE, gate_probability=None)
    ref = _FilterpyBattlefield(dim_x=4, dim_z=2, dim_u=2)
    ref.x = x0.reshape(4, 1).copy()
    ref.P = P0.copy()
    ref.Q = NOISE.Q(DT)
    updates = 0
    for u, fix, _truth in _scripted_run():
        ours.predict(u, DT)
        ref.predict(u)
        np.testing.assert_allclose(ours.x, ref.x.ravel(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ours.P, ref.P, rtol=1e-9, atol=1e-12)
        if fix is not None:
            z, R = fix
            result = ours.update(z, R)
            ref.update(z.reshape(2, 1), HJacobian=lambda x: H_POSITION, Hx=lambda x: x[:2], R=R)
            assert result.accepted
            updates += 1
            np.testing.assert_allclose(ours.x, ref.x.ravel(), rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(ours.P, ref.P, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(ours.y, ref.y.ravel(), rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(ours.S, ref.S, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(ours.K, ref.K, rtol=1e-9, atol=1e-12)
            assert result.nis == pytest.approx((ref.y.T @ ref.SI @ ref.y).item(), rel=1e-9)
            assert result.nis == pytest.approx(ref.mahalanobis**2, rel=1e-9)
    assert updates == 40


def test_nis_is_chi_square_on_data_from_the_true_model():
    """Correct Q and R: NIS ~ chi2(2), so mean NIS * N ~ chi2(2N) and 95 % of NIS fall below chi2.ppf(0.95, 2).

    The rover drives circles for 4000 steps (theta crosses the seam many times), with a fix every 2nd step.
    """
    rng = np.random.default_rng(2024)
    R = np.array([[0.09, 0.03], [0.03, 0.16]])
    truth = np.array([0.0, 0.0, 1.0, 1.5])
    ekf = ExtendedKalmanFilter(truth + rng.multivariate_normal(np.zeros(4), P0), P0, LIM, NOISE, gate_probability=None)
    nis = []
    for k in range(4000):
        u = np.array([1.5, 0.03 + 0.02 * math.sin(k / 50.0)])
        truth = sample(truth, u, LIM, DT, NOISE, 1.0, rng)
        ekf.predict(u, DT)
        if k % 2 == 1:
            z = truth[:2] + rng.multivariate_normal(np.zeros(2), R)
            nis.append(ekf.update(z, R).nis)
        assert -math.pi < ekf.x[2] <= math.pi
    nis = np.array(nis)
    n = len(nis)
    assert n == 2000
    lo, hi = stats.chi2.ppf([0.005, 0.995], 2 * n) / n
    assert lo < nis.mean() < hi
    inside = np.mean(nis < stats.chi2.ppf(0.95, 2))
    assert 0.93 < inside < 0.97  # binomial sd 0.005 at n = 2000
    # And the estimate is actually good: heading error small, position within a few sigma.
    assert abs(wrap_angle(ekf.x[2] - truth[2])) < 0.1


def test_gate_rejects_a_fix_50_sigma_away_and_leaves_the_state():
    ekf = ExtendedKalmanFilter([0, 0, 0.5, 1.0], P0, LIM, NOISE)
    for _ in range(5):
        ekf.predict([1.0, 0.0], DT)
    x, P = ekf.x.copy(), ekf.P.copy()
    R = np.eye(2) * 0.04
    sigma = math.sqrt((ekf.P[:2, :2] + R)[0, 0])
    result = ekf.update(ekf.x[:2] + np.array([50 * sigma, 0.0]), R)
    assert isinstance(result, UpdateResult)
    assert not result.accepted
    assert result.gate == pytest.approx(stats.chi2.ppf(0.997, 2))
    assert result.nis >= 2500 * (1 - 1e-9)
    assert ekf.nis == result.nis
    np.testing.assert_array_equal(ekf.x, x)
    np.testing.assert_array_equal(ekf.P, P)
    assert ekf.K is None
    # A fix near the estimate passes the same gate.
    assert ekf.update(ekf.x[:2] + np.array([0.5 * sigma, 0.0]), R).accepted
    # The probability is configurable, and None disables the gate.
    assert ExtendedKalmanFilter([0, 0, 0, 0], P0, LIM, NOISE, gate_probability=0.9).gate(2) == pytest.approx(
        stats.chi2.ppf(0.9, 2)
    )
    open_gate = ExtendedKalmanFilter(x, P, LIM, NOISE, gate_probability=None)
    result = open_gate.update(x[:2] + np.array([50 * sigma, 0.0]), R)
    assert result.accepted and result.gate == math.inf
    assert not np.array_equal(open_gate.x, x)


def test_theta_stays_wrapped_across_the_seam():
    # Predictions turning through +pi.
    ekf = ExtendedKalmanFilter([0, 0, math.pi - 0.05, 1.0], P0, LIM, NOISE)
    for _ in range(20):
        ekf.predict([1.0, 0.05], DT)
        assert -math.pi < ekf.x[2] <= math.pi
    assert ekf.x[2] == pytest.approx(wrap_angle(math.pi - 0.05 + 20 * 0.05), abs=1e-9)
    # An update whose correction pushes theta over +pi (x and theta correlated in P).
    P = np.diag([1.0, 1.0, 0.1, 0.1])
    P[0, 2] = P[2, 0] = 0.3
    ekf = ExtendedKalmanFilter([0, 0, math.pi - 0.01, 1.0], P, LIM, NOISE)
    R = np.eye(2) * 0.01
    result = ekf.update([1.0, 0.0], R)
    assert result.accepted
    K = P @ H_POSITION.T @ np.linalg.inv(H_POSITION @ P @ H_POSITION.T + R)
    unwrapped = math.pi - 0.01 + (K @ np.array([1.0, 0.0]))[2]
    assert unwrapped > math.pi  # the test really crosses the seam
    assert -math.pi < ekf.x[2] <= math.pi
    assert ekf.x[2] == pytest.approx(unwrapped - 2 * math.pi, abs=1e-12)
    # The initial state is wrapped too.
    assert ExtendedKalmanFilter([0, 0, 3 * math.pi, 0], P0, LIM, NOISE).x[2] == pytest.approx(math.pi)


def test_speed_and_generic_updates():
    P = np.diag([0.5, 0.5, 0.05, 0.2])
    ekf = ExtendedKalmanFilter([0, 0, 0, 1.0], P, LIM, NOISE)
    result = ekf.update_speed(1.5, 0.05)
    assert result.accepted and result.gate == pytest.approx(stats.chi2.ppf(0.997, 1))
    gain = 0.2 / (0.2 + 0.05)
    assert ekf.x[3] == pytest.approx(1.0 + gain * 0.5, rel=1e-12)
    assert ekf.P[3, 3] == pytest.approx((1 - gain) * 0.2, rel=1e-12)
    np.testing.assert_array_equal(ekf.x[:3], [0, 0, 0])  # uncorrelated: nothing else moves
    assert result.nis == pytest.approx(0.25 / 0.25)

    # A heading measurement through update_generic, with an angle-aware residual hook.
    ekf = ExtendedKalmanFilter([0, 0, math.pi - 0.02, 1.0], P0, LIM, NOISE)
    calls = []

    def angle_residual(a, b):
        calls.append((a.copy(), b.copy()))
        return wrap_angle(a - b)

    res = ekf.update_generic(
        [-math.pi + 0.02],
        0.01,  # scalar R means R * I
        h=lambda x: x[2:3],
        H_jacobian=lambda x: np.array([[0.0, 0.0, 1.0, 0.0]]),
        residual=angle_residual,
    )
    assert res.accepted and len(calls) == 1
    assert ekf.y == pytest.approx([0.04])  # not -2 pi + 0.04
    g = 0.05 / 0.06
    assert ekf.x[2] == pytest.approx(wrap_angle(math.pi - 0.02 + g * 0.04), abs=1e-12)


def test_same_inputs_same_outputs():
    def run():
        ekf = ExtendedKalmanFilter([2.3, -0.7, 0.25, 0.1], P0, LIM, NOISE)
        out = []
        for u, fix, _ in _scripted_run(seed=11):
            ekf.predict(u, DT)
            if fix is not None:
                out.append(ekf.update(*fix))
            out.append((ekf.x.copy(), ekf.P.copy()))
        return out

    a, b = run(), run()
    for ra, rb in zip(a, b, strict=True):
        if isinstance(ra, UpdateResult):
            assert ra == rb
        else:
            np.testing.assert_array_equal(ra[0], rb[0])
            np.testing.assert_array_equal(ra[1], rb[1])


def test_prior_and_posterior_attributes():
    ekf = ExtendedKalmanFilter([0, 0, 0, 1.0], P0, LIM, NOISE)
    ekf.predict([1.0, 0.0], DT)
    np.testing.assert_array_equal(ekf.x_prior, ekf.x)
    ekf.update([0.3, 0.2], np.eye(2) * 0.1)
    np.testing.assert_array_equal(ekf.x_post, ekf.x)
    np.testing.assert_array_equal(ekf.P_post, ekf.P)
    assert np.all(np.linalg.eigvalsh(ekf.P) > 0) and np.array_equal(ekf.P, ekf.P.T)
    assert not np.array_equal(ekf.x_prior, ekf.x)


def test_bad_inputs_raise():
    with pytest.raises(ValueError):
        ExtendedKalmanFilter([0, 0, 0], P0, LIM, NOISE)
    with pytest.raises(ValueError):
        ExtendedKalmanFilter([0, 0, 0, 0], np.eye(3), LIM, NOISE)
    with pytest.raises(ValueError):
        ExtendedKalmanFilter([0, 0, 0, 0], P0, LIM, NOISE, gate_probability=1.0)
    ekf = ExtendedKalmanFilter([0, 0, 0, 0], P0, LIM, NOISE)
    with pytest.raises(ValueError):
        ekf.update([0, 0], np.eye(3))
    with pytest.raises(ValueError):
        ekf.update([0, 0], [[1.0, 0.5], [0.0, 1.0]])  # not symmetric
    with pytest.raises(ValueError):
        ekf.predict([1.0, 0.0], 0.0)


# --------------------------------------------------------------------------------------------- mutation-found gaps
# (docs/mutation.md) The gate and the per-call options, checked against scipy's chi-square quantiles, hand-built
# innovations and finite differences of the motion model.


def _innovation_of_nis(S: np.ndarray, nis: float, direction=(1.0, -0.4)) -> np.ndarray:
    """An innovation y with y^T S^-1 y = nis exactly."""
    d = np.asarray(direction[: len(S)], dtype=float)
    return d * math.sqrt(nis / float(d @ np.linalg.solve(S, d)))


@pytest.mark.parametrize("p", [0.5, 0.9, 0.99, 0.997, 0.9999])
def test_position_and_speed_gates_accept_exactly_the_nis_below_chi2_ppf(p):
    """For any gate probability p: NIS just under chi2.ppf(p, m) is fused, just over (and at 2x) is rejected."""
    x0, P, R = np.array([1.0, -2.0, 0.3, 1.2]), np.diag([0.4, 0.3, 0.02, 0.1]), np.array([[0.2, 0.05], [0.05, 0.1]])
    for m, S in ((2, P[:2, :2] + R), (1, P[3:, 3:] + 0.05)):
        gate = stats.chi2.ppf(p, m)
        for factor in (0.5, 0.999, 1.001, 1.5, 2.0 * 0.999, 2.5):
            ekf = ExtendedKalmanFilter(x0, P, LIM, NOISE, gate_probability=p)
            y = _innovation_of_nis(S, factor * gate)
            res = ekf.update(x0[:2] + y, R) if m == 2 else ekf.update_speed(x0[3] + y[0], 0.05)
            assert res.nis == pytest.approx(factor * gate, rel=1e-9)
            assert res.gate == pytest.approx(gate, rel=1e-12)
            assert res.accepted == (factor < 1.0), (m, p, factor)
            assert np.array_equal(ekf.x, x0) != res.accepted


def test_gated_false_fuses_what_the_gate_would_reject():
    x0, P = np.array([0.0, 0.0, 0.0, 1.0]), np.diag([0.1, 0.1, 0.01, 0.01])
    far = ExtendedKalmanFilter(x0, P, LIM, NOISE).update([30.0, 0.0], np.eye(2) * 0.01, gated=False)
    assert far.accepted and far.gate == math.inf
    speed = ExtendedKalmanFilter(x0, P, LIM, NOISE).update_speed(9.0, 0.01, gated=False)
    assert speed.accepted and speed.gate == math.inf
    lm = ExtendedKalmanFilter(x0, P, LIM, NOISE).update_landmark(
        (10.0, 0.0), 40.0, 1.0, np.diag([0.01, 1e-4]), gated=False
    )
    assert lm.accepted and lm.gate == math.inf
    # The same three through the gate are rejected.
    assert not ExtendedKalmanFilter(x0, P, LIM, NOISE).update([30.0, 0.0], np.eye(2) * 0.01).accepted
    assert not ExtendedKalmanFilter(x0, P, LIM, NOISE).update_speed(9.0, 0.01).accepted
    assert (
        not ExtendedKalmanFilter(x0, P, LIM, NOISE)
        .update_landmark((10.0, 0.0), 40.0, 1.0, np.diag([0.01, 1e-4]))
        .accepted
    )


def test_a_position_update_uses_the_residual_it_is_given():
    # A residual in a frame shifted by (1, 0): the fix (1, 0) then means "no innovation".
    ekf = ExtendedKalmanFilter([0, 0, 0, 1.0], P0, LIM, NOISE)
    res = ekf.update([1.0, 0.0], np.eye(2) * 0.1, residual=lambda z, h: z - h - np.array([1.0, 0.0]))
    assert res.accepted and res.nis == 0.0
    np.testing.assert_array_equal(ekf.x, [0, 0, 0, 1.0])


def test_a_landmark_given_as_a_column_is_the_same_landmark():
    x0, P, R = np.array([0.0, 0.0, 0.1, 1.0]), np.diag([0.1, 0.1, 0.01, 0.01]), np.diag([0.04, 1e-4])
    flat = ExtendedKalmanFilter(x0, P, LIM, NOISE)
    column = ExtendedKalmanFilter(x0, P, LIM, NOISE)
    flat.update_landmark([10.0, 3.0], 10.5, 0.2, R)
    column.update_landmark([[10.0], [3.0]], 10.5, 0.2, R)
    np.testing.assert_array_equal(flat.x, column.x)


def test_predict_uses_the_terrain_factor_and_the_given_q():
    """P <- F P F^T + Q with F the finite-difference Jacobian of the motion model at that terrain factor."""
    x0, u, tau = np.array([1.0, 2.0, 0.4, 1.5]), np.array([2.5, 0.05]), 0.6
    Q = np.diag([0.01, 0.02, 0.003, 0.004])
    Q[0, 1] = Q[1, 0] = 0.005
    F = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        F[:, j] = (step(x0 + e, u, LIM, DT, terrain_factor=tau) - step(x0 - e, u, LIM, DT, terrain_factor=tau)) / 2e-6
    ekf = ExtendedKalmanFilter(x0, P0, LIM, NOISE)
    ekf.predict(u, DT, Q=Q, terrain_factor=tau)
    np.testing.assert_allclose(ekf.x, step(x0, u, LIM, DT, terrain_factor=tau), atol=1e-12)
    np.testing.assert_allclose(ekf.P, F @ P0 @ F.T + Q, atol=1e-7)
    with pytest.raises(ValueError, match=r"^Q must have shape \(4, 4\), got \(3, 3\)$"):
        ekf.predict(u, DT, Q=np.eye(3))


def test_bad_matrices_are_named_and_float_noise_is_tolerated():
    with pytest.raises(ValueError, match=r"^P must have shape \(4, 4\), got \(3, 3\)$"):
        ExtendedKalmanFilter([0, 0, 0, 0], np.eye(3), LIM, NOISE)
    bad = np.eye(4)
    bad[0, 1] = math.nan
    with pytest.raises(ValueError, match=r"^P must be finite$"):
        ExtendedKalmanFilter([0, 0, 0, 0], bad, LIM, NOISE)
    ekf = ExtendedKalmanFilter([0, 0, 0, 0], P0, LIM, NOISE)
    for asym in ([[1.0, 0.5], [0.0, 1.0]], [[2.0, 1.0 + 1e-7], [1.0, 2.0]], [[1e-3, 1e-10], [0.0, 1e-3]]):
        with pytest.raises(ValueError, match=r"^R must be symmetric$"):
            ekf.update([0.0, 0.0], asym)
    assert ekf.update([0.0, 0.0], [[1.0, 1e-13], [0.0, 1.0]]).accepted  # rounding-level asymmetry is fine


def test_an_integer_start_state_is_wrapped_as_a_float():
    ekf = ExtendedKalmanFilter([0, 0, 4, 1], P0, LIM, NOISE)
    assert ekf.x[2] == pytest.approx(4 - 2 * math.pi)


def test_a_fresh_filter_has_no_innovation_yet_and_bad_options_are_named():
    ekf = ExtendedKalmanFilter([0, 0, 0, 0], P0, LIM, NOISE)
    assert (ekf.y, ekf.S, ekf.K, ekf.nis) == (None, None, None, None)  # documented: None before the first update
    for p in (0.0, 1.0, -0.5):
        with pytest.raises(ValueError, match=rf"^gate_probability must be in \(0, 1\) or None, got {p!r}$"):
            ExtendedKalmanFilter([0, 0, 0, 0], P0, LIM, NOISE, gate_probability=p)
    with pytest.raises(ValueError, match=r"^z must be a vector, got shape \(2, 2\)$"):
        ekf.update(np.zeros((2, 2)), np.eye(2))
    # update_generic gates by default: a 50-sigma speed is refused.
    res = ekf.update_generic([50.0], [[0.01]], lambda x: x[3:4], lambda x: np.array([[0.0, 0.0, 0.0, 1.0]]))
    assert not res.accepted


def test_a_landmark_bearing_across_the_seam_is_a_small_innovation():
    # Landmark behind the rover: predicted bearing -pi + 0.01, measured pi - 0.01 (0.02 rad apart, not 2 pi).
    x0 = np.array([0.0, 0.0, 0.0, 0.0])
    lm = (-10.0, 10.0 * math.tan(-0.01))
    r, b = 10.0 / math.cos(0.01), math.pi - 0.01
    res = ExtendedKalmanFilter(x0, P0, LIM, NOISE).update_landmark(lm, r, b, np.diag([0.01, 0.02**2]))
    assert res.accepted and res.nis < 2.0


def test_h_and_the_residual_may_return_columns():
    # update_generic's contract is "(m,)"-like: a column from h or from the residual is the same measurement.
    x0, R, z = np.array([1.0, 2.0, 0.0, 0.0]), np.eye(2) * 0.1, np.array([1.5, 1.8])
    flat = ExtendedKalmanFilter(x0, P0, LIM, NOISE)
    flat.update(z, R)
    column_h = ExtendedKalmanFilter(x0, P0, LIM, NOISE)
    column_h.update_generic(z, R, lambda x: x[:2].reshape(2, 1), lambda x: H_POSITION)
    column_y = ExtendedKalmanFilter(x0, P0, LIM, NOISE)
    column_y.update_generic(z, R, lambda x: x[:2], lambda x: H_POSITION, residual=lambda a, b: (a - b).reshape(2, 1))
    np.testing.assert_array_equal(column_h.x, flat.x)
    np.testing.assert_array_equal(column_y.x, flat.x)


def test_the_default_q_is_the_noise_q_of_each_dt_and_of_the_noise_in_use():
    """P <- F P F^T + noise.Q(dt) at every step, whatever dt and noise came before (Q is cached per pair)."""
    ekf = ExtendedKalmanFilter([1.0, 2.0, 0.4, 1.5], P0, LIM, NOISE)
    other = ProcessNoise(sigma_x=0.4, sigma_y=0.2, sigma_theta=0.1, sigma_v=0.3)
    u = np.array([2.5, 0.05])
    for dt, noise in ((0.1, NOISE), (0.25, NOISE), (0.1, NOISE), (0.1, other), (0.25, other), (0.1, NOISE)):
        ekf.noise = noise
        x, P = ekf.x.copy(), ekf.P.copy()
        F = jacobian_state(x, u, LIM, dt)
        ekf.predict(u, dt)
        np.testing.assert_allclose(ekf.x, step(x, u, LIM, dt), atol=1e-12)
        np.testing.assert_allclose(ekf.P, F @ P @ F.T + noise.Q(dt), rtol=1e-12, atol=1e-15)


def test_every_size_of_r_must_be_finite_and_symmetric():
    ekf = ExtendedKalmanFilter([0, 0, 0, 1.0], P0, LIM, NOISE)
    for bad in ([[math.nan]], [[math.inf]]):
        with pytest.raises(ValueError, match=r"^R must be finite$"):
            ekf.update_generic([1.0], bad, lambda x: x[3:4], lambda x: np.array([[0.0, 0.0, 0.0, 1.0]]))
    for bad in ([[1.0, 0.0], [0.0, math.nan]], [[1.0, -math.inf], [-math.inf, 1.0]], [[math.inf, 0.0], [0.0, 1.0]]):
        with pytest.raises(ValueError, match=r"^R must be finite$"):
            ekf.update([0.0, 0.0], bad)
    # Every 2 x 2 of entries 0, 1, 2 whose off-diagonal entries differ, however its other entries coincide.
    for a, b, c, d in itertools.product((0.0, 1.0, 2.0), repeat=4):
        if b != c:
            with pytest.raises(ValueError, match=r"^R must be symmetric$"):
                ekf.update([0.0, 0.0], [[a, b], [c, d]])
    np.testing.assert_array_equal(ekf.x, [0, 0, 0, 1.0])  # nothing was fused
    assert ekf.update_speed(1.0, 0.01).accepted  # a 1 x 1 R is symmetric


def test_q_and_p_must_be_finite_and_symmetric_to_rounding():
    ekf = ExtendedKalmanFilter([0, 0, 0, 1.0], P0, LIM, NOISE)
    Q = np.diag([0.01, 0.02, 0.003, 0.004])
    for i, j in ((0, 3), (2, 1), (3, 2)):
        bad = Q.copy()
        bad[i, j] += 1e-3
        with pytest.raises(ValueError, match=r"^Q must be symmetric$"):
            ekf.predict([1.0, 0.0], DT, Q=bad)
        bad[i, j] = math.inf
        with pytest.raises(ValueError, match=r"^Q must be finite$"):
            ekf.predict([1.0, 0.0], DT, Q=bad)
    close = Q.copy()
    close[0, 3] = 1e-15  # rounding-level asymmetry
    F = jacobian_state(ekf.x, [1.0, 0.0], LIM, DT)
    P = ekf.P.copy()
    ekf.predict([1.0, 0.0], DT, Q=close)
    np.testing.assert_allclose(ekf.P, F @ P @ F.T + Q, rtol=1e-12, atol=1e-13)
    asym = P0.copy()
    asym[1, 2] = 0.01
    with pytest.raises(ValueError, match=r"^P must be symmetric$"):
        ExtendedKalmanFilter([0, 0, 0, 0], asym, LIM, NOISE)


def test_a_three_dimensional_r_must_be_symmetric_in_every_pair():
    ekf = ExtendedKalmanFilter([0, 0, 0, 1.0], P0, LIM, NOISE)
    h, H = (lambda x: x[:3]), (lambda x: np.eye(4)[:3])
    for i, j in ((0, 1), (0, 2), (1, 2), (2, 0)):
        R = np.eye(3)
        R[i, j] = 0.3
        with pytest.raises(ValueError, match=r"^R must be symmetric$"):
            ekf.update_generic([0.1, 0.0, 0.0], R, h, H)
    R = np.eye(3)
    R[1, 2] = math.nan
    with pytest.raises(ValueError, match=r"^R must be finite$"):
        ekf.update_generic([0.1, 0.0, 0.0], R, h, H)
    assert ekf.update_generic([0.1, 0.0, 0.0], np.eye(3), h, H).accepted


@pytest.mark.parametrize("p", [0.9, 0.997, 0.9999])
def test_a_nis_of_exactly_the_gate_is_accepted(p):
    """A measurement is rejected only beyond chi2.ppf(p, m) (the module docstring): at it, it is fused."""
    gate = stats.chi2.ppf(p, 1)
    y = math.sqrt(gate)
    assert y * y == gate  # for these p the square root squares back exactly; S = 0.5 + 0.5 = 1: NIS = y^2
    at = ExtendedKalmanFilter([0, 0, 0, 0.0], np.diag([1.0, 1.0, 1.0, 0.5]), LIM, NOISE, gate_probability=p)
    res = at.update_speed(y, 0.5)
    assert res.nis == res.gate == gate and res.accepted
    above = ExtendedKalmanFilter([0, 0, 0, 0.0], np.diag([1.0, 1.0, 1.0, 0.5]), LIM, NOISE, gate_probability=p)
    assert not above.update_speed(float(np.nextafter(y, math.inf)), 0.5).accepted
