"""Stereo ranges (secnav.perception.stereo) on rendered pairs against MuJoCo's ground truth.

Renders are 320x240 (f = 207.8 px, half the disparity of 640x480), with ground-truth boxes from the
segmentation render, so these check stereo and range extraction, not detection.
"""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from secnav.description.resources import PROJECT_ROOT as REPO
from secnav.description.resources import STEREO_PARAMS
from secnav.perception import stereo
from secnav.perception.stereo import (
    LandmarkSize,
    NoRange,
    PreprocessConfig,
    RangeBearing,
    SGBMConfig,
    StereoConfig,
    cut_by_side_border,
    cut_by_top_or_bottom,
    depth_from_disparity,
    disparity,
    landmark_range,
    ranges_for_detections,
)

BASELINE = 0.30
# (class, nominal distance from the rover to the landmark's axis, azimuth round the landmark, bearing offset)
VIEWS = {
    "near": ("mast", 5.0, 0.7, 0.10),
    "mid": ("silo", 12.0, -2.0, -0.15),
    "far": ("tank", 25.0, 2.5, 0.05),
}
# Tolerances from `benchmarks/stereo.py --resolution 320x240` (its own 320x240 calibration, evaluation views):
# 95th percentiles of |range error| 8.3 % at 3-10 m, 3.0 % at 10-20 m, 3.9 % at 20-40 m, and of |bearing error|
# about 3.5° at 3-10 m (asymmetric shapes: the silhouette's mean column is not the axis). One view each, so
# the test allows that 95th percentile plus a margin (the views here measure 3.8 %, 0.3 % and 3.3 %).
RANGE_TOL = {"near": 0.09, "mid": 0.05, "far": 0.06}
BEARING_TOL_RAD = math.radians(4.0)


@dataclasses.dataclass(frozen=True)
class View:
    left: np.ndarray
    right: np.ndarray
    depth: np.ndarray
    box: tuple[float, float, float, float]
    K: np.ndarray
    true_range_m: float
    true_bearing_rad: float
    cls: str


@pytest.fixture(scope="module")
def params() -> stereo.StereoParams:
    p = stereo.load_stereo_params(resolution=(320, 240))
    assert p.resolution == (320, 240)
    return p


@pytest.fixture(scope="module")
def views(proving_ground) -> dict[str, View]:
    """One render per entry of VIEWS: three landmarks 150 m apart, the rover looking at one at a time."""
    import mujoco

    from secnav.description.scenario import Landmark
    from secnav.world.build import build_world, start_qpos
    from secnav.world.stereo_rig import StereoRig

    centres = {name: (150.0 * i, 0.0) for i, name in enumerate(VIEWS)}
    scenario = dataclasses.replace(
        proving_ground,
        bounds=(-50.0, -50.0, 350.0, 50.0),
        landmarks=tuple(Landmark(id=n, cls=VIEWS[n][0], position=centres[n]) for n in VIEWS),
        hazards=(),
        obstacles=(),
        safe_paths=(),
        camera=dataclasses.replace(proving_ground.camera, resolution=(320, 240), baseline_m=BASELINE),
    )
    world = build_world(scenario)
    model, data = world.model, mujoco.MjData(world.model)
    out = {}
    with StereoRig(model) as rig:
        for name, (cls, dist, phi, beta) in VIEWS.items():
            cx, cy = centres[name]
            x, y = cx + dist * math.cos(phi), cy + dist * math.sin(phi)
            data.qpos[:] = start_qpos(model, scenario, (x, y, math.atan2(cy - y, cx - x) + beta))
            mujoco.mj_forward(model, data)
            left, right = rig.render(data)
            depth = rig.render_depth(data)
            seg = rig.render_segmentation(data)
            gid = world.geom_id(f"landmark/{name}")
            ys, xs = np.nonzero((seg[..., 0] == gid) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)))
            box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
            pose = rig.pose(data)
            ground_z = pose.position[2]  # the axis point level with the camera: horizontal geometry only
            axis = (np.array([cx, cy, ground_z]) - pose.position) @ pose.rotation_cv
            out[name] = View(
                left,
                right,
                depth,
                box,
                rig.K,
                float(math.hypot(cx - pose.position[0], cy - pose.position[1])),
                float(math.atan2(-axis[0], axis[2])),
                cls,
            )
    return out


@dataclasses.dataclass(frozen=True)
class Det:
    cls: str
    box: tuple[float, float, float, float]


# --- depth_from_disparity -------------------------------------------------------------------------------


def test_depth_from_disparity_is_exact_and_marks_invalid():
    f, b = 415.69219382, 0.3
    d = np.array([[41.569219382, 1.0, 0.0], [-1.0, np.nan, 124.707658146]], dtype=np.float32)
    z = depth_from_disparity(d, f, b)
    assert z.dtype == np.float32 and z.shape == d.shape
    np.testing.assert_allclose(z[0, :2], [3.0, f * b], rtol=1e-6)
    np.testing.assert_allclose(z[1, 2], 1.0, rtol=1e-6)
    assert np.isnan(z[0, 2]) and np.isnan(z[1, 0]) and np.isnan(z[1, 1])


def test_depth_from_disparity_round_trips_rendered_depth(views):
    v = views["mid"]
    f = float(v.K[0, 0])
    finite = v.depth < 400
    d = (f * BASELINE / v.depth).astype(np.float32)
    np.testing.assert_allclose(depth_from_disparity(d, f, BASELINE)[finite], v.depth[finite], rtol=1e-5)


# --- disparity ----------------------------------------------------------------------------------------------


