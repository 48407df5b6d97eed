"""The paper's battlefield motion model: deterministic step, noisy sample, analytic Jacobians.

State ``[x, y, theta, v]`` (metres, radians counter-clockwise from +x, m/s); control ``[v_desired, dtheta]``
(the speed command and the heading change asked for in this step). One step of length ``dt``:

* velocity (eq. vel_update): ``min(v + a dt, v_des, v_max)`` if ``v_des > v``, else ``max(v - d dt, v_des, 0)``;
* heading (eq. head_update): ``theta + clip(dtheta, -m dt, m dt)``, wrapped to (-pi, pi]; ``dtheta`` is the
  change asked for in this step, and eq. head_update2's ``omega_t dt`` is read as this same clipped change;
* position (eq. pos_update): ``p + v_{t+1} dt [cos theta_{t+1}, sin theta_{t+1}]``.

Terrain
-------
The paper's noisy velocity update ``v_{t+1} = f(v_t, a_t, tau, eps_v)`` leaves f unspecified. Here the terrain
factor ``tau`` in (0, 1] scales what the terrain lets the unit achieve: the acceleration (``tau a``) and the top
speed (``tau v_max``). Deceleration and the turn rate are not scaled: rough ground does not stop a unit from
slowing down, and turning is bounded by the vehicle, not the ground. The speed command is first limited to the
top speed, ``target = min(v_des, tau v_max)``, and the paper's two cases are applied to the target::

    v_{t+1} = min(v + tau a dt, target)         if target > v
    v_{t+1} = max(v - d dt, target, 0)          otherwise

For ``tau = 1`` and ``v <= v_max`` (every state the model can reach) this is exactly eq. vel_update. It differs
only for a unit already faster than the (terrain-reduced) top speed: the paper's first case would drop it to
``v_max`` in one step, here it brakes towards it at the deceleration limit.

Noise
-----
eqs. vel_update2, head_update2, pos_update2 add Gaussian terms eps_x, eps_y, eps_theta, eps_v. They are added to
the deterministic step's result, ``X_{t+1} = f(X_t, U_t) + W_t``, which is the form the paper's EKF assumes
(eq. state_transition_func); the position update uses the noise-free ``v_{t+1}, theta_{t+1}``. ``ProcessNoise``
gives standard deviations per square-root second (random-walk densities), so a step's covariance is
``Q(dt) = diag(sigma^2) dt`` whatever the rate, and ``sample`` draws exactly from ``N(f(X, U), Q(dt))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from secnav.description.geometry import wrap_angle

X, Y, THETA, V = 0, 1, 2, 3  # state indices
V_DES, DTHETA = 0, 1  # control indices

__all__ = [
    "DTHETA",
    "THETA",
    "V_DES",
    "MotionLimits",
    "ProcessNoise",
    "V",
    "X",
    "Y",
    "jacobian_control",
    "jacobian_state",
    "sample",
    "step",
    "wrap_angle",
]


@dataclass(frozen=True)
class MotionLimits:
    """The paper's motion-model limits (all strictly positive).

    Attributes
    ----------
    v_max : maximum speed, m/s
    a : acceleration capability, m/s^2
    d : deceleration capability, m/s^2
    m : maneuverability, the maximum heading rate, rad/s
    """

    v_max: float
    a: float
    d: float
    m: float

    def __post_init__(self) -> None:
        _check_fields(self, strictly_positive=True)

    @classmethod
    def from_limits(cls, limits: Any) -> MotionLimits:
        """From any object with ``v_max, a, d, m`` attributes, such as the scenario's ``RoverLimits``."""
        return cls(v_max=float(limits.v_max), a=float(limits.a), d=float(limits.d), m=float(limits.m))


