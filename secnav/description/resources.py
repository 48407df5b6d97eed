"""Where secnav's scenes, assets and build outputs lie: the one place that knows the layout.

One lookup serves both ways secnav runs:

- **from a checkout** (``make setup``'s editable install, or ``PYTHONPATH``): the assets are the repository's
  top-level ``sim/``, beside the ``secnav`` package;
- **installed** from a wheel or an sdist: the build maps ``sim/`` to the package ``secnav._sim``
  (``pyproject.toml``'s ``package-dir``), so the same files lie in ``secnav/_sim/`` inside site-packages.

``sim/`` stays the one copy in git; the package folder ``_sim`` exists only in a built distribution, so its
presence tells the two apart. Paths are plain files on disk either way (pip installs wheels unpacked), which
MuJoCo needs for meshes and textures.

Nothing secnav writes by default goes into an installed package: run outputs are relative to the current
directory (``out/...``), :data:`BUILD_DIR` moves to a per-user cache and :func:`regenerate_target` sends the
commands that regenerate a packaged file to ``./out/``.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR: Path = Path(__file__).resolve().parents[1]
"""The ``secnav`` package folder."""

_BUNDLED_SIM_DIR: Path = PACKAGE_DIR / "_sim"

IN_CHECKOUT: bool = not _BUNDLED_SIM_DIR.is_dir()
"""True when secnav runs from a source checkout, False when it runs from an installed wheel or sdist."""

PROJECT_ROOT: Path = PACKAGE_DIR.parent
"""The checkout (the folder holding ``sim/`` and ``pyproject.toml``); for an installed package, its site-packages."""

SIM_DIR: Path = PROJECT_ROOT / "sim" if IN_CHECKOUT else _BUNDLED_SIM_DIR
SCENES_DIR: Path = SIM_DIR / "scenes"
ASSETS_DIR: Path = SIM_DIR / "assets"
"""Committed, regenerable assets: meshes, textures, the detector, the fitted stereo and sensor models."""

DEFAULT_SCENARIO: Path = SCENES_DIR / "battlefield.yaml"
LANDMARK_MANIFEST: Path = ASSETS_DIR / "landmarks" / "manifest.json"
DETECTOR_DIR: Path = ASSETS_DIR / "detector"
DETECTOR_WEIGHTS: Path = DETECTOR_DIR / "landmarks.onnx"
STEREO_PARAMS: Path = ASSETS_DIR / "stereo_params.json"
RANGE_SIGMA: Path = ASSETS_DIR / "range_sigma.json"
SENSOR_MODEL: Path = ASSETS_DIR / "sensor_model.json"
PAPER_NOISE: Path = ASSETS_DIR / "paper_noise.json"
"""The kinematic world's paper-noise profile (`secnav experiment fit-paper-noise`)."""
PHYSICS_NOISE: Path = ASSETS_DIR / "physics_noise.json"
"""The kinematic world's physics-matched profile: the physics rover's measured process noise
(`secnav experiment fit-process-noise`)."""


def _user_cache_dir() -> Path:
    # The XDG base-directory rule (what pip and ultralytics follow on Linux): $XDG_CACHE_HOME, else ~/.cache.
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "secnav"


BUILD_DIR: Path = PROJECT_ROOT / "build" if IN_CHECKOUT else _user_cache_dir()
"""Ultralytics' offline configuration and the training runs: ``build/`` of the checkout (ignored by git), or
``$XDG_CACHE_HOME/secnav`` (default ``~/.cache/secnav``) when installed, never inside site-packages."""


def scenes() -> list[Path]:
    """Every scenario file shipped in ``sim/scenes/``, sorted by name."""
    return sorted(SCENES_DIR.glob("*.yaml"))


def repo_path(path: Path) -> str:
    """A file of ``sim/`` as the repository names it (``sim/scenes/battlefield.yaml``), installed or not."""
    return (Path("sim") / path.resolve().relative_to(SIM_DIR)).as_posix()


def regenerate_target(path: Path) -> Path:
    """Where a command that regenerates the shipped ``path`` (a scene, the assets, a fitted model) writes by default.

    In a checkout, ``path`` itself: ``sim/`` is the source of truth and regenerating it is the point. Installed,
    ``./out/`` plus the path inside ``sim/`` (``out/scenes/battlefield.yaml``): site-packages is not written to.
    """
    return path if IN_CHECKOUT else Path("out") / path.relative_to(SIM_DIR)
