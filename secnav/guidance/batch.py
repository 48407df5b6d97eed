"""The paper's guidance over a batch axis: :class:`~secnav.guidance.controller.Guidance` for many trials at once.

The same decisions as the scalar class, on the same inputs (``tests/test_kinematic.py`` runs both): projection on
the reference searched from ``progress − max_backtrack_m`` on, the segment that never moves back, the stop within
``goal_tolerance_m``, pure pursuit at ``lookahead_m``, the motion-model roll-out over ``horizon_s`` (the turn ending
once the heading error is used up, the roll-out once it would pass the goal), the hull test of the current and the
next segment and, where it fails, ComputeNewControlInput: steer at the next hull's centroid, slower. The hull test
is the half-plane test of :func:`~secnav.guidance.hull.points_in_convex_polygon` (the scalar class uses the even-odd
rule; on a convex hull the two agree, within the same boundary band).
"""

from __future__ import annotations

import numpy as np

from secnav.description.geometry import wrap_angle
from secnav.estimation.motion import MotionLimits
from secnav.guidance.controller import GuidanceConfig
from secnav.guidance.hull import PIP_RTOL, polygon_area
from secnav.guidance.safe_path import SafePathGeometry

__all__ = ["BatchCommand", "BatchGuidance"]


class BatchCommand:
    """One guidance decision per row: ``v_desired``, ``dtheta``, ``stop`` (within the goal tolerance) and ``done``
    (stopping and stopped), ``safe`` (the predicted position in the current or next hull), ``s`` (progress, m)."""

    __slots__ = ("done", "dtheta", "s", "safe", "stop", "v_desired")

    def __init__(self, v_desired, dtheta, stop, done, safe, s) -> None:
        self.v_desired, self.dtheta, self.stop, self.done, self.safe, self.s = v_desired, dtheta, stop, done, safe, s


