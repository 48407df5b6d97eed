"""The working state of one generation attempt, and the signal that drops it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from secnav.battlefield.params import BattlefieldParams
from secnav.battlefield.polylines import resample

PathRecord = tuple[str, int, np.ndarray, list[int]]
"""A reference path: (id, path class, polyline (K, 2), the cluster numbers it goes through)."""


class LayoutRejectedError(Exception):
    """This attempt failed at a stage (the message names it); start a new layout."""


@dataclass
class Layout:
    """Working state of one attempt, filled in stage by stage."""

    centroids: np.ndarray  # (C, 2), in tour order (cluster number = index + 1)
    paths: list[PathRecord]
    lm_xy: np.ndarray | None = None  # (N, 2)
    lm_cluster: np.ndarray | None = None  # (N,) cluster index

    @property
    def polylines(self) -> list[np.ndarray]:
        return [path[2] for path in self.paths]


def sample_points(lay: Layout, p: BattlefieldParams) -> tuple[np.ndarray, np.ndarray]:
    """The distinct (position, heading) sample points of all paths, in path order.

    Paths share their first legs; a point is checked once however many paths pass it.
    """
    samples = [resample(line, p.visibility_step_m) for line in lay.polylines]
    xy = np.concatenate([s[0] for s in samples])
    hd = np.concatenate([s[1] for s in samples])
    _, first = np.unique(np.round(np.column_stack([xy, hd]), 6), axis=0, return_index=True)
    first = np.sort(first)
    return xy[first], hd[first]
