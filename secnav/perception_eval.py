"""LanBLoc measured on rendered views: ``secnav eval-perception`` and ``secnav calibrate-sensor``.

Both commands run the same survey (:func:`survey`): ``views`` poses drawn along the scenario's safe paths
(a path uniformly, arc length uniform, lateral offset uniform within half the margin, heading along the path
+- 5 deg: where the navigator drives), the stereo pair rendered there by MuJoCo, LanBLoc run on it with a
prior as the navigator would have one (the true pose + N(0, 0.5 m) per axis, N(0, 2 deg)), and the outcome
compared with MuJoCo's ground truth:

- every landmark the sensor model counts as visible (in the camera's horizontal field of view, within the
  detection range, clear 2-D line of sight: :class:`secnav.perception.visibility.Visibility`) gives
  one record: detected and ranged or not, range error against the true horizontal distance from the rover's
  reference point to the landmark's axis, bearing error, the sigma the pipeline reported;
- every view gives the fix error (x, y), or the reason there was no fix, and LanBLoc's stage timings.

``eval-perception`` summarises it in ``perception.json`` (+ a plot of range error against range); with
``--fix-method both`` the same measurements of each view (one detection and stereo pass) are located by
trilateration and by resection (:mod:`secnav.perception.resection`), and each method's localisation figures are
reported under ``fix_methods``;
``calibrate-sensor`` fits the sensor model (:func:`secnav.perception.sensor_model.fit_sensor_model`) and
writes ``sim/assets/sensor_model.json``. Views are independent; the random draws come from one seeded
Generator, so the same seed gives the same views.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.description.camera import range_bins
from secnav.description.geometry import wrap_angle
from secnav.description.scenario import Scenario
from secnav.perception.stereo import cut_by_side_border

if TYPE_CHECKING:
    from secnav.perception.detector import Detector
    from secnav.perception.results import LanBLocResult
    from secnav.perception.sensor_model import SensorModelParams
    from secnav.perception.visibility import Visibility


@dataclass(frozen=True)
class ViewOutcome:
    pose: tuple[float, float, float]
    fix_xy: tuple[float, float] | None
    no_fix_reason: str | None
    heading: float | None
    landmarks_used: int
    timings: dict[str, float]
    excluded: str | None = None  # the landmark resection's outlier test left out
    covariance: tuple[tuple[float, float], tuple[float, float]] | None = None  # the fix's 2x2 (x, y), m²


def sample_poses(scenario: Scenario, n: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """``n`` poses along the safe paths (see the module docstring)."""
    from secnav.guidance.safe_path import build_safe_path

    geos = [build_safe_path(p) for p in scenario.safe_paths]
    poses = []
    for _ in range(n):
        g = geos[int(rng.integers(len(geos)))]
        s = float(rng.uniform(0.0, g.length_m))
        lateral = float(rng.uniform(-0.5, 0.5)) * g.margin_m
        p = g.point_at(s)
        q = g.point_at(min(s + 0.5, g.length_m))
        o = g.point_at(max(s - 0.5, 0.0))
        heading = math.atan2(q[1] - o[1], q[0] - o[0])
        normal = np.array([-math.sin(heading), math.cos(heading)])
        xy = p + lateral * normal
        poses.append((float(xy[0]), float(xy[1]), heading + float(rng.normal(0.0, math.radians(5.0)))))
    return poses


def score_view(
    pose: tuple[float, float, float], result: LanBLocResult, visibility: Visibility, image_width: int | None = None
) -> list[dict[str, Any]]:
    """One record per landmark visible from ``pose``: ranged or not, its range and bearing errors, its sigma, its
    surface range, and (with ``image_width``) whether the image's side border cuts its box."""
    by_id = {
        o.landmark_id: o for o in result.observations if o.landmark_id is not None and hasattr(o.measurement, "range_m")
    }
    records = []
    for lm, true_range, true_bearing in visibility(pose):
        o = by_id.get(lm.id)
        m = o.measurement if o is not None else None
        ranged = m is not None and m.range_m <= visibility.max_range_m
        records.append(
            {
                "landmark": lm.id,
                "cls": lm.cls,
                "range_m": float(true_range),
                "detected": bool(ranged),
                "range_error_m": float(m.range_m - true_range) if ranged else math.nan,
                "bearing_error_rad": float(wrap_angle(m.bearing_rad - true_bearing)) if ranged else math.nan,
                "reported_sigma_m": float(m.sigma_m) if ranged else math.nan,
                "surface_m": float(m.surface_range_m) if ranged else math.nan,  # before the axis offset
                "cut_by_border": bool(
                    ranged and image_width is not None and cut_by_side_border(o.detection.box, image_width)
                ),
                "confused": False,
            }
        )
    return records


