"""The closed loop: one episode of the navigator driving the rover along a safe path.

:func:`run_episode` builds the world and the environment, resets them, and loops
``timestep = env.step(navigator.act(timestep.observation))`` until the navigator reports it is done (goal
reached and stopped, or stopped safely for lack of fixes), the time limit, or the rover tipping over. Ground
truth is read from the physics here, for the metrics and the recording only; the navigator never sees it.

The perception decides the rover's sensor (:mod:`secnav.sensors`): ``rendered`` gives the env a
:class:`~secnav.sensors.RenderedStereo` and the navigator a LanBLoc; ``model`` gives the env a
:class:`~secnav.sensors.ModelSensor` and the navigator none (the observation carries the fix).

Randomness: one ``numpy.random.Generator`` per episode from ``SeedSequence([scenario.seed, seed])``; the
gyro noise draws from it, the sensor model (``model`` perception) from its first spawned child, and the
rendered pipeline is deterministic, so the same inputs give the same trajectory and summary (wall times
aside).

:func:`write_outputs` writes docs/design.md's files: ``summary.json``, ``trajectory.csv``, ``truth.tum`` and
``estimate.tum`` (TUM: ``t x y z qx qy qz qw``, so ``evo_ape tum truth.tum estimate.tum`` works).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.defences import lanbloc_config
from secnav.description.faults import FaultSpec, check_fault_set, parse_fault
from secnav.description.resources import SENSOR_MODEL
from secnav.description.rover_geometry import left_camera_xy
from secnav.description.scenario import SafePath, Scenario
from secnav.env import EnvConfig, RoverEnvironment, Sensor, make_env, true_pose
from secnav.estimation.estimators import APPROACHES as ESTIMATOR_APPROACHES
from secnav.estimation.estimators import EstimatorConfig
from secnav.estimation.motion import MotionLimits
from secnav.faults import FaultEvent, FaultInjector, FaultPlan
from secnav.files import atomic_write_text
from secnav.guidance.controller import GuidanceConfig, path_corners
from secnav.guidance.safe_path import SafePathGeometry, build_safe_path
from secnav.metrics import PathMetrics, integrity_stats, path_metrics
from secnav.navigator import Navigator, NavigatorConfig
from secnav.perception.detection_faults import FaultyDetector
from secnav.perception.lanbloc import LanBLoc
from secnav.perception.rig import RigCalibration
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.sensors import ModelSensor, RenderedStereo
from secnav.world.build import World, build_world

if TYPE_CHECKING:
    from secnav.perception.detector import Detector
    from secnav.recording import Recorder

PERCEPTIONS = ("rendered", "model")
APPROACHES = ESTIMATOR_APPROACHES  # "ekf", "lanbloc", "ekf-landmarks": secnav.estimation.estimators's


@dataclass(frozen=True)
class EpisodeConfig:
    """One episode's settings; with the scenario file, everything needed to rerun it."""

    path_id: str | None = None  # None: the scenario's first safe path
    approach: str = "ekf"
    perception: str = "rendered"
    seed: int = 0
    resolution: tuple[int, int] | None = None  # None: the scenario's camera resolution
    baseline_m: float | None = None  # None: the scenario's baseline
    time_limit_s: float | None = None  # None: 2 x the path at cruise speed + 60 s
    goal_radius_m: float = 1.0  # reached_goal: the true end point within this of the reference's end
    sensor_model: str | None = None  # sensor-model parameter file (model perception); None: the committed one
    navigator: NavigatorConfig = field(default_factory=NavigatorConfig)
    faults: tuple[FaultSpec | str, ...] = ()  # injected besides the scenario's `faults:` (docs/faults.md)

    def __post_init__(self) -> None:
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        if self.approach not in APPROACHES:
            raise ValueError(f"approach must be one of {APPROACHES}, got {self.approach!r}")
        if self.approach != self.navigator.approach:
            object.__setattr__(self, "navigator", dataclasses.replace(self.navigator, approach=self.approach))
        if self.baseline_m is not None and not 0.02 <= self.baseline_m <= 2.0:
            raise ValueError(f"baseline {self.baseline_m} m is outside [0.02, 2.0]")
        if self.time_limit_s is not None and not 0 < self.time_limit_s < math.inf:
            raise ValueError(f"time_limit_s must be a finite number > 0, got {self.time_limit_s}")
        if not self.goal_radius_m > 0:
            raise ValueError(f"goal_radius_m must be > 0, got {self.goal_radius_m}")
        # Faults may be given as their strings ("spoof=15,at=30"); kept as FaultSpecs.
        faults = tuple(parse_fault(f) if isinstance(f, str) else f for f in self.faults)
        check_fault_set(faults)
        object.__setattr__(self, "faults", faults)


