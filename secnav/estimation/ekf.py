"""Extended Kalman filter on the battlefield motion model (the paper's "EBKF"), with a chi-square gate.

In filterpy's style: explicit ``predict`` and ``update`` calls, the filter's working matrices kept as attributes
for inspection (``y``, ``S``, ``K``, ``x_prior``, ...), and measurement models injected as functions
(``update_generic``), so wheel odometry (``h(x) = v``) can be fused beside the LanBLoc position fixes, and a
mapped landmark's range and bearing (``update_landmark``, :mod:`secnav.estimation.landmark_model`) instead of them.

State ``x = [x, y, theta, v]``, control ``u = [v_desired, dtheta]``. One cycle, as in the paper's equations
predicted_state, residual_cov, kalman_gain and state_update:

* predict: ``x <- f(x, u)`` with :func:`secnav.estimation.motion.step`; ``P <- F P F^T + Q`` with
  ``F = df/dx`` evaluated at the previous estimate (the paper writes "evaluated at x_{k+1}"; the standard EKF
  linearises f where it is applied, at the previous estimate x_k). The paper's ``+ w_k`` in the predicted mean
  is dropped: the noise has zero mean, it enters through Q;
* update: ``y = z - h(x)``, ``S = H P H^T + R``, ``K = P H^T S^-1``, ``x <- x + K y``, and the covariance in
  Joseph form ``P <- (I - K H) P (I - K H)^T + K R K^T``. The paper writes the short form ``(I - K H) P``; the
  two are equal for the optimal K, and the Joseph form stays symmetric and positive semi-definite under
  rounding (filterpy uses it too). The correction is added to the *predicted* state (the paper's
  ``x_{k+1} = x_k + K y`` means the prior x_{k+1|k}). theta is wrapped to (-pi, pi] after every update.

Gating: before it is applied, a measurement's normalised innovation squared ``NIS = y^T S^-1 y`` is compared
with ``chi2.ppf(gate_probability, dim z)``; a fix beyond that is rejected and leaves ``x`` and ``P`` untouched.
A LanBLoc fix from a misidentified or spoofed landmark is typically many sigma off, which is what this catches.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from secnav.estimation.landmark_model import landmark_h, landmark_jacobian, range_bearing_residual
from secnav.estimation.motion import THETA, MotionLimits, ProcessNoise, jacobian_state, step, wrap_angle

__all__ = ["H_POSITION", "H_SPEED", "ExtendedKalmanFilter", "UpdateResult"]

Residual = Callable[[np.ndarray, np.ndarray], np.ndarray]

H_POSITION = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # position fix: h(x) = [x, y]
H_SPEED = np.array([[0.0, 0.0, 0.0, 1.0]])  # wheel-odometry speed: h(x) = v
_EYE = np.eye(4)  # the identity of the Joseph form (dim_x 4)
_EYE.flags.writeable = False
H_POSITION.flags.writeable = False
H_SPEED.flags.writeable = False


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one measurement update.

    Attributes
    ----------
    accepted : whether the measurement was applied (False: rejected by the gate, state unchanged)
    nis : normalised innovation squared ``y^T S^-1 y`` of the measurement against the prior
    gate : the chi-square threshold it was compared with (``inf`` when gating is off)
    """

    accepted: bool
    nis: float
    gate: float


