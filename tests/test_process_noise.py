"""The physics rover's process-noise fit (secnav.process_noise): its residuals recover known noise.

The reference is a trajectory written here with the scalar motion model (``motion.step``) plus known noise: speed
and heading noise, and sideways slip (perpendicular to the new heading: slip along it would be indistinguishable from
speed). The rover moves with its noisy speed and heading, so the x and y residuals of ``f`` (whose position step uses
the noise-free ones) are the slip plus what the speed and heading noise moved it: ``x - f(X, U)_x``.
"""

from __future__ import annotations

import math

import numpy as np

from secnav.description.resources import PHYSICS_NOISE
from secnav.estimation import motion
from secnav.estimation.estimators import EstimatorConfig
from secnav.kinematic import load_profile
from secnav.process_noise import residuals

LIMITS = motion.MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.8)
DT = 0.1


def _trajectory(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses (n, 3), commands (n, 2) and each step's ``X_{t+1} - f(X_t, U_t)`` (n - 1, 4)."""
    state = np.array([2.0, -1.0, 0.3, 0.0])
    poses, commands, noise = [state[:3].copy()], [], []
    for k in range(n - 1):
        u = np.array([1.2 if k < n - 30 else 0.0, 0.05 * math.sin(k / 7)])
        nxt = motion.step(state, u, LIMITS, DT)
        e_theta, e_v, slip = rng.normal(0, [0.002, 0.01, 0.003])
        theta1 = nxt[motion.THETA] + e_theta
        v1 = nxt[motion.V] + e_v
        # the position from the noisy speed and heading, plus slip across the heading
        x = state[0] + v1 * DT * math.cos(theta1) - slip * math.sin(theta1)
        y = state[1] + v1 * DT * math.sin(theta1) + slip * math.cos(theta1)
        noise.append([x - nxt[motion.X], y - nxt[motion.Y], e_theta, e_v])
        state = np.array([x, y, theta1, v1])
        poses.append(state[:3].copy())
        commands.append(u)
    commands.append(np.zeros(2))
    return np.array(poses), np.array(commands), np.array(noise)


def test_the_residuals_are_the_noise_added_to_the_motion_model():
    poses, commands, noise = _trajectory(200, np.random.default_rng(4))
    res = residuals(poses, commands, LIMITS, DT)
    # residual t is the noise of step t+1: the first step has no true speed before it
    np.testing.assert_allclose(res, noise[1:], atol=1e-9)


def test_the_physics_matched_profile_is_the_committed_fit_and_leaves_the_estimator_alone():
    profile = load_profile("physics-matched")
    fit = profile.fit_info
    assert fit["command"].startswith("secnav experiment fit-process-noise")
    for name in ("process_sigma_xy", "process_sigma_theta", "process_sigma_v"):
        assert math.isclose(getattr(profile, name), fit[name], rel_tol=1e-3), (PHYSICS_NOISE, name)
    # the measured truth noise is far below what the EKF assumes; the EKF's own values are unchanged
    assert EstimatorConfig().process_sigma_v == 0.3 and profile.process_sigma_v < 0.05
