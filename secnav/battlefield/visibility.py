"""What each path point sees: the visibility guarantee, measured on a scenario and kept up while placing.

The guarantee, as the package docstring states it: from every point every ``visibility_step_m`` along
every path, at least ``min_visible`` landmarks within ``max_range_m`` with a clear 2-D sight line, and at
least ``min_visible`` of them inside the camera's horizontal field of view looking along the path. Sight
lines follow :mod:`secnav.description.geometry`: landmark footprint discs and obstacle footprints block, a
landmark's own disc does not.

:func:`visible_counts` counts it from scratch (the final check, the report, each obstacle placed);
:class:`Coverage` (greedy placement) and :class:`Sights` (one-landmark moves) keep it up incrementally
while landmarks are added or moved, without obstacles, with every footprint at the bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from secnav.battlefield.layout import Layout, sample_points
from secnav.battlefield.params import BattlefieldParams
from secnav.battlefield.polylines import resample
from secnav.description.camera import horizontal_fov_rad
from secnav.description.geometry import (
    Blockers,
    angle_off,
    disc_cuts_sight,
    segment_point_distance,
    segments_cross,
)
from secnav.description.scenario import Landmark, Obstacle, Scenario, landmark_footprint_radius


def sight_blockers(lm_xy: np.ndarray, radii: np.ndarray, obstacles: Sequence[Obstacle]) -> tuple[Blockers, np.ndarray]:
    """The blockers of landmarks (discs owned by their index) and obstacles, and each landmark's own disc."""
    owners = [str(j) for j in range(len(lm_xy))]
    discs = [(tuple(xy), float(r), owner) for xy, r, owner in zip(lm_xy, radii, owners, strict=True)]
    discs += [(o.position, o.size[0], "") for o in obstacles if o.shape == "cylinder"]
    blockers = Blockers.build(discs, [o.outline() for o in obstacles if o.shape != "cylinder"])
    return blockers, blockers.own_discs(owners)[1]


