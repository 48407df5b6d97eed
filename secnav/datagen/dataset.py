"""Rendering a whole dataset into its folder: :func:`generate_dataset` and :class:`DatasetSummary`.

Image ``i`` of split ``s`` draws everything (pose, lighting, effects) from its own generator,
``default_rng(SeedSequence(seed).spawn(4)[s].spawn(n_s)[i])``; child 3 seeds the noise bank. The folder is
written as a whole into a temporary sibling and renamed at the end. Image effects, JPEG encoding and file
writes run on a worker thread while the next view renders.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from secnav.datagen.appearance import (
    IMAGE_SUFFIX,
    SPLIT_LIGHTING,
    Appearance,
    apply_effects,
    encode_jpeg,
    sample_appearance,
)
from secnav.datagen.labeller import Labeller, resolution_scale
from secnav.datagen.poses import POSE_MIX, PoseSampler
from secnav.datagen.records import (
    BOX_COLUMNS,
    DEFAULT_SPLIT,
    SPLITS,
    DatasetRun,
    Tally,
    csv_text,
    data_yaml,
    image_name,
    manifest,
    pose_columns,
    split_counts,
)
from secnav.datagen.scene_lighting import with_small_sky
from secnav.description.camera import horizontal_fov_rad
from secnav.description.scenario import Scenario, load_scenario
from secnav.files import atomic_write_bytes, atomic_write_text
from secnav.progress import Progress

LABEL_RANGE_FACTOR = 1.5  # default label range: this times the camera's detection range (max_range_m)
NOISE_MARGIN_PX = 32  # the noise bank is this much larger than an image, so each image cuts its own patch
MAX_QUEUED_WRITES = 3  # images rendered but not yet written: bounds the memory the writer thread holds


@dataclass(frozen=True)
class DatasetSummary:
    out_dir: Path
    images: dict[str, int]
    boxes: dict[str, int]  # per split
    per_class: dict[str, int]  # kept boxes over all splits
    skipped: dict[str, int]  # by reason, over all splits
    elapsed_s: float
    images_per_s: float
    manifest: dict[str, Any] = field(repr=False, default_factory=dict)


def generate_dataset(
    scenario: Scenario | str | Path,
    out_dir: str | Path,
    n_images: int,
    seed: int = 0,
    split: Sequence[float] = DEFAULT_SPLIT,
    resolution: tuple[int, int] = (640, 480),
    progress: bool = True,
    overwrite: bool = False,
    pose_mix: Sequence[float] = POSE_MIX,
    label_range_m: float | Literal["auto"] | None = "auto",
) -> DatasetSummary:
    """Render ``n_images`` auto-labelled views of ``scenario`` into a YOLO dataset at ``out_dir``.

    Parameters
    ----------
    scenario
        A :class:`~secnav.description.scenario.Scenario` or the path of a scenario file.
    out_dir
        The dataset folder; it is written as a whole into a temporary sibling and renamed at the end,
        so an interrupted run leaves nothing. An existing non-empty folder needs ``overwrite``.
    n_images
        Images over all splits; ``split`` gives the train/val/test fractions (val and test rounded).
    seed
        Everything random derives from ``SeedSequence(seed)``: same inputs, same files.
    resolution
        (width, height) of the images.
    progress
        Show progress (:mod:`secnav.progress`: a bar on a terminal, a line every 10 s otherwise); False: none.
    label_range_m
        Landmarks farther than this from the camera are not labelled (skip reason ``too_far``): the
        detector serves LanBLoc, which uses landmarks within the camera's detection range only. ``"auto"``:
        ``LABEL_RANGE_FACTOR`` (1.5) times ``camera.max_range_m`` (90 m on the battlefield), a margin so
        that a landmark just beyond the detection range is still learnt; None: no limit (every landmark
        that passes the size, occlusion and truncation filters, out to several hundred metres).
    """
    t_start = time.perf_counter()
    if isinstance(scenario, str | Path):
        scenario_path = str(scenario)
        scenario = load_scenario(scenario)
    else:
        scenario_path = scenario.source
    width, height = _checked_size(n_images, resolution)
    counts = split_counts(int(n_images), split)
    out = Path(out_dir).absolute()
    _prepare_out_dir(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    scenario = replace(scenario, camera=replace(scenario.camera, resolution=(width, height)))
    if label_range_m == "auto":
        label_range_m = LABEL_RANGE_FACTOR * scenario.camera.max_range_m

    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        run, tally = _render_dataset(
            tmp, scenario, scenario_path, seed, split, counts, pose_mix, label_range_m, progress
        )
        elapsed = time.perf_counter() - t_start
        doc = manifest(run, tally, elapsed)
        _write_records(tmp, out, tally, doc)
        _install(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return DatasetSummary(
        out_dir=out,
        images=counts,
        boxes={s: tally.boxes(s) for s in SPLITS},
        per_class=tally.per_class,
        skipped=tally.skipped,
        elapsed_s=elapsed,
        images_per_s=int(n_images) / elapsed,
        manifest=doc,
    )


def _checked_size(n_images: int, resolution: tuple[int, int]) -> tuple[int, int]:
    """(width, height) after checking the image count and resolution; ValueError for either out of range."""
    if isinstance(n_images, bool) or not isinstance(n_images, int | np.integer) or n_images < 1:
        raise ValueError(f"n_images must be a positive integer, got {n_images!r}")
    width, height = (int(v) for v in resolution)
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ValueError(f"resolution {width}x{height} outside 16..4096 pixels per side")
    return width, height


def _render_dataset(
    tmp: Path,
    scenario: Scenario,
    scenario_path: str,
    seed: int,
    split: Sequence[float],
    counts: dict[str, int],
    pose_mix: Sequence[float],
    label_range_m: float | None,
    progress: bool,
) -> tuple[DatasetRun, Tally]:
    """Render every image and label into ``tmp``; what was drawn, and the tallies for the records."""
    from secnav.world.build import build_world

    width, height = scenario.camera.resolution
    world = with_small_sky(build_world(scenario))
    hfov = horizontal_fov_rad(width, height, scenario.camera.fovy_deg)
    sampler = PoseSampler(scenario, hfov, mix=pose_mix)
    root = np.random.SeedSequence(seed)
    split_seqs = dict(zip(SPLITS, root.spawn(3), strict=True))
    noise_bank = np.random.default_rng(root.spawn(1)[0]).standard_normal(
        (height + NOISE_MARGIN_PX, width + NOISE_MARGIN_PX, 3), dtype=np.float32
    )
    meter = Progress(sum(counts.values()), "images", quiet=not progress)
    tally = Tally()
    for s in SPLITS:
        (tmp / "images" / s).mkdir(parents=True)
        (tmp / "labels" / s).mkdir(parents=True)
    with Labeller(world, width, height, label_range_m) as lab, _ImageWriter(noise_bank) as writer, meter:
        scale = resolution_scale(width, height)
        for s in SPLITS:
            for i, child in enumerate(split_seqs[s].spawn(counts[s])):
                rng = np.random.default_rng(child)
                pose = sampler.sample(rng)
                look = sample_appearance(rng, SPLIT_LIGHTING[s], noise_margin=NOISE_MARGIN_PX, scale=scale)
                view = lab.render_view(pose, look)
                name = image_name(s, i)
                text = "".join(b.yolo(width, height) + "\n" for b in view.boxes)
                writer.submit(
                    tmp / "images" / s / f"{name}{IMAGE_SUFFIX}",
                    tmp / "labels" / s / f"{name}.txt",
                    view.image,
                    look,
                    text,
                )
                tally.add(s, name, pose, look, view, lab.root_qpos)
                meter.update(info=s)
        writer.finish()
        thresholds = lab.thresholds
    run = DatasetRun(scenario, scenario_path, seed, tuple(split), counts, thresholds, tuple(sampler.mix), hfov)
    return run, tally


class _ImageWriter:
    """Applies image effects and writes images and labels on one worker thread, a few images behind."""

    def __init__(self, noise_bank: np.ndarray) -> None:
        self.noise_bank = noise_bank
        self._pool = ThreadPoolExecutor(max_workers=1)
        self._pending: list[Future] = []

    def submit(self, image_path: Path, label_path: Path, image: np.ndarray, look: Appearance, text: str) -> None:
        self._pending.append(self._pool.submit(self._write, image_path, label_path, image, look, text))
        while len(self._pending) > MAX_QUEUED_WRITES:
            self._pending.pop(0).result()

    def _write(self, image_path: Path, label_path: Path, image: np.ndarray, look: Appearance, text: str) -> None:
        atomic_write_bytes(image_path, encode_jpeg(apply_effects(image, look, self.noise_bank)))
        atomic_write_text(label_path, text)

    def finish(self) -> None:
        """Wait for every write; raise the first error one of them met."""
        for f in self._pending:
            f.result()

    def __enter__(self) -> _ImageWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self._pool.shutdown(wait=True)


def _write_records(tmp: Path, out: Path, tally: Tally, doc: dict[str, Any]) -> None:
    import json

    atomic_write_text(tmp / "poses.csv", csv_text(pose_columns(), tally.pose_rows))
    atomic_write_text(tmp / "boxes.csv", csv_text(BOX_COLUMNS, tally.box_rows))
    atomic_write_text(tmp / "data.yaml", data_yaml(out))
    atomic_write_text(tmp / "manifest.json", json.dumps(doc, indent=2) + "\n")


def _prepare_out_dir(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} exists and is not empty (pass overwrite=True / --overwrite to replace it)")


def _install(tmp: Path, out: Path) -> None:
    """Move the finished dataset into place; an existing ``out`` is replaced only after success."""
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.replace(out, old / out.name)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