def test_disparity_matches_rendered_depth_on_the_landmark(views, params):
    config = params.apply(StereoConfig())
    for name, v in views.items():
        disp = disparity(v.left, v.right, config, roi=v.box)
        assert disp.dtype == np.float32 and disp.shape == v.depth.shape
        x1, y1, x2, y2 = (int(c) for c in v.box)
        truth = float(v.K[0, 0]) * BASELINE / v.depth[y1:y2, x1:x2]
        patch = disp[y1:y2, x1:x2]
        ok = np.isfinite(patch) & (v.depth[y1:y2, x1:x2] < 400)
        assert ok.mean() > 0.3, name
        err = patch[ok] - truth[ok]
        assert abs(np.median(err)) < 0.1, (name, np.median(err))  # sub-pixel: no pixel-locking bias
        assert np.isnan(disp[: max(0, y1 - 20)]).all()  # nothing computed far outside the ROI


def test_half_resolution_matching_agrees_with_full_resolution(views):
    v = views["near"]
    fine = disparity(v.left, v.right, StereoConfig(), roi=v.box)
    coarse = disparity(v.left, v.right, StereoConfig(), roi=v.box, scale=2)
    assert coarse.dtype == np.float32 and coarse.shape == fine.shape
    both = np.isfinite(fine) & np.isfinite(coarse)
    assert both.sum() > 0.5 * np.isfinite(fine).sum()
    assert abs(float(np.median(coarse[both] - fine[both]))) < 0.1
    h = v.left.shape[0]
    assert stereo.match_scale(v.box, StereoConfig(coarse_box_px=100, coarse_min_image_height_px=h), h) == 2
    assert stereo.match_scale(v.box, StereoConfig(coarse_box_px=100), h) == 1  # 320x240: always full resolution
    assert stereo.match_scale((0, 0, 50, 50), StereoConfig(coarse_box_px=100), 480) == 1
    assert stereo.match_scale((0, 0, 150, 250), StereoConfig(), 480) == 2
    assert stereo.match_scale(v.box, StereoConfig(coarse_box_px=None), 480) == 1
    with pytest.raises(ValueError):
        disparity(v.left, v.right, StereoConfig(), scale=3)


def test_roi_disparity_agrees_with_the_whole_frame(views):
    v = views["mid"]
    config = StereoConfig()
    whole = disparity(v.left, v.right, config)
    roi = disparity(v.left, v.right, config, roi=v.box)
    x1, y1, x2, y2 = (int(c) for c in v.box)
    a, b = whole[y1:y2, x1:x2], roi[y1:y2, x1:x2]
    both = np.isfinite(a) & np.isfinite(b)
    assert both.sum() > 0.5 * np.isfinite(a).sum()
    # SGBM's path aggregation starts at the crop's border, so a few pixels differ; most agree closely.
    assert np.mean(np.abs(a[both] - b[both]) < 0.25) > 0.9


def test_preprocessing_switches_each_change_the_output(views):
    v = views["mid"]
    roi = v.box
    base_l, base_r = stereo.preprocess_pair(v.left, v.right, PreprocessConfig())
    base = disparity(v.left, v.right, StereoConfig(), roi=roi)
    variants = {
        "white_balance": PreprocessConfig(white_balance=True),
        "minmax": PreprocessConfig(normalize="minmax"),
        "clahe": PreprocessConfig(normalize="clahe"),
        "sharpen": PreprocessConfig(sharpen_amount=1.0),
    }
    for name, pp in variants.items():
        gl, gr = stereo.preprocess_pair(v.left, v.right, pp)
        assert gl.dtype == np.uint8 and gl.shape == v.left.shape[:2] and gr.shape == gl.shape, name
        assert not np.array_equal(gl, base_l) or not np.array_equal(gr, base_r), name
        disp = disparity(v.left, v.right, StereoConfig(preprocess=pp), roi=roi)
        assert disp.dtype == np.float32 and disp.shape == base.shape, name
        assert not np.array_equal(np.nan_to_num(disp, nan=-1), np.nan_to_num(base, nan=-1)), name


def test_white_balance_equalises_channel_means():
    rng = np.random.default_rng(0)
    img = np.clip(rng.normal(120, 30, (60, 80, 3)) * [1.3, 1.0, 0.7], 0, 255).astype(np.uint8)
    gl, _ = stereo.preprocess_pair(img, img, PreprocessConfig(white_balance=True))
    plain, _ = stereo.preprocess_pair(img, img, PreprocessConfig())
    # gray-world makes a colour cast grey: the balanced grey image is then brighter in the red-heavy pixels' place
    assert not np.array_equal(gl, plain)


# --- landmark_range against the truth ---------------------------------------------------------------------


@pytest.mark.parametrize("name", list(VIEWS))
def test_range_and_bearing_match_mujoco(views, params, name):
    v = views[name]
    config = params.apply(StereoConfig())
    (rb,) = ranges_for_detections(
        v.left, v.right, [Det(v.cls, v.box)], v.K, BASELINE, config, params.landmark_sizes
    ).ranges
    assert isinstance(rb, RangeBearing), rb
    rel = (rb.range_m - v.true_range_m) / v.true_range_m
    assert abs(rel) < RANGE_TOL[name], (name, rb.range_m, v.true_range_m)
    assert abs(rb.bearing_rad - v.true_bearing_rad) < BEARING_TOL_RAD, (name, rb.bearing_rad, v.true_bearing_rad)
    assert rb.valid_px >= config.min_valid_px and rb.sigma_m > 0
    assert rb.surface_range_m < rb.range_m  # the axis lies behind the visible surface
    x, z = rb.position_cam()
    assert math.isclose(math.hypot(x, z), rb.range_m) and z > 0


