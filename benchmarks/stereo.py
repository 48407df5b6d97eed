"""Stereo range accuracy and speed on rendered landmarks, SGBM parameter sweep, and parameter fitting.

    .venv/bin/python benchmarks/stereo.py [--resolution 320x240]  # accuracy + timing with the committed params (~1 min)
    .venv/bin/python benchmarks/stereo.py --sweep        # SGBM grid, each variant calibrated + evaluated (~8 min)
    .venv/bin/python benchmarks/stereo.py --preprocess   # each preprocessing switch, calibrated + evaluated
    # regenerate sim/assets/stereo_params.json (one calibration per resolution, ~2.5 and ~1.5 min):
    .venv/bin/python benchmarks/stereo.py --calibrate --out sim/assets/stereo_params.json
    .venv/bin/python benchmarks/stereo.py --calibrate --resolution 320x240 --out sim/assets/stereo_params.json

Scenes: one landmark of each of the 12 classes alone on the proving ground's terrain (gentle 0.4 m hills), the
rover placed at a known horizontal distance from the landmark's axis (5-60 m, nearest surface >= 3 m), seen
from several azimuths round it and at several bearings in the image (640x480, fovy 60°, 0.30 m baseline by
default). Boxes come from the segmentation render (ground-truth boxes), so this measures stereo, not detection.
Truth: the horizontal distance from the left camera's centre to the landmark's axis (MuJoCo's camera pose) and
the rendered z-depth. The calibration set and the evaluation set use different azimuths and bearings (seeds).

Figures: the error of a range is ``range - truth``; tables give, per range bin, the median and 95th percentile
of |error| (metres and percent of truth), the signed median (bias), the RMS of error / sigma (1 = honest
sigmas), the bearing error and the median per-pixel disparity error on the landmark's interior against the
rendered depth. Time: the ``disparity`` call on the box's band at the scale ``ranges_for_detections`` would
use, median and 95th percentile over frames, with OpenCV on ``--threads`` threads; and a whole frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2
import numpy as np

from secnav.description.catalog import LANDMARK_CLASSES, load_manifest
from secnav.description.geometry import wrap_angle_mod
from secnav.description.resources import PROJECT_ROOT, SCENES_DIR, STEREO_PARAMS
from secnav.description.scenario import Landmark, load_scenario
from secnav.perception import stereo
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

RANGES_M = (5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0)
BINS_M = ((3.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 60.0))  # [3, 10], (10, 20], (20, 40), [40, 60]
MIN_SURFACE_M = 3.0  # the closest the rover gets to a landmark's surface (numDisparities 64 covers 1.95 m)
VIEWS_PER_RANGE = 3
CALIBRATION_VIEWS_PER_RANGE = 8
SEEDS = {"calibrate": 0, "evaluate": 1}
GENERATOR = "benchmarks/stereo.py --calibrate"


@dataclass
class Sample:
    """One rendered view of one landmark, cropped to the rows the box needs."""

    cls: str
    nominal_range_m: float  # the rover's distance from the axis (bins use it)
    true_range_m: float
    true_bearing_rad: float
    view_azimuth_rad: float  # direction from the landmark's axis to the camera, in the landmark's frame
    box: tuple[float, float, float, float]  # full-image coordinates
    left: np.ndarray  # full-width RGB band
    right: np.ndarray
    depth: np.ndarray  # rendered z-depth of the band (left camera)
    mask: np.ndarray  # the landmark's pixels in the band
    row0: int  # first image row of the band
    shape: tuple[int, int]  # full image (H, W)


def _scene(cls: str, resolution: tuple[int, int], baseline: float):
    sc = load_scenario(SCENES_DIR / "proving_ground.yaml")
    return dataclasses.replace(
        sc,
        bounds=(-100.0, -100.0, 100.0, 100.0),
        landmarks=(Landmark(id="L", cls=cls, position=(0.0, 0.0), yaw=0.0),),
        hazards=(),
        obstacles=(),
        safe_paths=(),
        camera=dataclasses.replace(sc.camera, resolution=resolution, baseline_m=baseline),
    )


def render_samples(
    classes: tuple[str, ...],
    resolution: tuple[int, int],
    baseline: float,
    seed: int,
    views: int = VIEWS_PER_RANGE,
    band_margin: int = 24,
) -> tuple[list[Sample], np.ndarray, float]:
    """Render every (class, range, view) of one set; views draw azimuth and image bearing from ``seed``."""
    import mujoco  # after secnav: secnav/__init__.py sets MUJOCO_GL

    rng = np.random.default_rng(seed)
    manifest = load_manifest()
    samples = []
    for cls in classes:
        sc = _scene(cls, resolution, baseline)
        world = build_world(sc)
        model, data = world.model, mujoco.MjData(world.model)
        gid = world.geom_id("landmark/L")
        radius = manifest[cls].footprint_radius_m
        with StereoRig(model) as rig:
            rig.set_baseline(baseline)
            half_fov = math.atan(rig.width / 2 / rig.focal_px)
            for r in RANGES_M:
                if r - radius < MIN_SURFACE_M:
                    continue
                for _ in range(views):
                    phi = rng.uniform(-math.pi, math.pi)
                    # Keep the landmark's axis inside the image with its half-width to spare (or 60 % of fov).
                    max_b = max(0.0, min(0.6 * half_fov, half_fov - math.atan(radius / r) - 0.02))
                    beta = rng.uniform(-max_b, max_b)
                    x, y = r * math.cos(phi), r * math.sin(phi)
                    heading = math.atan2(-y, -x) + beta
                    data.qpos[:] = start_qpos(model, sc, (x, y, heading))
                    mujoco.mj_forward(model, data)
                    # Re-aim so the *left camera* is at distance r (the rover origin is not the camera).
                    pose = rig.pose(data, "left")
                    cam_xy = pose.position[:2]
                    true_r = math.hypot(*cam_xy)
                    left, right = rig.render(data)
                    depth = rig.render_depth(data, "left")
                    seg = rig.render_segmentation(data, "left")
                    mask = (seg[..., 0] == gid) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
                    if mask.sum() < 30:
                        continue
                    ys, xs = np.nonzero(mask)
                    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
                    axis_cam = (np.array([0.0, 0.0, pose.position[2]]) - pose.position) @ pose.rotation_cv
                    bearing = math.atan2(-axis_cam[0], axis_cam[2])
                    r0 = max(0, int(box[1]) - band_margin)
                    r1 = min(rig.height, int(box[3]) + band_margin)
                    samples.append(
                        Sample(
                            cls,
                            r,
                            true_r,
                            bearing,
                            math.atan2(cam_xy[1], cam_xy[0]),  # the landmark has yaw 0
                            box,
                            left[r0:r1].copy(),
                            right[r0:r1].copy(),
                            depth[r0:r1].copy(),
                            mask[r0:r1].copy(),
                            r0,
                            (rig.height, rig.width),
                        )
                    )
            K, focal = rig.K, rig.focal_px
    return samples, K, focal


def _band_box(s: Sample) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = s.box
    return x1, y1 - s.row0, x2, y2 - s.row0


def _band_K(K: np.ndarray, s: Sample) -> np.ndarray:
    Kb = K.copy()
    Kb[1, 2] -= s.row0
    return Kb


def in_bin(nominal_m: float, b: tuple[float, float]) -> bool:
    lo, hi = b
    if b == BINS_M[0]:
        return lo <= nominal_m <= hi
    if b == BINS_M[-1]:
        return lo <= nominal_m <= hi
    if hi == BINS_M[-1][0]:
        return lo < nominal_m < hi
    return lo < nominal_m <= hi


@dataclass
class Result:
    """One sample's outcome; ``surface_m`` is the range before the axis offset (NaN when none)."""

    cls: str
    nominal_m: float
    true_m: float
    azimuth_rad: float
    range_m: float
    surface_m: float
    bearing_err_rad: float
    sigma_m: float
    pixel_disp_err_px: float  # median disparity error over the landmark's interior (rendered depth)
    time_s: float
    code: str
    scale: int = 1


