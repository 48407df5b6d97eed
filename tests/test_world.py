"""The MuJoCo world: every scene steps cleanly, the rover drives as specified, the cameras are exact."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from conftest import SCENES, with_camera

from secnav.description.camera import intrinsics
from secnav.description.scenario import load_scenario
from secnav.env import EnvConfig, make_env, true_pose
from secnav.world import rover as rover_parts
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

SCENE_FILES = sorted(SCENES.glob("*.yaml"))


@pytest.mark.parametrize("path", SCENE_FILES, ids=lambda p: p.stem)
def test_scene_compiles_and_steps_without_warnings(path):
    scenario = load_scenario(path)
    world = build_world(scenario)
    model, data = world.model, mujoco.MjData(world.model)
    data.qpos[:] = world.start_qpos
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(0)
    for _ in range(round(2.0 / scenario.timing.control_dt)):
        data.ctrl[:] = rng.uniform(-1.0, 1.0, 2) * world.rover.max_wheel_speed
        mujoco.mj_step(model, data, nstep=scenario.timing.substeps)
    warnings = {mujoco.mjtWarning(i).name: data.warning[i].number for i in range(len(data.warning))}
    assert not any(warnings.values()), warnings
    assert np.all(np.isfinite(data.qpos))
    up = data.xmat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, rover_parts.ROVER)].reshape(3, 3)[2, 2]
    assert up > 0.95, "the rover tipped over"
    x0, y0, _ = scenario.rover.start
    assert math.dist((x0, y0), data.qpos[:2]) < 2.0 * scenario.rover.limits.v_max * 2.0


# -- driving --------------------------------------------------------------------------------


def _drive(env, action, seconds):
    poses, times = [], []
    for _ in range(round(seconds / env.control_timestep())):
        ts = env.step(action)
        poses.append(true_pose(env.physics))
        times.append(float(ts.observation["time"]))
    return np.array(times), np.array(poses)


@pytest.fixture()
def blind_env(flat_ground):
    env = make_env(flat_ground, EnvConfig(time_limit_s=60.0))
    env.reset()
    yield env
    env.close()


def test_constant_wheel_speed_gives_expected_speed(blind_env, flat_ground):
    r = flat_ground.rover.wheel_radius_m
    w = 5.0  # rad/s -> 0.75 m/s, below v_max
    _drive(blind_env, np.array([w, w]), 3.0)  # past the acceleration ramp (0.75 / a = 1.5 s)
    t, poses = _drive(blind_env, np.array([w, w]), 3.0)
    speed = math.dist(poses[0, :2], poses[-1, :2]) / (t[-1] - t[0])
    # Tolerance 1 % (measured 0.35 % slow): contact softness and the servo's steady-state error.
    assert speed == pytest.approx(r * w, rel=0.01)
    assert abs(poses[-1, 2] - poses[0, 2]) < 0.01, "a straight command must not turn the rover"


def test_differential_wheel_speed_gives_expected_turn_rate(blind_env, flat_ground):
    r, track = flat_ground.rover.wheel_radius_m, flat_ground.rover.track_m
    wl, wr = 2.0, 4.0  # yaw rate r (wr - wl) / track = 0.5 rad/s, below m
    _drive(blind_env, np.array([wl, wr]), 2.0)
    t, poses = _drive(blind_env, np.array([wl, wr]), 3.0)
    yaw = np.unwrap(poses[:, 2])
    rate = (yaw[-1] - yaw[0]) / (t[-1] - t[0])
    # Tolerance 2 % (measured 0.1 %): point contacts at the nominal track; the casters are frictionless.
    assert rate == pytest.approx(r * (wr - wl) / track, rel=0.02)


def test_drive_limits_match_the_motion_model(blind_env, flat_ground):
    lim = flat_ground.rover.limits
    full = blind_env.action_spec().maximum
    t, poses = _drive(blind_env, np.array([full, full]), 1.0)
    speed_after_1s = math.dist(poses[-2, :2], poses[-1, :2]) / blind_env.control_timestep()
    assert speed_after_1s == pytest.approx(lim.a * 1.0, abs=0.08), "acceleration must be limited to a"
    _drive(blind_env, np.array([full, full]), 4.0)
    t, poses = _drive(blind_env, np.array([full, full]), 1.0)
    speed = math.dist(poses[0, :2], poses[-1, :2]) / (t[-1] - t[0])
    assert speed == pytest.approx(lim.v_max, rel=0.03)
    t, poses = _drive(blind_env, np.array([-full, full]), 2.0)
    rate = abs(np.diff(np.unwrap(poses[:, 2]))[-5:].mean()) / blind_env.control_timestep()
    assert rate <= lim.m * 1.03, "turn rate must be limited to the maneuverability m"


# -- cameras --------------------------------------------------------------------------------


def _view(world, target, distance, bearing=0.0):
    """MjData with the rover `distance` m from landmark `target`, facing it."""
    scenario = world.scenario
    lm = scenario.landmark(target)
    x = lm.position[0] - distance * math.cos(bearing)
    y = lm.position[1] - distance * math.sin(bearing)
    data = mujoco.MjData(world.model)
    data.qpos[:] = start_qpos(world.model, scenario, (x, y, bearing))
    mujoco.mj_forward(world.model, data)
    return data


def _world_vertices(model, data, geom):
    mesh = model.geom_dataid[geom]
    start, n = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    local = model.mesh_vert[start : start + n]
    return data.geom_xpos[geom] + local @ data.geom_xmat[geom].reshape(3, 3).T


@pytest.fixture(scope="module")
def camera_world(flat_ground):
    return build_world(with_camera(flat_ground, resolution=(320, 240)))


def test_intrinsics_follow_mujoco_fovy(camera_world):
    with StereoRig(camera_world.model) as rig:
        K = rig.K
    assert K[0, 0] == pytest.approx(120 / math.tan(math.radians(30)))
    assert K[1, 1] == K[0, 0] and (K[0, 2], K[1, 2]) == (160, 120)
    np.testing.assert_allclose(K, intrinsics(320, 240, 60.0))


@pytest.mark.parametrize("target,bearing", [("L5", math.pi / 2), ("L2", -math.pi / 2), ("L6", 0.0)])
def test_landmark_vertices_project_onto_its_segmentation(camera_world, target, bearing):
    model = camera_world.model
    data = _view(camera_world, target, 26.0, bearing)
    geom = camera_world.geom_id(f"landmark/{target}")
    with StereoRig(model) as rig:
        seg = rig.render_segmentation(data)
        pose = rig.pose(data, "left")
        uv, z = pose.world_to_pixel(rig.K, _world_vertices(model, data, geom))
    mask = (seg[..., 0] == geom) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
    assert mask.sum() > 200, "the landmark should be in view"
    assert np.all(z > 0)
    rows, cols = np.nonzero(mask)
    # Pixel (col, row) covers u in [col, col + 1): compare the silhouette's extent with the projection's.
    assert uv[:, 0].min() == pytest.approx(cols.min(), abs=1.5)
    assert uv[:, 0].max() == pytest.approx(cols.max() + 1, abs=1.5)
    assert uv[:, 1].min() == pytest.approx(rows.min(), abs=1.5)
    assert uv[:, 1].max() == pytest.approx(rows.max() + 1, abs=1.5)
    grown = mask.copy()  # every vertex of a closed mesh projects inside its silhouette
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            grown |= np.roll(np.roll(mask, dr, 0), dc, 1)
    inside = grown[np.clip(uv[:, 1].astype(int), 0, 239), np.clip(uv[:, 0].astype(int), 0, 319)]
    assert inside.mean() > 0.97  # sub-pixel parts (antennas, struts) need not rasterise


@pytest.mark.parametrize("distance", [6.0, 15.0, 35.0])
def test_rendered_depth_equals_ray_distance(camera_world, distance):
    model = camera_world.model
    data = _view(camera_world, "L5", distance, math.pi / 2)
    geom = camera_world.geom_id("landmark/L5")
    rover = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, rover_parts.ROVER)
    with StereoRig(model) as rig:
        depth = rig.render_depth(data)
        seg = rig.render_segmentation(data)
        pose, K = rig.pose(data, "left"), rig.K
    mask = seg[..., 0] == geom
    core = mask & np.roll(mask, 1, 0) & np.roll(mask, -1, 0) & np.roll(mask, 1, 1) & np.roll(mask, -1, 1)
    rows, cols = np.nonzero(core)
    assert len(rows) > 10
    pick = np.random.default_rng(0).choice(len(rows), size=min(60, len(rows)), replace=False)
    geomid = np.zeros(1, dtype=np.int32)
    errors = []
    for row, col in zip(rows[pick], cols[pick], strict=True):
        ray_cv = np.linalg.solve(K, [col + 0.5, row + 0.5, 1.0])  # z = 1 along the optical axis
        direction = pose.rotation_cv @ ray_cv
        dist = mujoco.mj_ray(model, data, pose.position, direction, None, 1, rover, geomid)
        assert geomid[0] == geom
        errors.append(depth[row, col] - dist)  # |direction| scales dist to z-depth already
    errors = np.abs(errors)
    assert np.median(errors) < 0.002 * distance + 0.005
    assert np.max(errors) < 0.01 * distance + 0.02


def test_changing_baseline_moves_only_the_right_camera(camera_world):
    world = build_world(camera_world.scenario)
    model = world.model
    data = _view(world, "L5", 12.0, math.pi / 2)
    arrays = {
        name: getattr(model, name).copy() for name in dir(model) if isinstance(getattr(model, name, None), np.ndarray)
    }
    with StereoRig(model) as rig:
        left0, right0 = rig.render(data)
        before_left, before_right = rig.pose(data, "left"), rig.pose(data, "right")
        assert rig.baseline == pytest.approx(world.scenario.camera.baseline_m)
        rig.set_baseline(0.45)
        mujoco.mj_forward(model, data)
        left1, right1 = rig.render(data)
        after_left, after_right = rig.pose(data, "left"), rig.pose(data, "right")
        right_id = rig.camera_id("right")
        assert rig.baseline == pytest.approx(0.45)
    changed = {n for n, a in arrays.items() if not np.array_equal(a, getattr(model, n))}
    assert changed == {"cam_pos"}
    diff = model.cam_pos - arrays["cam_pos"]
    assert np.count_nonzero(np.abs(diff).sum(axis=1)) == 1 and np.any(diff[right_id])
    np.testing.assert_array_equal(left0, left1)
    assert not np.array_equal(right0, right1)
    np.testing.assert_allclose(after_left.position, before_left.position)
    body_y = data.xmat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, rover_parts.ROVER)].reshape(3, 3)[:, 1]
    np.testing.assert_allclose(after_right.position - after_left.position, -0.45 * body_y, atol=1e-9)
    np.testing.assert_allclose(after_right.rotation, before_right.rotation)


def test_view_culling_does_not_change_the_images():
    """StereoRig skips landmarks and obstacles outside the view; the pixels must be the same as drawing all."""
    from conftest import BATTLEFIELD

    scenario = with_camera(load_scenario(BATTLEFIELD), resolution=(160, 120))
    world = build_world(scenario)
    model = world.model
    groups = model.geom_group.copy()
    rng = np.random.default_rng(5)
    with StereoRig(model) as culled, StereoRig(model) as full:
        full._static = full._static[:0]  # draws everything
        skipped = 0
        for path in scenario.safe_paths[:4]:
            for k in range(0, len(path.points), 3):
                x, y = path.points[k]
                data = mujoco.MjData(model)
                data.qpos[:] = start_qpos(model, scenario, (x, y, rng.uniform(-math.pi, math.pi)))
                mujoco.mj_forward(model, data)
                skipped += len(culled._outside_view(data))
                for a, b in zip(culled.render(data), full.render(data), strict=True):
                    np.testing.assert_array_equal(a, b)
    assert skipped > 0, "some landmarks must have been outside the view"
    np.testing.assert_array_equal(model.geom_group, groups)


def test_one_scene_update_serves_rgb_and_geom_labels(camera_world):
    """update_scene + render_rgb / render_geom_labels agree with the one-call renders; hide and only act on
    the scene alone and leave the model's geom groups as they were."""
    model = camera_world.model
    data = _view(camera_world, "L5", 15.0, math.pi / 2)
    geom = camera_world.geom_id("landmark/L5")
    groups = model.geom_group.copy()
    with StereoRig(model) as rig:
        seg = rig.render_segmentation(data)
        left, _ = rig.render(data)
        rig.update_scene(data, "left")
        rgb = rig.render_rgb()
        ids = rig.render_geom_labels()
        doubled = rig.render_geom_labels(2 * np.arange(model.ngeom))
        rig.update_scene(data, "left", hide=[geom])
        without = rig.render_geom_labels()
        rig.update_scene(data, "left", only=[geom])
        alone = rig.render_geom_labels()
    np.testing.assert_array_equal(ids, np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1))
    np.testing.assert_array_equal(doubled, np.where(ids >= 0, 2 * ids, -1))
    np.testing.assert_array_equal(rgb, left)
    assert (ids == geom).sum() > 200 and not (without == geom).any()
    assert set(np.unique(alone)) == {-1, geom}
    assert (alone == geom).sum() >= (ids == geom).sum() and np.all(alone[ids == geom] == geom)
    np.testing.assert_array_equal(model.geom_group, groups)