# Both methods: trilateration first, so its figures stay the top-level ones (LanBLocConfig's fix_method values).
FIX_METHOD_CHOICES = {
    "trilateration": ("trilateration",),
    "resection": ("resection",),
    "both": ("trilateration", "resection"),
}


def survey(
    scenario: Scenario,
    views: int,
    seed: int = 0,
    detector: Detector | None = None,
    progress: bool = True,
) -> tuple[list[dict[str, Any]], list[ViewOutcome]]:
    """Render ``views`` poses, run LanBLoc, return (per-visible-landmark records, per-view outcomes)."""
    records, outcomes = survey_by_method(scenario, views, seed, detector, progress)
    return records, outcomes["trilateration"]


def _outcome(pose: tuple[float, float, float], result: LanBLocResult, render_s: float) -> ViewOutcome:
    return ViewOutcome(
        pose,
        result.fix.position if result.ok else None,
        None if result.ok else result.fix.reason,
        result.heading,
        len(result.landmarks_used),
        {"render_pair": render_s, **{k: float(v) for k, v in result.timings.items()}},
        getattr(result.fix, "excluded", None),
        tuple(map(tuple, result.fix.covariance.tolist())) if result.ok else None,
    )


def survey_by_method(
    scenario: Scenario,
    views: int,
    seed: int = 0,
    detector: Detector | None = None,
    progress: bool = True,
    fix_methods: tuple[str, ...] = ("trilateration",),
    bearing_sigma_rad: float | None = None,
) -> tuple[list[dict[str, Any]], dict[str, list[ViewOutcome]]]:
    """:func:`survey` with each of ``fix_methods`` run on the same measurements of every view: (records of the
    first method, method -> per-view outcomes). Identity comes before the fix, so the records do not depend on it.
    ``bearing_sigma_rad`` replaces resection's bearing sigma (None: :class:`LanBLocConfig`'s default).
    """
    import dataclasses

    import mujoco

    from secnav.episode import rig_calibration
    from secnav.perception.identification import LandmarkIdentifier
    from secnav.perception.lanbloc import LanBLoc
    from secnav.perception.visibility import Visibility, blockers_from_scenario
    from secnav.progress import Progress
    from secnav.world.build import build_world, start_qpos
    from secnav.world.stereo_rig import StereoRig

    rng = np.random.default_rng(np.random.SeedSequence([scenario.seed, seed, 7]))
    poses = sample_poses(scenario, views, rng)
    rig_cal = rig_calibration(scenario)
    lanbloc = LanBLoc.from_scenario(scenario, rig=rig_cal, detector=detector)
    base = lanbloc.config
    if bearing_sigma_rad is not None:
        base = dataclasses.replace(base, bearing_sigma_rad=bearing_sigma_rad)
    identifiers = {
        m: LandmarkIdentifier(lanbloc.landmarks, lanbloc.bounds, dataclasses.replace(base, fix_method=m))
        for m in fix_methods
    }
    # The same visibility rule as the sensor model at run time (its defaults).
    visibility = Visibility(
        lanbloc.landmarks,
        blockers_from_scenario(scenario),
        rig_cal.horizontal_fov_rad,
        scenario.camera.max_range_m,
        rig_cal.camera_xy_body,
    )
    world = build_world(scenario)
    data = mujoco.MjData(world.model)
    records: list[dict[str, Any]] = []
    outcomes: dict[str, list[ViewOutcome]] = {m: [] for m in fix_methods}
    with StereoRig(world.model) as rig, Progress(views, "views", quiet=not progress) as bar:
        for pose in poses:
            data.qpos[:] = start_qpos(world.model, scenario, pose)
            mujoco.mj_forward(world.model, data)
            t0 = time.perf_counter()
            left, right = rig.render(data)
            render_s = time.perf_counter() - t0
            prior = (
                pose[0] + float(rng.normal(0, 0.5)),
                pose[1] + float(rng.normal(0, 0.5)),
                pose[2] + float(rng.normal(0, math.radians(2.0))),
            )
            measured = lanbloc.measure(left, right, prior=prior)
            for k, (method, ident) in enumerate(identifiers.items()):
                result = lanbloc.locate(measured, ident)
                if k == 0:
                    records += score_view(pose, result, visibility, left.shape[1])
                outcomes[method].append(_outcome(pose, result, render_s))
            bar.update(info=" ".join(f"{m} {sum(o.fix_xy is not None for o in v)}" for m, v in outcomes.items()))
    return records, outcomes