@dataclass(frozen=True)
class EpisodeSummary:
    """What an episode achieved, as ``summary.json`` holds it (docs/design.md's fields).

    The values are unrounded; :meth:`to_dict` rounds them as the file has them. ``wall_time_s`` and
    ``timings_s`` (set-up and per-stage wall seconds) are the only fields a rerun does not reproduce.
    """

    scenario: str  # the scenario file as given, or the scenario's name
    path: str
    path_class: int
    approach: str
    perception: str
    seed: int
    status: str  # "goal", "no_fix", "safe_stop" (integrity fail-safe), "timeout" or "tipped"
    metrics: PathMetrics
    fixes: int
    captures: int
    ticks: int
    sim_time_s: float
    path_length_m: float
    wall_time_s: float
    timings_s: Mapping[str, float]
    config: Mapping[str, Any]  # EpisodeConfig as JSON gives it back, with the scenario's camera and timing
    faults: tuple[Mapping[str, Any], ...] = ()  # secnav.faults.FaultInjector.summary(): what each fault did
    defences: Mapping[str, Any] | None = None  # counts and integrity figures; None (left out) with no defence on

    @property
    def fix_rate(self) -> float:
        return self.fixes / self.captures if self.captures else 0.0

    @property
    def real_time_factor(self) -> float | None:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else None

    def to_dict(self) -> dict[str, Any]:
        """The ``summary.json`` object: plain JSON values, in the file's key order and rounding."""
        rtf = self.real_time_factor
        return {
            "scenario": self.scenario,
            "path": self.path,
            "path_class": self.path_class,
            "approach": self.approach,
            "perception": self.perception,
            "seed": self.seed,
            "status": self.status,
            **self.metrics.to_dict(),
            "fixes": self.fixes,
            "captures": self.captures,
            "fix_rate": round(self.fix_rate, 6),
            "ticks": self.ticks,
            "sim_time_s": round(self.sim_time_s, 6),
            "path_length_m": round(self.path_length_m, 6),
            **({"defences": self.defences} if self.defences is not None else {}),
            "wall_time_s": round(self.wall_time_s, 3),
            "real_time_factor": round(rtf, 3) if rtf is not None else None,
            "timings_s": {k: round(v, 4) for k, v in self.timings_s.items()},
            "config": self.config,
            **({"faults": list(self.faults)} if self.faults else {}),  # only with faults: clean runs stay as before
        }


@dataclass
class EpisodeResult:
    """Everything an episode produced: its summary and the per-tick arrays."""

    summary: EpisodeSummary
    t: np.ndarray  # (n,) s
    truth: np.ndarray  # (n, 3) x, y, theta
    estimate: np.ndarray  # (n, 3)
    fix: np.ndarray  # (n, 2), NaN where no fix arrived that tick
    inside: np.ndarray  # (n,) bool
    fault_events: list[FaultEvent] = field(default_factory=list)  # what the injected faults did, in time order
    hpl: np.ndarray | None = None  # (n,) m: the horizontal protection level each tick (secnav.defences)
    alert_limit: np.ndarray | None = None  # (n,) m: estimate's distance to the corridor edge minus half width
    speed_scale: np.ndarray | None = None  # (n,) the integrity fail-safe's speed factor (1 without it)

    @property
    def horizontal_error(self) -> np.ndarray:
        """(n,) m: the estimate's true horizontal error each tick (the Stanford diagram's x)."""
        return np.hypot(self.estimate[:, 0] - self.truth[:, 0], self.estimate[:, 1] - self.truth[:, 1])


