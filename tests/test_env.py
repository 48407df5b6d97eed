"""The dm_control environment: dm_env's own conformance tests on every scene and sensor, and what the
observations carry."""

from __future__ import annotations

import functools
import itertools
import unittest
from pathlib import Path

import numpy as np
import pytest
from conftest import PROVING_GROUND, with_camera
from dm_env import test_utils

from secnav.description.resources import scenes
from secnav.description.scenario import Scenario, load_scenario
from secnav.env import EnvConfig, RoverEnvironment, make_env, true_pose
from secnav.episode import PERCEPTIONS, rig_calibration
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.sensors import ModelSensor, RenderedStereo
from secnav.world.build import World, build_world

SMALL = (64, 48)


@functools.cache
def _scenario(scene: Path) -> Scenario:
    return with_camera(load_scenario(scene), resolution=SMALL)


@functools.cache
def _world(scene: Path) -> World:
    return build_world(_scenario(scene))


@functools.cache
def _sensor_model(scene: Path) -> SensorModel:
    scenario = _scenario(scene)
    return SensorModel(scenario, load_sensor_model(), rig_calibration(scenario))


def _env(scene: Path, perception: str | None, seed: int = 0, time_limit_s: float = 5.0) -> RoverEnvironment:
    """An env on ``scene`` at its first safe path; ``perception`` None: odometry only."""
    scenario, world = _scenario(scene), _world(scene)
    rng = np.random.default_rng(seed)
    sensor = None
    if perception == "rendered":
        sensor = RenderedStereo(world.model)
    elif perception == "model":
        sensor = ModelSensor(_sensor_model(scene), rng)
    config = EnvConfig(path_id=scenario.safe_paths[0].id, time_limit_s=time_limit_s)
    return make_env(scenario, config, rng, world, sensor)


def _conformance_case(scene: Path, perception: str) -> type:
    class Case(test_utils.EnvironmentTestMixin, unittest.TestCase):
        """dm_env.test_utils.EnvironmentTestMixin: specs, step types, resets, end of episode."""

        def make_object_under_test(self):
            # A 1 s time limit so make_action_sequence runs past the end of an episode.
            return _env(scene, perception, seed=3, time_limit_s=1.0)

        def make_action_sequence(self):
            for _ in range(25):
                yield self.make_action()

    Case.__name__ = Case.__qualname__ = f"TestConformance_{scene.stem}_{perception}"
    return Case


for _scene in scenes():
    for _perception in PERCEPTIONS:
        _case = _conformance_case(_scene, _perception)
        globals()[_case.__name__] = _case
del _scene, _perception, _case


def _drive(env: RoverEnvironment, ticks: int, action=(3.0, 3.2)) -> list:
    out = [env.reset()]
    out += [env.step(np.array(action)) for _ in range(ticks)]
    return out


def test_the_pair_is_rendered_on_capture_ticks_and_held_in_between():
    env = _env(PROVING_GROUND, "rendered")
    steps = _drive(env, 8)
    env.close()
    every = _scenario(PROVING_GROUND).capture_every
    assert [bool(ts.observation["capture"]) for ts in steps] == [i % every == 0 for i in range(len(steps))]
    for prev, ts in itertools.pairwise(steps):
        same = all(np.array_equal(prev.observation[k], ts.observation[k]) for k in ("left", "right"))
        # The rover moves, so a new capture shows a new view; between captures the last pair is held.
        assert same != bool(ts.observation["capture"])


def test_model_sensor_fixes_the_true_position_on_capture_ticks_only():
    env = _env(PROVING_GROUND, "model")
    sensor = env.task.sensor
    ts, fixes = env.reset(), 0
    for _ in range(20):
        obs, result = ts.observation, sensor.last_result
        if not obs["capture"]:
            assert result is None and not obs["fix_ok"] and np.isnan(obs["fix_xy"]).all()
        elif result.ok:
            fixes += 1
            assert obs["fix_ok"]
            np.testing.assert_array_equal(obs["fix_xy"], result.fix.position)
            # The fix scatters about the true position as its covariance says (chi-square, 2 dof, 99.9 %).
            err = obs["fix_xy"] - np.asarray(true_pose(env.physics)[:2])
            assert err @ np.linalg.solve(obs["fix_cov"], err) < 13.8
        else:
            assert not obs["fix_ok"]
        ts = env.step(np.array([3.0, 3.2]))
    env.close()
    assert fixes > 0