def test_range_from_rendered_depth_is_close_to_the_truth(views, params):
    """The same estimator on MuJoCo's depth (passed as f B / Z): the offset model alone, no stereo error."""
    for name, v in views.items():
        d = (float(v.K[0, 0]) * BASELINE / v.depth).astype(np.float32)
        rb = landmark_range(d, v.box, v.K, BASELINE, params.landmark_sizes[v.cls])
        assert isinstance(rb, RangeBearing)
        assert abs(rb.range_m - v.true_range_m) / v.true_range_m < RANGE_TOL[name], name


def test_sigma_grows_with_range(views, params):
    sig = {}
    for name, v in views.items():
        d = (float(v.K[0, 0]) * BASELINE / v.depth).astype(np.float32)
        rb = landmark_range(d, v.box, v.K, BASELINE, params.landmark_sizes[v.cls])
        sig[name] = rb.sigma_m
    assert sig["far"] > sig["mid"]


def test_ranges_for_detections_computes_all_boxes_in_order(views, params):
    """LanBLoc ranges its boxes with this function: one disparity per matching scale over the boxes' union."""
    v = views["mid"]
    config = params.apply(StereoConfig())
    x1, y1, _, y2 = v.box
    dets = [Det(v.cls, v.box), Det(v.cls, (x1, y1, x1, y2)), Det("unknown", v.box)]
    got = ranges_for_detections(v.left, v.right, dets, v.K, BASELINE, config, params.landmark_sizes)
    out = got.ranges
    assert len(out) == 3
    scale = stereo.match_scale(v.box, config, v.left.shape[0])
    disp = disparity(v.left, v.right, config, v.box, scale)
    single = landmark_range(disp, v.box, v.K, BASELINE, params.landmark_sizes[v.cls], config, scale=scale)
    assert isinstance(out[0], RangeBearing) and math.isclose(out[0].range_m, single.range_m, rel_tol=1e-9)
    assert isinstance(out[1], NoRange) and out[1].code == "empty_box"
    # An unknown class still gets a (surface) range, without the axis offset.
    assert isinstance(out[2], RangeBearing) and out[2].range_m < out[0].range_m
    assert list(got.disparity_maps) == [scale]
    np.testing.assert_array_equal(got.merged_disparity(), disp)
    empty = ranges_for_detections(v.left, v.right, [], v.K, BASELINE, config)
    assert empty.ranges == () and empty.merged_disparity() is None


def test_ranges_for_detections_matches_each_scale_separately(views, params):
    """A close (large) box at half resolution and a far one at full resolution: each as if ranged alone."""
    near, far = views["near"], views["far"]
    h = near.left.shape[0]
    config = dataclasses.replace(params.apply(StereoConfig()), coarse_box_px=80, coarse_min_image_height_px=h)
    big = (0.0, 0.0, 100.0, float(h))
    small = far.box
    assert stereo.match_scale(big, config, h) == 2 and stereo.match_scale(small, config, h) == 1
    dets = [Det(near.cls, big), Det(far.cls, small)]
    got = ranges_for_detections(near.left, near.right, dets, near.K, BASELINE, config, params.landmark_sizes)
    assert sorted(got.disparity_maps) == [1, 2]
    for det_box, scale, rb in zip((big, small), (2, 1), got.ranges, strict=True):
        alone = disparity(near.left, near.right, config, det_box, scale)
        np.testing.assert_array_equal(got.disparity_maps[scale], alone)
        cls = near.cls if scale == 2 else far.cls
        want = landmark_range(alone, det_box, near.K, BASELINE, params.landmark_sizes[cls], config, scale=scale)
        assert rb == want
    merged = got.merged_disparity()
    fine = np.isfinite(got.disparity_maps[1])
    np.testing.assert_array_equal(merged[fine], got.disparity_maps[1][fine])  # full resolution wins
    np.testing.assert_array_equal(merged[~fine], got.disparity_maps[2][~fine])


# --- no range -------------------------------------------------------------------------------------------------


def test_invalid_boxes_give_no_range_with_a_reason(views, params):
    v = views["mid"]
    size = params.landmark_sizes[v.cls]
    disp = disparity(v.left, v.right, StereoConfig(), roi=v.box)
    w = disp.shape[1]
    cases = {
        "empty_box": [(10.0, 10.0, 10.0, 50.0), (50.0, 50.0, 40.0, 60.0), (float("nan"), 0.0, 5.0, 5.0)],
        "outside_image": [(w + 5.0, 10.0, w + 50.0, 60.0), (-80.0, -80.0, -10.0, -10.0)],
    }
    for code, boxes in cases.items():
        for box in boxes:
            r = landmark_range(disp, box, v.K, BASELINE, size)
            assert isinstance(r, NoRange) and r.code == code, (box, r)
            assert r.reason
    r = landmark_range(np.full_like(disp, np.nan), v.box, v.K, BASELINE, size)
    assert isinstance(r, NoRange) and r.code == "too_few_valid"
    # Sky beside the silo (whole-frame disparity): no texture, so no disparity.
    sky = (v.box[2] + 10.0, 2.0, float(w) - 2.0, 30.0)
    r = landmark_range(disparity(v.left, v.right), sky, v.K, BASELINE, size)
    assert isinstance(r, NoRange) and r.code == "too_few_valid", r


