"""The world as a dm_control environment: wheel velocities in, the rover's sensor readings out.

The Task is the rover's body and drive electronics, nothing more: it applies the commanded wheel speeds
through the rover's limits and reads the wheel encoders and gyro; a :class:`Sensor` it is given (the rendered
stereo pair or the statistical LanBLoc model, :mod:`secnav.sensors`) adds its readings on capture ticks.
Ground truth stays in ``physics``; the navigator only sees observations.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper as dm_wrapper
from dm_control.rl import control
from dm_env import specs

from secnav.description.scenario import Scenario
from secnav.world import rover as rover_parts
from secnav.world.build import World, build_world, start_qpos

if TYPE_CHECKING:
    from secnav.perception.results import LanBLocResult

DEFAULT_TIME_LIMIT_S = 1800.0
GYRO_NOISE_STD = 0.002  # rad/s, a MEMS gyro after bias calibration


@dataclass(frozen=True)
class EnvConfig:
    """Where the rover starts, how long an episode may last, and its gyro's noise."""

    path_id: str | None = None  # start at this safe path's first point; None = scenario.rover.start
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    gyro_noise_std: float = GYRO_NOISE_STD


class Sensor(Protocol):
    """A perception sensor on the rover: the observation entries it adds to the odometry.

    The task calls :meth:`reset` at the start of every episode, :meth:`observe` on every tick (``capture``
    says whether the rig captures on this tick) and :meth:`close` once. Implementations:
    :class:`secnav.sensors.RenderedStereo` and :class:`secnav.sensors.ModelSensor`.
    """

    @property
    def timings(self) -> Mapping[str, float]:
        """Wall seconds spent in the sensor since it was built, per stage (``render``, ``sensor_model``)."""
        ...

    @property
    def last_result(self) -> LanBLocResult | None:
        """The localisation the sensor itself computed on the latest tick, or None (for the recording only:
        it is not part of the observation, so the navigator never sees it)."""
        ...

    def observation_spec(self) -> Mapping[str, specs.Array]: ...

    def reset(self, physics: dm_mujoco.Physics) -> None: ...

    def observe(self, physics: dm_mujoco.Physics, capture: bool) -> Mapping[str, np.ndarray]: ...

    def close(self) -> None: ...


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


@dataclass(frozen=True)
class _Addresses:
    """Where in a model's arrays the task writes the wheel commands and reads the encoders, gyro and body."""

    motors: tuple[int, int]  # actuator ids of the left and right wheel motors
    left_encoder: int  # sensordata indices
    right_encoder: int
    gyro_z: int
    rover: int  # body id