def summarize(records: list[dict[str, Any]], outcomes: list[ViewOutcome]) -> dict[str, Any]:
    """``perception.json``'s range, localization and timing figures (mAP is added by the caller)."""
    bins: dict[str, Any] = {}
    for lo, hi in range_bins():
        sel = [r for r in records if lo <= r["range_m"] < hi]
        errs = np.array([r["range_error_m"] for r in sel if r["detected"]])
        rel = np.array([r["range_error_m"] / r["range_m"] for r in sel if r["detected"]])
        key = f"{lo:.0f}-{hi:.0f}"
        if len(errs) == 0:
            bins[key] = {"n": 0, "visible": len(sel)}
            continue
        bins[key] = {
            "n": len(errs),
            "visible": len(sel),
            "detected_share": round(len(errs) / len(sel), 4) if sel else None,
            "median_abs_m": round(float(np.median(np.abs(errs))), 4),
            "p95_abs_m": round(float(np.percentile(np.abs(errs), 95)), 4),
            "median_rel_pct": round(100 * float(np.median(np.abs(rel))), 3),
            "p95_rel_pct": round(100 * float(np.percentile(np.abs(rel), 95)), 3),
            "median_signed_rel_pct": round(100 * float(np.median(rel)), 3),
        }
    # Whether the range sigma the pipeline reports is honest, per class: the error in units of that sigma has RMS 1
    # where it is (the trilateration weights, RAIM, the EKF's gate and the landmark monitor all read it).
    z_by_cls: dict[str, list[float]] = {}
    for r in records:
        if r["detected"] and "cls" in r and r.get("reported_sigma_m", 0.0) > 0.0:
            z_by_cls.setdefault(r["cls"], []).append(r["range_error_m"] / r["reported_sigma_m"])
    sigma_check = {
        c: {
            "n": len(z),
            "mean_z": round(float(np.mean(z)), 3),
            "rms_z": round(float(np.sqrt(np.mean(np.square(z)))), 3),
        }
        for c, z in sorted(z_by_cls.items())
    }
    fixed = [o for o in outcomes if o.fix_xy is not None]
    ex = np.array([o.fix_xy[0] - o.pose[0] for o in fixed])
    ey = np.array([o.fix_xy[1] - o.pose[1] for o in fixed])
    eh = np.array([wrap_angle(o.heading - o.pose[2]) for o in fixed if o.heading is not None])
    reasons: dict[str, int] = {}
    for o in outcomes:
        if o.no_fix_reason is not None:
            key = o.no_fix_reason.split(" (")[0].split(",")[0][:60]
            reasons[key] = reasons.get(key, 0) + 1
    stages = sorted({k for o in outcomes for k in o.timings})
    latency = {k: round(1e3 * float(np.median([o.timings[k] for o in outcomes if k in o.timings])), 2) for k in stages}
    err = np.hypot(ex, ey) if len(fixed) else np.array([])
    return {
        "range_error": bins,
        "range_sigma_by_class": sigma_check,
        "localization_rmse_x_m": round(float(np.sqrt(np.mean(ex**2))), 4) if len(fixed) else None,
        "localization_rmse_y_m": round(float(np.sqrt(np.mean(ey**2))), 4) if len(fixed) else None,
        "localization_median_m": round(float(np.median(err)), 4) if len(fixed) else None,
        "localization_p95_m": round(float(np.percentile(err, 95)), 4) if len(fixed) else None,
        "localization_max_m": round(float(err.max()), 4) if len(fixed) else None,
        "heading_rmse_deg": round(math.degrees(float(np.sqrt(np.mean(eh**2)))), 4) if len(eh) else None,
        "fix_rate": round(len(fixed) / len(outcomes), 4) if outcomes else 0.0,
        "no_fix_reasons": reasons,
        "landmarks_per_fix": round(float(np.mean([o.landmarks_used for o in fixed])), 3) if fixed else None,
        "latency_median_ms": latency,
        "views": len(outcomes),
    }


