"""The world as a dm_control environment: wheel velocities in, stereo pairs and odometry out.

The Task is the rover's body and drive electronics, nothing more: it applies the commanded wheel
speeds through the rover's limits, renders the stereo pair on capture ticks and reads the
wheel encoders and gyro. Ground truth stays in ``physics``; the navigator only sees observations.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper as dm_wrapper
from dm_control.rl import control
from dm_env import specs

from secnav.description.scenario import Scenario
from secnav.world import rover as rover_parts
from secnav.world.build import World, build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

DEFAULT_TIME_LIMIT_S = 1800.0
GYRO_NOISE_STD = 0.002  # rad/s, a MEMS gyro after bias calibration


@dataclass(frozen=True)
class EnvConfig:
    path_id: str | None = None  # start at this safe path's first point; None = scenario.rover.start
    render_images: bool = True  # False for `--perception model`: no rendering, no image observations
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    gyro_noise_std: float = GYRO_NOISE_STD


class DriveLimiter:
    """The rover's drive electronics: wheel-speed commands within the motion model's limits.

    A command becomes body speed and turn rate, clipped to ``v_max`` and the maneuverability ``m``;
    speed changes at most ``a`` (speeding up) or ``d`` (slowing down) per second.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.limits = scenario.rover.limits
        self.r = scenario.rover.wheel_radius_m
        self.track = scenario.rover.track_m
        self.dt = scenario.timing.control_dt
        self.v = 0.0

    def reset(self) -> None:
        self.v = 0.0

    def __call__(self, wheel_speeds: np.ndarray) -> np.ndarray:
        wl, wr = (float(w) for w in wheel_speeds)
        v_cmd = self.r * (wl + wr) / 2
        w_cmd = self.r * (wr - wl) / self.track
        lim = self.limits
        v_cmd = min(max(v_cmd, -lim.v_max), lim.v_max)
        w_cmd = min(max(w_cmd, -lim.m), lim.m)
        speeding_up = abs(v_cmd) > abs(self.v) and v_cmd * self.v >= 0
        step = (lim.a if speeding_up else lim.d) * self.dt
        self.v += min(max(v_cmd - self.v, -step), step)
        half = w_cmd * self.track / 2
        return np.array([(self.v - half) / self.r, (self.v + half) / self.r])


