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
        vis = self.visibility
        x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
        c, s = np.cos(th), np.sin(th)
        bx, by = vis.camera_xy_body
        camx, camy = x + c * bx - s * by, y + s * bx + c * by
        lx, ly = self.landmark_xy[:, 0], self.landmark_xy[:, 1]
        dx, dy = lx[None] - x[:, None], ly[None] - y[:, None]
        rng = np.hypot(dx, dy)
        vx, vy = lx[None] - camx[:, None], ly[None] - camy[:, None]
        d_cam = np.hypot(vx, vy)
        b_cam = wrap_angle_mod(np.arctan2(vy, vx) - th[:, None])
        r_own = vis.own_radius[None]
        half = np.arcsin(np.minimum(1.0, r_own / np.maximum(d_cam, 1e-9)))
        in_view = np.abs(b_cam) + vis.footprint_in_view * half <= vis.hfov_rad / 2 - vis.margin_rad
        ok = (rng <= vis.max_range_m) & in_view & (d_cam > r_own)
        bi, li = np.nonzero(ok)  # line of sight only for the pairs still in the running (a few per pose)
        if len(bi):
            blocked = ~self._clear(camx[bi], camy[bi], li, vx[bi, li], vy[bi, li])
            ok[bi[blocked], li[blocked]] = False
        bearing = wrap_angle_mod(np.arctan2(dy, dx) - th[:, None])
        return ok, rng, bearing

    def _clear(self, cx: np.ndarray, cy: np.ndarray, li: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
        """Whether the sight lines from cameras (cx, cy) along (vx, vy) to landmarks ``li`` are clear (P,)."""
        bl = self.blockers
        clear = np.ones(len(cx), dtype=bool)
        if len(bl.disc_r):
            wx, wy = bl.disc_xy[None, :, 0] - cx[:, None], bl.disc_xy[None, :, 1] - cy[:, None]
            hit = disc_cuts_sight(wx, wy, vx[:, None], vy[:, None], bl.disc_r[None] ** 2)
            hit &= np.arange(len(bl.disc_r))[None] != self.visibility.own_disc[li][:, None]
            clear &= ~hit.any(axis=1)
        if len(bl.edge_a):
            # A polygon can cut a sight line only if the line passes within its circumscribed disc: the edge test
            # runs on those pairs only.
            wx = self._poly_centre[None, :, 0] - cx[:, None]
            wy = self._poly_centre[None, :, 1] - cy[:, None]
            near = disc_cuts_sight(wx, wy, vx[:, None], vy[:, None], self._poly_r2[None])
            pi, gi = np.nonzero(near & clear[:, None])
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
        vis, r_true, b_true = self.visible(poses)
        bins = np.clip(np.searchsorted(self._bins, r_true, side="right") - 1, 0, len(self._bins) - 2)
        spread, b_spread = p["range_sigma_rel"][bins], p["bearing_sigma_rad"][bins]
        reported = p["reported_sigma_rel"][bins]
        if noise_scale is not None:
            k = np.asarray(noise_scale, dtype=float)[:, None]
            spread, b_spread, reported = spread * k, b_spread * k, reported * k
        rel = p["range_bias_rel"][bins] + spread * z_range
        r_meas = np.maximum(r_true * (1.0 + rel), 0.0)
        b_meas = b_true + b_spread * z_bearing
        sigma = np.maximum(reported * r_meas, self.config.min_range_sigma_m)
        ranged = vis & (u_det < p["p_detect"][bins]) & (r_meas <= self.config.max_range_m)
        # Each pose's ranged landmarks first, in database order, cut to the largest count: the fix's arrays are
        # then a few columns wide instead of every candidate's.
        k = max(int(ranged.sum(axis=1).max(initial=0)), 1)
        idx = np.argsort(~ranged, axis=1, kind="stable")[:, :k]
        used = np.take_along_axis(ranged, idx, axis=1)
        r_used, b_used = np.take_along_axis(r_meas, idx, axis=1), np.take_along_axis(b_meas, idx, axis=1)
        lm_xy = self.landmark_xy[idx]  # (B, k, 2)
        hint = _layout_origin(r_used, b_used, lm_xy, used)
        fix = trilaterate_batch(
            lm_xy,
            r_used,
            np.take_along_axis(sigma, idx, axis=1),
            used,
            self.bounds,
            min_landmarks=self.config.min_landmarks,
            max_residual_m=self.config.max_residual_m,
            hint=hint,
        )
        heading, heading_sigma = _heading(fix, lm_xy, b_used, used)
        return BatchObservation(fix, heading, heading_sigma, vis, ranged)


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
    n = np.maximum(m.sum(axis=1), 1.0)
    bx, by = r * np.cos(b), r * np.sin(b)
    mbx, mby = (bx * m).sum(axis=1) / n, (by * m).sum(axis=1) / n
    lx, ly = lm_xy[..., 0], lm_xy[..., 1]
    mwx, mwy = (lx * m).sum(axis=1) / n, (ly * m).sum(axis=1) / n
    ax, ay = (bx - mbx[:, None]) * m, (by - mby[:, None]) * m
    wx, wy = (lx - mwx[:, None]) * m, (ly - mwy[:, None]) * m
    angle = np.arctan2((ax * wy - ay * wx).sum(axis=1), (ax * wx + ay * wy).sum(axis=1))
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([mwx - (c * mbx - s * mby), mwy - (s * mbx + c * mby)], axis=1)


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
    mean = np.arctan2((w * np.sin(samples)).sum(axis=1), (w * np.cos(samples)).sum(axis=1))
    total = w.sum(axis=1)
    ok = fix.ok & (total > 0)
    return np.where(ok, mean, np.nan), np.where(ok, 1.0 / np.sqrt(np.where(ok, total, 1.0)), np.nan)
