"""The motion model and the navigation estimators over a batch axis: one row per trial, one numpy program for all.

The kinematic world (:mod:`secnav.kinematic`) runs a path's trials together. These classes are the scalar ones of
:mod:`secnav.estimation.motion` and :mod:`secnav.estimation.estimators` with a leading trial axis, equal to them on
the same inputs (``tests/test_kinematic.py`` runs both):

- :func:`step_batch`: :func:`~secnav.estimation.motion.step` (the same branches of the velocity rule, ties included,
  the same heading clip), and the Jacobian of :func:`~secnav.estimation.motion.jacobian_state`;
- :class:`BatchEkf`: :class:`~secnav.estimation.estimators.EkfEstimator` (approach 2): predict, the ungated encoder
  speed update, the gated position fix with its re-initialisation after a run of agreeing rejections, the gated
  heading update, all in Joseph form;
- :class:`BatchFixEstimator`: :class:`~secnav.estimation.estimators.FixEstimator` (approach 1);
- :class:`BatchDeadReckoning`: approach 1's prediction with every fix ignored (odometry only);
- :class:`BatchOracle`: the true state itself, so guidance alone is measured.

Every estimator has ``state`` (B, 4), ``predict``, ``correct`` (rows without a fix have NaN in ``z``) and ``take``
(keep some rows: the kinematic world drops the trials that have finished).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from secnav.description.geometry import wrap_angle
from secnav.description.reductions import row_sum
from secnav.estimation.estimators import EstimatorConfig
from secnav.estimation.motion import THETA, MotionLimits, ProcessNoise, V, X, Y

__all__ = [
    "BATCH_APPROACHES",
    "BatchDeadReckoning",
    "BatchEkf",
    "BatchFixEstimator",
    "BatchOracle",
    "make_batch_estimator",
    "step_batch",
]


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.asarray(wrap_angle(a), dtype=float).reshape(np.shape(a))


def step_batch(
    state: np.ndarray,
    v_des: np.ndarray,
    dtheta: np.ndarray,
    limits: MotionLimits,
    dt: float,
    terrain_factor: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`~secnav.estimation.motion.step` per row: the next states (B, 4), and ``v_{t+1}``, ``dv_{t+1}/dv`` and the
    applied heading change (B,) (what the Jacobian and the wheels need)."""
    return _step(state, v_des, dtheta, limits, dt, terrain_factor)[:4]


