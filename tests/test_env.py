"""The dm_control environment: dm_env's own conformance tests, and what the observations carry."""

from __future__ import annotations

import unittest

import numpy as np
import pytest
from conftest import PROVING_GROUND, with_camera
from dm_env import test_utils

from secnav.description.scenario import load_scenario
from secnav.env import EnvConfig, make_env, true_pose


def _scenario():
    return with_camera(load_scenario(PROVING_GROUND), resolution=(64, 48))


class RoverEnvironmentConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    """dm_env.test_utils.EnvironmentTestMixin: specs, step types, resets, end of episode."""

    def make_object_under_test(self):
        # A short time limit so make_action_sequence reaches the end of an episode.
        return make_env(_scenario(), EnvConfig(path_id="pg-1", time_limit_s=1.0), rng=np.random.default_rng(3))

    def make_action_sequence(self):
        for _ in range(25):
            yield self.make_action()


@pytest.fixture()
def env():
    e = make_env(_scenario(), EnvConfig(path_id="pg-1", time_limit_s=5.0), rng=np.random.default_rng(1))
    yield e
    e.close()


def test_images_arrive_on_capture_ticks_only(env):
    ts = env.reset()
    assert ts.observation["capture"]
    assert ts.observation["left"].shape == (48, 64, 3)
    captures = []
    for _ in range(6):
        ts = env.step(np.array([3.0, 3.0]))
        captures.append(bool(ts.observation["capture"]))
    assert captures == [False, True, False, True, False, True]  # 5 Hz capture, 10 Hz control


def test_starts_at_the_path_start_and_odometry_counts_wheel_turns(env):
    scenario = _scenario()
    x0, y0, th0 = scenario.path("pg-1").start_pose
    env.reset()
    x, y, th = true_pose(env.physics)
    assert (x, y) == pytest.approx((x0, y0), abs=0.01) and th == pytest.approx(th0, abs=1e-3)
    for _ in range(20):
        ts = env.step(np.array([4.0, 4.0]))
    x1, y1, _ = true_pose(env.physics)
    travelled = np.hypot(x1 - x, y1 - y)
    wheel_arc = ts.observation["wheel_angles"].mean() * scenario.rover.wheel_radius_m
    assert wheel_arc == pytest.approx(travelled, rel=0.03)
    tick = 2 * np.pi / scenario.rover.encoder_ticks_per_rev
    np.testing.assert_allclose(ts.observation["wheel_angles"] / tick, np.round(ts.observation["wheel_angles"] / tick))


def test_same_seed_same_observations():
    def run(seed):
        e = make_env(_scenario(), EnvConfig(path_id="pg-1"), rng=np.random.default_rng(seed))
        e.reset()
        out = [e.step(np.array([2.0, 3.0])).observation for _ in range(5)]
        e.close()
        return out

    a, b, c = run(7), run(7), run(8)
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    assert any(oa["gyro_z"] != oc["gyro_z"] for oa, oc in zip(a, c, strict=True))


def test_bad_action_is_rejected(env):
    env.reset()
    with pytest.raises(ValueError, match="wheel speeds"):
        env.step(np.array([np.nan, 1.0]))
