"""The closed loop: one episode of the navigator driving the rover along a safe path.

:func:`run_episode` builds the world and the environment, resets them, and loops
``timestep = env.step(navigator.act(timestep.observation))`` until the navigator reports it is done (goal
reached and stopped, or stopped safely for lack of fixes), the time limit, or the rover tipping over. Ground
truth is read from the physics here, for the metrics and the recording only; the navigator never sees it.

Randomness: one ``numpy.random.Generator`` per episode from ``SeedSequence([scenario.seed, seed])``; the
environment (gyro noise) and the sensor model (``model`` perception) draw from it in a fixed order, and the
rendered pipeline is deterministic, so the same inputs give the same trajectory and summary (wall times
aside).

:func:`write_outputs` writes DESIGN.md's files: ``summary.json``, ``trajectory.csv``, ``truth.tum`` and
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
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from secnav.description.rover_geometry import left_camera_xy
from secnav.description.scenario import Scenario
from secnav.files import atomic_write_text
from secnav.guidance.safe_path import build_safe_path
from secnav.metrics import path_metrics
from secnav.navigator import Navigator, NavigatorConfig

PERCEPTIONS = ("rendered", "model")
APPROACHES = ("ekf", "lanbloc")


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

    def __post_init__(self) -> None:
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        if self.approach not in APPROACHES:
            raise ValueError(f"approach must be one of {APPROACHES}, got {self.approach!r}")
        if self.approach != self.navigator.approach:
            object.__setattr__(self, "navigator", dataclasses.replace(self.navigator, approach=self.approach))
        if self.baseline_m is not None and not 0.02 <= self.baseline_m <= 2.0:
            raise ValueError(f"baseline {self.baseline_m} m is outside [0.02, 2.0]")
        if not self.goal_radius_m > 0:
            raise ValueError(f"goal_radius_m must be > 0, got {self.goal_radius_m}")


@dataclass
class EpisodeResult:
    """Everything an episode produced: the summary (DESIGN.md's fields), per-tick arrays and stage timings."""

    summary: dict[str, Any]
    t: np.ndarray  # (n,) s
    truth: np.ndarray  # (n, 3) x, y, theta
    estimate: np.ndarray  # (n, 3)
    fix: np.ndarray  # (n, 2), NaN where no fix arrived that tick
    inside: np.ndarray  # (n,) bool
    timings: dict[str, float]


def configure_scenario(scenario: Scenario, config: EpisodeConfig) -> Scenario:
    """The scenario with the episode's camera overrides applied."""
    cam = scenario.camera
    if config.resolution is not None:
        cam = dataclasses.replace(cam, resolution=tuple(config.resolution))
    if config.baseline_m is not None:
        cam = dataclasses.replace(cam, baseline_m=float(config.baseline_m))
    return dataclasses.replace(scenario, camera=cam)


def rig_calibration(scenario: Scenario):
    """The rover's own stereo calibration for ``scenario``'s camera (intrinsics from the model's fovy)."""
    from secnav.perception.lanbloc import RigCalibration

    cam = scenario.camera
    xy = left_camera_xy()
    return RigCalibration.from_camera(cam.resolution, cam.fovy_deg, cam.baseline_m, xy)


def run_episode(
    scenario: Scenario,
    config: EpisodeConfig | None = None,
    *,
    scenario_file: str | None = None,
    recorder: Any | None = None,
    detector: Any | None = None,
    progress: Callable[[str], None] | None = None,
) -> EpisodeResult:
    """Run one closed-loop episode and return its :class:`EpisodeResult`.

    ``recorder``: a :class:`secnav.recording.Recorder` (or None); ``detector``: a detector to share between
    episodes (default: the committed ONNX weights); ``progress``: called with one line every 10 simulated
    seconds.
    """
    from secnav.env import EnvConfig, make_env, true_pose
    from secnav.world.build import build_world

    config = config or EpisodeConfig()
    wall0 = time.perf_counter()
    scenario = configure_scenario(scenario, config)
    path = scenario.path(config.path_id) if config.path_id is not None else scenario.safe_paths[0]
    geometry = build_safe_path(path)
    limits = scenario.rover.limits
    cruise = config.navigator.guidance.cruise_fraction * limits.v_max
    time_limit = config.time_limit_s or 2.0 * path.length_m / cruise + 60.0
    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, config.seed]))
    rig = rig_calibration(scenario)

    localizer, sensor_model = None, None
    if config.perception == "rendered":
        from secnav.perception.lanbloc import LanBLoc

        localizer = LanBLoc.from_scenario(scenario, rig=rig, detector=detector)
    else:
        from secnav.perception.sensor_model import DEFAULT_PATH, SensorModel, load_sensor_model

        params = load_sensor_model(config.sensor_model or DEFAULT_PATH)
        sensor_model = SensorModel(scenario, params, rig)

    world = build_world(scenario)
    env = make_env(
        scenario,
        EnvConfig(path_id=path.id, render_images=config.perception == "rendered", time_limit_s=time_limit),
        rng,
        world,
        sensor_model,
    )
    navigator = Navigator(scenario, geometry, path.start_pose, localizer, config.navigator)
    setup_s = time.perf_counter() - wall0

    ts_list, truths, ests, fixes = [], [], [], []
    stage = {"physics": 0.0, "render": 0.0, "sensor_model": 0.0, "recording": 0.0}
    status = "timeout"
    try:
        if recorder is not None:
            t0 = time.perf_counter()
            recorder.log_static()
            stage["recording"] += time.perf_counter() - t0
        timestep = env.reset()
        next_report = 10.0
        tick = 0
        while True:
            obs = timestep.observation
            t = float(obs["time"])
            truth = true_pose(env.physics)
            action = navigator.act(obs)
            log = navigator.last
            for k, v in log.timings.items():
                stage[k] = stage.get(k, 0.0) + v
            est = navigator.estimate
            ts_list.append(t)
            truths.append(truth)
            ests.append((est[0], est[1], est[2]))
            fixes.append(log.fix_xy if log.fix_xy is not None else (math.nan, math.nan))
            if recorder is not None:
                t0 = time.perf_counter()
                _record(recorder, tick, t, truth, navigator, log, obs, env.task, geometry)
                stage["recording"] += time.perf_counter() - t0
            if progress is not None and t >= next_report:
                s = log.command.s if log.command is not None else 0.0
                progress(f"t {t:6.1f} s  s {s:6.1f}/{path.length_m:.1f} m  fixes {navigator.fixes}")
                next_report += 10.0
            if navigator.done:
                status = navigator.status
                break
            if timestep.last():
                status = "tipped" if timestep.discount == 0.0 else "timeout"
                break
            t0 = time.perf_counter()
            r0, m0 = env.task.render_time_s, env.task.model_time_s
            timestep = env.step(action)
            dt_step = time.perf_counter() - t0
            d_render, d_model = env.task.render_time_s - r0, env.task.model_time_s - m0
            stage["render"] += d_render
            stage["sensor_model"] += d_model
            stage["physics"] += dt_step - d_render - d_model
            tick += 1
    finally:
        env.close()
        if recorder is not None:
            recorder.close()

    t_arr = np.asarray(ts_list)
    truth_arr = np.asarray(truths, dtype=float).reshape(-1, 3)
    est_arr = np.asarray(ests, dtype=float).reshape(-1, 3)
    fix_arr = np.asarray(fixes, dtype=float).reshape(-1, 2)
    metrics = path_metrics(truth_arr[:, :2], est_arr[:, :2], geometry, scenario.hazards, config.goal_radius_m)
    inside = np.asarray(geometry.contains(truth_arr[:, :2]), dtype=bool)
    wall = time.perf_counter() - wall0
    sim_time = float(t_arr[-1]) if len(t_arr) else 0.0
    n_captures = int(sum(1 for i in range(len(t_arr)) if i % scenario.capture_every == 0))
    summary: dict[str, Any] = {
        "scenario": scenario_file if scenario_file is not None else scenario.name,
        "path": path.id,
        "path_class": path.path_class,
        "approach": config.approach,
        "perception": config.perception,
        "seed": config.seed,
        "status": status,
        **metrics.to_dict(),
        "fixes": navigator.fixes,
        "captures": n_captures,
        "fix_rate": round(navigator.fixes / n_captures, 6) if n_captures else 0.0,
        "ticks": len(t_arr),
        "sim_time_s": round(sim_time, 6),
        "path_length_m": round(path.length_m, 6),
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(sim_time / wall, 3) if wall > 0 else None,
        "timings_s": {k: round(v, 4) for k, v in {"setup": setup_s, **stage}.items()},
        "config": _config_dict(config, scenario),
    }
    return EpisodeResult(summary, t_arr, truth_arr, est_arr, fix_arr, inside, {"setup": setup_s, **stage})