class ExtendedKalmanFilter:
    """EKF with the battlefield motion model as its process model.

    Parameters
    ----------
    x : array_like, shape (4,)
        Initial state estimate ``[x, y, theta, v]``.
    P : array_like, shape (4, 4)
        Initial covariance.
    limits : MotionLimits
        The motion model's limits.
    noise : ProcessNoise
        Process noise; ``Q = noise.Q(dt)`` at each ``predict``.
    gate_probability : float or None
        Probability of the chi-square gate (default 0.997, about 3.4 sigma for a 2-D fix); None disables gating.

    Attributes
    ----------
    x, P : the current estimate and covariance (after the last predict or update)
    x_prior, P_prior : after the last predict
    x_post, P_post : after the last update (accepted or not: a rejected one leaves them equal to the prior)
    y, S, K : innovation, innovation covariance and gain of the last update (K is None if it was rejected)
    nis : NIS of the last update (None before the first)
    """

    dim_x = 4

    def __init__(
        self,
        x: ArrayLike,
        P: ArrayLike,
        limits: MotionLimits,
        noise: ProcessNoise,
        *,
        gate_probability: float | None = 0.997,
    ) -> None:
        if gate_probability is not None and not (0.0 < gate_probability < 1.0):
            raise ValueError(f"gate_probability must be in (0, 1) or None, got {gate_probability!r}")
        self.limits = limits
        self.noise = noise
        self.gate_probability = gate_probability
        self.x = np.array(x, dtype=float).reshape(self.dim_x)
        self.x[THETA] = wrap_angle(self.x[THETA])
        self.P = _covariance(P, self.dim_x, "P")
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self.y: np.ndarray | None = None
        self.S: np.ndarray | None = None
        self.K: np.ndarray | None = None
        self.nis: float | None = None
        self._gates: dict[int, float] = {}  # chi2.ppf per measurement dimension, computed once
        self._Q: dict[tuple[ProcessNoise, float], np.ndarray] = {}  # noise.Q(dt), computed once per noise and dt

    # ----------------------------------------------------------------------------------------- predict

    def predict(
        self, u: ArrayLike, dt: float, *, Q: ArrayLike | None = None, terrain_factor: float = 1.0
    ) -> np.ndarray:
        """Propagate through the motion model: ``x <- step(x, u)``, ``P <- F P F^T + Q``; returns the new x.

        ``Q`` defaults to ``noise.Q(dt)``; ``terrain_factor`` is passed to the motion model.
        """
        F = jacobian_state(self.x, u, self.limits, dt, terrain_factor=terrain_factor)  # at the previous estimate
        if Q is not None:
            Qk = _covariance(Q, self.dim_x, "Q")
        else:  # the noise is frozen: Q(dt) is computed once per (noise, dt)
            key = (self.noise, dt)
            Qk = self._Q.get(key)
            if Qk is None:
                Qk = self._Q[key] = self.noise.Q(dt)
        self.x = step(self.x, u, self.limits, dt, terrain_factor=terrain_factor)
        self.P = _symmetric(F @ self.P @ F.T + Qk)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        return self.x.copy()

    # ----------------------------------------------------------------------------------------- update

    def gate(self, dim_z: int) -> float:
        """The NIS threshold for a ``dim_z``-dimensional measurement (``inf`` when gating is off)."""
        if self.gate_probability is None:
            return math.inf
        if dim_z not in self._gates:
            self._gates[dim_z] = float(stats.chi2.ppf(self.gate_probability, dim_z))
        return self._gates[dim_z]

    def update(
        self, z: ArrayLike, R: ArrayLike, *, residual: Residual = np.subtract, gated: bool = True
    ) -> UpdateResult:
        """Fuse a position fix ``z = [x, y]`` with covariance ``R`` (2 x 2), e.g. a LanBLoc fix.

        ``h(x) = [x, y]`` with the constant Jacobian ``H_POSITION``; see :meth:`update_generic`.
        """
        return self.update_generic(z, R, _position, _position_jacobian, residual=residual, gated=gated)

    def update_speed(self, v: float, variance: float, *, gated: bool = True) -> UpdateResult:
        """Fuse a speed measurement (wheel odometry), ``h(x) = v``, with the given variance."""
        return self.update_generic([v], [[variance]], _speed, _speed_jacobian, gated=gated)

    def update_landmark(
        self, landmark_xy: ArrayLike, range_m: float, bearing_rad: float, R: ArrayLike, *, gated: bool = True
    ) -> UpdateResult:
        """Fuse one mapped landmark's range and bearing (the tightly coupled update), gated on its own.

        ``h(x)`` and its Jacobian are :mod:`secnav.estimation.landmark_model`'s; the bearing residual is wrapped.
        ``R`` is the 2 x 2 covariance of ``[range, bearing]``; the gate is ``chi2.ppf(gate_probability, 2)``.
        """
        lm = np.asarray(landmark_xy, dtype=float).reshape(2).copy()
        return self.update_generic(
            [range_m, bearing_rad],
            R,
            lambda x: landmark_h(x, lm),
            lambda x: landmark_jacobian(x, lm),
            residual=range_bearing_residual,
            gated=gated,
        )

    def update_generic(
        self,
        z: ArrayLike,
        R: ArrayLike,
        h: Callable[[np.ndarray], ArrayLike],
        H_jacobian: Callable[[np.ndarray], ArrayLike],
        *,
        residual: Residual = np.subtract,
        gated: bool = True,
    ) -> UpdateResult:
        """Fuse any measurement ``z = h(x) + v``, ``v ~ N(0, R)``.

        Parameters
        ----------
        z : array_like, shape (m,)
            The measurement.
        R : array_like, shape (m, m), or a scalar (``R * I``)
            Its covariance.
        h : callable
            ``h(x) -> (m,)``: the measurement the state ``x`` predicts.
        H_jacobian : callable
            ``H_jacobian(x) -> (m, 4)``: the Jacobian of h at x.
        residual : callable
            ``residual(z, h(x)) -> y``, subtraction by default; pass an angle-aware one for bearings.
        gated : bool
            Apply the chi-square gate (if the filter has one). False always applies the measurement.
        """
        zv = np.atleast_1d(np.asarray(z, dtype=float))
        if zv.ndim != 1:
            raise ValueError(f"z must be a vector, got shape {zv.shape}")
        m = zv.shape[0]
        Rm = np.eye(m) * float(R) if np.ndim(R) == 0 else _covariance(R, m, "R")
        H = np.asarray(H_jacobian(self.x), dtype=float).reshape(m, self.dim_x)
        y = np.asarray(residual(zv, np.asarray(h(self.x), dtype=float).reshape(m)), dtype=float).reshape(m)
        PHT = self.P @ H.T
        S = H @ PHT + Rm
        nis = float(y @ np.linalg.solve(S, y))
        self.y, self.S, self.nis = y, S, nis
        threshold = self.gate(m) if gated else math.inf
        if not nis <= threshold:  # also rejects a NaN NIS
            self.K = None
            self.x_post, self.P_post = self.x.copy(), self.P.copy()
            return UpdateResult(accepted=False, nis=nis, gate=threshold)
        K = np.linalg.solve(S, PHT.T).T  # P H^T S^-1, S symmetric
        x = self.x + K @ y
        x[THETA] = wrap_angle(x[THETA])
        I_KH = _EYE - K @ H
        self.P = _symmetric(I_KH @ self.P @ I_KH.T + K @ Rm @ K.T)  # Joseph form
        self.x, self.K = x, K
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        return UpdateResult(accepted=True, nis=nis, gate=threshold)