@dataclass
class _Trace:
    """The loop's per-tick records and stage wall times."""

    t: list[float] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    estimate: list[tuple[float, float, float]] = field(default_factory=list)
    fix: list[tuple[float, float]] = field(default_factory=list)
    hpl: list[float] = field(default_factory=list)
    alert_limit: list[float] = field(default_factory=list)
    speed_scale: list[float] = field(default_factory=list)
    stage: dict[str, float] = field(
        default_factory=lambda: {"physics": 0.0, "render": 0.0, "sensor_model": 0.0, "recording": 0.0}
    )
    status: str = "timeout"


def configure_scenario(scenario: Scenario, config: EpisodeConfig) -> Scenario:
    """The scenario with the episode's camera overrides applied."""
    cam = scenario.camera
    if config.resolution is not None:
        cam = dataclasses.replace(cam, resolution=tuple(config.resolution))
    if config.baseline_m is not None:
        cam = dataclasses.replace(cam, baseline_m=float(config.baseline_m))
    return dataclasses.replace(scenario, camera=cam)


def rig_calibration(scenario: Scenario) -> RigCalibration:
    """The rover's own stereo calibration for ``scenario``'s camera (intrinsics from the model's fovy)."""
    cam = scenario.camera
    return RigCalibration.from_camera(cam.resolution, cam.fovy_deg, cam.baseline_m, left_camera_xy())


def run_episode(
    scenario: Scenario,
    config: EpisodeConfig | None = None,
    *,
    scenario_file: str | None = None,
    recorder: Recorder | None = None,
    detector: Detector | None = None,
    progress: Callable[[str], None] | None = None,
) -> EpisodeResult:
    """Run one closed-loop episode and return its :class:`EpisodeResult`.

    ``recorder``: a :class:`secnav.recording.Recorder` (or None), closed at the end; ``detector``: a detector
    to share between episodes (default: the committed ONNX weights); ``progress``: called with one line
    every 10 simulated seconds.
    """
    config = config or EpisodeConfig()
    wall0 = time.perf_counter()
    scenario = configure_scenario(scenario, config)
    path = scenario.path(config.path_id) if config.path_id is not None else scenario.safe_paths[0]
    geometry = build_safe_path(path)
    cruise = config.navigator.guidance.cruise_fraction * scenario.rover.limits.v_max
    time_limit = config.time_limit_s or 2.0 * path.length_m / cruise + 60.0
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, config.seed]))
    faults = (*scenario.faults, *config.faults)
    plan = None
    world_scenario, extend = scenario, None
    if faults:
        plan = FaultPlan(scenario, faults, geometry, cruise, rig_calibration(scenario).horizontal_fov_rad)
        world_scenario, extend = plan.world_scenario(scenario), plan.extend_spec
    world = build_world(world_scenario, extend=extend)
    localizer, sensor = _perception(scenario, config, world, rng, detector, plan)
    env = make_env(scenario, EnvConfig(path_id=path.id, time_limit_s=time_limit), rng, world, sensor)
    navigator = Navigator(scenario, geometry, path.start_pose, localizer, config.navigator)
    setup_s = time.perf_counter() - wall0
    injector = sensor if isinstance(sensor, FaultInjector) else None
    try:
        trace = _drive(env, sensor, navigator, geometry, recorder, progress, injector)
    finally:
        env.close()
        if recorder is not None:
            recorder.close()
    defences = navigator.defences.summary() if config.navigator.defences.any else None
    result = _result(trace, scenario, config, path, geometry, navigator.fixes, scenario_file, setup_s, wall0, defences)
    if injector is not None:
        result.summary = dataclasses.replace(result.summary, faults=tuple(injector.summary()))
        result.fault_events = list(injector.events)
    return result


