"""The LanBLoc sensor model (secnav.perception.sensor_model): fit, files, visibility, simulated fixes."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import BATTLEFIELD, REPO
from shapely.geometry import LineString, Polygon
from shapely.geometry import Point as SPoint

from secnav.description.geometry import Blockers
from secnav.description.rover_geometry import left_camera_xy
from secnav.perception.identification import LanBLocConfig, LandmarkRef
from secnav.perception.rig import RigCalibration
from secnav.perception.sensor_model import (
    Observation,
    SensorModel,
    SensorModelParams,
    fit_sensor_model,
    load_sensor_model,
)
from secnav.perception.trilateration import Fix, NoFix, _spread_ratio
from secnav.perception.visibility import (
    DEFAULT_FOOTPRINT_IN_VIEW,
    DEFAULT_FOV_MARGIN_RAD,
    Visibility,
    blockers_from_scenario,
)

KNOWN = SensorModelParams(
    bins_m=(0.0, 10.0, 20.0, 40.0, 60.0),
    p_detect=(0.97, 0.95, 0.90, 0.80),
    range_bias_rel=(0.01, -0.005, 0.004, -0.008),
    range_sigma_rel=(0.02, 0.01, 0.008, 0.015),
    bearing_sigma_rad=(0.001, 0.002, 0.003, 0.004),
    reported_sigma_rel=(0.018, 0.011, 0.009, 0.02),
    p_confuse=(0.0, 0.01, 0.02, 0.05),
)
EXACT = dataclasses.replace(
    SensorModelParams.nominal(),
    p_detect=(1.0,),
    range_bias_rel=(0.0,),
    range_sigma_rel=(0.0,),
    bearing_sigma_rad=(0.0,),
    reported_sigma_rel=(0.01,),
)


def visible_landmarks(pose, landmarks, blockers, *rule, **kw):
    """What :class:`Visibility` (the object the sensor model queries) sees from one pose."""
    return Visibility(landmarks, blockers, *rule, **kw)(pose)


@pytest.fixture(scope="module")
def battlefield():
    from secnav.description.scenario import load_scenario

    return load_scenario(BATTLEFIELD)


@pytest.fixture(scope="module")
def rig(battlefield):
    cam = battlefield.camera
    return RigCalibration.from_camera(cam.resolution, cam.fovy_deg, cam.baseline_m)


@pytest.fixture(scope="module")
def nominal_model(battlefield, rig):
    return SensorModel(battlefield, SensorModelParams.nominal(), rig)


@pytest.fixture(scope="module")
def exact_model(battlefield, rig):
    return SensorModel(battlefield, EXACT, rig)


def path_poses(scenario, n: int, seed: int, heading_sd: float = 0.4, lateral_sd: float = 2.0) -> list[tuple]:
    """n poses near the reference paths: random arc length, a lateral offset, heading along the path + noise."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        sp = scenario.safe_paths[rng.integers(len(scenario.safe_paths))]
        pts = np.array(sp.points)
        k = rng.integers(len(pts) - 1)
        a, b = pts[k], pts[k + 1]
        th = math.atan2(b[1] - a[1], b[0] - a[0])
        p = a + rng.uniform() * (b - a) + rng.normal(0.0, lateral_sd) * np.array([-math.sin(th), math.cos(th)])
        out.append((float(p[0]), float(p[1]), float(th + rng.normal(0.0, heading_sd))))
    return out


