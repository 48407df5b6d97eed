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

import bisect
import math

import numpy as np

from secnav.description.geometry import wrap_angle
from secnav.description.reductions import clip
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
        # Per-path constants of the projection and the hull test (each as the per-call expression computed it).
        self._ax, self._ay = self._a[:, 0].copy(), self._a[:, 1].copy()
        self._abx, self._aby = self._ab[:, 0].copy(), self._ab[:, 1].copy()
        self._seg_len = np.sqrt(self._len2)
        self._s0 = self._s[:-1].copy()
        self._s_end = self._s0 + 1.0 * self._seg_len  # the largest arc length the projection gives on each edge
        self._s_end_list = self._s_end.tolist()
        self._edge_lo, self._edge_hi = np.minimum(ref[:-1], ref[1:]), np.maximum(ref[:-1], ref[1:])  # bounding boxes
        poly = self._hulls
        e = np.roll(poly, -1, axis=1) - poly
        length = np.hypot(e[..., 0], e[..., 1])
        self._hx, self._hy = poly[..., 0].copy(), poly[..., 1].copy()
        self._hex, self._hey = e[..., 0].copy(), e[..., 1].copy()
        # A zero-length (padding) edge has e = 0, so its cross product is ±0 and its signed distance ±0 (the 0 the
        # guarded division gave): dividing it by 1 instead keeps the test as it was.
        self._hlen = np.where(length > 0, length, 1.0)
        self._hpad = np.where(length > 0, 0.0, np.inf)  # padding edges do not bound the clearance
        # The six per-edge tables stacked (6, segments, k): one take gathers a row's hull (faster than indexing
        # each table, the same elements).
        self._hull_table = np.stack([self._hx, self._hy, self._hex, self._hey, self._hlen, self._hpad])
        self._steps = max(1, round(self.config.horizon_s / self.dt))
        self._hmax = np.abs(poly).max(axis=(1, 2))
        self.segment = np.zeros(n, dtype=np.int64)
        self.progress = np.zeros(n)

    def take(self, keep: np.ndarray) -> None:
        self.segment, self.progress = self.segment[keep], self.progress[keep]

    def _project(self, xy: np.ndarray) -> np.ndarray:
        # The arc length of the nearest point of the reference (searched from progress - max_backtrack_m on), per
        # coordinate: rel·ab is rel_x ab_x + rel_y ab_y and the distance sqrt(dx² + dy²), as the sums over the
        # last axis of the (B, S, 2) form computed them.
        start = self.progress - self.config.max_backtrack_m
        edges = self._edges(xy, start)
        x, y = xy[:, 0:1], xy[:, 1:2]
        ax, ay, abx, aby = self._ax[edges], self._ay[edges], self._abx[edges], self._aby[edges]
        rx, ry = x - ax, y - ay
        t = clip((rx * abx + ry * aby) / self._len2[edges], 0.0, 1.0)
        ex, ey = ax + t * abx - x, ay + t * aby - y
        s = self._s0[edges] + t * self._seg_len[edges]
        d = np.sqrt(ex * ex + ey * ey)
        behind = s < start[:, None]
        d[behind] = np.inf
        # A row behind its search start on every edge takes the start itself, as Guidance._project explains.
        nearest = s.take(np.arange(len(xy)) * s.shape[1] + np.argmin(d, axis=1))  # s[rows, argmin], flat
        return np.where(behind.all(axis=1), start, nearest)

    def _edges(self, xy: np.ndarray, start: np.ndarray) -> np.ndarray | slice:
        """The reference edges :meth:`_project` must evaluate: every edge that can hold some row's nearest point.

        Left out: the edges that end before every row's search start (an arc length on an edge is at most its end:
        the rule would set their distances to inf for every row; the last edge, ending at the path's length, always
        stays), and the edges farther from the rows' bounding box than ``bound``, the largest over the rows of the
        distance to the first edge that starts at or after the row's search start (an edge the rule never marks
        behind for that row, so its nearest point is at most that far). A left-out edge is then farther from every
        row than a kept one (by 1e-6 m at least, far more than rounding), so it is never the minimum nor ties it:
        the same argmin, and no row is behind on every kept edge unless it was on every edge.
        """
        first = float(start.min())
        # bisect_left on the list is searchsorted's side="left", without its per-call cost for one number
        j0 = min(bisect.bisect_left(self._s_end_list, first), len(self._s_end) - 1) if first == first else 0  # NaN: all
        ahead = np.searchsorted(self._s0, start)  # each row's first edge starting at or after its search start
        if len(self._s0) - j0 <= 2 or not len(xy) or ahead.max() >= len(self._s0):
            return slice(j0, None)
        x, y = xy[:, 0], xy[:, 1]
        ax, ay, abx, aby = self._ax[ahead], self._ay[ahead], self._abx[ahead], self._aby[ahead]
        t = clip(((x - ax) * abx + (y - ay) * aby) / self._len2[ahead], 0.0, 1.0)
        ex, ey = ax + t * abx - x, ay + t * aby - y
        bound = float(np.sqrt(ex * ex + ey * ey).max())
        x0, x1, y0, y1 = float(x.min()), float(x.max()), float(y.min()), float(y.max())
        if not all(map(math.isfinite, (bound, x0, x1, y0, y1))):  # a NaN row: every edge, as the rule has it
            return slice(j0, None)
        gx = np.maximum(np.maximum(self._edge_lo[j0:, 0] - x1, x0 - self._edge_hi[j0:, 0]), 0.0)
        gy = np.maximum(np.maximum(self._edge_lo[j0:, 1] - y1, y0 - self._edge_hi[j0:, 1]), 0.0)
        return j0 + np.nonzero(np.hypot(gx, gy) <= bound * (1.0 + 1e-9) + 1e-6)[0]

    def _point_at(self, s: np.ndarray) -> np.ndarray:
        s = clip(s, 0.0, self.length)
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
        n_seg = len(self._ends)
        has_next = self.segment + 1 < n_seg
        nxt = np.minimum(self.segment + 1, n_seg - 1)
        # The roll-out moves the point by at most steps · dt · max(|v|, target speed) (its speed never leaves that
        # range): where the estimate is farther than that (and 1e-6 m) from every edge of its current hull, the
        # predicted point lies inside it and the command is safe, whatever the roll-out's exact end. Only the
        # other rows are rolled out and tested.
        reach = self._steps * self.dt * np.maximum(np.abs(v), np.minimum(v_des, self.limits.v_max))
        safe = self._clearance(xy[:, 0], xy[:, 1], self.segment) > reach + 1e-6
        todo = np.nonzero(~safe)[0]
        if len(todo):
            px, py = self._predict(state.take(todo, axis=0), v_des[todo], dtheta[todo], err[todo], remaining[todo])
            inside = self._inside(px, py, np.stack([self.segment[todo], nxt[todo]], axis=1))
            safe[todo] = inside[:, 0] | (has_next[todo] & inside[:, 1])
        bad = np.nonzero(~safe)[0]
        if len(bad):  # ComputeNewControlInput for the unsafe rows only (elementwise: each row's own numbers)
            aim = self._centroids.take(np.where(has_next[bad], nxt[bad], self.segment[bad]), axis=0)
            cv, cd, _ = self._steer(xy[bad], theta[bad], aim, remaining[bad])
            v_des[bad], dtheta[bad] = cv * cfg.correction_speed_fraction, cd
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
        dtheta = clip(cfg.heading_gain * err * self.dt, -bound, bound)
        cruise = cfg.cruise_fraction * lim.v_max
        v_des = cruise * np.maximum(cfg.min_speed_fraction, np.cos(err))
        v_des = np.minimum(v_des, np.sqrt(2.0 * cfg.stop_decel_fraction * lim.d * np.maximum(remaining, 0.0)))
        return v_des, dtheta, err

    def _predict(
        self, state: np.ndarray, v_des: np.ndarray, dtheta: np.ndarray, err: np.ndarray, remaining: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        # The motion model's step (step_batch), unrolled on plain arrays: the heading needs no wrapping here (only
        # its cosine and sine are used), and the speed's rule is that of step_batch. Each roll-out step turns by
        # min(|dtheta|, heading error left), clipped to the maneuverability bound m dt; the error left drops by the
        # unclipped amount. A row stops rolling (keeps its last point) once it would pass the goal.
        #
        # Evaluated for all steps at once where a step's value is a running sum (NumPy's cumsum adds in order, as
        # the step-by-step loop did): the error left is |err| minus |dtheta| per step until it is used up (the step
        # that uses it turns by what is left, later ones by 0), the headings and the positions are running sums,
        # and so is the distance travelled; the point kept is the last one before the distance passes remaining.
        lim, dt = self.limits, self.dt
        x, y, th, v = state[:, 0], state[:, 1], state[:, 2], state[:, 3]
        steps, m = self._steps, len(x)
        size = np.abs(dtheta)
        left = np.empty((steps, m))
        left[0] = np.abs(err)
        left[1:] = -size
        np.cumsum(left, axis=0, out=left)  # the error left before each step (negative once used up)
        turn = np.copysign(np.minimum(size, np.maximum(left, 0.0)), dtheta)
        bound = lim.m * dt
        if not (size <= bound).all():  # guidance's own commands are within it: the clip is then the identity
            turn = clip(turn, -bound, bound)
        heading = np.empty((steps + 1, m))
        heading[0], heading[1:] = th, turn
        heading = np.cumsum(heading, axis=0, out=heading)[1:]
        target = np.minimum(v_des, lim.v_max)
        floor = np.maximum(target, 0.0)
        up, down = lim.a * dt, lim.d * dt
        if not (target < 0.0).any():
            # A row below its target speed ramps up by a·dt per step until it reaches it and stays there; one at or
            # above it ramps down by d·dt until the floor (the target, >= 0 here) and stays: running sums clipped
            # at the end, each step's value that of the rule's step from the one before.
            ramp = np.empty((steps + 1, m))
            ramp[0] = v
            ramp[1:] = up
            rise = np.minimum(np.cumsum(ramp, axis=0)[1:], target)
            ramp[1:] = -down
            fall = np.maximum(np.cumsum(ramp, axis=0)[1:], floor)
            travel = np.where(target > v, rise, fall) * dt
        else:  # a negative target (not guidance's own commands): the rule step by step
            travel = np.empty((steps, m))
            for i in range(steps):
                v = np.where(target > v, np.minimum(v + up, target), np.maximum(v - down, floor))
                np.multiply(v, dt, out=travel[i])
        px, py = np.empty((steps + 1, m)), np.empty((steps + 1, m))
        px[0], py[0] = x, y
        np.multiply(travel, np.cos(heading), out=px[1:])
        np.multiply(travel, np.sin(heading), out=py[1:])
        np.cumsum(px, axis=0, out=px)
        np.cumsum(py, axis=0, out=py)
        # Only a row that may pass the goal needs its distance travelled: each step's length (the hypot of the
        # positions' difference) is |travel| to within rounding (< 1e-12 m on the battlefield), so a row whose
        # |travel| sum, with 1e-9 of it and 1e-6 m to spare, is below remaining never passes it (nor does a NaN
        # row: its comparison is False either way) and keeps its last point.
        last = np.full(m, steps)
        near = np.nonzero(np.abs(travel).sum(axis=0) * (1.0 + 1e-9) + 1e-6 >= remaining)[0]
        if len(near):
            hx, hy = px.take(near, axis=1), py.take(near, axis=1)
            travelled = np.cumsum(np.hypot(hx[1:] - hx[:-1], hy[1:] - hy[:-1]), axis=0)
            past = travelled > remaining[near]
            last[near] = np.where(past.any(axis=0), np.argmax(past, axis=0), steps)
        flat = last * m + np.arange(m)  # px[last, cols] through the flat index
        return px.take(flat), py.take(flat)

    def _inside(self, px: np.ndarray, py: np.ndarray, segment: np.ndarray) -> np.ndarray:
        """Whether each point (px, py) (b,) lies in the hulls of ``segment`` (b, j): (b, j); the boundary band as
        the scalar tests'."""
        ax, ay, ex, ey, length, _ = self._hull_table.take(segment, axis=1)  # (b, j, k) each
        cross = ex * (py[:, None, None] - ay) - ey * (px[:, None, None] - ax)
        signed = cross / length
        band = PIP_RTOL * np.maximum(self._hmax.take(segment), np.maximum(np.abs(px), np.abs(py))[:, None])
        inside = signed >= -band[..., None]
        out = inside[..., 0]
        for j in range(1, inside.shape[2]):  # np.all over the edges, without the reduction's per-row cost
            out = out & inside[..., j]
        return out

    def _clearance(self, px: np.ndarray, py: np.ndarray, segment: np.ndarray) -> np.ndarray:
        """The distance of each point (b,) inside its segment's hull to the hull's edges (the smallest signed
        distance to their lines; negative outside)."""
        ax, ay, ex, ey, length, pad = self._hull_table.take(segment, axis=1)  # (b, k) each
        cross = ex * (py[:, None] - ay) - ey * (px[:, None] - ax)
        signed = cross / length + pad
        out = signed[:, 0]
        for j in range(1, signed.shape[1]):  # the row minimum (np.minimum as min's reduction, value for value)
            out = np.minimum(out, signed[:, j])
        return out