def _perception(
    scenario: Scenario,
    config: EpisodeConfig,
    world: World,
    rng: np.random.Generator,
    detector: Detector | None,
    plan: FaultPlan | None = None,
) -> tuple[LanBLoc | None, Sensor]:
    """The navigator's localizer (None: the sensor delivers fixes) and the rover's sensor for the perception.

    With faults the sensor is a :class:`~secnav.faults.FaultInjector` around the perception's own, and the
    rendered pipeline's detector goes through its detector faults. The model sensor spawns its generator first.
    """
    rig = rig_calibration(scenario)  # the rover's calibration, whatever the true rig (baseline_error)
    d = config.navigator.defences
    lanbloc = lanbloc_config(scenario, d, config.navigator.fix_method)
    if config.perception == "rendered":
        sensor: Sensor = RenderedStereo(world.model)
        if plan is None:
            return LanBLoc.from_scenario(scenario, rig=rig, detector=detector, config=lanbloc), sensor
        injector = FaultInjector(plan, world, sensor, rng)
        if detector is None:
            from secnav.perception.detector import OnnxDetector

            detector = OnnxDetector()
        faulty = FaultyDetector(detector, injector.edit_detections)
        return LanBLoc.from_scenario(scenario, rig=rig, detector=faulty, config=lanbloc), injector
    params = load_sensor_model(config.sensor_model or SENSOR_MODEL)
    sensor = ModelSensor(SensorModel(scenario, params, rig, lanbloc), rng)
    return None, (sensor if plan is None else FaultInjector(plan, world, sensor, rng))


def _drive(
    env: RoverEnvironment,
    sensor: Sensor,
    navigator: Navigator,
    geometry: SafePathGeometry,
    recorder: Recorder | None,
    progress: Callable[[str], None] | None,
    injector: FaultInjector | None = None,
) -> _Trace:
    """``timestep = env.step(navigator.act(timestep.observation))`` until the navigator or the env ends it."""
    trace = _Trace()
    stage = trace.stage
    if recorder is not None:
        t0 = time.perf_counter()
        recorder.log_static()
        stage["recording"] += time.perf_counter() - t0
    timestep = env.reset()
    sensor_at_start = dict(sensor.timings)  # what the reset's observation cost is not the loop's
    step_s = 0.0
    tick = 0
    logged = 0  # fault events already sent to the recording
    next_report = 10.0
    while True:
        obs = timestep.observation
        t = float(obs["time"])
        truth = true_pose(env.physics)
        action = navigator.act(obs)
        log = navigator.last
        for k, v in log.timings.items():
            stage[k] = stage.get(k, 0.0) + v
        est = navigator.estimate
        trace.t.append(t)
        trace.truth.append(truth)
        trace.estimate.append((est[0], est[1], est[2]))
        trace.fix.append(log.fix_xy if log.fix_xy is not None else (math.nan, math.nan))
        trace.hpl.append(log.hpl)
        trace.alert_limit.append(log.alert_limit)
        trace.speed_scale.append(log.speed_scale)
        if recorder is not None:
            t0 = time.perf_counter()
            _record_tick(recorder, tick, t, truth, navigator, obs, sensor, geometry)
            if injector is not None:
                logged = _record_faults(recorder, tick, injector, logged)
            stage["recording"] += time.perf_counter() - t0
        if progress is not None and t >= next_report:
            s = log.command.s if log.command is not None else 0.0
            progress(f"t {t:6.1f} s  s {s:6.1f}/{geometry.length_m:.1f} m  fixes {navigator.fixes}")
            next_report += 10.0
        if navigator.done:
            trace.status = navigator.status
            break
        if timestep.last():
            trace.status = "tipped" if timestep.discount == 0.0 else "timeout"
            break
        t0 = time.perf_counter()
        timestep = env.step(action)
        step_s += time.perf_counter() - t0
        tick += 1
    sensor_s = {k: v - sensor_at_start[k] for k, v in sensor.timings.items()}
    stage.update(sensor_s)
    stage["physics"] = step_s - sum(sensor_s.values())  # the rest of env.step: mj_step and the env's own work
    return trace