def test_model_sensor_lists_the_landmarks_its_fix_used():
    """lm_* entries: the used observations of the sensor's own result, by database index, padded to the map."""
    env = _env(PROVING_GROUND, "model")
    sensor = env.task.sensor
    ids = [lm.id for lm in sensor.sensor_model.landmarks]
    ts, seen = env.reset(), 0
    for _ in range(20):
        obs, result = ts.observation, sensor.last_result
        n, n_ranged = int(obs["lm_count"]), int(obs["lm_ranged"])
        assert obs["lm_index"].shape == (len(ids),) and (obs["lm_index"][n_ranged:] == -1).all()
        assert np.isnan(obs["lm_range_m"][n_ranged:]).all()
        used = [o for o in result.observations if o.used] if result is not None and result.ok else []
        assert n == len(used)
        # After the used ones, the identified and ranged landmarks the fix left out (the range-scale defence's).
        observed = result.observations if result is not None else ()
        ranged = [o for o in observed if o.landmark_id is not None and hasattr(o.measurement, "range_m")]
        unused = [o for o in ranged if not (o.used and result.ok)]
        assert n_ranged == len(used) + len(unused)
        for k, o in enumerate(used + unused):
            assert ids[obs["lm_index"][k]] == o.landmark_id
            assert obs["lm_range_m"][k] == o.measurement.range_m
            assert obs["lm_bearing_rad"][k] == o.measurement.bearing_rad
            assert obs["lm_sigma_m"][k] == o.measurement.sigma_m
        seen += n
        ts = env.step(np.array([3.0, 3.2]))
    env.close()
    assert seen > 0


def test_model_sensor_leaves_the_gyro_noise_as_it_is():
    """The sensor model draws from its own child generator: the gyro's draws are the same with or without it."""

    def gyro(perception):
        env = _env(PROVING_GROUND, perception, seed=5)
        readings = [float(ts.observation["gyro_z"]) for ts in _drive(env, 10)]
        env.close()
        return readings

    assert gyro("model") == gyro(None)


def test_starts_at_the_path_start_and_odometry_counts_wheel_turns():
    scenario = _scenario(PROVING_GROUND)
    env = _env(PROVING_GROUND, None)
    x0, y0, th0 = scenario.safe_paths[0].start_pose
    env.reset()
    x, y, th = true_pose(env.physics)
    assert (x, y) == pytest.approx((x0, y0), abs=0.01) and th == pytest.approx(th0, abs=1e-3)
    for _ in range(20):
        ts = env.step(np.array([4.0, 4.0]))
    x1, y1, _ = true_pose(env.physics)
    env.close()
    travelled = np.hypot(x1 - x, y1 - y)
    wheel_arc = ts.observation["wheel_angles"].mean() * scenario.rover.wheel_radius_m
    assert wheel_arc == pytest.approx(travelled, rel=0.03)
    tick = 2 * np.pi / scenario.rover.encoder_ticks_per_rev
    np.testing.assert_allclose(ts.observation["wheel_angles"] / tick, np.round(ts.observation["wheel_angles"] / tick))


@pytest.mark.parametrize("perception", PERCEPTIONS)
def test_same_seed_same_observations(perception):
    def run(seed):
        env = _env(PROVING_GROUND, perception, seed=seed)
        out = [ts.observation for ts in _drive(env, 5, action=(2.0, 3.0))]
        env.close()
        return out

    a, b, c = run(7), run(7), run(8)
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    assert any(oa["gyro_z"] != oc["gyro_z"] for oa, oc in zip(a, c, strict=True))


def test_a_rig_on_another_model_is_refused():
    scenario = _scenario(PROVING_GROUND)
    other = build_world(scenario)
    env = make_env(scenario, EnvConfig(), np.random.default_rng(0), _world(PROVING_GROUND), RenderedStereo(other.model))
    with pytest.raises(ValueError, match="another model"):
        env.reset()
    env.close()


def test_bad_action_is_rejected():
    env = _env(PROVING_GROUND, None)
    env.reset()
    with pytest.raises(ValueError, match="wheel speeds"):
        env.step(np.array([np.nan, 1.0]))
    env.close()
