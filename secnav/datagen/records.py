"""What a dataset folder holds besides its images and labels: splits, ``poses.csv``, ``boxes.csv``,
``data.yaml`` and ``manifest.json``, and the per-image tallies they are written from."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from secnav.datagen.appearance import (
    JPEG_QUALITY,
    LIGHTING_BANDS,
    SHARED_RANGES,
    SPLIT_LIGHTING,
    Appearance,
)
from secnav.datagen.labeller import REFERENCE_RESOLUTION, SKIP_REASONS, Box, Thresholds, View
from secnav.datagen.poses import (
    LANDMARK_RANGE_M,
    MAX_PITCH_DEG,
    MAX_ROLL_DEG,
    PATH_HEADING_JITTER_DEG,
    PATH_LATERAL_MARGINS,
    POSE_MODES,
    ROVER_CLEARANCE_M,
    ViewPose,
)
from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.scenario import Scenario

GENERATOR = "secnav.datagen"
GENERATOR_VERSION = "1.0"
SPLITS: tuple[str, ...] = ("train", "val", "test")
DEFAULT_SPLIT = (0.8, 0.1, 0.1)
SEEDING = (
    "image i of split s (0 train, 1 val, 2 test): "
    "default_rng(SeedSequence(seed).spawn(4)[s].spawn(n_s)[i]); noise bank: child 3"
)
RANGE_HISTOGRAM_EDGES_M = (0, 5, 10, 20, 30, 45, 60, 90, math.inf)

POSE_COLUMNS = (
    "split",
    "image",
    "mode",
    "target",
    "x",
    "y",
    "heading_rad",
    "pitch_rad",
    "roll_rad",
    "qpos_z",
    "qw",
    "qx",
    "qy",
    "qz",
    "camera_x",
    "camera_y",
    "camera_z",
)
BOX_COLUMNS = (
    "split",
    "image",
    "landmark",
    "class",
    "class_index",
    "x_min",
    "y_min",
    "x_max",
    "y_max",
    "visible_px",
    "silhouette_px",
    "visible_fraction",
    "in_frame_fraction",
    "range_m",
    "status",
)


def split_counts(n_images: int, split: Sequence[float]) -> dict[str, int]:
    """Images per split: val and test rounded, train the rest."""
    if len(split) != 3 or min(split) < 0 or sum(split) <= 0:
        raise ValueError(f"split must be three non-negative fractions (train, val, test), got {list(split)}")
    total = float(sum(split))
    n_val = round(n_images * split[1] / total)
    n_test = round(n_images * split[2] / total)
    return {"train": n_images - n_val - n_test, "val": n_val, "test": n_test}


def image_name(split: str, index: int) -> str:
    return f"{split}_{index:06d}"


def pose_columns() -> tuple[str, ...]:
    """Columns of ``poses.csv``: the pose, the box counts, then every :class:`Appearance` field."""
    return (*POSE_COLUMNS, "boxes", "skipped", *Appearance().row().keys())


def pose_row(split: str, name: str, pose: ViewPose, look: Appearance, view: View, root_qpos: int) -> dict[str, Any]:
    q = view.qpos[root_qpos + 3 : root_qpos + 7]
    return {
        "split": split,
        "image": name,
        "mode": pose.mode,
        "target": pose.target,
        "x": pose.x,
        "y": pose.y,
        "heading_rad": pose.heading,
        "pitch_rad": pose.pitch,
        "roll_rad": pose.roll,
        "qpos_z": float(view.qpos[root_qpos + 2]),
        "qw": float(q[0]),
        "qx": float(q[1]),
        "qy": float(q[2]),
        "qz": float(q[3]),
        "camera_x": float(view.camera_position[0]),
        "camera_y": float(view.camera_position[1]),
        "camera_z": float(view.camera_position[2]),
        "boxes": len(view.boxes),
        "skipped": len(view.skipped),
        **look.row(),
    }


def box_row(split: str, name: str, box: Box) -> dict[str, Any]:
    return {
        "split": split,
        "image": name,
        "landmark": box.landmark,
        "class": box.cls,
        "class_index": box.cls_index,
        "x_min": box.x_min,
        "y_min": box.y_min,
        "x_max": box.x_max,
        "y_max": box.y_max,
        "visible_px": box.visible_px,
        "silhouette_px": box.silhouette_px,
        "visible_fraction": round(box.visible_fraction, 4),
        "in_frame_fraction": round(box.in_frame_fraction, 4),
        "range_m": round(box.range_m, 3),
        "status": box.reason or "kept",
    }


class Tally:
    """The CSV rows and counts of a dataset, gathered image by image."""

    def __init__(self) -> None:
        self.pose_rows: list[dict[str, Any]] = []
        self.box_rows: list[dict[str, Any]] = []
        self.per_split_class = {s: dict.fromkeys(LANDMARK_CLASSES, 0) for s in SPLITS}
        self.per_split_skip = {s: dict.fromkeys(SKIP_REASONS, 0) for s in SPLITS}
        self.ranges_kept: list[float] = []

    def add(self, split: str, name: str, pose: ViewPose, look: Appearance, view: View, root_qpos: int) -> None:
        self.pose_rows.append(pose_row(split, name, pose, look, view, root_qpos))
        for b in view.boxes:
            self.per_split_class[split][b.cls] += 1
            self.ranges_kept.append(b.range_m)
        for b in view.skipped:
            self.per_split_skip[split][b.reason] += 1
        self.box_rows.extend(box_row(split, name, b) for b in [*view.boxes, *view.skipped])

    @property
    def per_class(self) -> dict[str, int]:
        return {c: sum(self.per_split_class[s][c] for s in SPLITS) for c in LANDMARK_CLASSES}

    @property
    def skipped(self) -> dict[str, int]:
        return {r: sum(self.per_split_skip[s][r] for s in SPLITS) for r in SKIP_REASONS}

    def boxes(self, split: str) -> int:
        return sum(self.per_split_class[split].values())


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def csv_text(columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    """CSV with a header row; floats to 10 significant digits."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row[k]) for k in columns})
    return buf.getvalue()


