"""Shared fixtures: small scenes and low resolutions keep the suite fast on 2 cores."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see Makefile

REPO = Path(__file__).resolve().parents[1]
SCENES = REPO / "sim" / "scenes"
BATTLEFIELD = SCENES / "battlefield.yaml"
PROVING_GROUND = SCENES / "proving_ground.yaml"


def with_camera(scenario, **changes):
    return dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, **changes))


@pytest.fixture(scope="session")
def proving_ground():
    from secnav.scenario import load_scenario

    return load_scenario(PROVING_GROUND)


@pytest.fixture(scope="session")
def flat_ground(proving_ground):
    """The proving ground without hills, at 320x240: exact geometry for camera tests."""
    return dataclasses.replace(proving_ground, terrain=dataclasses.replace(proving_ground.terrain, amplitude_m=0.0))
