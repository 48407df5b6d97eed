"""The sensor model over a batch of poses: visibility, detection, range and bearing noise, fix and heading at once.

:class:`BatchSensorModel` is :class:`~secnav.perception.sensor_model.SensorModel` for the kinematic world
(:mod:`secnav.kinematic`), which localises every trial of a path in one numpy program. Per pose and landmark it
applies the same rules, with the same fitted parameters (:class:`~secnav.perception.sensor_model.SensorModelParams`):

- **visibility**: :class:`~secnav.perception.visibility.Visibility`'s rule (field of view with its margin, detection
  range, 2-D line of sight among the footprints), evaluated for all poses and landmarks together;
- **detection** with the range bin's ``p_detect``; **range** ``r (1 + b + σ n)`` and **bearing** ``β + σ_β n`` with
  the bin's bias and spreads; **reported sigma** ``reported_sigma_rel · r``, floored by
  :attr:`~secnav.perception.identification.LanBLocConfig.min_range_sigma_m`; ranges beyond the configuration's
  ``max_range_m`` dropped;
- the **fix**: :func:`~secnav.perception.batch_trilateration.trilaterate_batch` (equal to the scalar solver) started
  from the layout fit's translation (the 2-D rigid fit of the measured layout onto the map, as LanBLoc's identity
  step starts it), with the residual gate; the **heading**: the weighted circular mean of
  :func:`~secnav.perception.identification.heading_from_bearings`.

What it leaves out, and why: the identity step. A detection's landmark is known (the model's confusion probability
is 0 in the fitted model, and the battlefield has no two landmarks of a class within twice the detection range, so
LanBLoc's one-detection-per-class rule never drops a visible landmark there); the layout gate
(:attr:`LanBLocConfig.identity_gate_m`) is therefore not applied. A model with ``p_confuse > 0`` is refused.

The random numbers are inputs (``u_det``, ``z_range``, ``z_bearing``, one of each per pose and candidate landmark),
so a caller decides where they come from (the kinematic world: one stream per trial, see :mod:`secnav.kinematic`).
Landmarks and blockers are restricted to those that can matter within ``reach`` (a region the rover stays in), which
keeps the arrays small: a landmark farther than the detection range from every point of ``reach`` is never visible.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from secnav.description.geometry import Blockers, disc_cuts_sight, segments_cross, wrap_angle_mod
from secnav.description.reductions import hypot_exceeds, row_sum
from secnav.perception.batch_trilateration import BatchFix, trilaterate_batch
from secnav.perception.identification import LanBLocConfig, LandmarkIdentifier
from secnav.perception.rig import RigCalibration
from secnav.perception.sensor_model import SensorModelParams
from secnav.perception.stereo import LandmarkSize, load_stereo_params
from secnav.perception.visibility import (
    DEFAULT_FOOTPRINT_IN_VIEW,
    DEFAULT_FOV_MARGIN_RAD,
    Visibility,
    blockers_from_scenario,
)

if TYPE_CHECKING:
    from shapely.geometry.base import BaseGeometry

    from secnav.description.scenario import Scenario

__all__ = ["BatchObservation", "BatchSensorModel", "scaled_params"]

_HEADING_BEARING_SIGMA = math.radians(0.2)  # as heading_from_bearings


def scaled_params(params: SensorModelParams, scale: float) -> SensorModelParams:
    """The model with its localization noise times ``scale``: range spread, bearing spread and reported sigma (the
    pipeline knows its own noise, so the fix covariance stays as consistent as the fitted model's)."""
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"localization noise scale must be finite and > 0, got {scale!r}")
    return SensorModelParams(
        bins_m=params.bins_m,
        p_detect=params.p_detect,
        range_bias_rel=params.range_bias_rel,
        range_sigma_rel=tuple(scale * v for v in params.range_sigma_rel),
        bearing_sigma_rad=tuple(scale * v for v in params.bearing_sigma_rad),
        reported_sigma_rel=tuple(scale * v for v in params.reported_sigma_rel),
        p_confuse=params.p_confuse,
        fit_info={**params.fit_info, "localization_noise_scale": scale},
    )