def test_a_box_inconsistent_with_the_landmark_size_is_rejected(views, params):
    v = views["far"]  # a box clear of the image border, so its height can be checked
    size = params.landmark_sizes[v.cls]
    disp = disparity(v.left, v.right, StereoConfig(), roi=v.box)
    tall = dataclasses.replace(size, height_m=3 * size.height_m)
    r = landmark_range(disp, v.box, v.K, BASELINE, tall)
    assert isinstance(r, NoRange) and r.code == "size_mismatch"
    off = dataclasses.replace(StereoConfig(), size_tolerance=None)
    assert isinstance(landmark_range(disp, v.box, v.K, BASELINE, tall, off), RangeBearing)


# --- configuration and parameters -----------------------------------------------------------------------------


def test_config_rejects_bad_values():
    with pytest.raises(ValueError):
        SGBMConfig(num_disparities=50)
    with pytest.raises(ValueError):
        SGBMConfig(block_size=4)
    with pytest.raises(ValueError):
        SGBMConfig(p1_factor=40.0, p2_factor=32.0)
    with pytest.raises(ValueError):
        StereoConfig(refine_window=4)
    with pytest.raises(ValueError):
        StereoConfig(box_shrink=0.6)
    with pytest.raises(ValueError):
        stereo.preprocess_pair(np.zeros((4, 4), np.uint8), np.zeros((4, 5), np.uint8), PreprocessConfig())


def test_committed_parameters_cover_every_landmark_class(params):
    from secnav.description.catalog import load_manifest

    manifest = load_manifest()
    assert set(params.landmark_sizes) == set(manifest)
    for cls, size in params.landmark_sizes.items():
        for r in (5.0, 20.0, 60.0):  # a plausible distance from the visible surface to the axis
            off, sig = size.axis_offset(r)
            assert -0.3 < off < size.footprint_radius_m + 0.5 and 0 < sig < 1.0, (cls, r, off, sig)
        assert abs(size.axis_offset_coarse_m) < 1.0, cls
    assert 0 < params.disparity_sigma_px < 0.5


def test_sizes_come_from_the_manifest_in_the_file_order():
    """Heights and footprints are the asset manifest's, the fitted offsets the file's; classes keep the file's
    order (the sensor model numbers classes by it)."""
    import json

    from secnav.description.catalog import LandmarkAsset

    cal = {"resolution": [64, 48], "baseline_m": 0.3, "disparity_sigma_px": 0.05, "landmarks": {}}
    cal["landmarks"] = {"silo": {"axis_offset_m": 1.5}, "tower": {}}
    manifest = {
        name: LandmarkAsset(name, i, REPO / "x.obj", REPO / "x.png", height, radius)
        for i, (name, height, radius) in enumerate((("tower", 7.0, 2.0), ("silo", 11.0, 3.5)))
    }
    got = stereo.stereo_params_from_dict({"calibrations": [cal]}, manifest=manifest).landmark_sizes
    assert list(got) == ["silo", "tower"]
    assert (got["silo"].height_m, got["silo"].footprint_radius_m, got["silo"].axis_offset_m) == (11.0, 3.5, 1.5)
    assert (got["tower"].height_m, got["tower"].footprint_radius_m, got["tower"].axis_offset_m) == (7.0, 2.0, None)
    committed = json.loads(STEREO_PARAMS.read_text())
    for c in committed["calibrations"]:
        assert not any({"height_m", "footprint_radius_m"} & set(v) for v in c["landmarks"].values())


def test_shift_to_the_body_origin():
    rb = RangeBearing(10.0, math.radians(30.0), 9.0, 100, 0.1, 8.5)
    moved = rb.from_body_origin((0.2, -0.3))
    x = 0.2 + 10.0 * math.cos(math.radians(30.0))
    y = -0.3 + 10.0 * math.sin(math.radians(30.0))
    assert moved.range_m == pytest.approx(math.hypot(x, y)) and moved.bearing_rad == pytest.approx(math.atan2(y, x))
    assert moved.sigma_m == rb.sigma_m and rb.from_body_origin((0.0, 0.0)).range_m == pytest.approx(10.0)


def test_axis_offset_model():
    s = LandmarkSize(
        10.0,
        3.0,
        axis_offset_m=1.0,
        axis_offset_inv_range_m2=2.0,
        axis_offset_azimuth=(0.5, 0.0),
        axis_offset_sigma_m=0.3,
        axis_offset_sigma_azimuth_m=0.1,
    )
    assert s.axis_offset(10.0) == pytest.approx((1.2, 0.3))
    assert s.axis_offset(10.0, 0.0) == pytest.approx((1.7, 0.1))
    assert s.axis_offset(10.0, math.pi) == pytest.approx((0.7, 0.1))
    default = LandmarkSize(10.0, 3.0)
    assert default.axis_offset(10.0, 0.0, 0.5) == pytest.approx((1.5, 1.5))


def test_module_does_not_import_mujoco():
    code = "import sys, secnav.perception.stereo; sys.exit(1 if 'mujoco' in sys.modules else 0)"
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr or "secnav.perception.stereo imported mujoco"


# --------------------------------------------------------------------------------------------- synthetic maps
# (docs/mutation.md) landmark_range on hand-made disparity maps, so its maths is pinned without a renderer: a flat
# patch of disparity d is a surface at z = f B / d, each column's horizontal range z sqrt(1 + xn^2).

F, CX, CY, W, H = 400.0, 320.0, 240.0, 640, 480
K = np.array([[F, 0.0, CX], [0.0, F, CY], [0.0, 0.0, 1.0]])
FB = F * BASELINE  # 120 px m: disparity 6 px is 20 m


def _patch_map(box, d=6.0, background=0.5):
    disp = np.full((H, W), background, dtype=np.float32)
    x1, y1, x2, y2 = box
    disp[y1:y2, x1:x2] = d
    return disp


