"""Stage 1, the tour: the cluster centroids in the order every path visits them."""

from __future__ import annotations

import math

import numpy as np

from secnav.battlefield.layout import LayoutRejectedError
from secnav.battlefield.params import BattlefieldParams
from secnav.battlefield.polylines import round_cm
from secnav.description.geometry import segment_point_distance, segments_cross

_STEP_BUDGET = 4000  # walk steps over all starts of one tour; a dead-end map gives up instead of searching on
_STARTS = 20  # starting places of cluster 1 tried per tour
_TRIES_PER_STEP = 12  # random (turn, leg) pairs tried from each centroid before backtracking


class _Walk:
    """The depth-first self-avoiding walk behind :func:`draw_tour`."""

    def __init__(self, rng: np.random.Generator, p: BattlefieldParams) -> None:
        self.rng, self.p = rng, p
        self.lo, self.hi = p.cluster_edge_margin_m, p.map_size_m - p.cluster_edge_margin_m
        self.max_turn = math.radians(p.max_turn_deg)
        self.half = p.map_size_m / 2
        self.budget = _STEP_BUDGET

    def quadrants_reachable(self, pts: list[np.ndarray]) -> bool:
        """Whether the centroids still to come can fill every quadrant up to its minimum."""
        counts = np.zeros(4, dtype=int)
        for q in pts:
            counts[int(q[0] >= self.half) + 2 * int(q[1] >= self.half)] += 1
        missing = np.maximum(self.p.min_clusters_per_quadrant - counts, 0).sum()
        return missing <= self.p.n_clusters - len(pts)

    def allowed(self, pts: list[np.ndarray], nxt: np.ndarray) -> bool:
        p = self.p
        if nxt.min() < self.lo or nxt.max() > self.hi:
            return False
        arr = np.array(pts)
        if np.hypot(*(arr - nxt).T).min() < p.cluster_min_spacing_m:
            return False
        cur = arr[-1]
        # Earlier centroids must be clear of the new leg, and the new centroid clear of earlier legs.
        clearance = p.edge_centroid_clearance_m
        if len(arr) >= 2 and segment_point_distance(cur, nxt, arr[:-1]).min() < clearance:
            return False
        if len(arr) >= 3 and segment_point_distance(arr[:-2], arr[1:-1], nxt[None]).min() < clearance:
            return False
        if len(arr) >= 3 and segments_cross(arr[:-2], arr[1:-1], cur[None], nxt[None]).any():
            return False
        return self.quadrants_reachable([*pts, nxt])

    def extend(self, pts: list[np.ndarray], heading: float) -> list[np.ndarray] | None:
        """The walk completed from ``pts`` (arriving with ``heading``), or None at a dead end."""
        self.budget -= 1
        if len(pts) == self.p.n_clusters:
            return pts
        if self.budget < 0:
            return None
        first = len(pts) == 1  # the first leg may go any way and sets the short first path's length
        limit = np.pi if first else self.max_turn
        turns = self.rng.uniform(-limit, limit, _TRIES_PER_STEP)
        legs = self.rng.uniform(*(self.p.shortest_path_m if first else self.p.leg_length_m), _TRIES_PER_STEP)
        for turn, leg in zip(turns, legs, strict=True):
            h = heading + turn
            nxt = round_cm(pts[-1] + leg * np.array([math.cos(h), math.sin(h)]))
            if self.allowed(pts, nxt):
                found = self.extend([*pts, nxt], h)
                if found is not None:
                    return found
        return None


def draw_tour(rng: np.random.Generator, p: BattlefieldParams) -> np.ndarray:
    """The cluster centroids (C, 2) in tour order: a self-avoiding random walk with bounded turns.

    Cluster 1 is placed near ``tour_start_corner``; each next centroid is one leg of
    ``leg_length_m`` away, turning at most ``max_turn_deg``, at least ``cluster_min_spacing_m`` from
    every earlier centroid, without crossing the tour so far or passing another centroid closer than
    ``edge_centroid_clearance_m``; a dead end backtracks (depth-first). The walk must leave at least
    ``min_clusters_per_quadrant`` centroids in each quadrant of the map, so the clusters spread over it.

    Raises :class:`LayoutRejectedError` when no start leads to a complete tour.
    """
    walk = _Walk(rng, p)
    corner = np.asarray(p.tour_start_corner, dtype=float)
    inward = math.atan2(p.map_size_m / 2 - corner[1], p.map_size_m / 2 - corner[0])
    inside = corner < walk.half
    for _ in range(_STARTS):
        offset = np.where(inside, 1.0, -1.0) * rng.uniform(0, p.start_spread_m, 2)
        start = round_cm(np.where(inside, walk.lo, walk.hi) + offset)
        found = walk.extend([start], inward)
        if found is not None:
            return np.array(found)
    raise LayoutRejectedError("tour")