def range_histogram(ranges: Sequence[float]) -> dict[str, int]:
    edges = RANGE_HISTOGRAM_EDGES_M
    hist = np.histogram(np.asarray(ranges, dtype=float), bins=np.array(edges, dtype=float))[0]
    return {
        f"{lo}-{hi}" if hi != math.inf else f">{lo}": int(c) for lo, hi, c in zip(edges, edges[1:], hist, strict=False)
    }


def data_yaml(out: Path) -> str:
    """Ultralytics' dataset file: the absolute folder, the split folders and the class names in order."""
    import yaml

    doc = {
        "path": str(out),
        "train": "images/train",
        "val": "images/val",
        "test": "images/test",
        "nc": len(LANDMARK_CLASSES),
        "names": list(LANDMARK_CLASSES),
    }
    head = (
        f"# Written by {GENERATOR} {GENERATOR_VERSION}; see manifest.json. Class order: secnav.description.catalog.\n"
    )
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


@dataclass(frozen=True)
class DatasetRun:
    """What a dataset was generated from, as the manifest records it."""

    scenario: Scenario  # with the camera at the dataset's resolution
    scenario_path: str
    seed: int
    split: tuple[float, ...]
    counts: dict[str, int]
    thresholds: Thresholds
    pose_mix: tuple[float, ...]  # normalised, as the sampler used it
    hfov: float


def manifest(run: DatasetRun, tally: Tally, elapsed_s: float) -> dict[str, Any]:
    """The contents of ``manifest.json``."""
    per_class = tally.per_class
    return {
        "generator": GENERATOR,
        "generator_version": GENERATOR_VERSION,
        "seed": int(run.seed),
        "seeding": SEEDING,
        "scenario": run.scenario_path,
        "scenario_name": run.scenario.name,
        "resolution": list(run.scenario.camera.resolution),
        "image_format": "jpg",
        "jpeg_quality": JPEG_QUALITY,
        "classes": list(LANDMARK_CLASSES),
        "split_fractions": [float(v) for v in run.split],
        "splits": {
            s: {
                "images": run.counts[s],
                "boxes": tally.boxes(s),
                "per_class": tally.per_split_class[s],
                "skipped": tally.per_split_skip[s],
                "lighting": SPLIT_LIGHTING[s],
            }
            for s in SPLITS
        },
        "images": sum(run.counts.values()),
        "boxes": sum(per_class.values()),
        "per_class": per_class,
        "skipped": tally.skipped,
        "kept_range_m": range_histogram(tally.ranges_kept),
        "thresholds": asdict(run.thresholds) | {"reference_resolution": list(REFERENCE_RESOLUTION)},
        "poses": _pose_settings(run),
        "randomisation": {
            "lighting_bands": {k: {p: [list(iv) for iv in b] for p, b in v.items()} for k, v in LIGHTING_BANDS.items()},
            "split_lighting": SPLIT_LIGHTING,
            "shared": {k: list(v) if isinstance(v, tuple) else v for k, v in SHARED_RANGES.items()},
        },
        "files": {"poses": "poses.csv", "boxes": "boxes.csv", "data": "data.yaml"},
        "elapsed_s": round(elapsed_s, 2),
        "images_per_s": round(sum(run.counts.values()) / elapsed_s, 2),
    }


def _pose_settings(run: DatasetRun) -> dict[str, Any]:
    return {
        "mix": dict(zip(POSE_MODES, (float(v) for v in run.pose_mix), strict=True)),
        "path_heading_jitter_deg": PATH_HEADING_JITTER_DEG,
        "path_lateral_margins": PATH_LATERAL_MARGINS,
        "free_heading_jitter_deg": math.degrees(run.hfov / 2),
        "landmark_range_m": list(LANDMARK_RANGE_M),
        "rover_clearance_m": ROVER_CLEARANCE_M,
        "max_pitch_deg": MAX_PITCH_DEG,
        "max_roll_deg": MAX_ROLL_DEG,
        "mast_height_m": run.scenario.camera.mast_height_m,
    }