def measure(
    samples: list[Sample],
    K: np.ndarray,
    baseline: float,
    config: stereo.StereoConfig,
    sizes: dict[str, stereo.LandmarkSize],
    use_azimuth: bool = False,
) -> list[Result]:
    """Run :func:`stereo.disparity` (timed) and :func:`stereo.landmark_range` on every sample's GT box.

    The same steps as :func:`stereo.ranges_for_detections` for one detection (scale chosen by the box).
    """
    fb = float(K[0, 0]) * baseline
    kernel = np.ones((7, 7), np.uint8)
    out = []
    for s in samples:
        box = _band_box(s)
        az = s.view_azimuth_rad if use_azimuth else None
        scale = stereo.match_scale(box, config, s.shape[0])
        t0 = time.perf_counter()
        disp = stereo.disparity(s.left, s.right, config, box, scale)
        dt = time.perf_counter() - t0
        size = sizes[s.cls]
        rb = stereo.landmark_range(disp, box, _band_K(K, s), baseline, size, config, az, scale)
        inner = (cv2.erode(s.mask.astype(np.uint8), kernel) > 0) & np.isfinite(disp)
        pix = float(np.median(disp[inner] - fb / s.depth[inner])) if inner.any() else math.nan
        if isinstance(rb, stereo.RangeBearing):
            err_b = wrap_angle_mod(rb.bearing_rad - s.true_bearing_rad)
            measured = (rb.range_m, rb.surface_range_m, err_b, rb.sigma_m, "ok")
        else:
            measured = (math.nan, math.nan, math.nan, math.nan, rb.code)
        rng_m, surface_m, bearing_err, sigma, status = measured
        out.append(
            Result(
                s.cls,
                s.nominal_range_m,
                s.true_range_m,
                s.view_azimuth_rad,
                rng_m,
                surface_m,
                bearing_err,
                sigma,
                pix,
                dt,
                status,
                scale,
            )
        )
    return out