def synthetic_records(params: SensorModelParams, n: int, seed: int) -> list[dict]:
    """Records drawn from ``params`` the way fit_sensor_model reads them (detect, then maybe confuse)."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.5, 60.0, n)
    b = params.bin_index(r)
    seen = rng.random(n) < np.asarray(params.p_detect)[b]
    confused = seen & (rng.random(n) < np.asarray(params.p_confuse)[b])
    detected = seen & ~confused
    rel = np.asarray(params.range_bias_rel)[b] + np.asarray(params.range_sigma_rel)[b] * rng.standard_normal(n)
    berr = np.asarray(params.bearing_sigma_rad)[b] * rng.standard_normal(n)
    rep = np.asarray(params.reported_sigma_rel)[b] * r
    nan = math.nan
    return [
        {
            "range_m": float(r[i]),
            "detected": bool(detected[i]),
            "range_error_m": float(rel[i] * r[i]) if detected[i] else nan,
            "bearing_error_rad": float(berr[i]) if detected[i] else nan,
            "reported_sigma_m": float(rep[i]) if detected[i] else nan,
            "confused": bool(confused[i]),
        }
        for i in range(n)
    ]


# --- fitting ----------------------------------------------------------------------------------------------


def test_fit_recovers_known_parameters():
    fitted = fit_sensor_model(synthetic_records(KNOWN, 20_000, seed=1), KNOWN.bins_m, {"views": 123})
    np.testing.assert_allclose(fitted.p_detect, KNOWN.p_detect, atol=0.02)
    np.testing.assert_allclose(fitted.range_bias_rel, KNOWN.range_bias_rel, atol=2e-3)
    np.testing.assert_allclose(fitted.range_sigma_rel, KNOWN.range_sigma_rel, rtol=0.08)
    np.testing.assert_allclose(fitted.bearing_sigma_rad, KNOWN.bearing_sigma_rad, rtol=0.08)
    np.testing.assert_allclose(fitted.reported_sigma_rel, KNOWN.reported_sigma_rel, rtol=1e-9)
    np.testing.assert_allclose(fitted.p_confuse, KNOWN.p_confuse, atol=0.015)
    info = fitted.fit_info
    assert info["views"] == 123 and info["records"] == 20_000 and sum(info["visible"]) == 20_000
    assert info["detection_from_bin"] == [0, 1, 2, 3] and info["errors_from_bin"] == [0, 1, 2, 3]


def test_fit_accepts_observation_dataclasses():
    recs = synthetic_records(KNOWN, 2_000, seed=2)
    from_dicts = fit_sensor_model(recs, KNOWN.bins_m)
    from_obs = fit_sensor_model([Observation(**r) for r in recs], KNOWN.bins_m)
    assert from_dicts == from_obs


def test_fit_robust_to_gross_errors():
    recs = synthetic_records(KNOWN, 20_000, seed=3)
    rng = np.random.default_rng(4)
    for r in recs:  # 3 % gross range errors (wrong surface): the robust spread ignores them
        if r["detected"] and rng.random() < 0.03:
            r["range_error_m"] += 0.3 * r["range_m"]
    fitted = fit_sensor_model(recs, KNOWN.bins_m)
    np.testing.assert_allclose(fitted.range_sigma_rel, KNOWN.range_sigma_rel, rtol=0.15)


def test_sparse_bin_borrows_nearest_neighbour():
    recs = [r for r in synthetic_records(KNOWN, 8_000, seed=5) if r["range_m"] < 40.0]
    recs += [{"range_m": 50.0, "detected": True, "range_error_m": 5.0, "bearing_error_rad": 0.1,
              "reported_sigma_m": 9.0}] * 3  # fmt: skip
    fitted = fit_sensor_model(recs, KNOWN.bins_m)
    assert fitted.fit_info["visible"][3] == 3 and fitted.fit_info["ranged"][3] == 3
    assert fitted.fit_info["detection_from_bin"] == [0, 1, 2, 2]
    assert fitted.fit_info["errors_from_bin"] == [0, 1, 2, 2]
    for name in ("p_detect", "range_bias_rel", "range_sigma_rel", "bearing_sigma_rad", "reported_sigma_rel"):
        values = getattr(fitted, name)
        assert values[3] == values[2], name
    # A sparse middle bin takes the nearer-range neighbour on a tie.
    middle = [r for r in synthetic_records(KNOWN, 8_000, seed=6) if not 10.0 <= r["range_m"] < 20.0]
    assert fit_sensor_model(middle, KNOWN.bins_m).fit_info["errors_from_bin"] == [0, 0, 2, 3]


def test_fit_with_too_few_records_fails():
    with pytest.raises(ValueError, match="too few records"):
        fit_sensor_model([{"range_m": 5.0, "detected": False}] * 4)
    with pytest.raises(ValueError, match="record 0"):
        fit_sensor_model([{"detected": True}])


# --- parameters and files ---------------------------------------------------------------------------------


def test_bin_index_clips_into_the_first_and_last_bins():
    p = dataclasses.replace(SensorModelParams.nominal(), bins_m=(2.0, 10.0, 20.0, 40.0, 60.0))
    assert list(p.bin_index([0.0, 9.99, 10.0, 39.0, 60.0, 500.0])) == [0, 0, 1, 2, 3, 3]


def test_json_round_trip(tmp_path):
    fitted = fit_sensor_model(synthetic_records(KNOWN, 3_000, seed=7), KNOWN.bins_m, {"command": "secnav x"})
    path = fitted.to_json(tmp_path / "sub" / "model.json")
    assert SensorModelParams.from_json(path) == fitted
    assert load_sensor_model(path) == fitted
    assert [p.name for p in path.parent.iterdir()] == ["model.json"]  # no temporary file left behind
    data = json.loads(path.read_text())
    assert data["format"] == "secnav-sensor-model" and "date" not in json.dumps(data["fit_info"])


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = SensorModelParams.nominal().to_json(tmp_path / "model.json")
    before = path.read_text()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("os.replace", boom)
    with pytest.raises(OSError, match="disk full"):
        KNOWN.to_json(path)
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["model.json"]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("p_detect", [0.9, 1.2, 0.9, 0.9], r"p_detect\[1\]: 1.2 is not in \[0, 1\]"),
        ("p_confuse", -0.1, r"p_confuse\[0\]: -0.1 is not in \[0, 1\]"),
        ("range_sigma_rel", [0.01, -0.01, 0.01, 0.01], r"range_sigma_rel\[1\]: -0.01 is not >= 0"),
        ("bearing_sigma_rad", [-1.0], r"bearing_sigma_rad\[0\]: -1.0 is not >= 0"),
        ("reported_sigma_rel", [0.01, 0.01], r"reported_sigma_rel: expected 1 or 4 values"),
        ("range_bias_rel", [0.0, 0.0, 1.0, 0.0], r"range_bias_rel\[2\]: 1.0 is not in \(-1, 1\)"),
        ("bins_m", [0.0, 20.0, 10.0, 40.0, 60.0], r"bins_m: edges must be >= 0 and strictly increasing"),
        ("bins_m", [5.0], r"bins_m: need at least 2 edges"),
        ("p_detect", "high", r"p_detect: expected a number or a list"),
        ("p_detect", [0.9, None, 0.9, 0.9], r"p_detect: expected numbers"),
        ("fit_info", [1], r"fit_info: expected an object"),
        ("extra", 1, r"unknown field\(s\) 'extra'"),
    ],
)
def test_invalid_json_names_file_and_field(tmp_path, field, value, message):
    data = SensorModelParams.nominal().to_dict()
    data[field] = value
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message) as err:
        SensorModelParams.from_json(path)
    assert str(path) in str(err.value)


def test_missing_field_and_bad_json(tmp_path):
    data = SensorModelParams.nominal().to_dict()
    del data["range_sigma_rel"]
    (tmp_path / "a.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"missing field.*range_sigma_rel"):
        SensorModelParams.from_json(tmp_path / "a.json")
    (tmp_path / "b.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"b\.json: not valid JSON"):
        SensorModelParams.from_json(tmp_path / "b.json")
    with pytest.raises(ValueError, match=r"p_detect\[0\]"):
        dataclasses.replace(SensorModelParams.nominal(), p_detect=(2.0,))


def test_missing_default_file_says_how_to_make_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="secnav calibrate-sensor"):
        load_sensor_model(tmp_path / "sensor_model.json")


def test_no_mujoco_or_world_import():
    code = (
        "import sys, secnav.perception.sensor_model;"
        "bad = [k for k in sys.modules if k == 'mujoco' or k.startswith('secnav.world')];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


# --- visibility -------------------------------------------------------------------------------------------


def test_footprints_match_the_asset_manifest(battlefield):
    from secnav.description.scenario import landmark_footprint_radius

    occ = blockers_from_scenario(battlefield)
    for lm in battlefield.landmarks:
        assert occ.radius_of(lm.id) == pytest.approx(landmark_footprint_radius(lm), rel=1e-9)
    n_cyl = sum(o.shape == "cylinder" for o in battlefield.obstacles)
    assert len(occ.disc_r) == len(battlefield.landmarks) + n_cyl
    assert len(occ.polygons) == len(battlefield.obstacles) - n_cyl


def shapely_visible(scenario, pose, margin=DEFAULT_FOV_MARGIN_RAD) -> tuple[set[str], int]:
    """Visible landmark ids computed independently with shapely; also how many in-view ones were occluded."""
    from secnav.description.scenario import landmark_footprint_radius

    cam = scenario.camera
    w, h = cam.resolution
    half_fov = math.atan(math.tan(math.radians(cam.fovy_deg) / 2) * w / h)
    x, y, th = pose
    cb = left_camera_xy()
    cx, cy = x + math.cos(th) * cb[0] - math.sin(th) * cb[1], y + math.sin(th) * cb[0] + math.cos(th) * cb[1]
    discs = [(lm.id, SPoint(lm.position), landmark_footprint_radius(lm)) for lm in scenario.landmarks]
    discs += [("", SPoint(o.position), o.size[0]) for o in scenario.obstacles if o.shape == "cylinder"]
    boxes = [Polygon(o.outline()) for o in scenario.obstacles if o.shape == "box"]
    seen, occluded = set(), 0
    for lm in scenario.landmarks:
        if math.dist((x, y), lm.position) > cam.max_range_m:
            continue
        d = math.dist((cx, cy), lm.position)
        bearing = math.remainder(math.atan2(lm.position[1] - cy, lm.position[0] - cx) - th, math.tau)
        r_own = landmark_footprint_radius(lm)
        if d <= r_own or abs(bearing) + DEFAULT_FOOTPRINT_IN_VIEW * math.asin(r_own / d) > half_fov - margin:
            continue
        sight = LineString([(cx, cy), lm.position])
        blocked = any(lid != lm.id and sight.distance(c) < r for lid, c, r in discs)
        blocked = blocked or any(sight.intersects(b) for b in boxes)
        if blocked:
            occluded += 1
        else:
            seen.add(lm.id)
    return seen, occluded


def behind_blockers(scenario, n: int, seed: int) -> list[tuple]:
    """Poses looking at a landmark past an obstacle or another landmark (near the sight line, not always on it)."""
    rng = np.random.default_rng(seed)
    blockers = [o.position for o in scenario.obstacles] + [lm.position for lm in scenario.landmarks]
    out = []
    while len(out) < n:
        target = np.array(scenario.landmarks[rng.integers(len(scenario.landmarks))].position)
        near = [np.array(b) for b in blockers if 8.0 < math.dist(b, target) < 45.0]
        if not near:
            continue
        b = near[rng.integers(len(near))]
        u = (b - target) / np.linalg.norm(b - target)
        p = b + rng.uniform(3.0, 12.0) * u + rng.normal(0.0, 1.5) * np.array([-u[1], u[0]])
        th = math.atan2(*(target - p)[::-1]) + rng.normal(0.0, 0.2)
        out.append((float(p[0]), float(p[1]), th))
    return out


def test_visible_landmarks_match_shapely(battlefield, rig, nominal_model):
    occ = blockers_from_scenario(battlefield)
    refs = [LandmarkRef(lm.id, lm.cls, lm.position, lm.yaw) for lm in battlefield.landmarks]
    view = Visibility(refs, occ, nominal_model.hfov_rad, 60.0, rig.camera_xy_body)
    rng = np.random.default_rng(11)
    poses = path_poses(battlefield, 35, seed=10)
    poses += [(*rng.uniform(0, 200, 2), rng.uniform(-math.pi, math.pi)) for _ in range(10)]
    poses += behind_blockers(battlefield, 15, seed=12)
    occluded_total, counts = 0, []
    for pose in poses:
        got = visible_landmarks(pose, refs, occ, nominal_model.hfov_rad, 60.0, rig.camera_xy_body)
        want, occluded = shapely_visible(battlefield, pose)
        assert {lm.id for lm, _, _ in got} == want, pose
        occluded_total += occluded
        counts.append(len(want))
        for lm, r, b in got:  # range and bearing from the reference point
            assert r == pytest.approx(math.dist(pose[:2], lm.position), abs=1e-9)
            ang = math.atan2(lm.position[1] - pose[1], lm.position[0] - pose[0]) - pose[2]
            assert b == pytest.approx(math.remainder(ang, math.tau), abs=1e-9)
        assert [lm.id for lm, _, _ in nominal_model.visible(pose)] == [lm.id for lm, _, _ in got]
        assert view(pose) == got  # built once, queried per pose: the same answer
    assert occluded_total >= 8, "the poses should exercise the line-of-sight test"
    assert max(counts) >= 3 and min(counts) <= 2


def test_fov_edges():
    occ = Blockers.build([((0.0, 0.0), 1.0, "a")])  # only the landmark's own disc
    lm = [LandmarkRef("a", "tower", (0.0, 0.0))]
    hfov, d = math.radians(60.0), 30.0
    edge = hfov / 2 - 0.01 - math.asin(1.0 / d)  # the bearing at which the footprint touches the margin
    for delta, expect in ((-1e-6, True), (1e-6, False)):
        for side in (1, -1):
            b = side * (edge + delta)  # camera at the origin of the body: place the rover so the bearing is b
            pose = (-d * math.cos(b), -d * math.sin(b), 0.0)
            assert bool(visible_landmarks(pose, lm, occ, hfov, 60.0, (0.0, 0.0), footprint_in_view=1.0)) == expect, (
                side,
                delta,
            )
    assert visible_landmarks((-30.0, 0.0, 0.0), lm, occ, hfov, 60.0, (0.0, 0.0))
    assert not visible_landmarks((-30.0, 0.0, math.pi), lm, occ, hfov, 60.0, (0.0, 0.0))  # behind
    assert not visible_landmarks((-60.5, 0.0, 0.0), lm, occ, hfov, 60.0, (0.0, 0.0))  # out of range
    assert not visible_landmarks((-0.5, 0.0, 0.0), lm, occ, hfov, 60.0, (0.0, 0.0))  # inside its footprint
    # Axis-only rule: the bearing of the axis itself may reach the margin.
    axis_edge = hfov / 2 - 0.01
    for delta, expect in ((-1e-6, True), (1e-6, False)):
        b = axis_edge + delta
        pose = (-d * math.cos(b), -d * math.sin(b), 0.0)
        assert bool(visible_landmarks(pose, lm, occ, hfov, 60.0, (0.0, 0.0), footprint_in_view=0.0)) == expect
    # The field of view is centred on the left camera, not on the reference point.
    far = [LandmarkRef("a", "tower", (25.5, 15.7))]  # 0.55 rad left of the rover's axis: outside +-0.51
    occ_far = Blockers.build([((25.5, 15.7), 1.0, "a")])
    assert not visible_landmarks((0.0, 0.0, 0.0), far, occ_far, hfov, 60.0, (0.0, 0.0))
    assert visible_landmarks((0.0, 0.0, 0.0), far, occ_far, hfov, 60.0, (0.0, 5.0))  # camera 5 m to the left
    ahead = [LandmarkRef("a", "tower", (30.0, 0.0))]
    occ_ahead = Blockers.build([((30.0, 0.0), 1.0, "a")])
    assert not visible_landmarks((0.0, 0.0, 0.0), ahead, occ_ahead, hfov, 60.0, (0.0, 20.0))


def test_blockers_block():
    lm = [LandmarkRef("a", "tower", (20.0, 0.0)), LandmarkRef("b", "tower", (40.0, 0.0))]
    disc = Blockers.build([((20.0, 0.0), 1.0, "a"), ((40.0, 0.0), 1.0, "b")])
    got = visible_landmarks((0.0, 0.0, 0.0), lm, disc, 1.0, 60.0, (0.0, 0.0))
    assert [x[0].id for x in got] == ["a"]  # a's disc hides b, its own does not hide a
    square = [(9.0, -1.0), (11.0, -1.0), (11.0, 1.0), (9.0, 1.0)]
    wall = Blockers.build([((20.0, 0.0), 1.0, "a")], [square])
    assert not visible_landmarks((0.0, 0.0, 0.0), lm[:1], wall, 1.0, 60.0, (0.0, 0.0))
    assert visible_landmarks((0.0, 3.0, 0.0), lm[:1], wall, 1.0, 60.0, (0.0, 0.0))


# --- the model ----------------------------------------------------------------------------------------------


def test_same_seed_same_result(nominal_model, battlefield):
    poses = path_poses(battlefield, 10, seed=20, heading_sd=0.1)
    for pose in poses:
        a = nominal_model.observe(pose, np.random.default_rng(5))
        b = nominal_model.observe(pose, np.random.default_rng(5))
        assert a.fix == b.fix and a.observations == b.observations and a.heading == b.heading
        assert a.mode == "model" and "model" in a.timings and a.disparity is None
    seq1 = [nominal_model.observe(p, g).observations for g in [np.random.default_rng(6)] for p in poses]
    seq2 = [nominal_model.observe(p, g).observations for g in [np.random.default_rng(7)] for p in poses]
    assert seq1 != seq2


def test_zero_noise_gives_exact_fix(exact_model, battlefield):
    poses = [p for p in path_poses(battlefield, 80, seed=21, heading_sd=0.2) if len(exact_model.visible(p)) >= 3]
    fixes = 0
    for pose in poses:
        res = exact_model.observe(pose, np.random.default_rng(0), prior=pose)
        vis = exact_model.visible(pose)
        assert len(res.observations) == len(vis)
        if isinstance(res.fix, NoFix):  # only for a layout that is truly collinear
            assert res.fix.code == "collinear"
            assert _spread_ratio(np.array([lm.position for lm, _, _ in vis])) < 0.05
            continue
        fixes += 1
        assert math.dist(res.fix.position, pose[:2]) < 1e-6
        assert math.remainder(res.heading - pose[2], math.tau) == pytest.approx(0.0, abs=1e-9)
        assert set(res.fix.landmarks) == {lm.id for lm, _, _ in vis}
        assert all(o.used for o in res.observations)
        for o in res.observations:
            lm = next(lm for lm, _, _ in vis if lm.id == o.landmark_id)
            assert o.detection.cls == lm.cls and o.measurement.sigma_m == pytest.approx(0.01 * o.measurement.range_m)
            x1, y1, x2, y2 = o.detection.box
            assert 0 <= x1 < x2 <= 640 and 0 <= y1 < y2 <= 480
    assert fixes >= 30


def test_resection_option_gives_the_exact_pose_also_where_trilateration_refuses(battlefield, rig):
    config = dataclasses.replace(
        LanBLocConfig.for_detection_range(battlefield.camera.max_range_m), fix_method="resection"
    )
    model = SensorModel(battlefield, EXACT, rig, config=config)
    poses = [p for p in path_poses(battlefield, 40, seed=21, heading_sd=0.2) if len(model.visible(p)) >= 3]
    assert len(poses) >= 15
    for pose in poses:
        res = model.observe(pose, np.random.default_rng(0), prior=pose)
        assert isinstance(res.fix, Fix) and res.fix.method == "resection", res.fix
        assert math.dist(res.fix.position, pose[:2]) < 1e-6
        assert math.remainder(res.heading - pose[2], math.tau) == pytest.approx(0.0, abs=1e-9)
        assert res.heading_sigma == pytest.approx(math.sqrt(res.fix.pose_covariance[2, 2]))


def test_noise_statistics_follow_the_parameters(battlefield, rig):
    params = dataclasses.replace(KNOWN, p_confuse=(0.0,))
    model = SensorModel(battlefield, params, rig)
    pose = next(p for p in path_poses(battlefield, 200, seed=22, heading_sd=0.1) if len(model.visible(p)) >= 4)
    vis = {lm.cls: (lm, r, b) for lm, r, b in model.visible(pose)}
    rng = np.random.default_rng(23)
    errs = {c: [] for c in vis}
    for _ in range(600):
        for o in model.observe(pose, rng, prior=pose).observations:
            _, r, b = vis[o.detection.cls]
            errs[o.detection.cls].append((o.measurement.range_m / r - 1.0, o.measurement.bearing_rad - b))
    for cls, (_, r, _) in vis.items():
        k = int(params.bin_index(r))
        e = np.array(errs[cls])
        assert len(e) / 600 == pytest.approx(params.p_detect[k], abs=0.05), cls
        assert e[:, 0].mean() == pytest.approx(params.range_bias_rel[k], abs=4 * params.range_sigma_rel[k] / 20)
        assert e[:, 0].std() == pytest.approx(params.range_sigma_rel[k], rel=0.15)
        assert e[:, 1].std() == pytest.approx(params.bearing_sigma_rad[k], rel=0.15)


def nis_mean(model, pose, draws: int, seed: int) -> tuple[float, int]:
    rng = np.random.default_rng(seed)
    nis = []
    for _ in range(draws):
        fix = model.observe(pose, rng, prior=pose).fix
        if isinstance(fix, Fix):
            e = np.array(fix.position) - np.array(pose[:2])
            nis.append(float(e @ np.linalg.solve(fix.covariance, e)))
    return float(np.mean(nis)), len(nis)


def test_fix_errors_consistent_with_covariance(battlefield, rig, exact_model):
    pose = next(
        p
        for p in path_poses(battlefield, 200, seed=24, heading_sd=0.1)
        if len(vis := exact_model.visible(p)) >= 4 and _spread_ratio(np.array([lm.position for lm, _, _ in vis])) > 0.3
    )  # well spread: a nearly collinear layout (spread 0.05-0.1) flips some fixes to its mirror image
    nominal = SensorModel(battlefield, SensorModelParams.nominal(), rig)
    mean, n = nis_mean(nominal, pose, 300, seed=25)
    assert n >= 200
    assert 1.4 < mean < 2.8  # chi-square with 2 degrees of freedom: mean 2 (std of the mean ~0.13 here)
    # Reported sigmas 3x too small: the same errors look 9x too large.
    over = dataclasses.replace(SensorModelParams.nominal(), reported_sigma_rel=(0.005, 0.0033, 0.0033, 0.005))
    mean_over, _ = nis_mean(SensorModel(battlefield, over, rig), pose, 100, seed=26)
    assert mean_over > 8.0


def test_too_few_or_collinear_landmarks_give_no_fix(battlefield, rig, exact_model):
    few = [p for p in path_poses(battlefield, 300, seed=27) if len(exact_model.visible(p)) < 3][:10]
    assert few
    for pose in few:
        res = exact_model.observe(pose, np.random.default_rng(1), prior=pose)
        assert isinstance(res.fix, NoFix) and res.fix.code == "too_few"
    from secnav.description.scenario import Landmark

    def scene(*landmarks):
        return dataclasses.replace(battlefield, landmarks=tuple(landmarks), obstacles=())

    line = scene(
        Landmark("L1", "mast", (70.0, 95.0)),
        Landmark("L2", "lighthouse", (80.0, 100.0)),
        Landmark("L3", "tower", (90.0, 105.0)),
    )
    model = SensorModel(line, EXACT, rig)
    pose = (50.0, 100.0, 0.0)
    assert len(model.visible(pose)) == 3
    res = model.observe(pose, np.random.default_rng(2))
    assert isinstance(res.fix, NoFix) and res.fix.code == "collinear"
    two = SensorModel(scene(*line.landmarks[:2]), EXACT, rig).observe(pose, np.random.default_rng(2))
    assert isinstance(two.fix, NoFix) and two.fix.code == "too_few" and len(two.observations) == 2
    tri = scene(*line.landmarks[:2], Landmark("L3", "tower", (85.0, 115.0)))
    ok = SensorModel(tri, EXACT, rig).observe(pose, np.random.default_rng(2))
    assert isinstance(ok.fix, Fix) and math.dist(ok.fix.position, pose[:2]) < 1e-6


def test_confusion_changes_the_class(battlefield, rig):
    params = dataclasses.replace(EXACT, p_confuse=(1.0,))
    model = SensorModel(battlefield, params, rig)
    pose = next(p for p in path_poses(battlefield, 200, seed=28, heading_sd=0.1) if len(model.visible(p)) >= 3)
    true_class = {round(r, 9): lm.cls for lm, r, _ in model.visible(pose)}  # exact ranges name the landmark
    res = model.observe(pose, np.random.default_rng(3), prior=pose)
    assert res.observations
    for o in res.observations:
        assert o.detection.cls != true_class[round(o.measurement.range_m, 9)]
