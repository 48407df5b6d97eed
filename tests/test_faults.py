"""Fault and attack injection (docs/faults.md): each fault parses the same from the command line and a scenario
file, and really acts, in the MuJoCo world, the rendered images and the sensor model."""

from __future__ import annotations

import dataclasses
import json
import math

import mujoco
import numpy as np
import pytest
import yaml
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper as dm_wrapper

from secnav.cli import main
from secnav.description.faults import FaultSpecError, canonical_faults, faults_from_canonical, parse_fault
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import ScenarioError, load_scenario, scenario_from_dict
from secnav.episode import EpisodeConfig, rig_calibration, run_episode
from secnav.faults import HIDDEN_Z_M, FaultInjector, FaultPlan
from secnav.guidance.safe_path import build_safe_path
from secnav.perception.sensor_model import SensorModel, SensorModelParams
from secnav.sensors import ModelSensor, RenderedStereo
from secnav.world import rover as rover_parts
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

SCENE = load_scenario(DEFAULT_SCENARIO)
PATH = SCENE.path("pc1-p1")
GEOMETRY = build_safe_path(PATH)


# -- the spec ----------------------------------------------------------------------------------------------------
def test_cli_string_and_yaml_mapping_give_the_same_fault():
    text = "spoof=15,at=30,landmark=c01-mast,dir=90"
    tree = yaml.safe_load(SCENE_YAML)
    tree["faults"] = [
        text,
        {"spoof": 15, "at": 30, "landmark": "c01-mast", "dir": 90},
        {"false": 0.2, "at": "120m", "for": 5},  # YAML reads the key `false` as a boolean
    ]
    scenario = scenario_from_dict(tree, "scene.yaml")
    assert scenario.faults[0] == scenario.faults[1] == parse_fault(text)
    assert scenario.faults[2] == parse_fault("false=0.2,at=120m,for=5")
    assert faults_from_canonical(canonical_faults(scenario.faults)) == scenario.faults


SCENE_YAML = DEFAULT_SCENARIO.read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("item", "field", "words"),
    [
        ("spoof=-3", "faults[0].spoof", "(0, 500]"),
        ({"blind": 10, "at": "3x"}, "faults[0].at", "expected a number"),
        ("slip=0.3,at=20", "faults[0].at", "distance along the path"),
        ("spoof=5,landmark=nope", "faults[0].landmark", "no landmark"),
        ("drop=1.5", "faults[0].drop", "[0, 1]"),
        ("spoof=5,mode=black", "faults[0].mode", "unknown key"),
        (7, "faults[0]", "expected NAME=VALUE"),
    ],
)
def test_bad_faults_in_a_scenario_name_file_field_and_range(item, field, words):
    tree = yaml.safe_load(SCENE_YAML)
    tree["faults"] = [item]
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(tree, "scene.yaml")
    assert err.value.file == "scene.yaml" and err.value.field == field and words in err.value.message