def localization_figures(outcomes: list[ViewOutcome]) -> dict[str, Any]:
    """One fix method's figures for ``perception.json``'s ``fix_methods``: RMSE per axis, median, p95, max,
    heading RMSE, fix rate, no-fix reasons, landmarks per fix, views where an outlier was left out."""
    s = summarize([], outcomes)
    keys = ("localization_rmse_x_m", "localization_rmse_y_m", "localization_median_m", "localization_p95_m")
    keys += ("localization_max_m", "heading_rmse_deg", "fix_rate", "no_fix_reasons", "landmarks_per_fix")
    fix_ms = [1e3 * o.timings["trilateration"] for o in outcomes if "trilateration" in o.timings]
    # NEES of the position: e' P^-1 e with P the fix's reported covariance; a consistent one averages 2.
    nees = [
        float(e @ np.linalg.solve(np.array(o.covariance), e))
        for o in outcomes
        if o.fix_xy is not None and o.covariance is not None
        for e in [np.subtract(o.fix_xy, o.pose[:2])]
    ]
    return {
        **{k: s[k] for k in keys},
        "nees_xy_mean": round(float(np.mean(nees)), 3) if nees else None,
        "nees_xy_median": round(float(np.median(nees)), 3) if nees else None,
        "outlier_excluded": sum(o.excluded is not None for o in outcomes),
        "fix_latency_median_ms": round(float(np.median(fix_ms)), 3) if fix_ms else None,
    }


def detector_map(weights: Path, data: Path | None) -> dict[str, Any]:
    """mAP on the held-out split: measured now with ultralytics on ``data`` or, without it, the training JSON's."""
    if data is None:
        info = json.loads(weights.with_suffix(".json").read_text())
        test = info.get("metrics", {}).get("test_onnx") or info.get("metrics", {}).get("test", {})
        return {"map50": test.get("map50"), "map50_95": test.get("map50_95"), "map_source": f"{weights.name} JSON"}
    from secnav.perception import offline

    offline.configure()
    from ultralytics import YOLO

    info = json.loads(weights.with_suffix(".json").read_text())
    res = YOLO(str(weights), task="detect").val(
        data=str((data / "data.yaml").resolve()), split="test", imgsz=info["imgsz"], batch=16, plots=False, device="cpu"
    )
    return {"map50": round(float(res.box.map50), 4), "map50_95": round(float(res.box.map), 4), "map_source": str(data)}


