"""The kinematic world: the paper's own protocol, no MuJoCo, all trials of one path as one numpy program.

The paper's episodes are not physics-simulated: the battlefield motion model *is* the vehicle. Here:

- **truth**: :func:`secnav.estimation.motion.step` with the profile's terrain factor, plus its process noise
  ``W ~ N(0, Q(dt))`` (eqs. vel_update2, head_update2, pos_update2), driven by the guidance command ``(v_desired,
  dtheta)``: ``X_{t+1} = f(X_t, U_t) + W_t``;
- **odometry**, derived from the truth: the wheel encoders count whole ticks of the wheel angles the motion gives
  (the distance ``v_{t+1} dt`` of each step and the applied turn, spread over the two wheels of the rover's track),
  so the speed is quantised as the physics world's encoders quantise it; the gyro measures the true heading change
  of the step plus ``N(0, gyro_noise_std)`` rad/s. Slip (the process noise of x and y) is what odometry cannot see;
- **perception**: the fitted sensor model (:class:`~secnav.perception.batch_sensor_model.BatchSensorModel`:
  visibility, detection, range and bearing noise, the fix by trilateration, the heading from bearings) at the
  true pose on every capture tick;
- the **navigator** as in the physics world: estimator predict with the last command and the gyro's heading
  change, the encoder speed update, the correction on each fix, the safety stop after ``max_fix_age_s`` without an
  accepted fix, the paper's guidance (:class:`~secnav.guidance.batch.BatchGuidance`).

Approaches: ``lanbloc`` (approach 1), ``ekf`` (approach 2), ``dead-reckoning`` (odometry only: every fix ignored)
and ``oracle`` (the true state into the same guidance), :mod:`secnav.estimation.batch`.

Randomness: each trial has its own generator, ``default_rng(SeedSequence([scenario.seed, seed]))`` as an episode of
the physics world, and draws its noise in blocks of :data:`BLOCK_TICKS` ticks (:class:`NoiseTape`), so a trial's
result does not depend on which other trials share its batch: a sweep gives the same row for a trial whether it ran
alone, among a thousand, or after an interruption. The tape of one block, per trial: ``standard_normal`` of the
block's ticks × (eps_x, eps_y, eps_theta, eps_v, gyro), then ``standard_normal`` of its captures × (range, bearing)
× the path's candidate landmarks, then ``random`` of its captures × the candidate landmarks (detection).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import LineString

from secnav.description.geometry import wrap_angle
from secnav.description.resources import PAPER_NOISE, PHYSICS_NOISE, SENSOR_MODEL
from secnav.description.rover_geometry import left_camera_xy
from secnav.description.scenario import SafePath, Scenario
from secnav.estimation.batch import BATCH_APPROACHES, BatchOracle, make_batch_estimator, step_batch
from secnav.estimation.estimators import EstimatorConfig
from secnav.estimation.motion import THETA, MotionLimits, ProcessNoise, V
from secnav.files import atomic_write_text
from secnav.guidance.batch import BatchGuidance
from secnav.guidance.safe_path import SafePathGeometry, build_safe_path
from secnav.metrics import path_metrics_packed, reference_clearance
from secnav.navigator import NavigatorConfig
from secnav.perception.batch_sensor_model import BatchSensorModel, scaled_params
from secnav.perception.rig import RigCalibration
from secnav.perception.sensor_model import load_sensor_model

__all__ = [
    "APPROACHES",
    "BLOCK_TICKS",
    "PROFILES",
    "KinematicConfig",
    "KinematicProfile",
    "KinematicRun",
    "NoiseTape",
    "kinematic_episode",
    "load_profile",
    "run_trials",
]

APPROACHES = BATCH_APPROACHES
PROFILES = ("calibrated", "paper-noise", "physics-matched")
"""``calibrated``: the fitted sensor model as it is; ``paper-noise``: its localization noise scaled by the factor
fitted so that approach 1 gives the paper's Table I mean (``secnav experiment fit-paper-noise``, sim/assets/
paper_noise.json); ``physics-matched``: the calibrated sensor model with the truth's process noise measured on the
physics rover instead of the EKF's assumed one (``secnav experiment fit-process-noise``, sim/assets/
physics_noise.json; :mod:`secnav.process_noise`)."""
BLOCK_TICKS = 100
"""Ticks per block of a trial's noise tape (a multiple of every capture interval the scenarios allow is not
needed: a block holds the captures of the ticks it covers)."""
MOTION_DRAWS = 5  # eps_x, eps_y, eps_theta, eps_v, gyro
_PROFILE_FORMAT = "secnav-kinematic-profile"


@dataclass(frozen=True)
class KinematicProfile:
    """The kinematic world's noise: the truth's process noise and terrain factor, the gyro, the localization noise.

    The process noise defaults to the one the estimators assume (:class:`EstimatorConfig`): the paper's EKF models
    the motion as ``f(X, U) + W`` with the noise it is given, and here that model is the truth (the
    ``physics-matched`` profile has the noise measured on the physics rover instead, :mod:`secnav.process_noise`;
    the estimators' assumed noise is the same in every profile). The gyro's noise is
    the physics world's (``secnav.env.GYRO_NOISE_STD``, 0.002 rad/s). The terrain factor scales acceleration and top
    speed (:mod:`secnav.estimation.motion`): 1 on the battlefield's flat ground. ``localization_noise_scale``
    multiplies the fitted sensor model's range and bearing spreads and its reported sigma.
    """

    name: str = "calibrated"
    localization_noise_scale: float = 1.0
    terrain_factor: float = 1.0
    process_sigma_xy: float = EstimatorConfig.process_sigma_xy
    process_sigma_theta: float = EstimatorConfig.process_sigma_theta
    process_sigma_v: float = EstimatorConfig.process_sigma_v
    gyro_noise_std: float = 0.002
    fit_info: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.localization_noise_scale) and self.localization_noise_scale > 0):
            raise ValueError(f"localization_noise_scale must be > 0, got {self.localization_noise_scale!r}")
        if not 0.0 < self.terrain_factor <= 1.0:
            raise ValueError(f"terrain_factor must be in (0, 1], got {self.terrain_factor!r}")
        for name in ("process_sigma_xy", "process_sigma_theta", "process_sigma_v", "gyro_noise_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")

    def noise(self) -> ProcessNoise:
        s = self.process_sigma_xy
        return ProcessNoise(s, s, self.process_sigma_theta, self.process_sigma_v)

    def to_dict(self) -> dict[str, Any]:
        return {"format": _PROFILE_FORMAT, **dataclasses.asdict(self)}

    def to_json(self, path: str | Path) -> Path:
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_json(cls, path: str | Path) -> KinematicProfile:
        """Read :meth:`to_json`'s file; a bad field raises ``ValueError`` naming the file and the field."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON: {exc}") from None
        if not isinstance(data, dict) or data.get("format") != _PROFILE_FORMAT:
            raise ValueError(f"{path}: format: expected {_PROFILE_FORMAT!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known - {"format"})
        if unknown:
            raise ValueError(f"{path}: unknown field(s) {', '.join(unknown)}; known: {sorted(known)}")
        values = {k: v for k, v in data.items() if k != "format"}
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: {exc}") from None


def load_profile(name: str) -> KinematicProfile:
    """A profile by name (:data:`PROFILES`); ``paper-noise`` is read from :data:`~secnav.description.resources.
    PAPER_NOISE`."""
    if name == "calibrated":
        return KinematicProfile()
    if name == "paper-noise":
        if not PAPER_NOISE.exists():
            raise FileNotFoundError(f"{PAPER_NOISE}: not found; fit it with `secnav experiment fit-paper-noise`")
        return KinematicProfile.from_json(PAPER_NOISE)
    if name == "physics-matched":
        if not PHYSICS_NOISE.exists():
            raise FileNotFoundError(f"{PHYSICS_NOISE}: not found; fit it with `secnav experiment fit-process-noise`")
        return KinematicProfile.from_json(PHYSICS_NOISE)
    raise ValueError(f"profile must be one of {', '.join(PROFILES)}, got {name!r}")


@dataclass(frozen=True)
class KinematicConfig:
    """One path's trials in the kinematic world; the navigator's settings are the physics world's."""

    path_id: str | None = None  # None: the scenario's first safe path
    approach: str = "ekf"
    profile: KinematicProfile = field(default_factory=KinematicProfile)
    time_limit_s: float | None = None  # None: 2 x the path at cruise speed + 60 s, as the physics world
    goal_radius_m: float = 1.0
    sensor_model: str | None = None  # sensor-model parameter file; None: the committed one
    reach_m: float = (
        30.0  # landmarks and blockers farther than the detection range + this from the corridor are left out
    )
    navigator: NavigatorConfig = field(default_factory=NavigatorConfig)

    def __post_init__(self) -> None:
        if self.approach not in APPROACHES:
            raise ValueError(f"approach must be one of {', '.join(APPROACHES)}, got {self.approach!r}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["navigator"]["approach"] = self.approach
        for k in EstimatorConfig.LANDMARK_FIELDS:
            d["navigator"]["estimator"].pop(k)
        return json.loads(json.dumps(d))


class NoiseTape:
    """One trial's random numbers, drawn block by block from its own generator (see the module docstring)."""

    def __init__(self, seed_sequence: np.random.SeedSequence, n_landmarks: int, capture_every: int) -> None:
        self.rng = np.random.default_rng(seed_sequence)
        self.n_landmarks = n_landmarks
        self.capture_every = capture_every
        self.block = -1

    def captures_in(self, block: int) -> int:
        """Capture ticks (``tick % capture_every == 0``) among the block's ticks."""
        start, stop = block * BLOCK_TICKS, (block + 1) * BLOCK_TICKS
        return len(range(-(-start // self.capture_every) * self.capture_every, stop, self.capture_every))

    def draw(self, block: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Block ``block`` (drawn in order): motion (ticks, 5), perception normals (captures, 2, N), uniforms
        (captures, N)."""
        n, c = self.n_landmarks, self.captures_in(block)
        out = np.empty((BLOCK_TICKS, MOTION_DRAWS)), np.empty((c, 2, n)), np.empty((c, n))
        self.draw_into(block, *out)
        return out

    def draw_into(self, block: int, motion: np.ndarray, normals: np.ndarray, uniforms: np.ndarray) -> None:
        """:meth:`draw` into the given arrays (C-contiguous float64 of :meth:`draw`'s shapes): the same numbers, a
        generator fills an ``out`` array as it fills a new one."""
        if block != self.block + 1:
            raise ValueError(f"noise blocks are drawn in order: expected {self.block + 1}, got {block}")
        self.block = block
        self.rng.standard_normal(out=motion)
        self.rng.standard_normal(out=normals)
        self.rng.random(out=uniforms)


@dataclass
class KinematicRun:
    """A batch's outcome: one summary row per trial (:data:`secnav.sweep.SUMMARY_FIELDS` but the wall-clock
    share), and with ``record`` the per-tick arrays of each trial (``t`` (n,), ``truth`` and ``estimate`` (n, 3),
    ``fix`` (n, 2), NaN where no fix arrived)."""

    rows: list[dict[str, Any]]
    tracks: list[dict[str, np.ndarray]] | None
    wall_time_s: float
    path: SafePath
    geometry: SafePathGeometry


def rig_for(scenario: Scenario) -> RigCalibration:
    """The rover's stereo calibration for the scenario's camera (as the physics world's episode builds it)."""
    cam = scenario.camera
    return RigCalibration.from_camera(cam.resolution, cam.fovy_deg, cam.baseline_m, left_camera_xy())


class _Odometry:
    """Wheel encoders on the kinematic truth: whole ticks of the angles the motion turns the wheels by."""

    def __init__(self, scenario: Scenario, n: int) -> None:
        rv = scenario.rover
        self.r, self.half_track = rv.wheel_radius_m, rv.track_m / 2.0
        self.per_tick = 2.0 * math.pi / rv.encoder_ticks_per_rev
        self.distance = np.zeros(n)
        self.turned = np.zeros(n)
        self.left, self.right = self._read()

    def take(self, keep: np.ndarray) -> None:
        self.distance, self.turned = self.distance[keep], self.turned[keep]
        self.left, self.right = self.left[keep], self.right[keep]

    def _read(self) -> tuple[np.ndarray, np.ndarray]:
        """The left and right wheel angles the encoders count (whole ticks)."""
        left = (self.distance - self.half_track * self.turned) / self.r
        right = (self.distance + self.half_track * self.turned) / self.r
        return np.floor(left / self.per_tick) * self.per_tick, np.floor(right / self.per_tick) * self.per_tick

    def move(self, travelled: np.ndarray, turn: np.ndarray, dt: float) -> np.ndarray:
        """Add one step's travel and turn; returns the encoder speed ``r · mean(Δ angle) / dt``."""
        self.distance = self.distance + travelled
        self.turned = self.turned + turn
        left, right = self._read()
        # The mean of the two angle changes as NumPy's mean over them computes it: (0 + Δl + Δr) / 2.
        mean = ((left - self.left) + 0.0 + (right - self.right)) / 2.0
        v = self.r * mean / dt
        self.left, self.right = left, right
        return v


@dataclass
class _Batch:
    """The active trials' state (rows are compacted as trials finish)."""

    ids: np.ndarray
    truth: np.ndarray
    tapes: list[NoiseTape]
    last_v_des: np.ndarray
    last_fix_time: np.ndarray
    no_fix: np.ndarray
    fixes: np.ndarray
    gyro_dtheta: np.ndarray
    odo_speed: np.ndarray
    block: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    block_rows: np.ndarray | None = None  # each active trial's row of ``block``; None: row i is trial i
    scale: np.ndarray | None = None

    def take(self, keep: np.ndarray) -> None:
        for name in ("ids", "truth", "last_v_des", "last_fix_time", "no_fix", "fixes", "gyro_dtheta", "odo_speed"):
            setattr(self, name, getattr(self, name)[keep])
        if self.scale is not None:
            self.scale = self.scale[keep]
        self.tapes = [self.tapes[i] for i in np.nonzero(keep)[0]]
        # The block's noise stays where it was drawn (copying its arrays at every finish would cost more than
        # the block): the active trials' rows are looked up.
        rows = np.arange(len(keep)) if self.block_rows is None else self.block_rows
        self.block_rows = rows[keep]

    def noise(self, part: int, *index: int | slice) -> np.ndarray:
        """The active trials' entries of block array ``part`` at ``index`` (rows in the trials' order)."""
        a = self.block[part][(slice(None), *index)]  # type: ignore[index]
        return a if self.block_rows is None else a.take(self.block_rows, axis=0)  # take: faster than a[rows]


def _draw_block(batch: _Batch, block: int) -> None:
    """Every active trial's tape block, drawn straight into the batch's arrays (trial-major)."""
    tape = batch.tapes[0]
    n, c = tape.n_landmarks, tape.captures_in(block)
    b = len(batch.tapes)
    motion, normals, uniforms = np.empty((b, BLOCK_TICKS, MOTION_DRAWS)), np.empty((b, c, 2, n)), np.empty((b, c, n))
    for i, tape in enumerate(batch.tapes):
        tape.draw_into(block, motion[i], normals[i], uniforms[i])
    batch.block, batch.block_rows = (motion, normals, uniforms), None


def run_trials(
    scenario: Scenario,
    seeds: Sequence[int],
    config: KinematicConfig | None = None,
    *,
    record: bool = False,
    noise_scales: Sequence[float] | None = None,
) -> KinematicRun:
    """Run one trial per seed on ``config.path_id`` with ``config.approach``, all together; see the module docstring.

    ``record``: also return each trial's per-tick truth, estimate and fix (for ``secnav run --world kinematic`` and
    the plots; a sweep needs only the rows). ``noise_scales``: one further localization-noise factor per trial, on
    top of the profile's (several noise levels in one batch, for ``secnav experiment fit-paper-noise``).
    """
    config = config or KinematicConfig()
    wall0 = time.perf_counter()
    path = scenario.path(config.path_id) if config.path_id is not None else scenario.safe_paths[0]
    geometry = build_safe_path(path)
    nav, prof = config.navigator, config.profile
    limits = MotionLimits.from_limits(scenario.rover.limits)
    dt, ce = scenario.timing.control_dt, scenario.capture_every
    cruise = nav.guidance.cruise_fraction * limits.v_max
    step_limit = (config.time_limit_s or 2.0 * path.length_m / cruise + 60.0) / dt
    params = scaled_params(load_sensor_model(config.sensor_model or SENSOR_MODEL), prof.localization_noise_scale)
    reach = LineString(geometry.reference).buffer(geometry.margin_m + config.reach_m)
    sensor = BatchSensorModel(scenario, params, rig_for(scenario), reach)
    n = len(seeds)
    start = path.start_pose
    est = make_batch_estimator(config.approach, start, n, limits, nav.estimator)
    # Dead reckoning and the oracle ignore every fix: the sensor is not run for them (their rows count no fixes).
    uses_no_fixes = config.approach in ("dead-reckoning", "oracle")
    guide = BatchGuidance(geometry, limits, dt, n, nav.guidance)
    odo = _Odometry(scenario, n)
    tapes = [NoiseTape(np.random.SeedSequence([scenario.seed, int(s)]), sensor.n_landmarks, ce) for s in seeds]
    batch = _Batch(
        np.arange(n), np.tile([*start, 0.0], (n, 1)), tapes, np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool),
        np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n),
    )  # fmt: skip
    std = prof.noise().std(dt)
    if noise_scales is not None and len(noise_scales) != n:
        raise ValueError(f"noise_scales: expected one per seed ({n}), got {len(noise_scales)}")
    batch.scale = None if noise_scales is None else np.asarray(noise_scales, dtype=float)
    # Per tick, the active trials' ids and their row (truth xy, estimate xy[, headings, fix]): packed into one
    # array, trial after trial, once the ticks are known.
    frames: list[tuple[np.ndarray, np.ndarray]] = []
    ticks, status, fixes = np.zeros(n, dtype=np.int64), np.full(n, "", dtype=object), np.zeros(n, dtype=np.int64)
    k, cap_first = 0, 0
    while True:
        t = k * dt
        off = k % BLOCK_TICKS
        if off == 0:
            _draw_block(batch, k // BLOCK_TICKS)
            cap_first = -(-k // ce) * ce
        if k > 0:
            est.predict(batch.last_v_des, batch.gyro_dtheta, dt, batch.odo_speed)
        if isinstance(est, BatchOracle):
            est.observe_truth(batch.truth)
        fix_xy = np.full((len(batch.ids), 2), np.nan) if record else None
        if k % ce == 0 and not uses_no_fixes:
            ci = (k - cap_first) // ce
            normals = batch.noise(1, ci)
            obs = sensor.observe(batch.truth[:, :3], batch.noise(2, ci), normals[:, 0], normals[:, 1], batch.scale)
            accepted = est.correct(obs.fix.xy, obs.fix.covariance, obs.heading, obs.heading_sigma)
            batch.fixes += obs.fix.ok
            batch.last_fix_time[accepted] = t
            fix_xy = obs.fix.xy
        if uses_no_fixes:
            batch.last_fix_time[:] = t  # never stopped for lack of fixes: it does not use them
        batch.no_fix |= t - batch.last_fix_time > nav.max_fix_age_s
        cmd = guide(est.state)
        v_des = np.where(batch.no_fix, 0.0, cmd.v_desired)
        dtheta = np.where(batch.no_fix, 0.0, cmd.dtheta)
        done = np.where(batch.no_fix, np.abs(est.state[:, V]) < nav.guidance.stopped_speed, cmd.done)
        row = np.concatenate([batch.truth[:, :2], est.state[:, :2]], axis=1)
        if record:
            row = np.concatenate([row, batch.truth[:, 2:3], est.state[:, 2:3], fix_xy], axis=1)
        frames.append((batch.ids, row))
        timeout = ~done & (k >= step_limit)
        finish = done | timeout
        if finish.any():
            ids = batch.ids[finish]
            ticks[ids] = k + 1
            fixes[ids] = batch.fixes[finish]
            status[ids] = np.where(timeout[finish], "timeout", np.where(batch.no_fix[finish], "no_fix", "goal"))
            keep = ~finish
            batch.take(keep)
            est.take(keep)
            guide.take(keep)
            odo.take(keep)
            v_des, dtheta = v_des[keep], dtheta[keep]
            if not len(batch.ids):
                break
        _move(batch, odo, v_des, dtheta, batch.noise(0, off), std, limits, dt, prof)
        k += 1
    wall = time.perf_counter() - wall0
    # Each trial's run contiguous, one after the other (trial i's tick k at row starts[i] + k): what the metrics take.
    # The ticks' rows, stacked tick after tick, are moved there by one take of the inverse permutation.
    starts = np.cumsum(ticks) - ticks
    where = np.concatenate([starts[ids] + tick for tick, (ids, _) in enumerate(frames)])
    order = np.empty_like(where)
    order[where] = np.arange(len(where))
    track = np.concatenate([row for _, row in frames]).take(order, axis=0)
    del frames
    rows, tracks = _rows(track, ticks, status, fixes, scenario, path, geometry, config, wall, record, dt, ce)
    return KinematicRun(rows, tracks, time.perf_counter() - wall0, path, geometry)


def _move(
    batch: _Batch,
    odo: _Odometry,
    v_des: np.ndarray,
    dtheta: np.ndarray,
    noise: np.ndarray,
    std: np.ndarray,
    limits: MotionLimits,
    dt: float,
    prof: KinematicProfile,
) -> None:
    """One true step, ``f(X, U) + W``, and what the encoders and the gyro read from it."""
    x1, v1, _, turn = step_batch(batch.truth, v_des, dtheta, limits, dt, prof.terrain_factor)
    x1 = x1 + std[None] * noise[:, :4]
    x1[:, THETA] = np.asarray(wrap_angle(x1[:, THETA]), dtype=float)
    change = np.asarray(wrap_angle(x1[:, THETA] - batch.truth[:, THETA]), dtype=float)
    batch.odo_speed = odo.move(v1 * dt, turn, dt)
    batch.gyro_dtheta = (change / dt + prof.gyro_noise_std * noise[:, 4]) * dt
    batch.truth = x1
    batch.last_v_des = v_des


def _rows(
    track: np.ndarray,
    ticks: np.ndarray,
    status: np.ndarray,
    fixes: np.ndarray,
    scenario: Scenario,
    path: SafePath,
    geometry: SafePathGeometry,
    config: KinematicConfig,
    wall: float,
    record: bool,
    dt: float,
    capture_every: int,
) -> tuple[list[dict[str, Any]], list[dict[str, np.ndarray]] | None]:
    """The summary row of each trial (the physics world's metrics, :func:`secnav.metrics.path_metrics`); ``track``
    holds the trials' runs packed (``ticks[i]`` rows each, in order)."""
    n = len(ticks)
    rows, tracks = [], [] if record else None
    ends = np.cumsum(ticks)
    runs = [track[int(e) - int(m) : int(e)] for e, m in zip(ends, ticks, strict=True)]
    every = path_metrics_packed(
        track[:, 0:2],
        track[:, 2:4],
        ticks,
        geometry,
        scenario.hazards,
        config.goal_radius_m,
        corridor="buffer",
    )
    for i in range(n):
        m, tr = int(ticks[i]), runs[i]
        metrics = every[i].to_dict()
        captures = len(range(0, m, capture_every))
        rows.append(
            {
                "status": str(status[i]),
                **metrics,
                "fixes": int(fixes[i]),
                "captures": captures,
                "fix_rate": round(int(fixes[i]) / captures, 6) if captures else 0.0,
                "ticks": m,
                "sim_time_s": round((m - 1) * dt, 6),
                "path_length_m": round(path.length_m, 6),
                "wall_time_s": round(wall / n, 6),
            }
        )
        if tracks is not None:
            tracks.append(
                {
                    "t": np.arange(m) * dt,
                    "truth": np.stack([tr[:, 0], tr[:, 1], tr[:, 4]], axis=1),
                    "estimate": np.stack([tr[:, 2], tr[:, 3], tr[:, 5]], axis=1),
                    "fix": tr[:, 6:8].copy(),
                    "inside": reference_clearance(tr[:, 0:2], geometry) >= 0.0,
                }
            )
    return rows, tracks


@dataclass(frozen=True)
class _Summary:
    """A kinematic episode's ``summary.json`` object (the physics world's keys, in their order)."""

    data: dict[str, Any]
    defences: None = None  # no defences in the kinematic world (write_outputs writes integrity.csv only with them)

    def to_dict(self) -> dict[str, Any]:
        return self.data


@dataclass(frozen=True)
class KinematicEpisode:
    """One kinematic trial as ``secnav.episode.write_outputs`` writes it: ``summary`` (``to_dict()``), ``t``,
    ``truth``, ``estimate`` (n, 3), ``fix`` (n, 2; NaN where none), ``inside`` (n,)."""

    summary: _Summary
    t: np.ndarray
    truth: np.ndarray
    estimate: np.ndarray
    fix: np.ndarray
    inside: np.ndarray
    hpl: None = None  # no protection level without defences


def kinematic_episode(
    scenario: Scenario, config: KinematicConfig, seed: int, scenario_file: str | None = None
) -> KinematicEpisode:
    """One trial (``secnav run --world kinematic``): the summary with the physics world's keys where they mean
    something (no images, so ``timings_s`` holds the one stage ``kinematic``) and the per-tick tracks."""
    run = run_trials(scenario, [seed], config, record=True)
    row, track = run.rows[0], run.tracks[0]  # type: ignore[index]
    metric_keys = ("reached_goal", "inside_fraction", "min_margin_m", "hazard_intrusions", "ade_m", "fde_m")
    metric_keys += ("length_error_pct", "ape_rmse_m", "ape_mean_m", "ape_max_m")
    wall = run.wall_time_s
    data = {
        "scenario": scenario_file if scenario_file is not None else scenario.name,
        "path": run.path.id,
        "path_class": run.path.path_class,
        "approach": config.approach,
        "perception": "model",
        "seed": int(seed),
        "status": row["status"],
        **{k: row[k] for k in metric_keys},
        **{k: row[k] for k in ("fixes", "captures", "fix_rate", "ticks", "sim_time_s", "path_length_m")},
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(row["sim_time_s"] / wall, 3) if wall > 0 else None,
        "timings_s": {"kinematic": round(wall, 4)},
        "config": {"world": "kinematic", **config.to_dict(), "control_dt": scenario.timing.control_dt},
    }
    return KinematicEpisode(
        _Summary(data), track["t"], track["truth"], track["estimate"], track["fix"], track["inside"]
    )