@pytest.mark.parametrize(
    ("arg", "words"),
    [("spoof=-1", "(0, 500]"), ("wobble=3", "unknown fault"), ("drop=nan", "finite"), ("remove=2", "no value")],
)
def test_bad_fault_on_the_command_line_exits_2_with_one_line(arg, words, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--perception", "model", "--fault", arg, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert "--fault" in lines[-1] and words in lines[-1]
    assert not (tmp_path / "x").exists()


def test_unknown_landmark_on_the_command_line_exits_2(capsys, tmp_path):
    assert main(["run", "--perception", "model", "--fault", "remove,landmark=L99", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "L99" in err[0]


def test_parse_errors_name_the_key():
    with pytest.raises(FaultSpecError) as err:
        parse_fault("kidnap=3,dir=400")
    assert err.value.field == "dir" and "[-360, 360]" in err.value.message


# -- the world ---------------------------------------------------------------------------------------------------
def _injected(faults: str, scenario=SCENE, sensor_kind: str = "model", resolution=(160, 120)):
    """A physics with the faults' injector as its sensor, the rover at the path's start (no env loop)."""
    scenario = dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, resolution=resolution))
    specs = faults_from_canonical(faults)
    plan = FaultPlan(scenario, specs, GEOMETRY, 1.0, rig_calibration(scenario).horizontal_fov_rad)
    world = build_world(plan.world_scenario(scenario), extend=plan.extend_spec)
    physics = dm_mujoco.Physics.from_model(dm_wrapper.MjModel(world.model))
    rng = np.random.default_rng(0)
    if sensor_kind == "model":
        inner = ModelSensor(SensorModel(scenario, SensorModelParams.nominal(), rig_calibration(scenario)), rng)
    else:
        inner = RenderedStereo(world.model)
    injector = FaultInjector(plan, world, inner, rng)
    with physics.reset_context():
        physics.data.qpos[:] = start_qpos(world.model, scenario, PATH.start_pose)
        injector.reset(physics)
    return plan, world, physics, injector


def test_spoof_moves_the_landmark_geom_by_the_distance_at_its_time():
    _plan, world, physics, injector = _injected("spoof=15,at=2,landmark=c02-lighthouse,dir=90")
    gid = world.geom_id("landmark/c02-lighthouse")
    before = world.model.geom_pos[gid].copy()
    injector.observe(physics, capture=True)  # t = 0: not yet
    np.testing.assert_array_equal(world.model.geom_pos[gid], before)
    physics.data.time = 2.0
    injector.observe(physics, capture=True)
    np.testing.assert_allclose(world.model.geom_pos[gid] - before, [0.0, 15.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(physics.data.geom_xpos[gid], world.model.geom_pos[gid])
    lm = SCENE.landmark("c02-lighthouse")
    truth = {t.id: t.position for t in injector.true_landmarks()}
    assert truth["c02-lighthouse"] == pytest.approx((lm.position[0], lm.position[1] + 15.0))
    # The sensor model now sees the moved landmark; the identity step still holds the map's position.
    sm = injector.sensor.sensor_model
    assert sm.visibility.landmark_xy[[r.id for r in sm.visibility.landmarks].index("c02-lighthouse")][1] == (
        pytest.approx(lm.position[1] + 15.0)
    )
    assert dict((r.id, r.position) for r in sm.landmarks)["c02-lighthouse"] == tuple(lm.position)
    assert injector.summary()[0]["active_from_s"] == 2.0


def test_spoof_ramp_creeps_at_its_speed_and_stops_at_max():
    _plan, world, physics, injector = _injected("spoof_ramp=0.5,at=1,landmark=c01-mast,dir=0,max=2")
    gid = world.geom_id("landmark/c01-mast")
    x0 = world.model.geom_pos[gid, 0]
    for t, expect in ((1.0, 0.0), (3.0, 1.0), (4.0, 1.5), (10.0, 2.0)):
        physics.data.time = t
        injector.observe(physics, capture=False)
        assert world.model.geom_pos[gid, 0] - x0 == pytest.approx(expect)


def test_remove_hides_and_decoy_shows_a_copy_of_the_class():
    _plan, world, physics, injector = _injected("remove,landmark=c01-mast;decoy=12,landmark=c02-windmill,dir=180")
    lm_gid = world.geom_id("landmark/c01-mast")
    decoy = world.geom_id("fault/decoy1")
    src = world.geom_id("landmark/c02-windmill")
    assert world.model.geom_pos[decoy, 2] < HIDDEN_Z_M / 2  # placed below ground at build time ...
    injector.observe(physics, capture=True)  # ... and both act from t = 0
    assert world.model.geom_pos[lm_gid, 2] < HIDDEN_Z_M / 2
    assert world.model.geom_dataid[decoy] == world.model.geom_dataid[src]  # the same mesh
    np.testing.assert_allclose(world.model.geom_pos[decoy], world.model.geom_pos[src] - [12.0, 0.0, 0.0], atol=1e-6)
    ids = [t.id for t in injector.true_landmarks()]
    assert "c01-mast" not in ids and "decoy1" in ids


def test_kidnap_displaces_the_true_pose_once():
    _plan, world, physics, injector = _injected("kidnap=3,at=1,dir=0")
    adr = int(world.model.jnt_qposadr[mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, "rover/root")])
    x0 = float(physics.data.qpos[adr])
    physics.data.time = 1.0
    injector.observe(physics, capture=False)
    assert physics.data.qpos[adr] - x0 == pytest.approx(3.0)
    assert physics.named.data.xpos[rover_parts.ROVER][0] - x0 == pytest.approx(3.0, abs=1e-6)
    injector.observe(physics, capture=False)
    assert physics.data.qpos[adr] - x0 == pytest.approx(3.0)  # once only


def test_slip_patch_makes_wheel_odometry_and_the_true_distance_diverge():
    # The rover drives the path's first metres on a patch starting at 0 m: with friction 0.02 the wheels spin.
    def driven(faults: str) -> tuple[float, float]:
        result = run_episode(
            SCENE,
            EpisodeConfig(path_id="pc1-p1", perception="model", time_limit_s=6.0, faults=faults_from_canonical(faults)),
        )
        eff = result.summary.faults[0]["effect"]
        return eff["odometry_m"], eff["true_m"]

    odo_slip, true_slip = driven("slip=0.02,at=0m,len=30")
    odo_ok, true_ok = driven("slip=1.2,at=0m,len=30")  # the wheels' own friction: no slip
    assert odo_ok == pytest.approx(true_ok, rel=0.05)
    assert odo_slip > 1.5 * true_slip + 0.2  # wheel odometry over-reads what the rover really drove


def test_blind_and_drop_in_model_perception_count_frames_and_give_no_fix():
    result = run_episode(
        SCENE,
        EpisodeConfig(
            path_id="pc1-p1",
            perception="model",
            time_limit_s=6.0,
            faults=faults_from_canonical("blind=2,at=1;drop=1,at=4"),
        ),
    )
    blind, drop = result.summary.faults
    assert blind["effect"]["frames_blinded"] == 10  # 2 s at 5 Hz
    assert drop["effect"]["frames_dropped"] == drop["effect"]["frames"] > 0
    t = result.t
    assert np.all(np.isnan(result.fix[(t >= 1.0) & (t < 3.0)]))
    assert np.all(np.isnan(result.fix[t >= 4.0]))
    assert np.any(~np.isnan(result.fix[t < 1.0]))


def test_no_fault_specs_leave_the_episode_unchanged():
    # Faults with no effect (rates 0, a decoy after the end, the wheels' own friction) change no draw.
    clean = run_episode(SCENE, EpisodeConfig(path_id="pc1-p1", perception="model", time_limit_s=5.0))
    inert = "miss=0;false=0;confuse=0;drop=0;decoy=20,at=999;slip=1.2,at=0m"
    faulted = run_episode(
        SCENE,
        EpisodeConfig(path_id="pc1-p1", perception="model", time_limit_s=5.0, faults=faults_from_canonical(inert)),
    )
    np.testing.assert_array_equal(clean.truth, faulted.truth)
    np.testing.assert_array_equal(clean.estimate, faulted.estimate)
    assert "faults" not in clean.summary.to_dict() and len(faulted.summary.to_dict()["faults"]) == 6


# -- the sensor model --------------------------------------------------------------------------------------------
def _quiet_model(scenario=SCENE) -> SensorModel:
    p = SensorModelParams.nominal()
    quiet = dataclasses.replace(
        p, p_detect=(1.0,) * 4, range_sigma_rel=(1e-6,) * 4, bearing_sigma_rad=(1e-7,) * 4, fit_info={}
    )
    return SensorModel(scenario, quiet, rig_calibration(scenario))


def test_model_baseline_error_scales_camera_ranges_by_the_stereo_factor():
    sm = _quiet_model()
    pose = PATH.start_pose
    idx, r0, _b0, d_cam, b_cam = sm.visibility.indices(pose)
    e = 1.1
    sm.set_truth(SCENE.landmarks, range_scale=1.0 / e)
    r, _b, d = sm._scaled_from_camera(pose, d_cam, b_cam)
    np.testing.assert_allclose(d, d_cam / e)  # Z = f B_cal / d with d = f (e B_cal) / Z_true
    res = sm.observe(pose, np.random.default_rng(0), prior=pose)
    ranges = {o.landmark_id: o.measurement.range_m for o in res.observations if o.landmark_id}
    for j, i in enumerate(idx):
        lm_id = sm.landmarks[i].id
        if lm_id in ranges:
            assert ranges[lm_id] == pytest.approx(r[j], rel=1e-4)
            assert ranges[lm_id] < r0[j]


def test_model_detector_faults_and_false_detections_ranged_from_the_box():
    sm = _quiet_model()
    pose = PATH.start_pose
    seen = sm.observe(pose, np.random.default_rng(0), prior=pose)
    assert seen.fix is not None
    none = sm.observe(pose, np.random.default_rng(0), prior=pose, edit=lambda d, size: [])
    assert none.observations == [] or all(o.landmark_id is None for o in none.observations)
    from secnav.perception.detection_faults import false_detection

    det = false_detection(1.0, np.random.default_rng(3), sm.class_ids, sm.rig.image_size)
    rb = sm._ground_range(det)
    f, cy = sm.rig.K[0, 0], sm.rig.K[1, 2]
    assert rb.z_depth_m == pytest.approx(min(f * sm.mast_height_m / (det.box[3] - cy), sm.max_range_m))


# -- rendered ----------------------------------------------------------------------------------------------------
def _landmark_depth(rig: StereoRig, physics, gid: int) -> float:
    depth = rig.render_depth(physics.data.ptr)
    seg = rig.render_segmentation(physics.data.ptr)
    mask = (seg[..., 0] == gid) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
    assert mask.sum() > 20, "the landmark is not in view"
    return float(np.median(depth[mask]))


def test_rendered_spoof_moves_the_landmark_in_the_depth_image():
    # Move the landmark straight away from the camera along its line of sight: its depth grows by D cos(bearing).
    target = "c02-lighthouse"
    x, y, th = PATH.start_pose
    lm = SCENE.landmark(target)
    dir_deg = math.degrees(math.atan2(lm.position[1] - y, lm.position[0] - x))
    _plan, world, physics, injector = _injected(f"spoof=6,at=1,landmark={target},dir={dir_deg}", sensor_kind="model")
    rig = StereoRig(world.model)
    try:
        gid = world.geom_id(f"landmark/{target}")
        physics.forward()
        before = _landmark_depth(rig, physics, gid)
        physics.data.time = 1.0
        injector.observe(physics, capture=True)
        after = _landmark_depth(rig, physics, gid)
    finally:
        rig.close()
    bearing = math.atan2(lm.position[1] - y, lm.position[0] - x) - th
    assert after - before == pytest.approx(6.0 * math.cos(bearing), abs=0.6)


def test_rendered_blind_frames_are_black_or_saturated():
    _, _world, physics, injector = _injected("blind=1,at=0;blind=5,at=2,mode=saturated", sensor_kind="rendered")
    try:
        physics.forward()
        obs = injector.observe(physics, capture=True)
        assert obs["left"].max() == 0 and obs["right"].max() == 0
        physics.data.time = 1.5
        obs = injector.observe(physics, capture=True)
        assert obs["left"].std() > 0  # between the two faults: a real image
        physics.data.time = 2.5
        obs = injector.observe(physics, capture=True)
        assert obs["left"].min() == 255
    finally:
        injector.close()


def test_rendered_baseline_error_puts_the_right_camera_at_the_true_baseline():
    _, world, _physics, _ = _injected("baseline_error=1.2", sensor_kind="model")
    left = world.model.cam_pos[world.model.camera(rover_parts.LEFT_CAMERA).id]
    right = world.model.cam_pos[world.model.camera(rover_parts.RIGHT_CAMERA).id]
    assert left[1] - right[1] == pytest.approx(1.2 * SCENE.camera.baseline_m)
    assert rig_calibration(SCENE).baseline_m == SCENE.camera.baseline_m  # the rover keeps its calibration


def _stereo_range(faults: str, target: str, resolution=(320, 240)) -> float:
    """The stereo stage of LanBLoc (SGBM over the landmark's box, range with the rover's calibrated baseline) on
    a pair rendered by a world built with ``faults``; the box comes from the segmentation (no detector)."""
    from secnav.perception.stereo import StereoConfig, disparity, landmark_range, load_stereo_params, match_scale

    _, world, physics, _ = _injected(faults, sensor_kind="model", resolution=resolution)
    params = load_stereo_params(resolution=resolution)
    config = params.apply(StereoConfig())
    cal = rig_calibration(dataclasses.replace(SCENE, camera=dataclasses.replace(SCENE.camera, resolution=resolution)))
    rig = StereoRig(world.model)
    try:
        physics.forward()
        left, right = rig.render(physics.data.ptr)
        seg = rig.render_segmentation(physics.data.ptr)
    finally:
        rig.close()
    mask = (seg[..., 0] == world.geom_id(f"landmark/{target}")) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
    rows, cols = np.nonzero(mask)
    box = (float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1))
    scale = match_scale(box, config, left.shape[0])
    disp = disparity(left, right, config, box, scale)
    cls = SCENE.landmark(target).cls
    return landmark_range(disp, box, cal.K, cal.baseline_m, params.landmark_sizes[cls], config, scale=scale).range_m


def test_rendered_baseline_error_biases_stereo_ranges_by_the_predicted_factor():
    # Range = f B_cal / d and d = f B_true / Z: a rig 1.2 times wider than calibrated reads ranges 1/1.2 as long.
    nominal = _stereo_range("miss=0", "c02-lighthouse")
    wide = _stereo_range("baseline_error=1.2", "c02-lighthouse")
    assert wide / nominal == pytest.approx(1 / 1.2, rel=0.04)


# -- the command line and the sweep ------------------------------------------------------------------------------
def test_run_with_faults_writes_the_faults_section(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "--path", "pc1-p1", "--perception", "model", "--time-limit", "2", "--quiet", "--out", str(out)]
    main([*args, "--fault", "drop=1,at=1", "--fault", "kidnap=2,at=1.5"])
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert list(summary)[-1] == "faults" and summary["config"]["faults"] == ["drop=1,at=1s", "kidnap=2,at=1.5s"]
    drop, kidnap = summary["faults"]
    assert drop["active_from_s"] == 1.0 and drop["effect"]["frames_dropped"] == drop["effect"]["frames"] == 6  # 1..2 s
    rows = (out / "trajectory.csv").read_text(encoding="utf-8").splitlines()[1:]
    assert all(r.split(",")[7] == "" for r in rows if float(r.split(",")[0]) >= 1.0)  # no fix once frames are lost
    assert kidnap["effect"]["done"] and math.dist(kidnap["effect"]["from_xy"], kidnap["effect"]["to_xy"]) == (
        pytest.approx(2.0)
    )
    assert "fault drop=1,at=1s: active from 1.0 s" in capsys.readouterr().out


def test_a_sweep_carries_its_faults_into_every_episode_and_row(tmp_path):
    from secnav import sweep

    specs = sweep.expand_grid(DEFAULT_SCENARIO, ["pc1-p1"], ("ekf",), trials=1, time_limit_s=2.0, faults="drop=1")
    assert specs[0].faults == "drop=1" and specs[0].key[sweep.KEY_FIELDS.index("faults")] == "drop=1"
    (row,) = sweep.run_sweep(specs, tmp_path / "results.csv", backend="serial")
    assert row["faults"] == "drop=1" and int(row["fixes"]) == 0
    clean = sweep.expand_grid(DEFAULT_SCENARIO, ["pc1-p1"], ("ekf",), trials=1, time_limit_s=2.0)
    assert sweep.fingerprint(clean) != sweep.fingerprint(specs)
    assert all("faults" not in sweep._fingerprinted(s) for s in clean)  # old sweeps keep their digest


def test_model_decoy_in_view_is_what_the_model_ranges():
    sm = _quiet_model()
    pose = PATH.start_pose
    idx, r0, b0, _, _ = sm.visibility.indices(pose)
    real = sm.landmarks[int(idx[0])]
    lm = SCENE.landmark(real.id)
    # Beside it (not hidden behind it), towards the middle of the view.
    across = np.array([-math.sin(pose[2] + b0[0]), math.cos(pose[2] + b0[0])]) * -np.sign(b0[0])
    place = np.array(lm.position) + 4.0 * across
    decoy = dataclasses.replace(lm, id="decoy0", position=tuple(place))
    sm.set_truth([decoy, *SCENE.landmarks])
    res = sm.observe(pose, np.random.default_rng(0), prior=pose)
    (obs,) = [o for o in res.observations if o.detection.cls == real.cls]
    expected = math.dist(pose[:2], place)
    assert abs(expected - r0[0]) > 0.1  # the two are told apart by their range
    assert obs.measurement.range_m == pytest.approx(expected, abs=0.01)