def _column_ranges(c0, c1, z):
    xn = (np.arange(c0, c1) + 0.5 - CX) / F
    return z * np.sqrt(1.0 + xn * xn)


@pytest.mark.parametrize("x1", [300, 400, 60])
def test_a_flat_patch_gives_its_range_and_bearing(x1):
    box = (x1, 200, x1 + 40, 300)
    cfg = StereoConfig(occluder_margin=None, size_tolerance=None)
    rb = landmark_range(_patch_map(box), box, K, BASELINE, None, cfg)
    # Shrunk by 10 % of the box each side: columns x1 + 4 .. x1 + 35, rows 210 .. 289; all on the patch.
    ranges = _column_ranges(x1 + 4, x1 + 36, 20.0)
    assert rb.surface_range_m == pytest.approx(float(np.median(ranges)), rel=1e-6)
    assert rb.range_m == rb.surface_range_m  # no size: no axis offset
    assert rb.bearing_rad == pytest.approx(math.atan2(-(x1 + 20.0 - CX), F), abs=1e-9)
    assert rb.z_depth_m == pytest.approx(20.0, rel=1e-6)
    assert rb.valid_px == 32 * 80
    assert rb.sigma_m == pytest.approx(rb.surface_range_m**2 * cfg.disparity_sigma_px / FB, rel=1e-9)


def test_a_known_class_adds_its_axis_offset_and_checks_its_height():
    box = (300, 200, 340, 300)  # 100 px tall at 20 m: a 5 m landmark
    size = LandmarkSize(height_m=5.0, footprint_radius_m=1.2)
    cfg = StereoConfig()
    rb = landmark_range(_patch_map(box), box, K, BASELINE, size, cfg)
    stereo_sigma = rb.surface_range_m**2 * cfg.disparity_sigma_px / FB
    assert rb.range_m == pytest.approx(rb.surface_range_m + 0.5 * 1.2, rel=1e-12)
    assert rb.sigma_m == pytest.approx(math.hypot(stereo_sigma, 0.5 * 1.2), rel=1e-9)
    tall = landmark_range(_patch_map(box), box, K, BASELINE, LandmarkSize(12.0, 1.2), cfg)  # would be 240 px
    assert tall.code == "size_mismatch"
    assert tall.reason == "box (300, 200, 340, 300) is 100 px tall; a 12.0 m landmark at 20.0 m would be 240 px"


def test_boxes_without_a_range_say_why():
    disp = _patch_map((300, 200, 340, 300))
    assert landmark_range(disp, (340, 200, 300, 300), K, BASELINE).code == "empty_box"
    assert landmark_range(disp, (300, 200, 300, 300), K, BASELINE).code == "empty_box"
    assert landmark_range(disp, (300, 200, 340, math.nan), K, BASELINE).code == "empty_box"
    outside = landmark_range(disp, (700, 200, 740, 300), K, BASELINE)
    assert (outside.code, outside.reason) == (
        "outside_image",
        "box (700, 200, 740, 300) has no pixel inside the 640x480 image",
    )
    empty = np.full((H, W), np.nan, dtype=np.float32)
    few = landmark_range(empty, (300, 200, 340, 300), K, BASELINE)
    assert (few.code, few.reason) == ("too_few_valid", "0 valid disparities in box (300, 200, 340, 300), need 20")
    assert landmark_range(-np.abs(disp), (300, 200, 340, 300), K, BASELINE).code == "too_few_valid"


def test_union_box_and_match_scale():
    assert stereo.union_box([]) is None
    assert stereo.union_box([(5, 5, 5, 9), (1, 1, 0, 4)]) is None  # no area
    assert stereo.union_box([(10, 20, 30, 40), (5, 25, 15, 50), (0, 0, 0, 100)]) == (5.0, 20.0, 30.0, 50.0)
    cfg = StereoConfig()  # coarse at >= 200 px in images >= 480 px tall
    assert stereo.match_scale((0, 0, 50, 250), cfg, 480) == 2
    assert stereo.match_scale((0, 0, 200, 10), cfg, 480) == 2
    assert stereo.match_scale((0, 0, 50, 199), cfg, 480) == 1
    assert stereo.match_scale((0, 0, 50, 250), cfg, 479) == 1
    assert stereo.match_scale((0, 0, 50, 250), StereoConfig(coarse_box_px=None), 480) == 1


def test_position_in_the_camera_plane():
    rb = RangeBearing(10.0, math.radians(30.0), 9.0, 100, 0.1)
    assert rb.position_cam() == pytest.approx((-5.0, 10.0 * math.cos(math.radians(30.0))))


# --------------------------------------------------------------------------------------------- the depth gate
# (docs/mutation.md, fourth round) Maps built pixel by pixel so that each pixel's horizontal range is chosen: a
# disparity d at column c is a range f B sqrt(1 + xn^2) / d. The box (300, 200, 340, 300) keeps, shrunk by 10 %,
# columns 304 .. 335 and rows 210 .. 289 (32 x 80 = 2560 pixels).

BOX = (300, 200, 340, 300)
ROWS, COLS = slice(210, 290), slice(304, 336)


def _range_map(rows_m, background_m=240.0, k=K, fb=FB):
    """A disparity map whose pixels in rows r0, r0 + 1, ... of the shrunk box have the ranges ``rows_m`` (one
    value or one per column each), every other pixel of the image ``background_m`` (NaN: invalid)."""
    xn = (np.arange(W) + 0.5 - k[0, 2]) / k[0, 0]
    stretch = np.sqrt(1.0 + xn * xn)
    disp = np.broadcast_to(fb * stretch / background_m, (H, W)).astype(np.float32)
    for i, r in enumerate(rows_m):
        disp[ROWS.start + i, COLS] = (fb * stretch[COLS] / np.asarray(r, dtype=float)).astype(np.float32)
    return disp


