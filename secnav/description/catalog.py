"""The landmark catalogue: class names and their order, each class's files, height and footprint.

The class order is a contract (the detector's class index). Heights and footprints are measured from the
generated meshes and listed in ``sim/assets/landmarks/manifest.json``, which ``secnav assets`` writes and
:func:`load_manifest` reads (once per asset folder: every layer asks for the same numbers).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from secnav.description.resources import ASSETS_DIR

LANDMARK_CLASSES: tuple[str, ...] = (
    "tower",
    "tank",
    "silo",
    "mast",
    "bunker",
    "monument",
    "water_tower",
    "lighthouse",
    "chimney",
    "radar",
    "windmill",
    "hangar",
)
"""Landmark class names; the position in this tuple is the detector's class index (a contract)."""

MANIFEST_RELPATH = "landmarks/manifest.json"
GENERATOR = "secnav assets"
"""The command that regenerates the assets (written into the manifest, quoted in errors)."""

MAX_FOOTPRINT_RADIUS_M = 4.0
"""Every landmark fits in a circle of this radius around its origin: the battlefield generator spaces
landmarks and corridors for it, and asset generation fails rather than exceed it."""


@dataclass(frozen=True)
class LandmarkAsset:
    """One landmark class's files and sizes, as listed in the manifest."""

    name: str
    index: int
    mesh_path: Path
    texture_path: Path
    height_m: float
    footprint_radius_m: float


def load_manifest(assets_dir: Path = ASSETS_DIR) -> Mapping[str, LandmarkAsset]:
    """Read ``landmarks/manifest.json`` under ``assets_dir`` (cached per folder; read-only).

    Returns
    -------
    Mapping
        Class name -> :class:`LandmarkAsset` with absolute paths, in class-index order.

    Raises
    ------
    FileNotFoundError
        If the manifest does not exist.
    ValueError
        If it is not valid JSON, lacks a field, or its classes differ from :data:`LANDMARK_CLASSES`.
    """
    return _load_manifest(Path(assets_dir).resolve())


def clear_manifest_cache() -> None:
    """Forget the manifests read so far (after regenerating assets in place)."""
    _load_manifest.cache_clear()


@functools.cache
def _load_manifest(assets_dir: Path) -> Mapping[str, LandmarkAsset]:
    path = assets_dir / MANIFEST_RELPATH
    hint = f"regenerate it with `{GENERATOR}`"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"landmark manifest not found: {path} ({hint})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"corrupt landmark manifest {path}: {exc} ({hint})") from None
    try:
        entries = data["landmarks"]
        assets = {
            e["class"]: LandmarkAsset(
                name=str(e["class"]),
                index=int(e["index"]),
                mesh_path=assets_dir / e["mesh"],
                texture_path=assets_dir / e["texture"],
                height_m=float(e["height_m"]),
                footprint_radius_m=float(e["footprint_radius_m"]),
            )
            for e in entries
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"corrupt landmark manifest {path}: bad or missing field {exc} ({hint})") from None
    order = tuple(a.name for a in sorted(assets.values(), key=lambda a: a.index))
    if order != LANDMARK_CLASSES or [a.index for a in assets.values()] != list(range(len(order))):
        raise ValueError(f"landmark manifest {path} lists classes {order}, expected {LANDMARK_CLASSES} ({hint})")
    return MappingProxyType(assets)


def class_height_m(cls: str, assets_dir: Path = ASSETS_DIR) -> float:
    """A class's height at the asset's own scale."""
    return load_manifest(assets_dir)[cls].height_m


def scaled_footprint_radius_m(cls: str, size: float | None, assets_dir: Path = ASSETS_DIR) -> float:
    """The footprint radius of a landmark of class ``cls`` scaled to height ``size`` (None: the asset's own)."""
    asset = load_manifest(assets_dir)[cls]
    scale = 1.0 if size is None else size / asset.height_m
    return asset.footprint_radius_m * scale