def _padded_hulls(geometry: SafePathGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Every segment's hull, counter-clockwise, padded to the same vertex count by repeating its last vertex (a
    zero-length edge, which the half-plane test ignores), and the centroids."""
    hulls = []
    for seg in geometry.segments:
        h = np.asarray(seg.hull, dtype=float)
        hulls.append(h[::-1] if polygon_area(h) < 0 else h)
    k = max(len(h) for h in hulls)
    out = np.stack([np.concatenate([h, np.repeat(h[-1:], k - len(h), axis=0)]) for h in hulls])
    return out, np.stack([np.asarray(seg.centroid, dtype=float) for seg in geometry.segments])


class BatchGuidance:
    """:class:`~secnav.guidance.controller.Guidance` for ``n`` trials on one safe path."""

    def __init__(
        self, geometry: SafePathGeometry, limits: MotionLimits, dt: float, n: int, config: GuidanceConfig | None = None
    ) -> None:
        self.geometry, self.limits, self.dt = geometry, limits, float(dt)
        self.config = config or GuidanceConfig()
        ref = np.asarray(geometry.reference, dtype=float)
        self._a, self._ab = ref[:-1], np.diff(ref, axis=0)
        self._len2 = np.maximum((self._ab * self._ab).sum(axis=1), 1e-12)
        self._s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref, axis=0), axis=1))])
        self._ref = ref
        self.length = float(self._s[-1])
        self._ends = np.array([seg.s_end for seg in geometry.segments])
        self._hulls, self._centroids = _padded_hulls(geometry)
        self.segment = np.zeros(n, dtype=np.int64)
        self.progress = np.zeros(n)

    def take(self, keep: np.ndarray) -> None:
        self.segment, self.progress = self.segment[keep], self.progress[keep]

    def _project(self, xy: np.ndarray) -> np.ndarray:
        rel = xy[:, None, :] - self._a[None]
        t = np.clip((rel * self._ab[None]).sum(axis=2) / self._len2[None], 0.0, 1.0)
        proj = self._a[None] + t[..., None] * self._ab[None]
        s = self._s[None, :-1] + t * np.sqrt(self._len2)[None]
        d = np.linalg.norm(proj - xy[:, None, :], axis=2)
        start = self.progress - self.config.max_backtrack_m
        behind = s < start[:, None]
        d[behind] = np.inf
        # A row behind its search start on every edge takes the start itself, as Guidance._project explains.
        return np.where(behind.all(axis=1), start, s[np.arange(len(xy)), np.argmin(d, axis=1)])

    def _point_at(self, s: np.ndarray) -> np.ndarray:
        s = np.clip(s, 0.0, self.length)
        return np.stack([np.interp(s, self._s, self._ref[:, 0]), np.interp(s, self._s, self._ref[:, 1])], axis=1)

    def __call__(self, state: np.ndarray) -> BatchCommand:
        cfg = self.config
        xy, theta, v = state[:, :2], state[:, 2], state[:, 3]
        s = self._project(xy)
        self.progress = np.maximum(self.progress, s)
        seg = np.minimum(np.searchsorted(self._ends, s, side="right"), len(self._ends) - 1)
        self.segment = np.maximum(self.segment, seg)
        remaining = self.length - s
        stop = remaining <= cfg.goal_tolerance_m
        target = self._point_at(s + cfg.lookahead_m)
        v_des, dtheta, err = self._steer(xy, theta, target, remaining)
        predicted = self._predict(state, v_des, dtheta, err, remaining)
        n_seg = len(self._ends)
        nxt = np.minimum(self.segment + 1, n_seg - 1)
        safe = self._inside(predicted, self.segment) | ((self.segment + 1 < n_seg) & self._inside(predicted, nxt))
        aim = self._centroids[np.where(self.segment + 1 < n_seg, nxt, self.segment)]
        cv, cd, _ = self._steer(xy, theta, aim, remaining)
        v_des = np.where(safe, v_des, cv * cfg.correction_speed_fraction)
        dtheta = np.where(safe, dtheta, cd)
        v_des = np.where(stop, 0.0, v_des)
        dtheta = np.where(stop, 0.0, dtheta)
        done = stop & (np.abs(v) < cfg.stopped_speed)
        return BatchCommand(v_des, dtheta, stop, done, safe | stop, s)

    def _steer(
        self, xy: np.ndarray, theta: np.ndarray, target: np.ndarray, remaining: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg, lim = self.config, self.limits
        heading = np.arctan2(target[:, 1] - xy[:, 1], target[:, 0] - xy[:, 0])
        err = np.asarray(wrap_angle(heading - theta), dtype=float).reshape(len(xy))
        bound = lim.m * self.dt
        dtheta = np.clip(cfg.heading_gain * err * self.dt, -bound, bound)
        cruise = cfg.cruise_fraction * lim.v_max
        v_des = cruise * np.maximum(cfg.min_speed_fraction, np.cos(err))
        v_des = np.minimum(v_des, np.sqrt(2.0 * cfg.stop_decel_fraction * lim.d * np.maximum(remaining, 0.0)))
        return v_des, dtheta, err

    def _predict(
        self, state: np.ndarray, v_des: np.ndarray, dtheta: np.ndarray, err: np.ndarray, remaining: np.ndarray
    ) -> np.ndarray:
        # The motion model's step (step_batch), unrolled on plain arrays: the heading needs no wrapping here (only
        # its cosine and sine are used), and the speed's rule is that of step_batch.
        lim, dt = self.limits, self.dt
        x, y, th, v = (np.array(state[:, i], dtype=float) for i in range(4))
        left = np.abs(err)
        travelled = np.zeros(len(x))
        rolling = np.ones(len(x), dtype=bool)
        target = np.minimum(v_des, lim.v_max)
        floor = np.maximum(target, 0.0)
        bound = lim.m * dt
        for _ in range(max(1, round(self.config.horizon_s / self.dt))):
            turn = np.copysign(np.minimum(np.abs(dtheta), left), dtheta)
            left = left - np.abs(turn)
            v1 = np.where(target > v, np.minimum(v + lim.a * dt, target), np.maximum(v - lim.d * dt, floor))
            th1 = th + np.clip(turn, -bound, bound)
            x1, y1 = x + v1 * dt * np.cos(th1), y + v1 * dt * np.sin(th1)
            travelled = travelled + np.hypot(x1 - x, y1 - y)
            rolling &= ~(travelled > remaining)
            x, y, th, v = (np.where(rolling, new, old) for new, old in ((x1, x), (y1, y), (th1, th), (v1, v)))
            if not rolling.any():
                break
        return np.stack([x, y], axis=1)

    def _inside(self, points: np.ndarray, segment: np.ndarray) -> np.ndarray:
        """Whether each point lies in its segment's hull (boundary band as the scalar tests')."""
        poly = self._hulls[segment]  # (b, k, 2)
        a = poly
        e = np.roll(poly, -1, axis=1) - a
        length = np.hypot(e[..., 0], e[..., 1])
        cross = e[..., 0] * (points[:, None, 1] - a[..., 1]) - e[..., 1] * (points[:, None, 0] - a[..., 0])
        signed = np.divide(cross, length, out=np.zeros_like(cross), where=length > 0)
        band = PIP_RTOL * np.maximum(np.abs(poly).max(axis=(1, 2)), np.abs(points).max(axis=1))
        return np.all(signed >= -band[:, None], axis=1)