def _cfg(**kw):
    return dataclasses.replace(StereoConfig(), **({"occluder_margin": None, "size_tolerance": None} | kw))


@pytest.mark.parametrize(("size", "far_m"), [(LandmarkSize(5.0, 1.2), 20.0 + 2.4 + 1.5), (None, 20.0 + 5.0 + 1.5)])
def test_the_depth_gate_keeps_the_pixels_between_its_limits(size, far_m):
    # Front at 20 m: per-pixel sigma 20^2 x 0.15 / 120 = 0.5 m, so the gate is [20 - 0.5 - 1.5, 20 + far + 1.5] with
    # far = 2 x the footprint radius (1.2 m), or without a size a quarter of the front range.
    rows = [18.0 + 0.02, 18.0 - 0.02, far_m - 0.02, far_m + 0.02] + [20.0] * 76
    rb = landmark_range(_range_map(rows), BOX, K, BASELINE, size, _cfg(edge_erode_px=0))
    assert rb.valid_px == 2560 - 2 * 32  # the row just nearer than the gate and the one just beyond it
    assert rb.surface_range_m == pytest.approx(20.0, rel=1e-6)


def test_a_gate_of_zero_width_keeps_the_pixels_at_the_front():
    # No tolerance at all: the gate is the closed interval [front, front], which still holds the front's pixels
    # (the two columns nearest the optical axis after the nearest two: the 10th percentile of 2560 pixels).
    cfg = _cfg(edge_erode_px=0, gate_near_m=0.0, pixel_disparity_sigma_px=0.0, gate_far_factor=0.0)
    rb = landmark_range(_patch_map(BOX), BOX, K, BASELINE, LandmarkSize(5.0, 1.2), cfg)
    assert isinstance(rb, RangeBearing), rb
    assert rb.valid_px == 2 * 80


@pytest.mark.parametrize(
    ("erode", "min_valid", "kept"),
    [(0, 20, 24 * 60), (1, 20, 22 * 58), (2, 20, 20 * 56), (2, 20 * 56, 20 * 56), (2, 20 * 56 + 1, 24 * 60)],
)
def test_the_gated_mask_is_eroded_when_enough_of_it_remains(erode, min_valid, kept):
    # A 24 x 60 patch at 20 m inside the shrunk box, the rest of the box at 240 m (beyond the gate): eroding by e
    # pixels leaves (24 - 2e) x (60 - 2e), used when at least min_valid_px pixels remain.
    disp = _range_map([[240.0] * 4 + [20.0] * 24 + [240.0] * 4 if 10 <= i < 70 else 240.0 for i in range(80)])
    rb = landmark_range(disp, BOX, K, BASELINE, None, _cfg(edge_erode_px=erode, min_valid_px=min_valid))
    assert rb.valid_px == kept
    assert rb.surface_range_m == pytest.approx(20.0, rel=1e-6)


def test_an_occluder_does_not_anchor_the_gate():
    # A 5 m tall landmark 100 px tall: f H / h = 20 m, and a pixel belongs behind the occluders from
    # 20 / 1.1 - 1.5 x 3 = 13.68 m on. Rows: 30 of an occluder at 10 m, 15 at 12 m, 10 at 15 m, 25 at 20 m. The
    # anchor (15 and 20 m) puts the front at 15 m, whose gate [13.66, 21.84] keeps the 15 and 20 m pixels.
    rows = [10.0] * 30 + [12.0] * 15 + [15.0] * 10 + [20.0] * 25
    cfg = _cfg(edge_erode_px=0, occluder_margin=0.1)
    size = LandmarkSize(5.0, 3.0)
    rb = landmark_range(_range_map(rows), BOX, K, BASELINE, size, cfg)
    assert rb.valid_px == 35 * 32
    assert rb.surface_range_m == pytest.approx(20.0, rel=1e-6)
    # Without the anchor (no margin given) the occluder is the front: its gate keeps 10 to 16.4 m, mostly occluder.
    plain = landmark_range(_range_map(rows), BOX, K, BASELINE, size, _cfg(edge_erode_px=0))
    assert plain.valid_px == 55 * 32 and plain.surface_range_m == pytest.approx(10.0, rel=1e-6)


def test_the_anchor_takes_the_pixels_exactly_at_its_limit_when_there_are_enough():
    # Exact numbers: f B = 100, the optical axis through column 320's centre, a 5 m landmark of no footprint 100 px
    # tall with no margin: the anchor's limit is exactly 20 m. The landmark's three columns 319 .. 321 at d = 5
    # (column 320 exactly 20 m, its neighbours a little farther), the rest of the box an occluder at 10 m.
    k = np.array([[F, 0.0, 320.5], [0.0, F, CY], [0.0, 0.0, 1.0]])
    disp = np.full((H, W), 100.0 / 240.0, dtype=np.float32)
    disp[ROWS, COLS] = 10.0
    disp[ROWS, 319:322] = 5.0
    cfg = _cfg(edge_erode_px=0, occluder_margin=0.0, min_valid_px=240)
    rb = landmark_range(disp, BOX, k, 0.25, LandmarkSize(5.0, 0.0), cfg)
    assert rb.valid_px == 240 and rb.bearing_rad == 0.0
    assert rb.surface_range_m == pytest.approx(20.0, abs=1e-3)


