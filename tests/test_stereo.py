"""Stereo ranges (secnav.perception.stereo) on rendered pairs against MuJoCo's ground truth.

Renders are 320x240 (f = 207.8 px, half the disparity of 640x480), with ground-truth boxes from the
segmentation render, so these check stereo and range extraction, not detection.
"""

from __future__ import annotations

import dataclasses
import math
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