def _position(x: np.ndarray) -> np.ndarray:
    return x[:2]


def _position_jacobian(x: np.ndarray) -> np.ndarray:
    return H_POSITION


def _speed(x: np.ndarray) -> np.ndarray:
    return x[3:4]


def _speed_jacobian(x: np.ndarray) -> np.ndarray:
    return H_SPEED


def _covariance(M: ArrayLike, n: int, name: str) -> np.ndarray:
    A = np.array(M, dtype=float)
    if A.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {A.shape}")
    if n <= 2:  # a fix's or a speed's R, every tick: the same checks on a few Python floats cost far less
        v = A.tolist()
        finite = all(math.isfinite(e) for row in v for e in row)
        exactly_symmetric = n < 2 or v[0][1] == v[1][0]
    else:
        finite = bool(np.isfinite(A).all())
        exactly_symmetric = bool((A == A.T).all())
    if not finite:
        raise ValueError(f"{name} must be finite")
    # Exactly symmetric (every covariance the filter builds) passes without allclose, which costs ~10x more.
    if not exactly_symmetric and not np.allclose(A, A.T, rtol=1e-9, atol=1e-12):
        raise ValueError(f"{name} must be symmetric")
    return A


def _symmetric(A: np.ndarray) -> np.ndarray:
    # Rounding makes F P F^T and the Joseph product drift from symmetry by an ulp or so; averaging removes it.
    return 0.5 * (A + A.T)