def bare_sizes() -> dict[str, stereo.LandmarkSize]:
    """Manifest sizes with a zero axis offset: landmark_range then returns the surface range."""
    return {c: stereo.LandmarkSize(a.height_m, a.footprint_radius_m, 0.0) for c, a in load_manifest().items()}


# ---------------------------------------------------------------------------------------------
# Fitting
# ---------------------------------------------------------------------------------------------

MIN_VIEWS_PER_SCALE = 12
AZIMUTH_ORDER = 2  # Fourier order of the azimuth term: order 4 overfits 88 views a class (evaluation set worse)


def _design(surface: np.ndarray, coarse: np.ndarray, azimuth: np.ndarray | None) -> np.ndarray:
    """Columns: a, b / R, the coarse-scale term, then c_k cos kα, s_k sin kα (zero with the azimuth unknown)."""
    cols = [np.ones_like(surface), 1.0 / surface, coarse.astype(float)]
    for k in range(1, AZIMUTH_ORDER + 1):
        if azimuth is None:
            cols += [np.zeros_like(surface)] * 2
        else:
            cols += [np.cos(k * azimuth), np.sin(k * azimuth)]
    return np.stack(cols, axis=1)


def _robust_sigma(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else math.nan


def fit_params(results: list[Result], fb: float, resolution: tuple[int, int], baseline: float) -> dict:
    """Per-class offset models and the stereo sigma, fitted end to end on stereo surface ranges.

    The offsets are fitted to the *stereo* surface ranges (not to rendered depth): what SGBM does at a
    silhouette (it fattens the landmark by a pixel or two) shifts the aggregated surface a few centimetres
    nearer, consistently per class, and the fit absorbs it with the geometry. A robust loss (soft L1, scale
    5 cm) keeps rare gross mismatches (periodic texture) from pulling the fit.
    """
    from scipy.optimize import least_squares

    landmarks = {}
    stereo_parts = []
    for cls in LANDMARK_CLASSES:
        rs = [r for r in results if r.cls == cls and math.isfinite(r.surface_m)]
        q = np.array([r.surface_m for r in rs])
        t = np.array([r.true_m for r in rs])
        az = np.array([r.azimuth_rad for r in rs])
        coarse = np.array([r.scale != 1 for r in rs])
        A = _design(q, coarse, az)
        # The coarse-scale term only where both scales have enough views of the class: at 320x240 few boxes
        # reach coarse_box_px, and a term fitted to two or three views is noise (metres of it).
        use = np.ones(A.shape[1], bool)
        use[2] = min(coarse.sum(), (~coarse).sum()) >= MIN_VIEWS_PER_SCALE
        fit = least_squares(
            lambda x, A=A[:, use], q=q, t=t: A @ x - (t - q), np.zeros(use.sum()), loss="soft_l1", f_scale=0.05
        )
        coef = np.zeros(A.shape[1])
        coef[use] = fit.x
        res_az = A @ coef - (t - q)
        res_plain = _design(q, coarse, None) @ coef - (t - q)
        near = t <= 15.5  # where the offset, not the disparity noise, dominates the residual
        far = t >= 29.5
        stereo_parts += list(res_plain[far] * fb / t[far] ** 2)
        # Heights and footprints are the asset manifest's; the file holds only what was fitted.
        landmarks[cls] = {
            "axis_offset_m": round(float(coef[0]), 4),
            "axis_offset_inv_range_m2": round(float(coef[1]), 4),
            "axis_offset_coarse_m": round(float(coef[2]), 4),
            "axis_offset_azimuth": [round(float(c), 4) for c in coef[3:]],
            "axis_offset_sigma_m": round(_robust_sigma(res_plain[near]), 4),
            "axis_offset_sigma_azimuth_m": round(_robust_sigma(res_az[near]), 4),
            "views": len(rs),
        }
    return {
        "resolution": list(resolution),
        "baseline_m": baseline,
        "disparity_correction": [],
        "disparity_sigma_px": round(_robust_sigma(np.array(stereo_parts)), 4),
        "landmarks": landmarks,
    }


def sizes_from_params(calibration: dict) -> dict[str, stereo.LandmarkSize]:
    return stereo.stereo_params_from_dict({"calibrations": [calibration]}).landmark_sizes


def write_calibration(path: Path, calibration: dict) -> None:
    """Add ``calibration`` to the parameter file at ``path``, replacing one at the same resolution."""
    data = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    cals = [c for c in data.get("calibrations", []) if c["resolution"] != calibration["resolution"]]
    cals.append(calibration)
    cals.sort(key=lambda c: (c["resolution"] != [640, 480], -c["resolution"][1]))  # the default first
    out = {
        "generator": f"{GENERATOR} --resolution WxH --out sim/assets/stereo_params.json (one call per resolution)",
        "note": "Fitted on rendered pairs (calibration views, seed 0) with StereoConfig's defaults. Regenerate after "
        "changing the renderer, the landmark assets, the camera or those defaults; `benchmarks/stereo.py` evaluates "
        "them on other views (seed 1).",
        "calibrations": cals,
    }
    path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")


# ---------------------------------------------------------------------------------------------
# Reports
# ---------------------------------------------------------------------------------------------


def bin_rows(results: list[Result]) -> list[dict]:
    rows = []
    for b in BINS_M:
        sel = [r for r in results if in_bin(r.nominal_m, b)]
        ok = [r for r in sel if math.isfinite(r.range_m)]
        if not sel:
            continue
        err = np.array([r.range_m - r.true_m for r in ok])
        rel = err / np.array([r.true_m for r in ok]) if ok else np.array([])
        z = err / np.array([r.sigma_m for r in ok]) if ok else np.array([])
        berr = np.degrees(np.abs([r.bearing_err_rad for r in ok]))
        nan = math.nan
        rows.append(
            {
                "bin": f"{b[0]:g}-{b[1]:g}",
                "n": len(sel),
                "ok": len(ok),
                "med_abs_m": float(np.median(np.abs(err))) if ok else nan,
                "p95_abs_m": float(np.percentile(np.abs(err), 95)) if ok else nan,
                "med_rel_pct": 100 * float(np.median(np.abs(rel))) if ok else nan,
                "p95_rel_pct": 100 * float(np.percentile(np.abs(rel), 95)) if ok else nan,
                "bias_pct": 100 * float(np.median(rel)) if ok else nan,
                "z_rms": float(np.sqrt(np.mean(z * z))) if ok else nan,
                "bearing_med_deg": float(np.median(berr)) if ok else nan,
                "bearing_p95_deg": float(np.percentile(berr, 95)) if ok else nan,
                "pix_disp_err_px": float(np.nanmedian([r.pixel_disp_err_px for r in sel])),
            }
        )
    return rows


def print_table(results: list[Result], title: str) -> None:
    print(f"\n{title}")
    print(
        f"{'bin m':>7} {'n':>4} {'ok':>4} {'med|e| m':>9} {'p95|e| m':>9} {'med|e| %':>9} {'p95|e| %':>9}"
        f" {'bias %':>7} {'z rms':>6} {'brg° med':>8} {'brg° p95':>8} {'pix d err':>9}"
    )
    for row in bin_rows(results):
        print(
            f"{row['bin']:>7} {row['n']:>4} {row['ok']:>4} {row['med_abs_m']:>9.3f} {row['p95_abs_m']:>9.3f}"
            f" {row['med_rel_pct']:>9.2f} {row['p95_rel_pct']:>9.2f} {row['bias_pct']:>+7.2f} {row['z_rms']:>6.2f}"
            f" {row['bearing_med_deg']:>8.2f} {row['bearing_p95_deg']:>8.2f} {row['pix_disp_err_px']:>+9.3f}"
        )
    t = np.array([r.time_s for r in results]) * 1000
    codes: dict[str, int] = {}
    for r in results:
        codes[r.code] = codes.get(r.code, 0) + 1
    print(
        f"disparity on the box band: median {np.median(t):.1f} ms, p95 {np.percentile(t, 95):.1f} ms; outcomes {codes}"
    )


def print_classes(results: list[Result]) -> None:
    print(f"\n{'class':<12} {'n':>3} {'bias% <=20m':>11} {'med|e|% <=20m':>13} {'bias% >20m':>10} {'med|e|% >20m':>12}")
    for cls in LANDMARK_CLASSES:
        sel = [r for r in results if r.cls == cls and math.isfinite(r.range_m)]
        if not sel:
            continue
        row: list = [cls, len(sel)]
        for near in (True, False):
            rel = np.array([(r.range_m - r.true_m) / r.true_m for r in sel if (r.nominal_m <= 20) == near])
            row += [100 * np.median(rel), 100 * np.median(np.abs(rel))] if rel.size else [math.nan, math.nan]
        print(f"{row[0]:<12} {row[1]:>3} {row[2]:>+11.2f} {row[3]:>13.2f} {row[4]:>+10.2f} {row[5]:>12.2f}")


def summary_line(results: list[Result]) -> str:
    rows = bin_rows(results)
    med = " ".join(f"{r['med_rel_pct']:5.2f}" for r in rows)
    p95 = " ".join(f"{r['p95_rel_pct']:5.2f}" for r in rows)
    t = float(np.median([r.time_s for r in results]) * 1000)
    fails = sum(not math.isfinite(r.range_m) for r in results)
    return f"{med} | {p95} | {t:5.1f} | {fails}"


def time_full_frame(samples: list[Sample], config: stereo.StereoConfig, shape: tuple[int, int]) -> float:
    """Median time of :func:`stereo.disparity` over a whole frame (bands padded to the frame height)."""
    times = []
    for s in samples[:: max(1, len(samples) // 20)]:
        h = shape[0]
        left = np.zeros((h, *s.left.shape[1:]), np.uint8)
        right = np.zeros_like(left)
        n = min(h, s.left.shape[0])
        left[:n], right[:n] = s.left[:n], s.right[:n]
        t0 = time.perf_counter()
        stereo.disparity(left, right, config)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# ---------------------------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------------------------


def sweep_grid(full: bool) -> list[dict]:
    """SGBM variants: one factor at a time round the base (the small grid), or the full product."""
    base = {"block_size": 5, "pf": (8, 32), "uniqueness_ratio": 10, "num_disparities": 64}
    if full:
        grid = {
            "block_size": (3, 5, 7, 9),
            "pf": ((4, 16), (8, 32), (8, 64), (16, 64)),
            "uniqueness_ratio": (5, 10, 15),
            "num_disparities": (48, 64),
        }
        return [dict(zip(grid, v, strict=True)) for v in itertools.product(*grid.values())]
    out = [base]
    for k, vals in (
        ("block_size", (3, 7, 9)),
        ("pf", ((4, 16), (8, 64), (16, 64), (2, 32))),
        ("uniqueness_ratio", (5, 15)),
        ("num_disparities", (48,)),
    ):
        out += [base | {k: v} for v in vals]
    return out


def calibrate_and_evaluate(cal, ev, K, baseline, config, resolution) -> tuple[dict, list[Result]]:
    fb = float(K[0, 0]) * baseline
    params = fit_params(measure(cal, K, baseline, config, bare_sizes()), fb, resolution, baseline)
    cfg = dataclasses.replace(config, disparity_sigma_px=params["disparity_sigma_px"])
    return params, measure(ev, K, baseline, cfg, sizes_from_params(params))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolution", default="640x480", help="WxH (default: %(default)s)")
    parser.add_argument("--baseline", type=float, default=0.30, help="metres (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=2, help="OpenCV threads (default: %(default)s)")
    parser.add_argument("--classes", default=",".join(LANDMARK_CLASSES))
    parser.add_argument("--calibrate", action="store_true", help="fit the parameters on the calibration views")
    parser.add_argument("--out", type=Path, help="with --calibrate: write the parameters (JSON) here")
    parser.add_argument("--params", type=Path, default=STEREO_PARAMS, help="parameters to evaluate")
    parser.add_argument("--sweep", action="store_true", help="SGBM grid; each variant calibrated, then evaluated")
    parser.add_argument("--full-grid", action="store_true", help="with --sweep: the full product grid (slow)")
    parser.add_argument("--preprocess", action="store_true", help="each preprocessing switch, calibrated + evaluated")
    parser.add_argument("--cal-views", type=int, default=CALIBRATION_VIEWS_PER_RANGE, help="calibration views/range")
    args = parser.parse_args(argv)
    w, h = (int(v) for v in args.resolution.lower().split("x"))
    classes = tuple(args.classes.split(","))
    stereo.set_opencv_threads(args.threads)
    config = stereo.StereoConfig()

    def render(kind: str, views: int):
        t0 = time.perf_counter()
        samples, K, _ = render_samples(classes, (w, h), args.baseline, SEEDS[kind], views=views)
        print(
            f"rendered {len(samples)} {kind} views ({w}x{h}, B={args.baseline} m) in {time.perf_counter() - t0:.0f} s"
        )
        return samples, K

    if args.calibrate:
        cal, K = render(kind="calibrate", views=args.cal_views)
        params = fit_params(
            measure(cal, K, args.baseline, config, bare_sizes()), float(K[0, 0]) * args.baseline, (w, h), args.baseline
        )
        print(json.dumps(params, indent=2))
        if args.out:
            write_calibration(args.out, params)
            print(f"wrote the {w}x{h} calibration to {args.out}")
        return 0

    ev, K = render(kind="evaluate", views=VIEWS_PER_RANGE)
    if args.sweep or args.preprocess:
        cal, _ = render(kind="calibrate", views=args.cal_views)
        if args.sweep:
            variants = []
            for g in sweep_grid(args.full_grid):
                sg = dataclasses.replace(
                    config.sgbm,
                    block_size=g["block_size"],
                    p1_factor=g["pf"][0],
                    p2_factor=g["pf"][1],
                    uniqueness_ratio=g["uniqueness_ratio"],
                    num_disparities=g["num_disparities"],
                )
                p1, p2 = g["pf"]
                label = f"block {g['block_size']} P {p1}/{p2} uniq {g['uniqueness_ratio']} nd {g['num_disparities']}"
                variants.append((label, dataclasses.replace(config, sgbm=sg)))
        else:
            variants = [
                (name, dataclasses.replace(config, preprocess=pp))
                for name, pp in {
                    "none": stereo.PreprocessConfig(),
                    "white_balance": stereo.PreprocessConfig(white_balance=True),
                    "minmax": stereo.PreprocessConfig(normalize="minmax"),
                    "clahe": stereo.PreprocessConfig(normalize="clahe"),
                    "sharpen 1.0": stereo.PreprocessConfig(sharpen_amount=1.0),
                }.items()
            ]
        print(f"\n{'variant':<36} | med|e|% per bin | p95|e|% per bin | ms | fails   (bins {BINS_M})")
        for label, cfg in variants:
            _, res = calibrate_and_evaluate(cal, ev, K, args.baseline, cfg, (w, h))
            print(f"{label:<36} | {summary_line(res)}", flush=True)
        return 0

    if args.params.exists():
        params = stereo.load_stereo_params(args.params, (w, h))
        if params.resolution != (w, h):
            print(f"no {w}x{h} calibration in {args.params}: using the {params.resolution} one")
        config = params.apply(config)
        sizes = params.landmark_sizes
        source = str(args.params.relative_to(PROJECT_ROOT) if args.params.is_relative_to(PROJECT_ROOT) else args.params)
    else:
        print(f"no fitted parameters at {args.params}: manifest sizes, default offsets")
        sizes = {c: stereo.LandmarkSize(a.height_m, a.footprint_radius_m) for c, a in load_manifest().items()}
        source = "-"
    res = measure(ev, K, args.baseline, config, sizes)
    print_table(res, f"StereoConfig defaults, parameters {source}, view azimuth unknown")
    print_classes(res)
    print_table(measure(ev, K, args.baseline, config, sizes, use_azimuth=True), "same, view azimuth known")
    print(f"\nwhole-frame disparity ({w}x{h}): median {1000 * time_full_frame(ev, config, (h, w)):.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
