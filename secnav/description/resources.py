"""Where the repository's scenes, assets and build outputs lie: the one place that knows the layout."""

from __future__ import annotations

from pathlib import Path

PROJECT_ROOT: Path = Path(__file__).resolve().parents[2]
"""The checkout (the folder holding ``sim/`` and ``pyproject.toml``)."""

SIM_DIR: Path = PROJECT_ROOT / "sim"
SCENES_DIR: Path = SIM_DIR / "scenes"
ASSETS_DIR: Path = SIM_DIR / "assets"
"""Committed, regenerable assets: meshes, textures, the detector, the fitted stereo and sensor models."""

DEFAULT_SCENARIO: Path = SCENES_DIR / "battlefield.yaml"
LANDMARK_MANIFEST: Path = ASSETS_DIR / "landmarks" / "manifest.json"
DETECTOR_DIR: Path = ASSETS_DIR / "detector"
DETECTOR_WEIGHTS: Path = DETECTOR_DIR / "landmarks.onnx"
STEREO_PARAMS: Path = ASSETS_DIR / "stereo_params.json"
SENSOR_MODEL: Path = ASSETS_DIR / "sensor_model.json"

BUILD_DIR: Path = PROJECT_ROOT / "build"
"""Ignored by git: ultralytics' offline configuration, training runs."""


def scenes() -> list[Path]:
    """Every scenario file shipped in ``sim/scenes/``, sorted by name."""
    return sorted(SCENES_DIR.glob("*.yaml"))
