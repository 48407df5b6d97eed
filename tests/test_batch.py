"""The batched estimators, motion step and trilateration against their scalar originals, row by row.

Fast unit tests (a few hundred small steps, no world): each batched class runs beside one scalar object per row,
fed the same commands, fixes and headings, and must give the same states, covariances, verdicts and counters;
the motion step's by-products against the scalar model's Jacobian. tests/test_kinematic.py compares whole trials.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import norm

from secnav.description.geometry import wrap_angle
from secnav.estimation import batch as eb
from secnav.estimation import motion
from secnav.estimation.estimators import EkfEstimator, EstimatorConfig, FixEstimator
from secnav.perception.batch_trilateration import CODES, trilaterate_batch
from secnav.perception.trilateration import Fix, RangeMeasurement, trilaterate

LIM = motion.MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.6)
START = (3.0, -2.0, 3.1)  # a heading near pi: the wraps matter


def _opt(a: float) -> float | None:
    """A batched NaN is the scalar API's None (no heading, no sigma)."""
    return None if not math.isfinite(a) else float(a)


def _fixes(rng, x: np.ndarray, k: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One frame's fixes for n rows around the estimates x, in five kinds of rows (by row index mod 5): no fix,
    a good fix, a fix 15 m off that agrees from frame to frame (the gate refuses it until the run of agreeing
    refusals re-initialises), one 15 m off that scatters (refused, never re-initialised), a good fix with a far
    heading (the heading gate refuses it)."""
    kind = np.arange(n) % 5
    z = x[:, :2] + rng.normal(0.0, 0.3, (n, 2))
    z[kind == 2] += np.array([15.0, 0.0]) if k >= 4 else 0.0
    z[kind == 3] += (np.array([0.0, 15.0]) + rng.normal(0.0, 3.0, (n, 2)))[kind == 3] if k >= 4 else 0.0
    z[kind == 0] = np.nan
    a = rng.uniform(0.05, 0.4, n)
    b = rng.uniform(0.05, 0.4, n)
    rho = rng.uniform(-0.6, 0.6, n)
    R = np.stack([np.stack([a * a, rho * a * b], -1), np.stack([rho * a * b, b * b], -1)], 1)
    heading = np.asarray(wrap_angle(x[:, 2] + rng.normal(0.0, 0.02, n)), dtype=float)
    heading[kind == 4] = np.asarray(wrap_angle(x[kind == 4, 2] + 2.5), dtype=float)
    heading[rng.random(n) < 0.2] = np.nan
    sigma = rng.choice([np.nan, 0.001, 0.01, 0.05], n)  # NaN and below the floor: the floor
    return z, R, heading, sigma


def _commands(rng, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v_des = rng.choice([0.0, 0.4, 1.5, 2.0, -0.3], n) + rng.uniform(0.0, 0.1, n)
    dtheta = rng.uniform(-0.1, 0.1, n)
    odo = rng.uniform(0.0, 1.6, n)
    return v_des, dtheta, odo


def _check_ekf(batch: eb.BatchEkf, scalar: list[EkfEstimator]) -> None:
    for i, s in enumerate(scalar):
        np.testing.assert_allclose(batch.x[i], s.state, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(batch.P[i], s.covariance, rtol=1e-8, atol=1e-13)
        assert batch.rejected_in_a_row[i] == s.rejected_in_a_row
        assert batch.reinitialisations[i] == s.reinitialisations


@pytest.mark.parametrize(
    "config",
    [
        EstimatorConfig(),
        EstimatorConfig(fuse_heading=False, max_consecutive_rejections=3, reinit_spread_m=2.0),
        EstimatorConfig(gate_probability=None, init_sigma_xy_m=0.2, process_sigma_v=0.1),
    ],
    ids=["default", "no-heading", "ungated"],
)
def test_the_batched_ekf_is_the_scalar_ekf_row_by_row(config):
    n = 20
    rng = np.random.default_rng(1)
    batch = eb.make_batch_estimator("ekf", START, n, LIM, config)
    assert isinstance(batch, eb.BatchEkf) and batch.name == "ekf"
    scalar = [EkfEstimator(START, LIM, config) for _ in range(n)]
    _check_ekf(batch, scalar)
    accepted_kinds, reinit = set(), 0
    for k in range(40):
        dt = 0.1 if k % 7 else 0.2  # two step lengths: two process noises
        v_des, dtheta, odo = _commands(rng, len(scalar))
        batch.predict(v_des, dtheta, dt, odo)
        for i, s in enumerate(scalar):
            s.predict(float(v_des[i]), float(dtheta[i]), dt, float(odo[i]))
        _check_ekf(batch, scalar)
        if k % 2:
            continue
        z, R, heading, sigma = _fixes(rng, batch.x, k, len(scalar))
        acc = batch.correct(z, R, heading, sigma)
        assert acc.dtype == bool and acc.shape == (len(scalar),)
        for i, s in enumerate(scalar):
            if not np.isfinite(z[i]).all():
                assert not acc[i]
                continue
            res = s.correct((float(z[i, 0]), float(z[i, 1])), R[i], _opt(heading[i]), _opt(sigma[i]))
            assert bool(acc[i]) == res.accepted, (k, i)
            if res.accepted:
                accepted_kinds.add(i % 5)
        _check_ekf(batch, scalar)
        reinit = int(batch.reinitialisations.sum())
        if k == 20:  # the trials that finished are dropped: the rows kept, in the order given
            keep = np.array([7, 0, 3, 12, 8, 2, 13, 17, 5, 18])
            batch.take(keep)
            scalar = [scalar[i] for i in keep]
            _check_ekf(batch, scalar)
    assert {1, 4} <= accepted_kinds  # fixes were fused
    if config.gate_probability is not None:
        assert reinit > 0 and max(s.rejected_in_a_row for s in scalar) > 0  # both branches of the gate


def test_the_batched_ekf_starts_where_the_scalar_one_does():
    c = EstimatorConfig(init_sigma_xy_m=0.3, init_sigma_theta_rad=0.02, init_sigma_v=0.4)
    batch = eb.BatchEkf((1.0, 2.0, 4.0), 3, LIM, c)  # a start heading beyond pi is wrapped
    np.testing.assert_array_equal(batch.state, np.tile([1.0, 2.0, 4.0 - 2 * math.pi, 0.0], (3, 1)))
    np.testing.assert_array_equal(batch.P, np.tile(np.diag([0.3**2, 0.3**2, 0.02**2, 0.4**2]), (3, 1, 1)))
    # The chi-square quantiles at 0.997 in closed form: -2 ln(1 - p) for 2 dof, the normal's two-sided one squared
    # for 1.
    assert batch.gate2 == pytest.approx(-2.0 * math.log(0.003), rel=1e-12)
    assert batch.gate1 == pytest.approx(norm.isf(0.0015) ** 2, rel=1e-12)
    ungated = eb.BatchEkf((1.0, 2.0, 0.0), 1, LIM, EstimatorConfig(gate_probability=None))
    assert ungated.gate1 == ungated.gate2 == math.inf
    assert (
        not eb.BatchEkf((1.0, 2.0, 0.0), 2, LIM, c)
        .correct(np.full((2, 2), np.nan), np.tile(np.eye(2), (2, 1, 1)), np.zeros(2), np.zeros(2))
        .any()
    )


@pytest.mark.parametrize("fuse_heading", [True, False])
def test_the_batched_fix_estimator_is_the_scalar_one(fuse_heading):
    n = 15
    config = EstimatorConfig(fuse_heading=fuse_heading)
    rng = np.random.default_rng(2)
    batch = eb.make_batch_estimator("lanbloc", START, n, LIM, config)
    assert type(batch) is eb.BatchFixEstimator and batch.name == "lanbloc"
    scalar = [FixEstimator(START, LIM, config) for _ in range(n)]
    for k in range(30):
        v_des, dtheta, odo = _commands(rng, n)
        batch.predict(v_des, dtheta, 0.1, odo)
        for i, s in enumerate(scalar):
            s.predict(float(v_des[i]), float(dtheta[i]), 0.1, float(odo[i]))
        z, R, heading, sigma = _fixes(rng, batch.state, k, n)
        heading[::4] += 7.0  # a heading beyond pi: wrapped where it replaces the estimate's
        acc = batch.correct(z, R, heading, sigma)
        for i, s in enumerate(scalar):
            if np.isfinite(z[i]).all():
                assert s.correct((float(z[i, 0]), float(z[i, 1])), R[i], _opt(heading[i]), _opt(sigma[i])).accepted
        np.testing.assert_array_equal(acc, np.isfinite(z).all(axis=1))
        np.testing.assert_allclose(batch.state, [s.state for s in scalar], rtol=0, atol=1e-12)
        if k == 10:
            keep = np.array([4, 1, 9, 0])
            batch.take(keep)
            scalar = [scalar[i] for i in keep]
            n = len(keep)


def test_dead_reckoning_and_the_oracle_ignore_every_fix():
    config = EstimatorConfig()
    rng = np.random.default_rng(3)
    dr = eb.make_batch_estimator("dead-reckoning", START, 6, LIM, config)
    ref = eb.make_batch_estimator("lanbloc", START, 6, LIM, EstimatorConfig())
    oracle = eb.make_batch_estimator("oracle", START, 6, LIM, config)
    assert (type(dr), type(oracle)) == (eb.BatchDeadReckoning, eb.BatchOracle)
    assert (dr.name, oracle.name) == ("dead-reckoning", "oracle")
    truth = rng.normal(0.0, 5.0, (6, 4))
    for _ in range(20):
        v_des, dtheta, odo = _commands(rng, 6)
        dr.predict(v_des, dtheta, 0.1, odo)
        ref.predict(v_des, dtheta, 0.1, odo)  # approach 1's prediction, never corrected
        oracle.predict(v_des, dtheta, 0.1, odo)
        oracle.observe_truth(truth)
        z = rng.normal(0.0, 50.0, (6, 2))
        z[::3] = np.nan
        R = np.tile(np.eye(2), (6, 1, 1))
        h = rng.uniform(-3.0, 3.0, 6)
        for est in (dr, oracle):
            np.testing.assert_array_equal(est.correct(z, R, h, h), np.isfinite(z).all(axis=1))
        np.testing.assert_array_equal(dr.state, ref.state)
        np.testing.assert_array_equal(oracle.state, truth)
        truth[:, :2] += 1.0  # the oracle holds a copy, not the world's array
    assert not np.array_equal(oracle.state, truth)
    assert oracle.state is not truth


def test_an_unknown_approach_is_named_with_the_choices():
    with pytest.raises(
        ValueError,
        match=r"^approach must be one of lanbloc, ekf, dead-reckoning, oracle in the kinematic world, got 'ekf2'$",
    ):
        eb.make_batch_estimator("ekf2", START, 2, LIM, EstimatorConfig())
    assert eb.BATCH_APPROACHES == ("lanbloc", "ekf", "dead-reckoning", "oracle")


def test_the_batched_step_by_products_are_the_scalar_models_jacobian():
    """step_batch's v_{t+1}, dv_{t+1}/dv and applied turn, and the Jacobian built from them, per row against
    motion.step and motion.jacobian_state (every branch of the speed and heading rules, ties included; a negative
    speed, as an estimate may have, at its own negative target)."""
    rng = np.random.default_rng(4)
    n = 500
    state = np.column_stack(
        [rng.normal(0, 10, n), rng.normal(0, 10, n), rng.uniform(-4, 4, n), rng.choice([0.0, 0.3, 1.5, 1.6, -0.2], n)]
    )
    v_des = rng.choice([0.0, 0.3, 0.35, 0.3 + 0.05, 1.5, 3.0, -0.2], n)
    dtheta = rng.choice([0.0, 0.06, -0.06, 0.02, -0.5, 0.5], n)
    for tau in (1.0, 0.6):
        out, v1, dv_dv, turn = eb.step_batch(state, v_des, dtheta, LIM, 0.1, tau)
        _, _, _, _, c, s = eb._step(state, v_des, dtheta, LIM, 0.1, tau)
        F = eb._jacobian_cs(v1, dv_dv, c, s, 0.1)
        for i in range(n):
            want = motion.step(state[i], (v_des[i], dtheta[i]), LIM, 0.1, terrain_factor=tau)
            np.testing.assert_allclose(out[i], want, atol=1e-12)
            assert v1[i] == want[3]
            Fi = motion.jacobian_state(state[i], (v_des[i], dtheta[i]), LIM, 0.1, terrain_factor=tau)
            np.testing.assert_allclose(F[i], Fi, atol=1e-12)
            assert dv_dv[i] == Fi[3, 3]
            assert math.remainder(state[i, 2] + turn[i] - want[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
            assert abs(turn[i]) <= LIM.m * 0.1 + 1e-15


def test_a_fix_with_one_coordinate_missing_is_no_fix():
    # Rows without a fix have NaN in z: one NaN coordinate is as much no fix as two, for every estimator.
    z = np.array([[np.nan, 1.0], [1.0, np.nan], [np.nan, np.nan], [3.0, -2.5]])
    R = np.tile(np.diag([0.04, 0.09]), (4, 1, 1))
    heading = np.full(4, 3.0)
    for approach in eb.BATCH_APPROACHES:
        est = eb.make_batch_estimator(approach, START, 4, LIM, EstimatorConfig())
        before = est.state.copy()
        acc = est.correct(z, R, heading, np.full(4, 0.01))
        np.testing.assert_array_equal(acc, [False, False, False, True])
        np.testing.assert_array_equal(est.state[:3], before[:3])  # untouched, no NaN fused
        if approach == "ekf":
            c = EstimatorConfig()
            P0 = np.diag([c.init_sigma_xy_m**2, c.init_sigma_xy_m**2, c.init_sigma_theta_rad**2, c.init_sigma_v**2])
            np.testing.assert_array_equal(est.P[:3], np.tile(P0, (3, 1, 1)))


def test_the_batched_ekfs_counters_are_counts_like_the_scalar_ones():
    batch = eb.BatchEkf(START, 2, LIM, EstimatorConfig(max_consecutive_rejections=2))
    scalar = EkfEstimator(START, LIM, EstimatorConfig(max_consecutive_rejections=2))
    far = np.array([[START[0] + 20.0, START[1]], [np.nan, np.nan]])
    R = np.tile(np.eye(2) * 0.01, (2, 1, 1))
    for _ in range(4):  # refused twice, then the third agreeing refusal re-initialises (each from a new view)
        batch.predict(np.zeros(2), np.full(2, 0.06), 0.1, np.zeros(2))
        scalar.predict(0.0, 0.06, 0.1, 0.0)
        batch.correct(far, R, np.full(2, np.nan), np.full(2, np.nan))
        scalar.correct(tuple(far[0]), R[0], None, None)
    for counter in ("reinitialisations", "rejected_in_a_row"):
        got, want = getattr(batch, counter)[0].item(), getattr(scalar, counter)
        assert got == want and type(got) is type(want)
    assert scalar.reinitialisations == 1


def test_a_fix_exactly_at_the_gate_is_accepted_and_one_beyond_it_is_not():
    # chi2.ppf(p, 2) = -2 ln(1 - p): 4 exactly at p = 1 - e^-2 (in floats too, asserted). P's position block and R
    # are 0.25 I, so S = 0.5 I and the innovation (1, 1) has NIS 4 exactly; (1, 1 + 2^-20) is just beyond.
    c = EstimatorConfig(gate_probability=1 - math.exp(-2), init_sigma_xy_m=0.5)
    batch = eb.BatchEkf((3.0, -2.0, 0.0), 2, LIM, c)
    assert batch.gate2 == 4.0
    z = np.array([[4.0, -1.0], [4.0, -1.0 + 2**-20]])
    R = np.tile(np.eye(2) * 0.25, (2, 1, 1))
    np.testing.assert_array_equal(batch.correct(z, R, np.full(2, np.nan), np.full(2, np.nan)), [True, False])
    for zi, want in zip(z, (True, False), strict=True):  # as the scalar filter's gate
        assert EkfEstimator((3.0, -2.0, 0.0), LIM, c).correct(tuple(zi), R[0], None, None).accepted == want


# ------------------------------------------------------------------------------------------------- trilateration
# secnav.perception.batch_trilateration against the scalar solver, fix by fix, on inputs that reach each of its
# checks and shortcuts (tests/test_kinematic.py has the battlefield-like case).


def _scalar_fixes(pos, r, sig, valid, bounds, **kw):
    hint = kw.pop("hint", None)
    out = []
    for b in range(len(r)):
        p = pos if pos.ndim == 2 else pos[b]
        ms = [
            RangeMeasurement(str(i), tuple(p[i]), float(r[b, i]), float(sig[b, i]))
            for i in range(r.shape[1])
            if valid[b, i] and math.isfinite(r[b, i]) and sig[b, i] > 0
        ]
        h = None if hint is None else (float(hint[b, 0]), float(hint[b, 1]))
        out.append(trilaterate(ms, bounds, hint=h, **kw))
    return out


def _same_fixes(got, want, atol=2e-5):
    for b, w in enumerate(want):
        if isinstance(w, Fix):
            assert got.ok[b] and got.code[b] == 0, (b, CODES[got.code[b]])
            np.testing.assert_allclose(got.xy[b], w.position, atol=atol)
            np.testing.assert_allclose(got.covariance[b], w.covariance, rtol=1e-4, atol=1e-9)
            assert got.residual_rms_m[b] == pytest.approx(w.residual_rms_m, abs=1e-5)
            assert got.chi2[b] == pytest.approx(w.chi2, rel=1e-4, abs=1e-8)
        else:
            assert not got.ok[b] and CODES[got.code[b]] == w.code, (b, CODES[got.code[b]], w.reason)
            assert np.isnan(got.xy[b]).all() and np.isnan(got.covariance[b]).all()
            assert math.isnan(got.residual_rms_m[b]) and math.isnan(got.chi2[b])


def BatchFixRows(fix, rows):  # a BatchFix of some rows
    return type(fix)(
        *(getattr(fix, f).take(rows, axis=0) for f in ("ok", "xy", "covariance", "residual_rms_m", "chi2", "code"))
    )


def _problems(seed, B=120, n=5, spread=100.0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, spread, (B, n, 2))
    truth = rng.uniform(0.2 * spread, 0.8 * spread, (B, 2))
    d = np.linalg.norm(pos - truth[:, None], axis=2)
    sig = 0.01 * d + 0.05
    r = d + sig * rng.standard_normal((B, n))
    valid = rng.random((B, n)) < 0.8
    return rng, pos, truth, r, sig, valid


@pytest.mark.parametrize("bounds", [None, (0.0, 0.0, 100.0, 100.0)])
def test_batched_trilateration_is_the_scalar_solver_with_and_without_bounds(bounds):
    _, pos, _, r, sig, valid = _problems(21)
    got = trilaterate_batch(pos, r, sig, valid, bounds)
    _same_fixes(got, _scalar_fixes(pos, r, sig, valid, bounds))
    assert set(got.code.tolist()) >= {0, 1}  # fixes and too few landmarks


def test_batched_fixes_stay_inside_tight_bounds():
    # Most optima outside a 20 m box: the fix on its edge, where the two solvers may differ by the projection (the
    # module docstring), so against the box only; the fixes the scalar solver finds inside it, exactly.
    _, pos, _, r, sig, valid = _problems(24)
    lo, hi = np.array([40.0, 40.0]), np.array([60.0, 60.0])
    got = trilaterate_batch(pos, r, sig, valid, (40.0, 40.0, 60.0, 60.0))
    assert (got.xy[got.ok] >= lo).all() and (got.xy[got.ok] <= hi).all()
    want = _scalar_fixes(pos, r, sig, valid, (40.0, 40.0, 60.0, 60.0))
    inner = [b for b, w in enumerate(want) if isinstance(w, Fix) and (np.abs(np.array(w.position) - 50.0) < 9.0).all()]
    assert len(inner) > 10
    for b in inner:
        np.testing.assert_allclose(got.xy[b], want[b].position, atol=2e-5)
    assert got.ok.sum() == sum(isinstance(w, Fix) for w in want)


def test_batched_trilateration_checks_as_the_scalar_solver():
    rng, pos, truth, r, sig, valid = _problems(22, B=200, n=6)
    pos[:15, :, 1] = 50.0 + 0.02 * pos[:15, :, 0]  # collinear layouts
    pos[15:30, :, 1] = 50.0 + 0.3 * (pos[15:30, :, 0] - 50.0) + rng.normal(0, 1.0, (15, 6))  # nearly: hint decides
    r[30:45, 0] += 12.0  # a gross error: inconsistent at 3 m, a fix at 20 m
    sig[45:50, 1] = 0.0  # a landmark with no usable sigma, one with no range: left out
    r[50:55, 2] = np.nan
    pos[55:60, 3] = pos[55:60, 4]  # two landmarks at one place
    for kw in (
        {"max_residual_m": 3.0},
        {"max_residual_m": 20.0, "min_landmarks": 4},
        {"collinearity_tol": 0.2},
        {"hint": truth + rng.normal(0, 0.5, truth.shape), "max_residual_m": 3.0},
        {"hint": truth + rng.normal(0, 0.5, truth.shape), "collinearity_tol": 0.001},
    ):
        bounds = (0.0, 0.0, 100.0, 100.0)
        got = trilaterate_batch(pos, r, sig, valid, bounds, **kw)
        want = _scalar_fixes(pos, r, sig, valid, bounds, **dict(kw))
        if kw.get("collinearity_tol") == 0.001:  # nearly collinear layouts accepted: two mirrored minima, where
            got = BatchFixRows(got, np.r_[0:15, 30:200])  # the two solvers may pick either: left out
            want = [want[b] for b in np.r_[0:15, 30:200]]
        _same_fixes(got, want)
        assert {"", "too_few", "collinear"} <= {CODES[c] for c in got.code.tolist()}


def test_batched_trilateration_shares_one_layout_and_takes_an_empty_one():
    rng = np.random.default_rng(23)
    layout = np.array([[0.0, 0.0], [60.0, 5.0], [20.0, 70.0], [80.0, 80.0]])
    truth = rng.uniform(10, 70, (40, 2))
    d = np.linalg.norm(layout[None] - truth[:, None], axis=2)
    sig = np.full_like(d, 0.2)
    r = d + rng.normal(0, 0.2, d.shape)
    valid = np.ones_like(d, dtype=bool)
    valid[::7, 1] = False
    got = trilaterate_batch(layout, r, sig, valid, None)  # (n, 2): the same landmarks for every fix
    _same_fixes(got, _scalar_fixes(layout, r, sig, valid, None))
    none = trilaterate_batch(np.empty((0, 2)), np.empty((3, 0)), np.empty((3, 0)), np.empty((3, 0), bool), None)
    assert (none.code == CODES.index("too_few")).all() and not none.ok.any() and none.xy.shape == (3, 2)


def test_batched_trilateration_on_a_landmark_and_from_far_starts():
    # The rover exactly on a landmark (a zero distance, the guarded divisions), and hints far from the fix (the
    # line search's shorter steps), against the scalar solver.
    layout = np.array([[10.0, 10.0], [70.0, 15.0], [30.0, 80.0], [85.0, 75.0]])
    truth = np.array([[10.0, 10.0], [70.0, 15.0], [40.0, 40.0], [50.0, 60.0], [20.0, 30.0], [60.0, 50.0]])
    d = np.linalg.norm(layout[None] - truth[:, None], axis=2)
    sig = 0.05 + 0.01 * d
    r = d.copy()
    r[2:] += np.array([0.0, 0.05, -0.1, 0.08])
    valid = np.ones_like(d, dtype=bool)
    box = (0.0, 0.0, 100.0, 100.0)
    hint = truth + np.array([[3.0, -2.0], [-2.0, 4.0], [30.0, -25.0], [-35.0, 30.0], [60.0, 50.0], [-45.0, -40.0]])
    for h in (None, hint):
        got = trilaterate_batch(layout, r, sig, valid, box, hint=h)
        _same_fixes(BatchFixRows(got, np.arange(2, 6)), _scalar_fixes(layout, r, sig, valid, box, hint=h)[2:])
        # On a landmark (exact ranges): the fix is the landmark, its covariance the other landmarks' information
        # (the one it stands on has no direction); L-BFGS-B stops ~3e-4 m off, at the cost's kink.
        for b in (0, 1):
            want = _scalar_fixes(layout[None], r[b : b + 1], sig[b : b + 1], valid[b : b + 1], box, hint=None)[0]
            np.testing.assert_allclose(got.xy[b], want.position, atol=1e-3)
            np.testing.assert_allclose(got.xy[b], truth[b], atol=1e-9)
            others = [i for i in range(4) if i != b]
            u = (layout[others] - truth[b]) / d[b, others][:, None]
            info = sum(np.outer(ui, ui) / s**2 for ui, s in zip(u, sig[b, others], strict=True))
            np.testing.assert_allclose(got.covariance[b], np.linalg.inv(info), rtol=1e-9)


def test_the_batched_ekf_counts_a_standing_rovers_view_once_as_the_scalar_one():
    # Rows: standing; turning 0.06 rad a tick; turning 0.04 rad (not a new view each tick, every other one is);
    # driving. The same agreeing far fix every frame: the rows re-initialise (or not) as their scalar twins do.
    cfg = EstimatorConfig(max_consecutive_rejections=3, init_sigma_xy_m=0.05)
    n = 4
    batch = eb.BatchEkf(START, n, LIM, cfg)
    scalar = [EkfEstimator(START, LIM, cfg) for _ in range(n)]
    v = np.array([0.0, 0.0, 0.0, 1.0])
    turn = np.array([0.0, 0.06, 0.04, 0.0])
    R = np.tile(np.eye(2) * 0.01, (n, 1, 1))
    far = np.tile(np.array([START[0] + 20.0, START[1]]), (n, 1))  # where the rows re-initialise to, and stay
    for _ in range(12):
        batch.predict(v, turn, 0.1, v)
        for i, s in enumerate(scalar):
            s.predict(float(v[i]), float(turn[i]), 0.1, float(v[i]))
        batch.correct(far, R, np.full(n, np.nan), np.full(n, np.nan))
        for i, s in enumerate(scalar):
            s.correct(tuple(far[i]), R[i], None, None)
        _check_ekf(batch, scalar)
    assert batch.reinitialisations.tolist() == [0, 1, 1, 1]  # standing never; turning slowly, later
    assert [s.reinitialisations for s in scalar] == [0, 1, 1, 1]


def test_a_hint_that_is_not_a_number_gives_no_fix_as_in_the_scalar_solver():
    # The kinematic world passes the estimate as the hint; a diverged filter's NaN must end that row's fix as
    # the scalar solver ends it (no_solution), not start the refinement from a clipped guess.
    rng, pos, truth, r, sig, valid = _problems(25, B=60, n=5)
    hint = truth + rng.normal(0, 0.5, truth.shape)
    hint[::4, 0] = np.nan
    hint[1::4, 1] = np.inf
    bounds = (0.0, 0.0, 100.0, 100.0)
    got = trilaterate_batch(pos, r, sig, valid, bounds, hint=hint)
    want = _scalar_fixes(pos, r, sig, valid, bounds, hint=hint)
    _same_fixes(got, want)
    bad = ~np.isfinite(hint).all(axis=1)
    assert (got.code[bad & (got.code != CODES.index("too_few"))] == CODES.index("no_solution")).all()
    assert got.ok[~bad].sum() > 10 and (got.code[bad] == CODES.index("no_solution")).sum() > 10