def _record_tick(
    recorder: Recorder,
    tick: int,
    t: float,
    truth: tuple[float, float, float],
    navigator: Navigator,
    obs: Mapping[str, Any],
    sensor: Sensor,
    geometry: SafePathGeometry,
) -> None:
    est = navigator.estimate
    log = navigator.last
    recorder.log_tick(
        tick,
        t,
        truth,
        est,
        estimate_cov=navigator.estimator.covariance,
        command=log.command,
        wheel_speeds=log.wheel_speeds,
        ape_m=float(np.hypot(est[0] - truth[0], est[1] - truth[1])),
        margin_m=float(geometry.signed_distance(np.array(truth[:2]))),
    )
    if navigator.config.defences.any:
        recorder.log_integrity(tick, t, log.hpl, log.alert_limit, log.speed_scale, log.events)
    if bool(obs["capture"]):
        # Rendered perception: the navigator's own LanBLoc result; model perception: the sensor's.
        result = log.result if log.result is not None else sensor.last_result
        recorder.log_capture(tick, t, obs.get("left"), obs.get("right"), result=result, truth=truth)


def _record_faults(recorder: Recorder, tick: int, injector: FaultInjector, logged: int) -> int:
    """The fault events since the last tick, to the recording; returns how many are logged now."""
    for ev in injector.events[logged:]:
        recorder.log_fault_event(tick, ev.t, ev.fault, ev.name, ev.text, ev.point)
    return len(injector.events)


def _result(
    trace: _Trace,
    scenario: Scenario,
    config: EpisodeConfig,
    path: SafePath,
    geometry: SafePathGeometry,
    fixes: int,
    scenario_file: str | None,
    setup_s: float,
    wall0: float,
    defences: dict[str, Any] | None = None,
) -> EpisodeResult:
    t_arr = np.asarray(trace.t)
    truth_arr = np.asarray(trace.truth, dtype=float).reshape(-1, 3)
    est_arr = np.asarray(trace.estimate, dtype=float).reshape(-1, 3)
    fix_arr = np.asarray(trace.fix, dtype=float).reshape(-1, 2)
    metrics = path_metrics(truth_arr[:, :2], est_arr[:, :2], geometry, scenario.hazards, config.goal_radius_m)
    inside = np.asarray(geometry.contains(truth_arr[:, :2]), dtype=bool)
    hpl, al = np.asarray(trace.hpl, dtype=float), np.asarray(trace.alert_limit, dtype=float)
    if defences is not None:
        err = np.hypot(est_arr[:, 0] - truth_arr[:, 0], est_arr[:, 1] - truth_arr[:, 1])
        defences = {**defences, **integrity_stats(hpl, err, al).to_dict()}
    summary = EpisodeSummary(
        scenario=scenario_file if scenario_file is not None else scenario.name,
        path=path.id,
        path_class=path.path_class,
        approach=config.approach,
        perception=config.perception,
        seed=config.seed,
        status=trace.status,
        metrics=metrics,
        fixes=fixes,
        captures=len(range(0, len(t_arr), scenario.capture_every)),  # the ticks the env captured on
        ticks=len(t_arr),
        sim_time_s=float(t_arr[-1]) if len(t_arr) else 0.0,
        path_length_m=path.length_m,
        wall_time_s=time.perf_counter() - wall0,
        timings_s={"setup": setup_s, **trace.stage},
        config=_config_dict(config, scenario, geometry),
        defences=defences,
    )
    scale = np.asarray(trace.speed_scale, dtype=float)
    # By keyword: fault_events sits between inside and hpl (set by the caller when there are faults).
    return EpisodeResult(
        summary, t_arr, truth_arr, est_arr, fix_arr, inside, hpl=hpl, alert_limit=al, speed_scale=scale
    )