def visible_counts(
    xy: np.ndarray,
    heading: np.ndarray,
    lm_xy: np.ndarray,
    blockers: Blockers,
    own: np.ndarray,
    max_range: float,
    half_fov: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per point: landmarks in range with a clear sight line ("omni"), and those of them in the FOV.

    ``own[j]``: the index of landmark j's own disc in ``blockers`` (:func:`sight_blockers`).
    """
    rel = lm_xy[None, :, :] - xy[:, None, :]
    pi, lj = np.nonzero(np.hypot(rel[..., 0], rel[..., 1]) <= max_range)
    a, b = xy[pi], lm_xy[lj]
    clear = np.ones(len(pi), dtype=bool)
    if len(blockers.disc_r):
        d = segment_point_distance(a[:, None, :], b[:, None, :], blockers.disc_xy[None, :, :])
        others = np.arange(len(blockers.disc_r))[None, :] != own[lj][:, None]
        clear &= ~((d < blockers.disc_r[None, :]) & others).any(axis=1)
    if len(blockers.edge_a):
        sel = np.nonzero(clear)[0]
        crossed = segments_cross(
            a[sel, None, :], b[sel, None, :], blockers.edge_a[None, :, :], blockers.edge_b[None, :, :]
        ).any(axis=1)
        clear[sel[crossed]] = False
    infov = clear & (angle_off(np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0]), heading[pi]) <= half_fov)
    return np.bincount(pi[clear], minlength=len(xy)), np.bincount(pi[infov], minlength=len(xy))


def visibility_report(
    scenario: Scenario,
    footprint_radius: float | Callable[[Landmark], float] | None = None,
    step_m: float = 1.0,
    min_visible: int = 3,
) -> dict[str, Any]:
    """The visibility guarantee, measured on a scenario.

    At points every ``step_m`` along each reference path: the landmarks within
    ``camera.max_range_m`` whose 2-D sight line misses every obstacle footprint and every other
    landmark's footprint disc ("omni"), and those of them inside the camera's horizontal field of
    view when looking along the path ("fov").

    Parameters
    ----------
    footprint_radius
        Landmark footprint radius: one number for all, a function of the landmark, or None for the
        asset manifest's (:func:`secnav.description.scenario.landmark_footprint_radius`).

    Returns
    -------
    dict
        ``{"paths": {path_id: {"min_omni", "min_fov", "points", "short": [[x, y, omni, fov], ...]}},
        "min_omni", "min_fov", "hfov_deg"}``; ``short`` lists the points that see fewer than
        ``min_visible`` landmarks in range or in view.
    """
    radius = landmark_footprint_radius if footprint_radius is None else footprint_radius
    if callable(radius):
        radii = np.array([radius(lm) for lm in scenario.landmarks], dtype=float)
    else:
        radii = np.full(len(scenario.landmarks), float(radius))
    cam = scenario.camera
    hfov = horizontal_fov_rad(cam.resolution[0], cam.resolution[1], cam.fovy_deg)
    lm_xy = np.array([lm.position for lm in scenario.landmarks], dtype=float)
    blockers, own = sight_blockers(lm_xy, radii, scenario.obstacles)
    out: dict[str, Any] = {"paths": {}, "hfov_deg": math.degrees(hfov)}
    for sp in scenario.safe_paths:
        xy, hd = resample(sp.points, step_m)
        omni, fov = visible_counts(xy, hd, lm_xy, blockers, own, cam.max_range_m, hfov / 2)
        short = np.nonzero((omni < min_visible) | (fov < min_visible))[0]
        out["paths"][sp.id] = {
            "min_omni": int(omni.min()),
            "min_fov": int(fov.min()),
            "points": len(xy),
            "short": [[round(float(xy[i, 0]), 2), round(float(xy[i, 1]), 2), int(omni[i]), int(fov[i])] for i in short],
        }
    out["min_omni"] = min(v["min_omni"] for v in out["paths"].values())
    out["min_fov"] = min(v["min_fov"] for v in out["paths"].values())
    return out


def guarantee_holds(lay: Layout, p: BattlefieldParams, obstacles: Sequence[Obstacle]) -> bool:
    """The visibility guarantee, with obstacles and footprints at the bound, at every distinct sample point."""
    assert lay.lm_xy is not None
    xy, hd = sample_points(lay, p)
    blockers, own = sight_blockers(lay.lm_xy, np.full(len(lay.lm_xy), p.landmark_footprint_bound_m), obstacles)
    omni, fov = visible_counts(xy, hd, lay.lm_xy, blockers, own, p.max_range_m, p.half_fov_rad)
    return bool(omni.min() >= p.min_visible and fov.min() >= p.min_visible)


class Sights:
    """Incremental visibility of the landmarks from the distinct sample points of all paths.

    ``cutby[k][q, j]`` says whether landmark k's footprint disc (radius: the bound) cuts the sight line
    from point q to landmark j; ``blocked`` is their sum over k != j. Moving one landmark only touches
    the points within reach of its old or new place: its own column, and its effect as a blocker on
    the other columns. Obstacles are not included (they come later; see :func:`guarantee_holds`).
    """

    def __init__(self, xy: np.ndarray, hd: np.ndarray, pos: np.ndarray, p: BattlefieldParams) -> None:
        self.xy, self.hd, self.p = xy, hd, p
        self.r2 = p.landmark_footprint_bound_m**2
        self.reach2 = (p.max_range_m + p.landmark_footprint_bound_m) ** 2
        self.half_fov = p.half_fov_rad
        self.pos = pos.copy()
        rows = np.arange(len(xy))
        self.vx = pos[None, :, 0] - xy[:, 0:1]  # sight vectors (N, M)
        self.vy = pos[None, :, 1] - xy[:, 1:2]
        self.cutby = np.stack([self._cuts(rows, c, self.vx, self.vy) for c in pos])  # (M, N, M)
        idx = np.arange(len(pos))
        self.cutby[idx, :, idx] = False  # a landmark's own disc does not hide it
        self.blocked = self.cutby.sum(axis=0, dtype=np.int16)
        self.inrange, self.incone = self._geometry(rows, self.vx, self.vy)
        self.deficit = self._deficit(self.blocked, self.inrange, self.incone)

    def _cuts(self, rows: np.ndarray, disc: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
        """Whether a disc at ``disc`` cuts the sight lines (vx, vy) from the points ``rows``."""
        return disc_cuts_sight(disc[0] - self.xy[rows, 0:1], disc[1] - self.xy[rows, 1:2], vx, vy, self.r2)

    def _geometry(self, rows: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        inrange = vx * vx + vy * vy <= self.p.max_range_m**2
        return inrange, angle_off(np.arctan2(vy, vx), self.hd[rows, None]) <= self.half_fov

    def _deficit(self, blocked: np.ndarray, inrange: np.ndarray, incone: np.ndarray) -> np.ndarray:
        seen = inrange & (blocked == 0)
        need = self.p.min_visible
        return np.maximum(need - seen.sum(axis=1), 0) + np.maximum(need - (seen & incone).sum(axis=1), 0)

    def seen_in_view(self, q: int) -> np.ndarray:
        return self.inrange[q] & self.incone[q] & (self.blocked[q] == 0)

    def evaluate(self, i: int, new: np.ndarray) -> tuple[int, tuple]:
        """Change of the total shortfall if landmark i moved to ``new``, and the update to apply."""
        d_old = np.sum((self.xy - self.pos[i]) ** 2, axis=1)
        d_new = np.sum((self.xy - new) ** 2, axis=1)
        rows = np.nonzero((d_old <= self.reach2) | (d_new <= self.reach2))[0]
        vx, vy = self.vx[rows], self.vy[rows]
        vx[:, i] = new[0] - self.xy[rows, 0]
        vy[:, i] = new[1] - self.xy[rows, 1]
        cut_i = self._cuts(rows, new, vx, vy)  # the new disc as a blocker
        cut_i[:, i] = False
        blocked = self.blocked[rows] - self.cutby[i][rows] + cut_i
        # Column i: every other landmark as a blocker of the new sight lines.
        cx = self.pos[None, :, 0] - self.xy[rows, 0:1]
        cy = self.pos[None, :, 1] - self.xy[rows, 1:2]
        ux, uy = vx[:, i : i + 1], vy[:, i : i + 1]
        col = disc_cuts_sight(cx, cy, ux, uy, self.r2)
        col[:, i] = False
        blocked[:, i] = col.sum(axis=1)
        inrange, incone = self.inrange[rows], self.incone[rows]
        col_r, col_c = self._geometry(rows, ux, uy)
        inrange[:, i], incone[:, i] = col_r[:, 0], col_c[:, 0]
        deficit = self._deficit(blocked, inrange, incone)
        delta = int(deficit.sum()) - int(self.deficit[rows].sum())
        return delta, (i, new, rows, vx, vy, cut_i, col, blocked, inrange, incone, deficit)

    def apply(self, update: tuple) -> None:
        i, new, rows, vx, vy, cut_i, col, blocked, inrange, incone, deficit = update
        self.pos = self.pos.copy()
        self.pos[i] = new
        self.vx[rows], self.vy[rows] = vx, vy
        self.cutby[i][rows] = cut_i
        self.cutby[:, rows, i] = col.T
        self.blocked[rows], self.inrange[rows], self.incone[rows] = blocked, inrange, incone
        self.deficit[rows] = deficit


class Coverage:
    """Which sample points see which candidate landmark places, for a set of placed candidates.

    The candidates are allowed places in the clusters' rings; the sight lines from the sample points
    to the candidates in range are kept as flat pairs, grouped by candidate. ``cut[pair]`` counts the
    placed landmarks (other than the pair's own) whose footprint disc cuts the line. ``omni`` and
    ``fov`` count, per sample point, the placed landmarks in range with a clear line, and those of
    them in view. Adding or removing a landmark updates all of this exactly.
    """

    def __init__(self, xy: np.ndarray, hd: np.ndarray, cxy: np.ndarray, p: BattlefieldParams) -> None:
        self.xy, self.cxy, self.p = xy, cxy, p
        self.need = p.min_visible
        dx = cxy[None, :, 0] - xy[:, 0:1]
        dy = cxy[None, :, 1] - xy[:, 1:2]
        pk, pq = np.nonzero((dx * dx + dy * dy <= p.max_range_m**2).T)
        self.pq, self.pk = pq, pk
        self.dx, self.dy = dx[pq, pk], dy[pq, pk]
        self.starts = np.searchsorted(pk, np.arange(len(cxy) + 1))
        self.inview = angle_off(np.arctan2(self.dy, self.dx), hd[pq]) <= p.half_fov_rad
        self.cut = np.zeros(len(pq), dtype=np.int16)
        self.r2 = p.landmark_footprint_bound_m**2
        self.reach2 = (p.max_range_m + p.landmark_footprint_bound_m) ** 2
        self.placed: list[int] = []
        self.placed_pairs = np.zeros(0, dtype=np.intp)
        self.omni = np.zeros(len(xy), dtype=np.int64)
        self.fov = np.zeros(len(xy), dtype=np.int64)

    def _cuts(self, k: int, pairs: np.ndarray | None = None) -> np.ndarray:
        """Indices of the pairs (all, or among the given ones) that candidate k's footprint cuts."""
        if pairs is None:  # only the sight lines from points within reach can be cut
            near = np.sum((self.xy - self.cxy[k]) ** 2, axis=1) <= self.reach2
            pairs = np.nonzero(near[self.pq])[0]
        q = self.pq[pairs]
        cx, cy = self.cxy[k, 0] - self.xy[q, 0], self.cxy[k, 1] - self.xy[q, 1]
        hit = disc_cuts_sight(cx, cy, self.dx[pairs], self.dy[pairs], self.r2)
        return pairs[hit & (self.pk[pairs] != k)]

    def deficit(self, omni: np.ndarray | None = None, fov: np.ndarray | None = None) -> np.ndarray:
        omni = self.omni if omni is None else omni
        fov = self.fov if fov is None else fov
        return np.maximum(self.need - omni, 0) + np.maximum(self.need - fov, 0)

    def gains(self) -> np.ndarray:
        """Estimated gain of adding each candidate: the short points it would be seen from."""
        clear = self.cut == 0
        w = (self.omni[self.pq] < self.need).astype(np.float64) + ((self.fov[self.pq] < self.need) & self.inview)
        return np.bincount(self.pk, weights=w * clear, minlength=len(self.cxy))

    def counts_with(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``omni`` and ``fov`` if candidate k were added."""
        sl = slice(self.starts[k], self.starts[k + 1])
        clear = self.cut[sl] == 0
        n = len(self.xy)
        omni = self.omni + np.bincount(self.pq[sl][clear], minlength=n)
        fov = self.fov + np.bincount(self.pq[sl][clear & self.inview[sl]], minlength=n)
        lost = self._cuts(k, self.placed_pairs[self.cut[self.placed_pairs] == 0])
        omni -= np.bincount(self.pq[lost], minlength=n)
        fov -= np.bincount(self.pq[lost[self.inview[lost]]], minlength=n)
        return omni, fov

    def add(self, k: int) -> None:
        self.omni, self.fov = self.counts_with(k)
        self.cut[self._cuts(k)] += 1
        self.placed.append(k)
        self.placed_pairs = np.concatenate([self.placed_pairs, np.arange(self.starts[k], self.starts[k + 1])])
