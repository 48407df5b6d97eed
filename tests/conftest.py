"""Shared fixtures: small scenes and low resolutions keep the suite fast on 2 cores."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see Makefile

import pytest
from hypothesis import Phase, settings

# secnav sets MUJOCO_GL (secnav/__init__.py); importing it here, before any test module imports mujoco, puts the
# default in place for the whole session.
from secnav.description.resources import DEFAULT_SCENARIO, PROJECT_ROOT, SCENES_DIR

# Mutation testing (tools/mutation.py sets SECNAV_MUTATION): a killed mutant is known at the first failing example,
# so property tests skip shrinking it, which can outlast mutmut's time limit and read as a timeout.
settings.register_profile("mutation", phases=[Phase.explicit, Phase.reuse, Phase.generate])
if os.environ.get("SECNAV_MUTATION"):
    settings.load_profile("mutation")

REPO = PROJECT_ROOT
SCENES = SCENES_DIR
BATTLEFIELD = DEFAULT_SCENARIO
PROVING_GROUND = SCENES / "proving_ground.yaml"


def with_camera(scenario, **changes):
    return dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, **changes))


@pytest.fixture(scope="session")
def proving_ground():
    from secnav.description.scenario import load_scenario

    return load_scenario(PROVING_GROUND)


@pytest.fixture(scope="session")
def flat_ground(proving_ground):
    """The proving ground without hills, at 320x240: exact geometry for camera tests."""
    return dataclasses.replace(proving_ground, terrain=dataclasses.replace(proving_ground.terrain, amplitude_m=0.0))