@dataclass(frozen=True)
class ProcessNoise:
    """Standard deviations of the process noise eps_x, eps_y, eps_theta, eps_v, per square-root second.

    Units: m/sqrt(s), m/sqrt(s), rad/sqrt(s), (m/s)/sqrt(s). Over one step of ``dt`` seconds each term has
    standard deviation ``sigma * sqrt(dt)``; the terms are independent.
    """

    sigma_x: float
    sigma_y: float
    sigma_theta: float
    sigma_v: float

    def __post_init__(self) -> None:
        _check_fields(self, strictly_positive=False)

    def std(self, dt: float) -> np.ndarray:
        """Per-step standard deviations ``[sx, sy, stheta, sv] * sqrt(dt)``."""
        _check_dt(dt)
        return np.array([self.sigma_x, self.sigma_y, self.sigma_theta, self.sigma_v]) * math.sqrt(dt)

    def Q(self, dt: float) -> np.ndarray:
        """Per-step process covariance, the EKF's Q: ``diag(sigma^2) * dt``."""
        return np.diag(self.std(dt) ** 2)


def _check_fields(obj: Any, strictly_positive: bool) -> None:
    """Every field of the dataclass ``obj`` finite and > 0 (or >= 0); the error names class and field."""
    for f in fields(obj):
        value = getattr(obj, f.name)
        if not (math.isfinite(value) and (value > 0 if strictly_positive else value >= 0)):
            bound = "> 0" if strictly_positive else ">= 0"
            raise ValueError(f"{type(obj).__name__}.{f.name} must be finite and {bound}, got {value!r}")


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")


def _unpack(state: ArrayLike, control: ArrayLike, dt: float, terrain_factor: float) -> tuple[np.ndarray, float, float]:
    s = np.asarray(state, dtype=float)
    u = np.asarray(control, dtype=float)
    if s.shape != (4,):
        raise ValueError(f"state must be [x, y, theta, v], got shape {s.shape}")
    if u.shape != (2,):
        raise ValueError(f"control must be [v_desired, dtheta], got shape {u.shape}")
    _check_dt(dt)
    if not (0.0 < terrain_factor <= 1.0):
        raise ValueError(f"terrain_factor must be in (0, 1], got {terrain_factor!r}")
    return s, float(u[V_DES]), float(u[DTHETA])


def _velocity(v: float, v_des: float, limits: MotionLimits, dt: float, tau: float) -> tuple[float, float, float]:
    """``(v_next, d v_next / d v, d v_next / d v_des)``; see the module docstring for the rule.

    Derivatives are those of the active branch of each min/max. At an exact tie the limit (the bound, not the
    rate term) is taken as active, so e.g. ``v + a dt == v_des`` gives derivative 0 in v and 1 in v_des.
    """
    cap = tau * limits.v_max
    # target = min(v_des, cap); on a tie the cap, a fixed limit, is active.
    target, d_target = (v_des, 1.0) if v_des < cap else (cap, 0.0)
    if target > v:  # accelerate
        ramp = v + tau * limits.a * dt
        if ramp < target:
            return ramp, 1.0, 0.0
        return target, 0.0, d_target
    ramp = v - limits.d * dt  # decelerate
    floor, d_floor = (target, d_target) if target > 0.0 else (0.0, 0.0)
    if ramp > floor:
        return ramp, 1.0, 0.0
    return floor, 0.0, d_floor


def _heading_change(dtheta: float, limits: MotionLimits, dt: float) -> tuple[float, float]:
    """``(applied change, d applied / d dtheta)``: the clip, with derivative 0 at and beyond its bounds."""
    bound = limits.m * dt
    if -bound < dtheta < bound:
        return dtheta, 1.0
    return (bound if dtheta > 0 else -bound), 0.0


