"""The physics rover's process noise: how far the MuJoCo motion strays from the motion model, per square-root second.

The kinematic world's truth is ``X_{t+1} = f(X_t, U_t) + W_t`` (:mod:`secnav.kinematic`, :mod:`secnav.estimation.
motion`). :func:`fit_process_noise` measures ``W`` on the physics rover: it drives physics episodes (model
perception, approach 2, the navigator as ``secnav run``), records each tick's true state and the command the
navigator sent, and takes the one-step residuals ``X_{t+1} - f(X_t, U_t)`` with ``X_t`` the true state:

- the true speed ``v_t`` is the signed distance the body moved over the step that ends at tick ``t`` (along its
  heading) over ``dt`` (the model's ``p_{t+1} = p_t + v_{t+1} dt [cos, sin]`` read backwards);
- the residual is ``X_{t+1} - f(X_t, U_t)`` exactly as the kinematic truth adds ``W``: eps_v is the true
  ``v_{t+1}`` minus the model's ramp from the true ``v_t``, eps_theta the true heading change minus the model's
  clipped turn, and eps_x, eps_y the true position minus the model's step with its noise-free ``v_{t+1}`` and
  heading (so they hold the sideways slip and what this step's speed and heading departures moved the body).

Each sigma is the root mean square of its residuals over every tick of every episode (bias included: the drive's
systematic departure from the model's ramp is part of what the kinematic truth must reproduce) divided by
``sqrt(dt)``; the x and y residuals share one sigma. The mean of each residual is reported too. The ticks after
the navigator stopped (goal or safety stop) are left out: the kinematic world ends a trial there.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from secnav.description.geometry import wrap_angle
from secnav.description.resources import PHYSICS_NOISE, SENSOR_MODEL, regenerate_target
from secnav.description.scenario import Scenario, load_scenario
from secnav.env import EnvConfig, make_env, true_pose
from secnav.episode import rig_calibration
from secnav.estimation.batch import step_batch
from secnav.estimation.motion import MotionLimits
from secnav.guidance.safe_path import build_safe_path
from secnav.kinematic import KinematicProfile
from secnav.navigator import Navigator, NavigatorConfig
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.sensors import ModelSensor
from secnav.world.build import build_world

__all__ = ["drive_log", "fit_physics_profile", "fit_process_noise", "residuals"]


def drive_log(scenario: Scenario, path_id: str, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """One physics episode (model perception, approach 2) as ``secnav run`` drives it: the true poses (n, 3) and the
    commands sent at each tick (n, 2: ``v_desired, dtheta``), and ``dt``. Ends when the navigator stops."""
    path = scenario.path(path_id)
    geometry = build_safe_path(path)
    nav_config = NavigatorConfig(approach="ekf")
    cruise = nav_config.guidance.cruise_fraction * scenario.rover.limits.v_max
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, seed]))
    world = build_world(scenario)
    sensor = ModelSensor(SensorModel(scenario, load_sensor_model(SENSOR_MODEL), rig_calibration(scenario)), rng)
    time_limit = 2.0 * path.length_m / cruise + 60.0
    env = make_env(scenario, EnvConfig(path_id=path.id, time_limit_s=time_limit), rng, world, sensor)
    navigator = Navigator(scenario, geometry, path.start_pose, None, nav_config)
    poses, commands = [], []
    try:
        timestep = env.reset()
        while True:
            poses.append(true_pose(env.physics))
            action = navigator.act(timestep.observation)
            commands.append(navigator.last.applied)
            if navigator.done or timestep.last():
                break
            timestep = env.step(action)
    finally:
        env.close()
    return np.asarray(poses, dtype=float), np.asarray(commands, dtype=float), scenario.timing.control_dt


def residuals(poses: np.ndarray, commands: np.ndarray, limits: MotionLimits, dt: float) -> np.ndarray:
    """One-step residuals ``X_{t+1} - f(X_t, U_t)`` (m, m, rad, m/s), (n - 2, 4), from the true poses (see the module
    docstring); the first tick, which has no true speed, is left out."""
    step = np.diff(poses[:, :2], axis=0)  # displacement over step t -> t+1, (n-1, 2)
    heading = poses[1:, 2]
    v = (step[:, 0] * np.cos(heading) + step[:, 1] * np.sin(heading)) / dt  # v[t] is the model's v_{t+1}
    state = np.column_stack([poses[1:-1], v[:-1]])  # X_t for t = 1 .. n-2, its speed from step t-1 -> t
    pred, _, _, _ = step_batch(state, commands[1:-1, 0], commands[1:-1, 1], limits, dt)
    true_next = np.column_stack([poses[2:], v[1:]])
    out = true_next - pred
    out[:, 2] = np.asarray(wrap_angle(out[:, 2]), dtype=float)
    return out


def fit_process_noise(scenario: Scenario, path_ids: list[str], seeds: list[int]) -> dict[str, Any]:
    """The process-noise sigmas (per sqrt(s)) of the physics rover over the episodes ``path_ids x seeds``, with the
    residuals' means and counts (see the module docstring)."""
    limits = MotionLimits.from_limits(scenario.rover.limits)
    parts, dt = [], scenario.timing.control_dt
    for path_id in path_ids:
        for seed in seeds:
            poses, commands, dt = drive_log(scenario, path_id, seed)
            parts.append(residuals(poses, commands, limits, dt))
    res = np.concatenate(parts)
    rms = np.sqrt(np.mean(res**2, axis=0)) / math.sqrt(dt)
    return {
        "process_sigma_xy": float(math.sqrt((rms[0] ** 2 + rms[1] ** 2) / 2)),
        "process_sigma_theta": float(rms[2]),
        "process_sigma_v": float(rms[3]),
        "residual_mean": [float(m) for m in res.mean(axis=0)],
        "residual_std_per_sqrt_s": [float(s) for s in res.std(axis=0) / math.sqrt(dt)],
        "ticks": len(res),
        "episodes": len(parts),
        "dt": dt,
    }


def fit_physics_profile(
    scenario_file: str, path_ids: list[str], seeds: list[int], out: str | Path | None = None
) -> tuple[KinematicProfile, Path]:
    """Fit the process noise (:func:`fit_process_noise`) and write it as the ``physics-matched`` profile (the
    calibrated sensor model, the measured truth noise; :data:`~secnav.description.resources.PHYSICS_NOISE`)."""
    fit = fit_process_noise(load_scenario(scenario_file), path_ids, seeds)
    command = f"secnav experiment fit-process-noise --scenario {scenario_file} --paths {','.join(path_ids)}"
    command += f" --seeds {','.join(str(s) for s in seeds)}"
    sigmas = {k: round(fit[k], 5) for k in ("process_sigma_xy", "process_sigma_theta", "process_sigma_v")}
    profile = KinematicProfile(name="physics-matched", **sigmas, fit_info={"command": command, **fit})
    path = Path(out) if out is not None else regenerate_target(PHYSICS_NOISE)
    path.parent.mkdir(parents=True, exist_ok=True)
    return profile, profile.to_json(path)