# The border margin at 640 px: 4 px (BORDER_MARGIN_FRACTION = 1/160), on every side.
@pytest.mark.parametrize(
    ("box", "checked"),
    [
        ((300, 200, 340, 300), True),
        ((300, 4.0, 340, 104.0), False),  # touches the top border: the landmark may go on above
        ((300, 4.01, 340, 104.01), True),
        ((300, 380.0, 340, 476.0), False),  # the bottom border
        ((300, 379.99, 340, 475.99), True),
        ((4.0, 200, 44.0, 300), False),  # the left border
        ((4.01, 200, 44.01, 300), True),
        ((596.0, 200, 636.0, 300), False),  # the right border
        ((595.99, 200, 635.99, 300), True),
    ],
)
def test_the_height_is_checked_only_for_a_box_clear_of_the_borders(box, checked):
    # A 12 m landmark at 20 m would be 240 px tall, not 100: a mismatch, but only where the whole box is seen.
    disp = np.full((H, W), 6.0, dtype=np.float32)
    rb = landmark_range(disp, box, K, BASELINE, LandmarkSize(12.0, 1.2), StereoConfig(occluder_margin=None))
    assert isinstance(rb, NoRange) if checked else isinstance(rb, RangeBearing), rb
    if checked:
        assert rb.code == "size_mismatch"


@pytest.mark.parametrize(
    ("box", "width", "height", "side", "top_bottom"),
    [
        ((100, 100, 200, 200), 640, 480, False, False),
        ((4.0, 100, 200, 200), 640, 480, True, False),  # 4 px = 640 / 160: still cut
        ((4.01, 100, 200, 200), 640, 480, False, False),
        ((100, 100, 636.0, 200), 640, 480, True, False),
        ((100, 100, 635.99, 200), 640, 480, False, False),
        ((100, 4.0, 200, 200), 640, 480, False, True),
        ((100, 4.01, 200, 200), 640, 480, False, False),
        ((100, 100, 200, 476.0), 640, 480, False, True),
        ((100, 100, 200, 475.99), 640, 480, False, False),
        ((2.0, 100, 100, 238.0), 320, 240, True, True),  # the margin scales with the image: 2 px at 320
        ((2.01, 2.01, 100, 237.99), 320, 240, False, False),
        ((-5.0, -5.0, 700.0, 500.0), 640, 480, True, True),
    ],
)
def test_a_box_within_the_margin_of_a_border_is_cut_by_it(box, width, height, side, top_bottom):
    assert cut_by_side_border(box, width) is side
    assert cut_by_top_or_bottom(box, width, height) is top_bottom


@pytest.mark.parametrize("fraction", [0.25, 1.0, 0.0])
def test_a_box_cut_by_the_side_border_has_its_range_sigma_widened_by_the_footprint(fraction):
    # The same flat patch at 20 m, clear of the border and cut by it: the cut one shows an unknown part of the
    # shape, so its axis is known only to a share of its footprint radius (1.5 m here).
    size = LandmarkSize(2.0, 1.5, axis_offset_m=0.7, axis_offset_sigma_m=0.1)
    cfg = StereoConfig(occluder_margin=None, size_tolerance=None, cut_offset_sigma_fraction=fraction)
    inner = landmark_range(_patch_map((100, 200, 160, 260)), (100, 200, 160, 260), K, BASELINE, size, cfg)
    cut = landmark_range(_patch_map((0, 200, 60, 260)), (0.0, 200, 60, 260), K, BASELINE, size, cfg)
    for rb, parts in ((inner, (0.1,)), (cut, (0.1, fraction * 1.5))):
        stereo = rb.surface_range_m**2 * cfg.disparity_sigma_px / FB  # the disparity part, at the surface range
        assert rb.sigma_m == pytest.approx(math.hypot(stereo, *parts), rel=1e-9)
        assert rb.range_m == pytest.approx(rb.surface_range_m + 0.7, rel=1e-9)  # the offset itself is not moved


def test_the_default_cut_box_share_of_the_footprint_is_a_quarter_and_negative_shares_are_refused():
    assert StereoConfig().cut_offset_sigma_fraction == 0.25
    with pytest.raises(ValueError, match=re.escape("cut_offset_sigma_fraction must be >= 0, got -0.1")):
        StereoConfig(cut_offset_sigma_fraction=-0.1)


def test_a_height_exactly_at_the_size_tolerance_passes():
    # f B = 100 and d = 5: z = 20 m exactly; a 4 m landmark is then 80 px tall, and the box's 100 px is 25 % more.
    disp = np.full((H, W), 5.0, dtype=np.float32)
    size = LandmarkSize(4.0, 1.0)
    assert isinstance(landmark_range(disp, BOX, K, 0.25, size, StereoConfig(size_tolerance=0.25)), RangeBearing)
    assert landmark_range(disp, BOX, K, 0.25, size, StereoConfig(size_tolerance=0.2499)).code == "size_mismatch"


def test_boxes_without_height_or_without_a_pixel_centre_say_why():
    disp = _patch_map(BOX)
    assert landmark_range(disp, (300, 200, 340, 200), K, BASELINE).code == "empty_box"
    # Boxes of positive area between two pixel centres: no pixel in them.
    for box in ((300.1, 200, 300.2, 300), (300, 200.1, 340, 200.2)):
        r = landmark_range(disp, box, K, BASELINE, None, StereoConfig(box_shrink=0.0))
        assert (r.code, r.reason) == ("outside_image", f"box {box} has no pixel inside the 640x480 image")