def _config_dict(config: EpisodeConfig, scenario: Scenario) -> dict[str, Any]:
    d = asdict(config)
    d["resolution"] = list(scenario.camera.resolution)
    d["baseline_m"] = scenario.camera.baseline_m
    d["capture_hz"] = scenario.camera.rate_hz
    d["control_dt"] = scenario.timing.control_dt
    return json.loads(json.dumps(d))  # tuples -> lists: what a reader gets back


def _record(recorder: Any, tick: int, t: float, truth, navigator: Navigator, log, obs, task, geometry) -> None:
    est = navigator.estimate
    cov = navigator.estimator.covariance[:2, :2]
    cmd = log.command
    xy = np.array(truth[:2])
    recorder.log_tick(
        tick,
        t,
        truth,
        (float(est[0]), float(est[1]), float(est[2])),
        estimate_cov=cov,
        segment_index=cmd.segment if cmd is not None else None,
        command=(cmd.v_desired, cmd.dtheta) if cmd is not None else None,
        wheel_speeds=tuple(log.wheel_speeds) if log.wheel_speeds is not None else None,
        ape_m=float(np.hypot(est[0] - truth[0], est[1] - truth[1])),
        margin_m=float(geometry.signed_distance(xy)),
    )
    if bool(obs["capture"]):
        result = log.result if log.result is not None else getattr(task, "last_model_result", None)
        recorder.log_capture(tick, t, obs.get("left"), obs.get("right"), result=result, truth=truth)


def write_outputs(result: EpisodeResult, out_dir: str | Path) -> Path:
    """Write ``summary.json``, ``trajectory.csv``, ``truth.tum``, ``estimate.tum`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(result.summary, indent=2) + "\n")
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
    for name, arr in (("truth.tum", result.truth), ("estimate.tum", result.estimate)):
        lines = [
            f"{t:.3f} {x:.6f} {y:.6f} 0.000000 0.000000 0.000000 {math.sin(th / 2):.9f} {math.cos(th / 2):.9f}"
            for t, (x, y, th) in zip(result.t, arr, strict=True)
        ]
        atomic_write_text(out / name, "\n".join(lines) + "\n")
    return out


def print_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