def step(
    state: ArrayLike, control: ArrayLike, limits: MotionLimits, dt: float, *, terrain_factor: float = 1.0
) -> np.ndarray:
    """One deterministic step of the motion model: the next ``[x, y, theta, v]``, theta in (-pi, pi].

    ``terrain_factor`` (tau) is 1 for the paper's noise-free model (eqs. vel_update, head_update, pos_update);
    see the module docstring for its meaning.
    """
    s, v_des, dtheta = _unpack(state, control, dt, terrain_factor)
    v1, _, _ = _velocity(float(s[V]), v_des, limits, dt, terrain_factor)
    turn, _ = _heading_change(dtheta, limits, dt)
    theta1 = float(s[THETA]) + turn
    # The paper's eq. pos_update2 has v_t in the y line but v_{t+1} in the x line and in its vector form; that
    # is a typo (eq. pos_update uses v_{t+1} for both), so both use v_{t+1}.
    x1 = float(s[X]) + v1 * dt * math.cos(theta1)
    y1 = float(s[Y]) + v1 * dt * math.sin(theta1)
    return np.array([x1, y1, wrap_angle(theta1), v1])


def sample(
    state: ArrayLike,
    control: ArrayLike,
    limits: MotionLimits,
    dt: float,
    noise: ProcessNoise,
    terrain_factor: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """One noisy step (eqs. vel_update2, head_update2, pos_update2): ``step(...) + W``, ``W ~ N(0, Q(dt))``.

    The draw is ``rng.standard_normal(4)``, in the order eps_x, eps_y, eps_theta, eps_v, so a seeded generator
    reproduces it. theta is wrapped after the noise is added; v is not clipped (the noise is Gaussian, as the
    EKF assumes), so a unit at rest can drift slightly negative, which the next step's rule brings back.
    """
    mean = step(state, control, limits, dt, terrain_factor=terrain_factor)
    out = mean + noise.std(dt) * rng.standard_normal(4)
    out[THETA] = wrap_angle(out[THETA])
    return out


def _branches(
    state: ArrayLike, control: ArrayLike, limits: MotionLimits, dt: float, terrain_factor: float
) -> tuple[float, float, float, float, float]:
    """The quantities both Jacobians need: ``v1, theta1, dv1/dv, dv1/dv_des, dtheta1/ddtheta``."""
    s, v_des, dtheta = _unpack(state, control, dt, terrain_factor)
    v1, dv_dv, dv_dvdes = _velocity(float(s[V]), v_des, limits, dt, terrain_factor)
    turn, dturn = _heading_change(dtheta, limits, dt)
    return v1, float(s[THETA]) + turn, dv_dv, dv_dvdes, dturn


def jacobian_state(
    state: ArrayLike, control: ArrayLike, limits: MotionLimits, dt: float, *, terrain_factor: float = 1.0
) -> np.ndarray:
    """``F = d step / d state`` (4 x 4) at ``state``: the EKF's state-transition Jacobian.

    The model is piecewise smooth; where a min, max or clip is active the derivative of the active branch is
    taken, and at an exact tie the limit's (see ``_velocity``). The wrap of theta does not change derivatives.
    """
    v1, theta1, dv_dv, _, _ = _branches(state, control, limits, dt, terrain_factor)
    c, s = math.cos(theta1), math.sin(theta1)
    F = np.eye(4)
    F[X, THETA] = -v1 * dt * s
    F[Y, THETA] = v1 * dt * c
    F[X, V] = dt * c * dv_dv
    F[Y, V] = dt * s * dv_dv
    F[V, V] = dv_dv
    return F


def jacobian_control(
    state: ArrayLike, control: ArrayLike, limits: MotionLimits, dt: float, *, terrain_factor: float = 1.0
) -> np.ndarray:
    """``B = d step / d control`` (4 x 2) at ``(state, control)``; branches as in :func:`jacobian_state`."""
    v1, theta1, _, dv_dvdes, dturn = _branches(state, control, limits, dt, terrain_factor)
    c, s = math.cos(theta1), math.sin(theta1)
    B = np.zeros((4, 2))
    B[X, V_DES] = dt * c * dv_dvdes
    B[Y, V_DES] = dt * s * dv_dvdes
    B[V, V_DES] = dv_dvdes
    B[X, DTHETA] = -v1 * dt * s * dturn
    B[Y, DTHETA] = v1 * dt * c * dturn
    B[THETA, DTHETA] = dturn
    return B