class RoverTask(control.Task):
    """Applies wheel commands, returns the rover's sensors. Not an RL task: the reward is 0."""

    def __init__(
        self, world: World, config: EnvConfig, rng: np.random.Generator, sensor_model: Any | None = None
    ) -> None:
        # control.Task keeps no random state of its own: every draw comes from rng.
        super().__init__()
        # `--perception model`: the statistical LanBLoc model is a sensor here, fed with the true pose, so the
        # navigator still sees only its output (secnav.perception.sensor_model).
        self.sensor_model = sensor_model
        self._model_rng = rng.spawn(1)[0] if sensor_model is not None else None
        self.last_model_result = None
        self.render_time_s = 0.0
        self.model_time_s = 0.0
        self.world = world
        self.scenario = world.scenario
        self.config = config
        self.rng = rng
        self.limiter = DriveLimiter(self.scenario)
        self.rig: StereoRig | None = None
        if config.render_images:
            self.rig = StereoRig(world.model)
        self.tick = 0
        self._images: tuple[np.ndarray, np.ndarray] | None = None
        self._ticks_per_rev = self.scenario.rover.encoder_ticks_per_rev
        geo = world.rover
        self._wheel_max = geo.max_wheel_speed
        self._start_pose = (
            self.scenario.path(config.path_id).start_pose if config.path_id is not None else self.scenario.rover.start
        )

    # -- dm_control Task API ----------------------------------------------------------------
    def initialize_episode(self, physics: dm_mujoco.Physics) -> None:
        # Called inside physics.reset_context(), which resets the data and runs mj_forward after.
        physics.data.qpos[:] = start_qpos(physics.model.ptr, self.scenario, self._start_pose)
        physics.data.qvel[:] = 0.0
        self.limiter.reset()
        self.tick = 0
        self._images = None
        self.last_model_result = None

    def before_step(self, action: np.ndarray, physics: dm_mujoco.Physics) -> None:
        action = np.asarray(action, dtype=float)
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 2 finite wheel speeds (rad/s), got {action!r}")
        physics.data.ctrl[self._motor_ids(physics)] = self.limiter(action)

    def after_step(self, physics: dm_mujoco.Physics) -> None:
        self.tick += 1

    def action_spec(self, physics: dm_mujoco.Physics) -> specs.BoundedArray:
        return specs.BoundedArray(
            shape=(2,),
            dtype=np.float64,
            minimum=-self._wheel_max,
            maximum=self._wheel_max,
            name="wheel_speeds",
        )

    def observation_spec(self, physics: dm_mujoco.Physics) -> collections.OrderedDict:
        obs = collections.OrderedDict()
        if self.rig is not None:
            shape = (self.rig.height, self.rig.width, 3)
            obs["left"] = specs.Array(shape, np.uint8, "left")
            obs["right"] = specs.Array(shape, np.uint8, "right")
        obs["capture"] = specs.Array((), np.bool_, "capture")
        if self.sensor_model is not None:
            obs["fix_ok"] = specs.Array((), np.bool_, "fix_ok")
            obs["fix_xy"] = specs.Array((2,), np.float64, "fix_xy")
            obs["fix_cov"] = specs.Array((2, 2), np.float64, "fix_cov")
            obs["fix_heading"] = specs.Array((), np.float64, "fix_heading")
            obs["fix_heading_sigma"] = specs.Array((), np.float64, "fix_heading_sigma")
        obs["wheel_angles"] = specs.Array((2,), np.float64, "wheel_angles")
        obs["gyro_z"] = specs.Array((), np.float64, "gyro_z")
        obs["time"] = specs.Array((), np.float64, "time")
        return obs

    def get_observation(self, physics: dm_mujoco.Physics) -> collections.OrderedDict:
        capture = self.tick % self.scenario.capture_every == 0
        obs = collections.OrderedDict()
        if self.rig is not None:
            if capture or self._images is None:
                t0 = time.perf_counter()
                self._images = self.rig.render(physics.data.ptr)
                self.render_time_s += time.perf_counter() - t0
            obs["left"], obs["right"] = self._images
        obs["capture"] = np.bool_(capture)
        if self.sensor_model is not None:
            self._model_observation(physics, capture, obs)
        angles = np.array(
            [
                physics.named.data.sensordata[rover_parts.LEFT_ENCODER][0],
                physics.named.data.sensordata[rover_parts.RIGHT_ENCODER][0],
            ]
        )
        # Encoders count whole ticks.
        per_tick = 2 * math.pi / self._ticks_per_rev
        obs["wheel_angles"] = np.floor(angles / per_tick) * per_tick
        gyro = float(physics.named.data.sensordata[rover_parts.GYRO][2])
        obs["gyro_z"] = np.float64(gyro + self.rng.normal(0.0, self.config.gyro_noise_std))
        obs["time"] = np.float64(physics.data.time)
        return obs

    def _model_observation(self, physics: dm_mujoco.Physics, capture: bool, obs: collections.OrderedDict) -> None:
        ok, xy, cov, heading, heading_sigma = False, np.full(2, np.nan), np.full((2, 2), np.nan), np.nan, np.nan
        self.last_model_result = None
        if capture:
            t0 = time.perf_counter()
            pose = true_pose(physics)
            # The true pose as the identity prior: the model stands for a pipeline whose identities are right.
            result = self.sensor_model.observe(pose, self._model_rng, prior=pose)
            self.model_time_s += time.perf_counter() - t0
            self.last_model_result = result
            if result.ok:
                ok, xy, cov = True, np.array(result.fix.position), np.array(result.fix.covariance)
                if result.heading is not None:
                    heading, heading_sigma = result.heading, result.heading_sigma
        obs["fix_ok"] = np.bool_(ok)
        obs["fix_xy"] = xy
        obs["fix_cov"] = cov
        obs["fix_heading"] = np.float64(heading)
        obs["fix_heading_sigma"] = np.float64(heading_sigma)

    def get_reward(self, physics: dm_mujoco.Physics) -> float:
        return 0.0

    def get_termination(self, physics: dm_mujoco.Physics) -> float | None:
        # A rover on its side or roof ends the episode.
        up = physics.named.data.xmat[rover_parts.ROVER].reshape(3, 3)[2, 2]
        return 0.0 if up < 0.3 else None

    # -- helpers ----------------------------------------------------------------------------
    @staticmethod
    def _motor_ids(physics: dm_mujoco.Physics) -> list[int]:
        return [
            physics.model.name2id(rover_parts.LEFT_MOTOR, "actuator"),
            physics.model.name2id(rover_parts.RIGHT_MOTOR, "actuator"),
        ]

    def close(self) -> None:
        if self.rig is not None:
            self.rig.close()
            self.rig = None


class RoverEnvironment(control.Environment):
    """``control.Environment`` that also closes the task's renderer."""

    def close(self) -> None:
        self.task.close()
        super().close()


def make_env(
    scenario: Scenario,
    config: EnvConfig | None = None,
    rng: np.random.Generator | None = None,
    world: World | None = None,
    sensor_model: Any | None = None,
) -> RoverEnvironment:
    """Build the dm_control environment for ``scenario``.

    ``rng`` is the episode's generator (see DESIGN.md: one Generator per episode); by default it is
    derived from the scenario seed. ``sensor_model`` (a :class:`secnav.perception.sensor_model.SensorModel`)
    adds the model perception's fix to the observation on capture ticks (``fix_ok``, ``fix_xy``,
    ``fix_cov``, ``fix_heading``, ``fix_heading_sigma``; NaN and False on other ticks).
    """
    config = config or EnvConfig()
    world = world or build_world(scenario)
    rng = rng or np.random.default_rng(scenario.seed)
    physics = dm_mujoco.Physics.from_model(dm_wrapper.MjModel(world.model))  # shares world.model
    task = RoverTask(world, config, rng, sensor_model)
    return RoverEnvironment(
        physics,
        task,
        time_limit=config.time_limit_s,
        control_timestep=scenario.timing.control_dt,
    )


def true_pose(physics: dm_mujoco.Physics) -> tuple[float, float, float]:
    """Ground-truth planar pose (x, y, heading) of the rover, for metrics and recording only."""
    x, y = physics.named.data.xpos[rover_parts.ROVER][:2]
    mat = physics.named.data.xmat[rover_parts.ROVER].reshape(3, 3)
    return float(x), float(y), math.atan2(mat[1, 0], mat[0, 0])