def plot_range_error(records: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sel = [r for r in records if r["detected"]]
    r = np.array([x["range_m"] for x in sel])
    e = np.array([100 * x["range_error_m"] / x["range_m"] for x in sel])
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ax.scatter(r, e, s=4, alpha=0.4, label="per landmark and view")
    for lo, hi in range_bins():
        m = (r >= lo) & (r < hi)
        if m.any():
            ax.hlines(np.median(e[m]), lo, hi, colors="k", lw=2)
            ax.hlines(np.percentile(np.abs(e[m]), 95) * np.array([-1, 1]), lo, hi, colors="r", lw=1, linestyles="--")
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xlabel("true range (m)")
    ax.set_ylabel("range error (%)")
    ax.set_ylim(-10, 10)
    ax.set_title("LanBLoc stereo range error: median (black), ±95th pct of |error| (red)")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def evaluate(
    scenario: Scenario,
    views: int,
    seed: int,
    detector: Detector,
    weights: Path,
    data: Path | None,
    out: Path,
    *,
    scenario_file: str,
    progress: bool = True,
    fix_method: str = "trilateration",
    bearing_sigma_deg: float | None = None,
) -> dict[str, Any]:
    """``eval-perception``: the survey's summary with the detector's mAP, written to ``out/perception.json``
    (+ ``out/range_error.png``, ``out/fix_error.png``); returns what was written. ``scenario_file`` is recorded
    as given. ``fix_method`` ``"trilateration"``, ``"resection"`` or ``"both"``: the top-level localisation
    figures and the plot are the first method's, ``fix_methods`` has each method's. ``bearing_sigma_deg``:
    resection's bearing sigma (None: the default, recorded as used)."""
    from secnav.files import atomic_write_text
    from secnav.perception.resection import DEFAULT_BEARING_SIGMA_RAD
    from secnav.plots import plot_fix_error_along_paths

    if views < 1:
        raise ValueError(f"--views: {views} must be >= 1")
    if fix_method not in FIX_METHOD_CHOICES:
        raise ValueError(f"--fix-method: {fix_method!r} is not one of {', '.join(FIX_METHOD_CHOICES)}")
    methods = FIX_METHOD_CHOICES[fix_method]
    if bearing_sigma_deg is not None and not (math.isfinite(bearing_sigma_deg) and bearing_sigma_deg > 0):
        raise ValueError(f"--bearing-sigma-deg: {bearing_sigma_deg} must be finite and > 0")
    sigma_rad = None if bearing_sigma_deg is None else math.radians(bearing_sigma_deg)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # mAP first: ultralytics imports torchvision, which segfaults once MuJoCo has an EGL context (the survey's).
    detector_scores = detector_map(weights, data)
    records, by_method = survey_by_method(scenario, views, seed, detector, progress, methods, sigma_rad)
    outcomes = by_method[methods[0]]
    result = {
        **detector_scores,
        **summarize(records, outcomes),
        "fix_method": methods[0],
        "fix_methods": {m: localization_figures(v) for m, v in by_method.items()},
        "resection_bearing_sigma_deg": bearing_sigma_deg or round(math.degrees(DEFAULT_BEARING_SIGMA_RAD), 4),
        "resolution": list(scenario.camera.resolution),
        "baseline_m": scenario.camera.baseline_m,
        "seed": seed,
        "scenario": scenario_file,
        "weights": str(weights),
        "wall_time_s": round(time.perf_counter() - t0, 1),
    }
    atomic_write_text(out / "perception.json", json.dumps(result, indent=2) + "\n")
    plot_range_error(records, out / "range_error.png")
    poses, fixes = [o.pose for o in outcomes], [o.fix_xy for o in outcomes]
    plot_fix_error_along_paths(scenario, poses, fixes, out / "fix_error.png")
    return result


def calibrate(
    scenario: Scenario,
    views: int,
    seed: int,
    detector: Detector,
    weights: Path,
    *,
    command: str,
    progress: bool = True,
) -> SensorModelParams:
    """``calibrate-sensor``: the sensor model fitted to the survey's records (``command`` is kept in its
    ``fit_info``, with the views, seed, resolution, weights and fix rate)."""
    from secnav.perception.sensor_model import fit_sensor_model

    if views < 1:
        raise ValueError(f"--views: {views} must be >= 1")
    records, outcomes = survey(scenario, views, seed, detector, progress=progress)
    info = {
        "command": command,
        "views": views,
        "seed": seed,
        "resolution": list(scenario.camera.resolution),
        "weights": weights.name,
        "fix_rate": summarize(records, outcomes)["fix_rate"],
    }
    return fit_sensor_model(records, fit_info=info)