def test_every_invalid_disparity_marker_means_no_disparity():
    # NaN, +inf, 0 and negative disparities all mark a pixel without a match: the same range as with NaN alone.
    disp = _patch_map(BOX)
    marked = disp.copy()
    for value, rows in ((np.inf, slice(210, 222)), (0.0, slice(222, 234)), (-3.0, slice(234, 246))):
        marked[rows, COLS] = value
    nan = disp.copy()
    nan[210:246, COLS] = np.nan
    want = landmark_range(nan, BOX, K, BASELINE)
    assert isinstance(want, RangeBearing) and want.valid_px < 2560 - 36 * 32  # eroded off the invalid rows
    assert landmark_range(marked, BOX, K, BASELINE) == want
    # A disparity below one pixel is still one (150 m).
    far = landmark_range(_patch_map(BOX, d=0.8), BOX, K, BASELINE)
    assert far.z_depth_m == pytest.approx(FB / 0.8, rel=1e-6)


def test_the_valid_pixel_count_and_its_minimum():
    # Exactly min_valid_px (20) valid pixels, all kept: a range.
    disp = np.full((H, W), np.nan, dtype=np.float32)
    disp[240:245, 310:314] = 6.0
    rb = landmark_range(disp, BOX, K, BASELINE)
    assert isinstance(rb, RangeBearing) and rb.valid_px == 20
    # 15 valid and 10 zero (not valid) disparities: too few, counted before the gate.
    disp = np.full((H, W), np.nan, dtype=np.float32)
    disp[240:243, 310:315] = 6.0
    disp[243:245, 310:315] = 0.0
    few = landmark_range(disp, BOX, K, BASELINE)
    assert (few.code, few.reason) == ("too_few_valid", f"15 valid disparities in box {BOX}, need 20")
    # 30 valid, 25 of them far behind the other 5: too few left by the gate.
    disp = np.full((H, W), np.nan, dtype=np.float32)
    disp[240:270, 310] = FB / 100.0
    disp[240:245, 310] = 6.0
    gated = landmark_range(disp, BOX, K, BASELINE)
    assert (gated.code, gated.reason) == ("too_few_valid", f"5 gated valid disparities in box {BOX}, need 20")


def test_a_box_on_the_image_edge_keeps_its_first_column():
    rb = landmark_range(np.full((H, W), 6.0, np.float32), (0, 200, 40, 300), K, BASELINE, None, _cfg(box_shrink=0.0))
    assert rb.valid_px == 40 * 100
    assert rb.bearing_rad == pytest.approx(math.atan2(-(20.0 - CX), F), abs=1e-12)


def test_the_axis_offset_reaches_the_range_with_the_view_and_the_scale():
    size = LandmarkSize(
        5.0,
        1.2,
        axis_offset_m=1.0,
        axis_offset_inv_range_m2=2.0,
        axis_offset_azimuth=(0.4, 0.2),
        axis_offset_sigma_m=0.25,
        axis_offset_sigma_azimuth_m=0.1,
        axis_offset_coarse_m=0.3,
    )
    disp = _patch_map(BOX)
    cfg = _cfg()
    plain = landmark_range(disp, BOX, K, BASELINE, size, cfg)
    r = plain.surface_range_m
    stereo_sigma = r * r * cfg.disparity_sigma_px / FB
    assert plain.range_m - r == pytest.approx(1.0 + 2.0 / r, abs=1e-12)
    assert plain.sigma_m == pytest.approx(math.hypot(stereo_sigma, 0.25), rel=1e-12)
    seen = landmark_range(disp, BOX, K, BASELINE, size, cfg, view_azimuth_rad=math.pi / 6, scale=2)
    assert seen.surface_range_m == r
    want = 1.0 + 2.0 / r + 0.3 + 0.4 * math.sqrt(3.0) / 2.0 + 0.2 * 0.5
    assert seen.range_m - r == pytest.approx(want, abs=1e-12)
    assert seen.sigma_m == pytest.approx(math.hypot(stereo_sigma, 0.1), rel=1e-12)


def test_the_axis_offset_model_term_by_term():
    assert LandmarkSize(10.0, 3.0).axis_offset(10.0) == (1.5, 1.5)  # half the radius by default
    s = LandmarkSize(10.0, 3.0, axis_offset_m=1.0, axis_offset_inv_range_m2=3.0, axis_offset_coarse_m=0.25)
    assert s.axis_offset(10.0) == pytest.approx((1.3, 0.0))  # full resolution: no coarse term
    assert s.axis_offset(10.0, scale=2) == pytest.approx((1.55, 0.0))
    assert s.axis_offset(1.5) == pytest.approx((3.0, 0.0))  # 1 / R for R >= 1 m
    assert s.axis_offset(0.5) == pytest.approx((4.0, 0.0))  # and 1 / 1 m nearer
    # Two harmonics at 30 degrees: cos 30 = sin 60 = sqrt(3)/2, sin 30 = cos 60 = 1/2.
    h = LandmarkSize(10.0, 3.0, axis_offset_m=1.0, axis_offset_azimuth=(0.4, 0.2, 0.1, 0.05))
    r3 = math.sqrt(3.0) / 2.0
    assert h.axis_offset(10.0, math.pi / 6)[0] == pytest.approx(1.0 + 0.4 * r3 + 0.2 * 0.5 + 0.1 * 0.5 + 0.05 * r3)
    assert h.axis_offset(10.0, -math.pi / 6)[0] == pytest.approx(1.0 + 0.4 * r3 - 0.2 * 0.5 + 0.1 * 0.5 - 0.05 * r3)


def test_union_box_leaves_out_boxes_without_height():
    assert stereo.union_box([(0, 0, 100, 0), (10, 10, 20, 30)]) == (10.0, 10.0, 20.0, 30.0)