def _step(
    state: np.ndarray,
    v_des: np.ndarray,
    dtheta: np.ndarray,
    limits: MotionLimits,
    dt: float,
    terrain_factor: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`step_batch`, and the cosine and sine of the new (unwrapped) heading, which the Jacobian reuses."""
    v = state[:, V]
    cap = terrain_factor * limits.v_max
    below = v_des < cap  # on a tie the cap, a fixed limit, is active
    target = np.where(below, v_des, cap)
    up = target > v
    ramp_up = v + terrain_factor * limits.a * dt
    ramp_down = v - limits.d * dt
    floor = np.where(target > 0.0, target, 0.0)
    v1 = np.where(up, np.where(ramp_up < target, ramp_up, target), np.where(ramp_down > floor, ramp_down, floor))
    dv_dv = np.where(up, ramp_up < target, ramp_down > floor).astype(float)
    bound = limits.m * dt
    inside = (-bound < dtheta) & (dtheta < bound)
    turn = np.where(inside, dtheta, np.where(dtheta > 0, bound, -bound))
    theta1 = state[:, THETA] + turn
    c, s = np.cos(theta1), np.sin(theta1)
    out = np.empty_like(state)
    out[:, X] = state[:, X] + v1 * dt * c
    out[:, Y] = state[:, Y] + v1 * dt * s
    out[:, THETA] = _wrap(theta1)
    out[:, V] = v1
    return out, v1, dv_dv, turn, c, s


_EYE4 = np.eye(4)


def _jacobian_cs(v1: np.ndarray, dv_dv: np.ndarray, c: np.ndarray, s: np.ndarray, dt: float) -> np.ndarray:
    """:func:`~secnav.estimation.motion.jacobian_state` per row, from :func:`_step`'s by-products: ``v_{t+1}``,
    ``dv_{t+1}/dv`` and the cosine and sine of the new heading (B, 4, 4)."""
    F = np.empty((len(v1), 4, 4))
    F[:] = _EYE4
    F[:, X, THETA] = -v1 * dt * s
    F[:, Y, THETA] = v1 * dt * c
    F[:, X, V] = dt * c * dv_dv
    F[:, Y, V] = dt * s * dv_dv
    F[:, V, V] = dv_dv
    return F


def _finite_rows(z: np.ndarray) -> np.ndarray:
    """Which fixes (B, 2) are finite: ``np.all(np.isfinite(z), axis=1)`` without the reduction's per-row cost."""
    return np.isfinite(z[:, 0]) & np.isfinite(z[:, 1])


def _transposed(A: np.ndarray) -> np.ndarray:
    """Each matrix of the stack transposed, contiguous: the matrix product takes it at twice the speed of the
    transposed view, with the same result to the bit (the same BLAS product either way)."""
    return np.ascontiguousarray(np.swapaxes(A, 1, 2))


def _sym(P: np.ndarray) -> np.ndarray:
    return 0.5 * (P + np.swapaxes(P, 1, 2))


def _joseph_axes(P: np.ndarray, K: np.ndarray, axes: slice, R: np.ndarray | float) -> np.ndarray:
    """``(I − K H) P (I − K H)ᵀ + K R Kᵀ`` per row (Joseph form) for ``H`` the rows ``axes`` of the identity (state
    components measured directly); K (b, 4, m), R (b, m, m) (or a number, the same variance for every row).

    ``K H`` then holds K's columns at ``axes`` and zeros (each entry one product with 1 or 0, which the matrix
    product gives exactly), so ``I − K H`` is written directly; with one measured component (R (b, 1, 1)),
    ``K R Kᵀ`` is the outer product ``(K R) Kᵀ`` (again one product per entry, as the matrix products give).
    """
    I_KH = np.empty_like(P)
    I_KH[:] = _EYE4
    I_KH[:, :, axes] = _EYE4[:, axes] - K
    KRK = (K * R) * np.swapaxes(K, 1, 2) if K.shape[2] == 1 else K @ R @ _transposed(K)
    return _sym(I_KH @ P @ _transposed(I_KH) + KRK)


_POS, _THETA, _SPEED = slice(X, Y + 1), slice(THETA, THETA + 1), slice(V, V + 1)  # the rows of H = I[rows]


class BatchEkf:
    """:class:`~secnav.estimation.estimators.EkfEstimator` for ``n`` trials that start at the same pose."""

    name = "ekf"

    def __init__(
        self, start: tuple[float, float, float], n: int, limits: MotionLimits, config: EstimatorConfig
    ) -> None:
        c = config
        self.config, self.limits = config, limits
        self.x = np.tile(np.array([start[0], start[1], float(wrap_angle(start[2])), 0.0]), (n, 1))
        P0 = np.diag([c.init_sigma_xy_m**2, c.init_sigma_xy_m**2, c.init_sigma_theta_rad**2, c.init_sigma_v**2])
        self.P = np.tile(P0, (n, 1, 1))
        self.noise: ProcessNoise = c.noise()
        p = c.gate_probability
        self.gate2 = math.inf if p is None else float(stats.chi2.ppf(p, 2))
        self.gate1 = math.inf if p is None else float(stats.chi2.ppf(p, 1))
        self.rejected_in_a_row = np.zeros(n, dtype=np.int64)
        self._ring = np.zeros((n, c.max_consecutive_rejections, 2))  # the latest rejected innovations
        self._rejected_at = np.full((n, 3), np.nan)  # the pose at the last refusal counted (NaN: none in the run)
        self.reinitialisations = np.zeros(n, dtype=np.int64)
        self._Q: dict[float, np.ndarray] = {}  # Q(dt) per dt (the same matrix every step)

    @property
    def state(self) -> np.ndarray:
        return self.x

    def take(self, keep: np.ndarray) -> None:
        """Keep the rows ``keep`` (indices or a mask), in that order."""
        for name in ("x", "P", "rejected_in_a_row", "_ring", "_rejected_at", "reinitialisations"):
            setattr(self, name, getattr(self, name)[keep])

    def predict(self, v_des: np.ndarray, dtheta: np.ndarray, dt: float, odometry_speed: np.ndarray) -> None:
        x1, v1, dv_dv, _, c, s = _step(self.x, v_des, dtheta, self.limits, dt)
        F = _jacobian_cs(v1, dv_dv, c, s, dt)  # at the previous estimate, as the EKF linearises
        self.x = x1
        Q = self._Q.get(dt)
        if Q is None:
            Q = self._Q.setdefault(dt, self.noise.Q(dt)[None])
        self.P = _sym(F @ self.P @ _transposed(F) + Q)
        # The encoder speed, h(x) = v, ungated (its variance R the same for every row).
        R = self.config.odometry_speed_sigma**2
        y = odometry_speed - self.x[:, V]
        S = self.P[:, V, V] + R
        K = self.P[:, :, V:V + 1] / S[:, None, None]  # fmt: skip
        self.x = self.x + K[:, :, 0] * y[:, None]
        self.x[:, THETA] = _wrap(self.x[:, THETA])
        self.P = _joseph_axes(self.P, K, _SPEED, R)

    def correct(self, z: np.ndarray, R: np.ndarray, heading: np.ndarray, heading_sigma: np.ndarray) -> np.ndarray:
        """Fuse the fixes (rows with a finite ``z``); returns which were accepted (re-initialisations count)."""
        c = self.config
        has = _finite_rows(z)
        rows = np.nonzero(has)[0]
        accepted = np.zeros(len(self.x), dtype=bool)
        if not len(rows):
            return accepted
        # take: the rows indexing would copy, without its per-row cost
        x, P, zr, Rr = (a.take(rows, axis=0) for a in (self.x, self.P, z, R))
        y = zr - x[:, :2]
        S = P[:, :2, :2] + Rr
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        Sinv = np.stack([np.stack([S[:, 1, 1], -S[:, 0, 1]], -1), np.stack([-S[:, 1, 0], S[:, 0, 0]], -1)], 1)
        Sinv = Sinv / det[:, None, None]
        Sy = (Sinv @ y[:, :, None])[:, :, 0]
        nis = row_sum(y * Sy)
        ok = nis <= self.gate2  # a NaN NIS is rejected
        K = P[:, :, :2] @ Sinv
        x_new = x + (K @ y[:, :, None])[:, :, 0]
        x_new[:, THETA] = _wrap(x_new[:, THETA])
        P_new = _joseph_axes(P, K, _POS, Rr)
        x = np.where(ok[:, None], x_new, x)
        P = np.where(ok[:, None, None], P_new, P)
        reinit = self._rejections(rows, ok, y, x[:, :3])
        if reinit.any():  # position := the fix, covariance := the fix's; the position's correlations dropped
            x[reinit, :2] = zr[reinit]
            Pi = P[reinit].copy()
            Pi[:, :2, :] = 0.0
            Pi[:, :, :2] = 0.0
            Pi[:, :2, :2] = Rr[reinit]
            P[reinit] = Pi
            self.reinitialisations[rows[reinit]] += 1
        ok |= reinit
        if c.fuse_heading:
            x, P = self._heading(x, P, ok, heading[rows], heading_sigma[rows])
        self.x[rows], self.P[rows] = x, P
        accepted[rows] = ok
        return accepted

    def _rejections(self, rows: np.ndarray, ok: np.ndarray, y: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Count the rejected fixes of ``rows`` (``pose``: their estimates' x, y, theta), each only from a new view
        (``EstimatorConfig.reinit_new_view_m`` / ``_rad``); True where a run of agreeing rejections re-initialises."""
        c = self.config
        n_keep = c.max_consecutive_rejections
        last = self._rejected_at[rows]
        first = np.isnan(last[:, 0])
        moved = np.hypot(pose[:, 0] - last[:, 0], pose[:, 1] - last[:, 1]) >= c.reinit_new_view_m
        turned = np.abs(_wrap(pose[:, 2] - last[:, 2])) >= c.reinit_new_view_rad
        counted = ~ok & (first | moved | turned)
        rej = rows[counted]
        self._rejected_at[rej] = pose[counted]
        self.rejected_in_a_row[rej] += 1
        self._ring[rej, (self.rejected_in_a_row[rej] - 1) % n_keep] = y[counted]
        reinit = counted & (self.rejected_in_a_row[rows] > n_keep)
        if reinit.any():  # the spread of the ring only where a run is long enough
            cand = np.nonzero(reinit)[0]
            spread = np.sqrt(self._ring[rows[cand]].var(axis=1).sum(axis=1))
            reinit[cand] = spread < c.reinit_spread_m
        done = rows[ok | reinit]
        self.rejected_in_a_row[done] = 0
        self._rejected_at[done] = np.nan
        return reinit

    def _heading(
        self, x: np.ndarray, P: np.ndarray, ok: np.ndarray, heading: np.ndarray, sigma: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The gated heading update of the accepted rows with a heading."""
        use = ok & np.isfinite(heading)
        if not use.any():
            return x, P
        sig = np.where(np.isfinite(sigma), sigma, 0.0)
        var = np.maximum(sig, self.config.heading_sigma_floor_rad) ** 2
        y = _wrap(heading - x[:, THETA])
        S = P[:, THETA, THETA] + var
        nis = y * y / S
        use &= nis <= self.gate1
        K = P[:, :, THETA:THETA + 1] / S[:, None, None]  # fmt: skip
        x_new = x + K[:, :, 0] * np.where(use, y, 0.0)[:, None]
        x_new[:, THETA] = _wrap(x_new[:, THETA])
        P_new = _joseph_axes(P, K, _THETA, var[:, None, None])
        return np.where(use[:, None], x_new, x), np.where(use[:, None, None], P_new, P)


class BatchFixEstimator:
    """:class:`~secnav.estimation.estimators.FixEstimator` (approach 1) for ``n`` trials: each fix replaces the
    position, its heading the heading."""

    name = "lanbloc"

    def __init__(
        self, start: tuple[float, float, float], n: int, limits: MotionLimits, config: EstimatorConfig
    ) -> None:
        self.config, self.limits = config, limits
        self.x = np.tile(np.array([start[0], start[1], start[2], 0.0]), (n, 1))

    @property
    def state(self) -> np.ndarray:
        return self.x

    def take(self, keep: np.ndarray) -> None:
        self.x = self.x[keep]

    def predict(self, v_des: np.ndarray, dtheta: np.ndarray, dt: float, odometry_speed: np.ndarray) -> None:
        self.x = step_batch(self.x, v_des, dtheta, self.limits, dt)[0]
        self.x[:, V] = odometry_speed

    def correct(self, z: np.ndarray, R: np.ndarray, heading: np.ndarray, heading_sigma: np.ndarray) -> np.ndarray:
        has = _finite_rows(z)
        self.x[has, :2] = z[has]
        if self.config.fuse_heading:
            h = has & np.isfinite(heading)
            self.x[h, THETA] = _wrap(heading[h])
        return has


class BatchDeadReckoning(BatchFixEstimator):
    """Odometry only: approach 1's prediction, every fix ignored.

    ``correct`` reports the fixes as accepted although it does not use them, so that the navigator's safety stop
    (no accepted fix for ``max_fix_age_s``), which guards the fix-based estimators, does not end the run: the row
    measures how far odometry alone drifts over the whole path.
    """

    name = "dead-reckoning"

    def correct(self, z: np.ndarray, R: np.ndarray, heading: np.ndarray, heading_sigma: np.ndarray) -> np.ndarray:
        return _finite_rows(z)


class BatchOracle(BatchFixEstimator):
    """The true state as the estimate (set by the world each tick with :meth:`observe_truth`): guidance alone."""

    name = "oracle"

    def predict(self, v_des: np.ndarray, dtheta: np.ndarray, dt: float, odometry_speed: np.ndarray) -> None:
        pass

    def observe_truth(self, truth: np.ndarray) -> None:
        self.x = np.array(truth, dtype=float)

    def correct(self, z: np.ndarray, R: np.ndarray, heading: np.ndarray, heading_sigma: np.ndarray) -> np.ndarray:
        return _finite_rows(z)


BATCH_APPROACHES = ("lanbloc", "ekf", "dead-reckoning", "oracle")
"""Approach 1, approach 2, odometry only, the true state."""

_CLASSES = {"lanbloc": BatchFixEstimator, "ekf": BatchEkf, "dead-reckoning": BatchDeadReckoning, "oracle": BatchOracle}


def make_batch_estimator(
    approach: str, start: tuple[float, float, float], n: int, limits: MotionLimits, config: EstimatorConfig
) -> BatchEkf | BatchFixEstimator:
    if approach not in _CLASSES:
        raise ValueError(
            f"approach must be one of {', '.join(BATCH_APPROACHES)} in the kinematic world, got {approach!r}"
        )
    return _CLASSES[approach](start, n, limits, config)