def _config_dict(config: EpisodeConfig, scenario: Scenario, geometry: SafePathGeometry) -> dict[str, Any]:
    d = asdict(config)
    d.pop("faults")  # clean runs' summaries stay as before; with faults, their canonical strings
    if config.faults:
        d["faults"] = [f.canonical for f in config.faults]
    if config.approach != "ekf-landmarks":  # settings the approach does not read: summaries stay as before
        for k in EstimatorConfig.LANDMARK_FIELDS:
            d["navigator"]["estimator"].pop(k)
    guidance = config.navigator.guidance
    if not path_corners(geometry.reference, MotionLimits.from_limits(scenario.rover.limits), guidance):
        for k in GuidanceConfig.CORNER_FIELDS:  # likewise on a path without corners (every battlefield path)
            d["navigator"]["guidance"].pop(k)
    if not config.navigator.defences.any:  # the paper's navigator: its summaries stay as they were
        d["navigator"].pop("defences")
    if config.navigator.fix_method == "trilateration":  # likewise with the paper's fix
        d["navigator"].pop("fix_method")
    d["resolution"] = list(scenario.camera.resolution)
    d["baseline_m"] = scenario.camera.baseline_m
    d["capture_hz"] = scenario.camera.rate_hz
    d["control_dt"] = scenario.timing.control_dt
    return json.loads(json.dumps(d))  # tuples -> lists: what a reader gets back


def write_outputs(result: EpisodeResult, out_dir: str | Path) -> Path:
    """Write ``summary.json``, ``trajectory.csv``, ``truth.tum``, ``estimate.tum`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(result.summary.to_dict(), indent=2) + "\n")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t", "x_true", "y_true", "theta_true", "x_est", "y_est", "theta_est", "x_fix", "y_fix", "inside"])
    for i in range(len(result.t)):
        fx, fy = result.fix[i]
        w.writerow(
            [f"{result.t[i]:.3f}"]
            + [f"{v:.6f}" for v in result.truth[i]]
            + [f"{v:.6f}" for v in result.estimate[i]]
            + (["", ""] if math.isnan(fx) else [f"{fx:.6f}", f"{fy:.6f}"])
            + [int(result.inside[i])]
        )
    atomic_write_text(out / "trajectory.csv", buf.getvalue())
    if result.summary.defences is not None and result.hpl is not None:
        atomic_write_text(out / "integrity.csv", integrity_csv(result))
    for name, arr in (("truth.tum", result.truth), ("estimate.tum", result.estimate)):
        lines = [
            f"{t:.3f} {x:.6f} {y:.6f} 0.000000 0.000000 0.000000 {math.sin(th / 2):.9f} {math.cos(th / 2):.9f}"
            for t, (x, y, th) in zip(result.t, arr, strict=True)
        ]
        atomic_write_text(out / name, "\n".join(lines) + "\n")
    return out


def integrity_csv(result: EpisodeResult) -> str:
    """``integrity.csv``: per tick ``t, hpl_m, alert_limit_m, h_error_m, speed_scale`` (a Stanford diagram's data)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["t", "hpl_m", "alert_limit_m", "h_error_m", "speed_scale"])
    err = result.horizontal_error
    scale = result.speed_scale if result.speed_scale is not None else np.ones(len(result.t))
    for i in range(len(result.t)):
        w.writerow(
            [
                f"{result.t[i]:.3f}",
                f"{result.hpl[i]:.6f}",
                f"{result.alert_limit[i]:.6f}",
                f"{err[i]:.6f}",
                f"{scale[i]:.4f}",
            ]
        )
    return buf.getvalue()


def print_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