@dataclass(frozen=True)
class BatchObservation:
    """One capture for ``B`` poses: the fixes, the heading (NaN without a fix) and its sigma, and which candidate
    landmarks were visible and which were detected and ranged (B, N)."""

    fix: BatchFix
    heading: np.ndarray
    heading_sigma: np.ndarray
    visible: np.ndarray
    ranged: np.ndarray


class BatchSensorModel:
    """The fitted sensor model for many poses at once, restricted to the landmarks that can be seen from ``reach``.

    ``scenario``, ``params``, ``rig``, ``config``, ``landmark_sizes``, ``margin_rad`` and ``footprint_in_view`` as for
    :class:`~secnav.perception.sensor_model.SensorModel`; ``reach``: the region the poses lie in (None: anywhere).
    """

    def __init__(
        self,
        scenario: Scenario,
        params: SensorModelParams,
        rig: RigCalibration,
        reach: BaseGeometry | None = None,
        config: LanBLocConfig | None = None,
        landmark_sizes: Mapping[str, LandmarkSize] | None = None,
        margin_rad: float = DEFAULT_FOV_MARGIN_RAD,
        footprint_in_view: float = DEFAULT_FOOTPRINT_IN_VIEW,
    ) -> None:
        if any(p > 0 for p in params.p_confuse):
            raise ValueError("BatchSensorModel: p_confuse must be 0 (identities are known, see the module docstring)")
        if landmark_sizes is None:
            landmark_sizes = load_stereo_params(resolution=rig.image_size).landmark_sizes
        identifier = LandmarkIdentifier.from_scenario(scenario, config)
        self.params = params
        self.config = identifier.config
        self.bounds = identifier.bounds
        self.max_range_m = float(scenario.camera.max_range_m)
        every = blockers_from_scenario(scenario, landmark_sizes)
        keep_lm = [
            lm
            for lm in identifier.landmarks
            if reach is None or reach.distance(Point(lm.position)) <= (self.max_range_m)
        ]
        self.landmarks = tuple(keep_lm)
        self.blockers = _blockers_near(every, reach, self.max_range_m)
        self.visibility = Visibility(
            self.landmarks, self.blockers, rig.horizontal_fov_rad, self.max_range_m, rig.camera_xy_body,
            margin_rad, footprint_in_view,
        )  # fmt: skip
        self.landmark_xy = self.visibility.landmark_xy
        polys = self.blockers.polygons
        k = max((len(p) for p in polys), default=0)
        # Each polygon's edges (padded by repeating its last one: a repeated edge crosses what the edge crosses) and
        # its circumscribed disc, a little enlarged so that touching lines are still tested exactly.
        self._poly_edges = np.array(
            [[(q[i % len(q)], q[(i + 1) % len(q)]) if i < len(q) else (q[-1], q[0]) for i in range(k)] for q in polys]
        ).reshape(len(polys), k, 2, 2)
        self._poly_centre = np.array([q.mean(axis=0) for q in polys]).reshape(-1, 2)
        self._poly_r2 = np.array(
            [(np.hypot(*(q - q.mean(axis=0)).T).max() * 1.001 + 1e-6) ** 2 for q in polys]
        ).reshape(-1)
        self._poly_r = np.sqrt(self._poly_r2)
        self._disc_r2 = self.blockers.disc_r**2
        # Coordinates as 1-D arrays: gathering from them is faster than indexing a column of the (G, 2) ones.
        self._disc_x, self._disc_y = (self.blockers.disc_xy[:, i].copy() for i in range(2))
        self._poly_cx, self._poly_cy = (self._poly_centre[:, i].copy() for i in range(2))
        own = self.visibility.own_disc
        self._own_rows, self._own_cols = np.nonzero(own >= 0)[0], own[own >= 0]
        self._view_limit = self.visibility.hfov_rad / 2 - self.visibility.margin_rad
        self._axis_only = self.visibility.footprint_in_view == 0.0 and bool(
            np.isfinite(self.visibility.own_radius).all()
        )
        # The field-of-view bound of _sight: tan of the view limit and 1e-6 rad, where that is an angle in (0, 90°).
        bound = self._view_limit + 1e-6
        self._fov_tan = math.tan(bound) if 0.0 < bound < math.pi / 2 else None
        self._range_bound = self.max_range_m + 1e-6  # what a pair in range cannot exceed, rounding included
        p = params
        self._bins = np.asarray(p.bins_m)
        self._per_bin = {
            k: np.asarray(getattr(p, k))
            for k in ("p_detect", "range_bias_rel", "range_sigma_rel", "bearing_sigma_rad", "reported_sigma_rel")
        }

    @property
    def n_landmarks(self) -> int:
        """How many candidate landmarks there are: the width of the random inputs of :meth:`observe`."""
        return len(self.landmarks)

    def visible(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For poses (B, 3): which candidate landmarks are visible (B, N), and their range and bearing from the
        reference point (B, N), by :class:`~secnav.perception.visibility.Visibility`'s rule."""
        sight = self._sight(poses)
        x, y = poses[:, 0], poses[:, 1]
        dx, dy = self.landmark_xy[:, 0][None] - x[:, None], self.landmark_xy[:, 1][None] - y[:, None]
        ok = np.zeros(dx.shape, dtype=bool)
        ok[sight.bi, sight.li] = True
        bearing = wrap_angle_mod(np.arctan2(dy, dx) - poses[:, 2][:, None])
        return ok, np.hypot(dx, dy), bearing

    def _sight(self, poses: np.ndarray) -> _Sight:
        """:meth:`visible`'s rule as index lists of the visible pairs (row-major order), with their ranges.

        The exact rule's numbers (hypot, arctan2 and the wrap: the costly part) are computed on few pairs only,
        after bounds that only drop pairs the rule rejects: the landmarks beyond the range (plus 1e-6 m) from the
        poses' bounding box, then per pair the squared distance beyond (range + 1e-6 m)² and the field-of-view
        bound (more than ``hfov/2 - margin`` plus 1e-6 rad off the camera's axis). The survivors then take the
        exact tests, elementwise as on the whole (B, N) grid, so the same pairs pass.
        """
        vis = self.visibility
        x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
        lxy = self.landmark_xy
        empty = np.zeros(0, dtype=np.int64)
        if not len(x):
            return _Sight(empty, empty, np.zeros(0))
        # The landmark culls bound all poses at once: a pose that is not finite (which sees nothing by the rule)
        # would spoil the bounds for the others, so they are skipped then.
        finite = bool(np.isfinite(poses).all())
        if finite:  # the poses' box (min and max are exact in any order; 1-D columns reduce fastest)
            lo, hi = np.array([x.min(), y.min()]), np.array([x.max(), y.max()])
            gap = np.maximum(np.maximum(lo - lxy, lxy - hi), 0.0)
            cols = np.nonzero(np.hypot(gap[:, 0], gap[:, 1]) <= self._range_bound)[0]
        else:
            cols = np.arange(len(lxy))
        c, s = np.cos(th), np.sin(th)
        bx, by = vis.camera_xy_body
        camx, camy = x + c * bx - s * by, y + s * bx + c * by
        if finite and self._fov_tan is not None and len(cols):
            cols = cols[self._may_be_in_view(camx, camy, th, cols)]
        if not len(cols):
            return _Sight(empty, empty, np.zeros(0))
        lx, ly = lxy[cols, 0], lxy[cols, 1]
        dx, dy = lx[None] - x[:, None], ly[None] - y[:, None]
        vx, vy = lx[None] - camx[:, None], ly[None] - camy[:, None]
        near = dx * dx + dy * dy <= self._range_bound**2
        if self._fov_tan is not None:
            fwd = vx * c[:, None] + vy * s[:, None]
            lat = vy * c[:, None] - vx * s[:, None]
            near &= np.abs(lat) <= self._fov_tan * fwd + 1e-9
        bi, ci = np.nonzero(near)
        li = cols[ci]
        flat = bi * len(cols) + ci  # the pairs' flat index into the fresh (B, C) arrays: take is faster than [bi, ci]
        pvx, pvy = vx.take(flat), vy.take(flat)
        b_cam = wrap_angle_mod(np.arctan2(pvy, pvx) - th[bi])
        if self._axis_only:  # footprint_in_view 0: |bearing| + 0 * half is |bearing| (as Visibility)
            keep = np.abs(b_cam) <= self._view_limit
            bi, flat, li, pvx, pvy = bi[keep], flat[keep], li[keep], pvx[keep], pvy[keep]
            ok = hypot_exceeds(pvx, pvy, vis.own_radius[li])  # the camera outside the landmark's own disc
        else:
            d_cam = np.hypot(pvx, pvy)
            r_own = vis.own_radius[li]
            half = np.arcsin(np.minimum(1.0, r_own / np.maximum(d_cam, 1e-9)))
            ok = (np.abs(b_cam) + vis.footprint_in_view * half <= self._view_limit) & (d_cam > r_own)
        rng = np.hypot(dx.take(flat), dy.take(flat))
        ok &= rng <= vis.max_range_m
        bi, li, pvx, pvy, rng = bi[ok], li[ok], pvx[ok], pvy[ok], rng[ok]
        if len(bi):  # line of sight only for the pairs still in the running (a few per pose)
            clear = self._clear(camx[bi], camy[bi], li, pvx, pvy)
            bi, li, rng = bi[clear], li[clear], rng[clear]
        return _Sight(bi, li, rng)

    def _may_be_in_view(self, camx: np.ndarray, camy: np.ndarray, th: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Which landmarks ``cols`` can lie in some camera's field of view: every camera is within ``spread`` of
        the cameras' box centre m and every heading within ``dev`` of the first, so a landmark seen from m at an
        angle α off that heading is seen off any camera's axis by at least |α| − asin(spread / distance) − dev;
        more than ``hfov/2 - margin`` (plus 1e-6 rad) means out of view for all."""
        x0, x1, y0, y1 = camx.min(), camx.max(), camy.min(), camy.max()
        mx, my = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        spread = 0.5 * math.hypot(x1 - x0, y1 - y0) + 1e-6
        dev = float(np.abs(wrap_angle_mod(th - th[0])).max())
        ox, oy = self.landmark_xy[cols, 0] - mx, self.landmark_xy[cols, 1] - my
        dist = np.hypot(ox, oy)
        seen = np.arcsin(np.minimum(1.0, spread / np.maximum(dist, spread)))  # π/2 where m is within spread
        off = np.abs(wrap_angle_mod(np.arctan2(oy, ox) - th[0]))
        return (dist <= spread) | (off - seen - dev <= self._view_limit + 1e-6)

    def _clear(self, cx: np.ndarray, cy: np.ndarray, li: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
        """Whether the sight lines from cameras (cx, cy) along (vx, vy) to landmarks ``li`` are clear (P,).

        The exact tests (a disc cuts a line, an edge of a polygon whose circumscribed disc the line passes crosses
        it) run only on the blockers that can cut some camera's line to the landmark: every camera lies within
        ``spread`` of the cameras' box centre m, so a disc of radius r that cuts a line from a camera to landmark L
        lies within r + spread of the segment m-L (the two segments are never farther apart than the cameras
        from m); that test, with 1e-6 m to spare for rounding, picks the candidates per landmark.
        """
        bl = self.blockers
        clear = np.ones(len(cx), dtype=bool)
        x0, x1, y0, y1 = cx.min(), cx.max(), cy.min(), cy.max()
        mx, my = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        spread = 0.5 * math.hypot(x1 - x0, y1 - y0) + 1e-6
        lvx, lvy = self.landmark_xy[:, 0] - mx, self.landmark_xy[:, 1] - my
        if len(bl.disc_r):
            cand = disc_cuts_sight(
                bl.disc_xy[None, :, 0] - mx, bl.disc_xy[None, :, 1] - my, lvx[:, None], lvy[:, None],
                (bl.disc_r[None] + spread) ** 2,
            )  # fmt: skip
            cand[self._own_rows, self._own_cols] = False  # a landmark's own disc does not hide it
            pi, gi = _expand(li, cand)
            if len(pi):
                wx, wy = self._disc_x[gi] - cx[pi], self._disc_y[gi] - cy[pi]
                hit = disc_cuts_sight(wx, wy, vx[pi], vy[pi], self._disc_r2[gi])
                clear[pi[hit]] = False
        if len(bl.edge_a):
            cand = disc_cuts_sight(
                self._poly_centre[None, :, 0] - mx, self._poly_centre[None, :, 1] - my, lvx[:, None], lvy[:, None],
                (self._poly_r[None] + spread) ** 2,
            )  # fmt: skip
            pi, gi = _expand(li, cand)
            if len(pi):
                wx, wy = self._poly_cx[gi] - cx[pi], self._poly_cy[gi] - cy[pi]
                near = disc_cuts_sight(wx, wy, vx[pi], vy[pi], self._poly_r2[gi])
                pi, gi = pi[near], gi[near]
                if len(pi):
                    ea, eb = self._poly_edges[gi, :, 0], self._poly_edges[gi, :, 1]  # (q, e, 2)
                    cam = np.stack([cx[pi], cy[pi]], axis=1)
                    crossed = segments_cross(cam[:, None], self.landmark_xy[li[pi]][:, None], ea, eb).any(axis=1)
                    clear[pi[crossed]] = False
        return clear

    def observe(
        self,
        poses: np.ndarray,
        u_det: np.ndarray,
        z_range: np.ndarray,
        z_bearing: np.ndarray,
        noise_scale: np.ndarray | None = None,
    ) -> BatchObservation:
        """One capture at the true poses (B, 3) with the given uniform and standard-normal draws (B, N) each.

        ``noise_scale`` (B,): a further factor on each pose's localization noise (as :func:`scaled_params`), to
        evaluate several noise levels in one batch (``secnav experiment fit-paper-noise``); None: 1.
        """
        p = self._per_bin
        sight = self._sight(poses)
        B, N = len(poses), self.n_landmarks
        bi, li = sight.bi, sight.li
        k_scale = None if noise_scale is None else np.asarray(noise_scale, dtype=float)
        # Detection and the range cut on the visible pairs only (elementwise, so each pair's numbers are those the
        # rule gives on the whole (B, N) grid).
        bins = self._bin(sight.rng)
        spread = p["range_sigma_rel"][bins]
        if k_scale is not None:
            spread = spread * k_scale[bi]
        rel = p["range_bias_rel"][bins] + spread * z_range[bi, li]
        r_meas = np.maximum(sight.rng * (1.0 + rel), 0.0)
        hit = (u_det[bi, li] < p["p_detect"][bins]) & (r_meas <= self.config.max_range_m)
        # (Pairs of a fresh (B, N) array are set and read through its flat index, rows of the landmark table taken
        # with take: the same elements as indexing, without its per-row cost.)
        vis = np.zeros((B, N), dtype=bool)
        vis.reshape(-1)[bi * N + li] = True
        ranged = np.zeros((B, N), dtype=bool)
        hb, hl = bi[hit], li[hit]
        ranged.reshape(-1)[hb * N + hl] = True
        idx, used = _columns(ranged, hb, hl)
        # The measurements of those columns (B, k), by the same elementwise rule.
        lm_xy = self.landmark_xy.take(idx, axis=0)  # (B, k, 2)
        rows = np.arange(B)[:, None]
        dx, dy = lm_xy[..., 0] - poses[:, 0][:, None], lm_xy[..., 1] - poses[:, 1][:, None]
        r_true = np.hypot(dx, dy)
        bins = self._bin(r_true)
        spread, b_spread = p["range_sigma_rel"][bins], p["bearing_sigma_rad"][bins]
        reported = p["reported_sigma_rel"][bins]
        if k_scale is not None:
            ks = k_scale[:, None]
            spread, b_spread, reported = spread * ks, b_spread * ks, reported * ks
        rel = p["range_bias_rel"][bins] + spread * z_range[rows, idx]
        r_used = np.maximum(r_true * (1.0 + rel), 0.0)
        b_true = wrap_angle_mod(np.arctan2(dy, dx) - poses[:, 2][:, None])
        b_used = b_true + b_spread * z_bearing[rows, idx]
        sigma = np.maximum(reported * r_used, self.config.min_range_sigma_m)
        hint = _layout_origin(r_used, b_used, lm_xy, used)
        fix = trilaterate_batch(
            lm_xy,
            r_used,
            sigma,
            used,
            self.bounds,
            min_landmarks=self.config.min_landmarks,
            max_residual_m=self.config.max_residual_m,
            hint=hint,
        )
        heading, heading_sigma = _heading(fix, lm_xy, b_used, used)
        return BatchObservation(fix, heading, heading_sigma, vis, ranged)

    def _bin(self, r: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(self._bins, r, side="right") - 1, 0, len(self._bins) - 2)


@dataclass(frozen=True)
class _Sight:
    """:meth:`BatchSensorModel._sight`: the visible pairs (pose indices ``bi``, landmark indices ``li``, row-major)
    and their ranges from the reference point."""

    bi: np.ndarray
    li: np.ndarray
    rng: np.ndarray


def _columns(ranged: np.ndarray, hb: np.ndarray, hl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The columns of each pose's fix (B, k) and which of them are ranged: its ranged landmarks first, in database
    order, then the first others, cut to the largest count k (``argsort(~ranged, kind="stable")[:, :k]``, so
    the fix's arrays are a few columns wide instead of every candidate's); ``hb``, ``hl``: the ranged pairs in
    row-major order.
    """
    B, N = ranged.shape
    count = np.bincount(hb, minlength=B)
    k = min(max(int(count.max(initial=0)), 1), N)  # no candidate at all: no column
    idx = np.empty((B, k), dtype=np.int64)
    flat = idx.reshape(-1)  # pairs set through the flat index (faster than idx[rows, cols], the same elements)
    flat[hb * k + np.arange(len(hb)) - (np.cumsum(count) - count)[hb]] = hl
    # A pose with fewer than k ranged landmarks takes the first k - count others: they lie among its first
    # k + count <= 2k columns.
    w = min(N, 2 * k)
    free = ~ranged[:, :w]
    rank = np.cumsum(free, axis=1)
    fr, fc = np.nonzero(free & (rank <= (k - count)[:, None]))
    flat[fr * k + count[fr] + rank.reshape(-1).take(fr * w + fc) - 1] = fc
    return idx, np.arange(k)[None] < count[:, None]


def _expand(li: np.ndarray, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For pairs looking at landmarks ``li`` (P,) and candidate blockers per landmark ``cand`` (N, G): every
    (pair, blocker) with the blocker a candidate of the pair's landmark, as two index arrays."""
    per = cand.sum(axis=1)
    _, cols = np.nonzero(cand)  # grouped by landmark, in order
    first = np.cumsum(per) - per
    count = per[li]
    pi = np.repeat(np.arange(len(li)), count)
    within = np.arange(len(pi)) - np.repeat(np.cumsum(count) - count, count)
    return pi, cols[np.repeat(first[li], count) + within]


def _blockers_near(blockers: Blockers, reach: BaseGeometry | None, max_range_m: float) -> Blockers:
    """The discs and polygons that can cut a sight line from ``reach`` to a landmark within ``max_range_m``."""
    if reach is None:
        return blockers
    area = reach.buffer(max_range_m)
    discs = [
        (tuple(xy), float(r), owner)
        for xy, r, owner in zip(blockers.disc_xy, blockers.disc_r, blockers.disc_owner, strict=True)
        if area.distance(Point(xy)) <= r
    ]
    polygons = [p for p in blockers.polygons if shapely.intersects(area, Polygon(p))]
    return Blockers.build(discs, polygons)


def _layout_origin(r: np.ndarray, b: np.ndarray, lm_xy: np.ndarray, used: np.ndarray) -> np.ndarray:
    """The body origin's world position from the 2-D rigid fit of the measured layout onto the map (B, 2); ``r``,
    ``b`` and ``used`` (B, k), the landmarks ``lm_xy`` (B, k, 2).

    In 2-D the best rotation of the centred body points ``a`` onto the centred world points ``w`` has the angle
    ``atan2(Σ a_x w_y − a_y w_x, Σ a_x w_x + a_y w_y)``: the closed form of the Kabsch fit
    (:func:`~secnav.perception.identification.rigid_fit`) that LanBLoc's identity step starts the fix from.
    """
    m = used.astype(float)
    n = np.maximum(row_sum(m), 1.0)
    bx, by = r * np.cos(b), r * np.sin(b)
    mbx, mby = row_sum(bx * m) / n, row_sum(by * m) / n
    lx, ly = lm_xy[..., 0], lm_xy[..., 1]
    mwx, mwy = row_sum(lx * m) / n, row_sum(ly * m) / n
    ax, ay = (bx - mbx[:, None]) * m, (by - mby[:, None]) * m
    wx, wy = (lx - mwx[:, None]) * m, (ly - mwy[:, None]) * m
    angle = np.arctan2(row_sum(ax * wy - ay * wx), row_sum(ax * wx + ay * wy))
    c, s = np.cos(angle), np.sin(angle)
    out = np.empty((len(r), 2))
    out[:, 0], out[:, 1] = mwx - (c * mbx - s * mby), mwy - (s * mbx + c * mby)
    return out


def _heading(fix: BatchFix, lm_xy: np.ndarray, bearing: np.ndarray, used: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~secnav.perception.identification.heading_from_bearings` per fix: the weighted circular mean of each
    used landmark's world bearing minus its measured bearing, and its sigma; NaN where there is no fix."""
    fx, fy = fix.xy[:, 0:1], fix.xy[:, 1:2]
    dx, dy = lm_xy[..., 0] - fx, lm_xy[..., 1] - fy
    d = np.hypot(dx, dy)
    samples = np.arctan2(dy, dx) - bearing
    trace = fix.covariance[:, 0, 0] + fix.covariance[:, 1, 1]
    pos_sigma = np.sqrt(np.maximum(trace, 1e-6) / 2)[:, None]
    m = used & fix.ok[:, None]
    w = np.where(m, 1.0 / (np.arctan2(pos_sigma, np.maximum(d, 1.0)) ** 2 + _HEADING_BEARING_SIGMA**2), 0.0)
    mean = np.arctan2(row_sum(w * np.sin(samples)), row_sum(w * np.cos(samples)))
    total = row_sum(w)
    ok = fix.ok & (total > 0)
    return np.where(ok, mean, np.nan), np.where(ok, 1.0 / np.sqrt(np.where(ok, total, 1.0)), np.nan)
