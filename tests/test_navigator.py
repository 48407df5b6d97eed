"""The navigator sees only the rover's observations: never the environment, its physics or ground truth."""

from __future__ import annotations

import gc
import types
from collections.abc import Iterator, Mapping
from typing import Any

import mujoco
import numpy as np
import pytest
from conftest import PROVING_GROUND
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control

from secnav.description.scenario import load_scenario
from secnav.env import EnvConfig, RoverTask, make_env
from secnav.episode import PERCEPTIONS, rig_calibration
from secnav.guidance.safe_path import build_safe_path
from secnav.navigator import Navigator
from secnav.perception.lanbloc import LanBLoc
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.sensors import ModelSensor, RenderedStereo
from secnav.world.build import World, build_world

TICKS = 30
# What holds ground truth or hands it out: none of it may be reachable from the navigator.
GROUND_TRUTH_HOLDERS = (
    control.Environment,
    dm_mujoco.Physics,
    mujoco.MjData,
    mujoco.MjModel,
    RoverTask,
    World,
    ModelSensor,
    RenderedStereo,
)


class ObservationOnly(Mapping):
    """The observation entries the env declared, and nothing else: any other key raises (also via ``get`` and
    ``in``), and it is a plain mapping, not a view of the env."""

    def __init__(self, observation: Mapping[str, Any], declared: Mapping[str, Any]) -> None:
        self._entries = {k: np.copy(observation[k]) for k in declared}

    def __getitem__(self, key: str) -> Any:
        if key not in self._entries:
            raise AssertionError(f"the navigator read {key!r}, which the observation does not declare")
        return self._entries[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self[key]  # Mapping.get would turn the error into the default

    def __contains__(self, key: object) -> bool:
        self[key]  # raises for an undeclared key
        return True

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)


def _navigator(scenario, perception: str) -> Navigator:
    path = scenario.safe_paths[0]
    localizer = LanBLoc.from_scenario(scenario, rig=rig_calibration(scenario)) if perception == "rendered" else None
    return Navigator(scenario, build_safe_path(path), path.start_pose, localizer)


def _closed_loop(scenario, perception: str, navigator: Navigator) -> tuple[list[ObservationOnly], list[np.ndarray]]:
    world = build_world(scenario)
    rng = np.random.default_rng(11)
    if perception == "rendered":
        sensor = RenderedStereo(world.model)
    else:
        sensor = ModelSensor(SensorModel(scenario, load_sensor_model(), rig_calibration(scenario)), rng)
    env = make_env(scenario, EnvConfig(path_id=scenario.safe_paths[0].id), rng, world, sensor)
    declared = env.observation_spec()
    observations, actions = [], []
    ts = env.reset()
    for _ in range(TICKS):
        obs = ObservationOnly(ts.observation, declared)
        action = navigator.act(obs)
        observations.append(obs)
        actions.append(action.copy())
        ts = env.step(action)
    env.close()
    return observations, actions


def _reachable(root: object) -> Iterator[object]:
    """Every object reachable from ``root`` through its references, modules, classes and code left out."""
    skip = (types.ModuleType, type, types.FunctionType, types.BuiltinFunctionType, types.CodeType)
    seen, stack = set(), [root]
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, skip):
            continue
        seen.add(id(obj))
        yield obj
        stack.extend(gc.get_referents(obj))


@pytest.mark.parametrize("perception", PERCEPTIONS)
def test_the_navigator_acts_on_observations_alone(perception):
    scenario = load_scenario(PROVING_GROUND)
    navigator = _navigator(scenario, perception)
    observations, actions = _closed_loop(scenario, perception, navigator)
    assert navigator.fixes > 0  # it did localise, from the observations

    # It holds no route to the env: nothing that holds or hands out ground truth is reachable from it.
    leaks = [type(o).__name__ for o in _reachable(navigator) if isinstance(o, GROUND_TRUTH_HOLDERS)]
    assert not leaks

    # With the env gone, a fresh navigator fed the same observations does exactly the same: nothing but the
    # observations decided its actions.
    gc.collect()
    replay = _navigator(scenario, perception)
    for obs, action in zip(observations, actions, strict=True):
        np.testing.assert_array_equal(replay.act(obs), action)
    np.testing.assert_array_equal(replay.estimate, navigator.estimate)


def test_a_navigator_that_reads_beyond_the_observation_is_caught():
    """The stub itself: an undeclared key raises through every way of asking for it."""
    obs = ObservationOnly({"time": 0.0, "truth": (1.0, 2.0)}, {"time": None})
    assert obs["time"] == 0.0 and list(obs) == ["time"]
    for read in (lambda o: o["truth"], lambda o: o.get("truth"), lambda o: "truth" in o):
        with pytest.raises(AssertionError, match="truth"):
            read(obs)
