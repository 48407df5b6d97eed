"""Detector faults: misses, false detections and class swaps applied to a detector's output (docs/faults.md).

The same functions act on YOLO's detections in rendered perception (:class:`FaultyDetector` wraps the detector
LanBLoc calls) and on the sensor model's detections in model perception, so ``miss``, ``false`` and ``confuse``
mean the same in both. Each draws a fixed number of values per call from the generator it is given (the fault's
own stream), whatever the outcome, so a fault never shifts another stream's draws.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from secnav.perception.detector import Detection, Detector

MIN_FALSE_BOX_PX = 0.04  # a false box spans 4-25 % of the image width: the size of a landmark at 10-60 m
MAX_FALSE_BOX_PX = 0.25


@dataclass
class DetectionCounts:
    """What the detector faults did so far."""

    frames: int = 0  # frames the fault was active on
    removed: int = 0
    added: int = 0
    swapped: int = 0


def miss(detections: Sequence[Detection], p: float, rng: np.random.Generator) -> list[Detection]:
    """Each detection lost with probability ``p`` (one uniform draw per detection)."""
    u = rng.random(len(detections))
    return [d for d, ui in zip(detections, u, strict=True) if ui >= p]


def confuse(
    detections: Sequence[Detection], p: float, rng: np.random.Generator, classes: Sequence[tuple[str, int]]
) -> tuple[list[Detection], int]:
    """Each detection given another of ``classes`` (name, class id), uniformly, with probability ``p``.

    Two draws per detection (swap or not, which class); returns the detections and how many were swapped.
    """
    u = rng.random(len(detections))
    k = rng.integers(0, max(len(classes) - 1, 1), size=len(detections))
    out, swapped = [], 0
    for d, ui, ki in zip(detections, u, k, strict=True):
        others = [c for c in classes if c[0] != d.cls]
        if ui < p and others:
            name, cid = others[int(ki) % len(others)]
            d = dataclasses.replace(d, cls=name, class_id=cid)
            swapped += 1
        out.append(d)
    return out, swapped


def false_detection(
    p: float, rng: np.random.Generator, classes: Sequence[tuple[str, int]], image_size: tuple[int, int]
) -> Detection | None:
    """With probability ``p`` a detection of a random class at a random place, else None (six draws per call).

    The box stands on the image's lower half (where a landmark's foot is seen from the mast) with a landmark's
    aspect (taller than wide); its score is 1, so it competes with real ones of its class.
    """
    w, h = image_size
    u, k, cx, bw, aspect, foot = rng.random(), rng.integers(0, max(len(classes), 1)), *rng.random(4)
    if u >= p or not classes:
        return None
    name, cid = classes[int(k) % len(classes)]
    half = 0.5 * w * (MIN_FALSE_BOX_PX + (MAX_FALSE_BOX_PX - MIN_FALSE_BOX_PX) * bw)
    x = half + (w - 2 * half) * cx
    bottom = h * (0.5 + 0.5 * foot)
    top = max(bottom - 2 * half * (1.5 + 2.0 * aspect), 0.0)
    return Detection(name, cid, (float(x - half), float(top), float(x + half), float(bottom)), 1.0)


DetectionEdit = Callable[[list[Detection], tuple[int, int]], list[Detection]]
"""A detector fault as a function of the frame's detections and the image size (width, height)."""


class FaultyDetector:
    """A detector whose output goes through ``edit`` (the active detector faults) before LanBLoc sees it."""

    def __init__(self, inner: Detector, edit: DetectionEdit) -> None:
        self.inner = inner
        self.classes = inner.classes
        self.edit = edit

    def __call__(self, image: np.ndarray) -> list[Detection]:
        return self.edit(list(self.inner(image)), (int(image.shape[1]), int(image.shape[0])))