class RoverTask(control.Task):
    """Applies wheel commands, returns the rover's sensors. Not an RL task: the reward is 0.

    Observation: ``capture`` (whether the rig captured this tick), the sensor's entries (none without a
    sensor), ``wheel_angles`` (encoder readings, whole ticks), ``gyro_z`` (noisy yaw rate) and ``time``.
    """

    def __init__(self, world: World, config: EnvConfig, rng: np.random.Generator, sensor: Sensor | None = None) -> None:
        # control.Task keeps no random state of its own: the gyro noise draws from rng, a sensor from its own.
        super().__init__()
        self.world = world
        self.scenario = world.scenario
        self.config = config
        self.rng = rng
        self.sensor = sensor
        self.limiter = DriveLimiter(self.scenario)
        self.tick = 0
        self._cache: tuple[object, _Addresses] | None = None  # (the model, where the task reads and writes in it)
        self._ticks_per_rev = self.scenario.rover.encoder_ticks_per_rev
        self._wheel_max = world.rover.max_wheel_speed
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
        if self.sensor is not None:
            self.sensor.reset(physics)

    def before_step(self, action: np.ndarray, physics: dm_mujoco.Physics) -> None:
        action = np.asarray(action, dtype=float)
        if action.shape != (2,) or not np.isfinite(action).all():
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
        obs["capture"] = specs.Array((), np.bool_, "capture")
        if self.sensor is not None:
            obs.update(self.sensor.observation_spec())
        obs["wheel_angles"] = specs.Array((2,), np.float64, "wheel_angles")
        obs["gyro_z"] = specs.Array((), np.float64, "gyro_z")
        obs["time"] = specs.Array((), np.float64, "time")
        return obs

    def get_observation(self, physics: dm_mujoco.Physics) -> collections.OrderedDict:
        capture = self.tick % self.scenario.capture_every == 0
        obs = collections.OrderedDict()
        obs["capture"] = np.bool_(capture)
        if self.sensor is not None:
            obs.update(self.sensor.observe(physics, capture))
        at = self._addresses(physics)
        sensordata = physics.data.sensordata
        angles = np.array([sensordata[at.left_encoder], sensordata[at.right_encoder]])
        # Encoders count whole ticks.
        per_tick = 2 * math.pi / self._ticks_per_rev
        obs["wheel_angles"] = np.floor(angles / per_tick) * per_tick
        gyro = float(sensordata[at.gyro_z])
        obs["gyro_z"] = np.float64(gyro + self.rng.normal(0.0, self.config.gyro_noise_std))
        obs["time"] = np.float64(physics.data.time)
        return obs

    def get_reward(self, physics: dm_mujoco.Physics) -> float:
        return 0.0

    def get_termination(self, physics: dm_mujoco.Physics) -> float | None:
        # A rover on its side or roof ends the episode.
        up = physics.data.xmat[self._addresses(physics).rover][8]  # the body z axis' world z
        return 0.0 if up < 0.3 else None

    # -- helpers ----------------------------------------------------------------------------
    def _motor_ids(self, physics: dm_mujoco.Physics) -> list[int]:
        return list(self._addresses(physics).motors)

    def _addresses(self, physics: dm_mujoco.Physics) -> _Addresses:
        # Looked up once per model: dm_control's name lookups (physics.named...) cost more than the rest of a tick's
        # reads; these are the same entries, read directly.
        model = physics.model.ptr
        if self._cache is None or self._cache[0] is not model:
            m = physics.model

            def sensor(name: str) -> int:
                return int(m.sensor_adr[m.name2id(name, "sensor")])

            addresses = _Addresses(
                motors=(m.name2id(rover_parts.LEFT_MOTOR, "actuator"), m.name2id(rover_parts.RIGHT_MOTOR, "actuator")),
                left_encoder=sensor(rover_parts.LEFT_ENCODER),
                right_encoder=sensor(rover_parts.RIGHT_ENCODER),
                gyro_z=sensor(rover_parts.GYRO) + 2,
                rover=m.name2id(rover_parts.ROVER, "body"),
            )
            self._cache = (model, addresses)
        return self._cache[1]

    def close(self) -> None:
        if self.sensor is not None:
            self.sensor.close()


class RoverEnvironment(control.Environment):
    """``control.Environment`` that also closes the task's sensor (a renderer holds a GL context)."""

    def close(self) -> None:
        self.task.close()
        super().close()


def make_env(
    scenario: Scenario,
    config: EnvConfig | None = None,
    rng: np.random.Generator | None = None,
    world: World | None = None,
    sensor: Sensor | None = None,
) -> RoverEnvironment:
    """Build the dm_control environment for ``scenario``.

    ``rng`` is the episode's generator (docs/design.md: one Generator per episode); by default it is derived
    from the scenario seed. ``sensor`` adds its observation entries (:mod:`secnav.sensors`); a sensor that
    renders must be built on ``world``'s model, so pass that ``world`` too. Without a sensor the rover has
    odometry only.
    """
    config = config or EnvConfig()
    world = world or build_world(scenario)
    rng = rng or np.random.default_rng(scenario.seed)
    physics = dm_mujoco.Physics.from_model(dm_wrapper.MjModel(world.model))  # shares world.model
    task = RoverTask(world, config, rng, sensor)
    return RoverEnvironment(
        physics,
        task,
        time_limit=config.time_limit_s,
        control_timestep=scenario.timing.control_dt,
    )


def true_pose(physics: dm_mujoco.Physics) -> tuple[float, float, float]:
    """Ground-truth planar pose (x, y, heading) of the rover, for metrics and recording only."""
    # By body id (the named indexer costs several times the read), row-major xmat: [3] is R[1, 0], [0] R[0, 0].
    body = physics.model.name2id(rover_parts.ROVER, "body")
    x, y = physics.data.xpos[body][:2]
    mat = physics.data.xmat[body]
    return float(x), float(y), math.atan2(mat[3], mat[0])
