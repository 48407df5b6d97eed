"""Guidance and wheel control: the paper's safety check (Algorithm 3) and a differential-drive controller.

The paper gives the decision, not the command it keeps: "if the [EKF-]predicted position lies within the
convex hull, it will move with the default command (desired speed, desired heading); otherwise it checks the
adjacent convex hulls and makes movement decisions" and, in Algorithm 3, "ComputeNewControlInput(current hull,
next hull)". What this module fills in, each choice a field of :class:`GuidanceConfig`:

1. **Progress.** The estimate is projected on the reference polyline (arc length ``s``); the current segment
   is the one containing ``s``, and never moves backwards (a noisy estimate must not send the rover back).
2. **Default command.** Pure pursuit: the desired heading points at the reference ``lookahead_m`` ahead of
   the projection; ``dtheta = clip(heading_gain * error * dt, +-m dt)``, a proportional heading-rate
   controller within the maneuverability limit. The desired speed is ``cruise_fraction * v_max``, reduced by
   ``cos(error)`` in turns and to ``sqrt(2 * stop_decel_fraction * d * remaining)`` before the goal, so the
   rover stops at the end of the path.
3. **Safety check (Algorithm 3).** The motion model rolls the command ``horizon_s`` ahead from the estimate
   (the turn stops once the heading error is used up); if the predicted position lies in the current or the
   next segment's convex hull (even-odd test, :func:`secnav.guidance.hull.point_in_convex_polygon`) the
   command is kept (``mode="follow"``). Otherwise **ComputeNewControlInput** steers at the next segment's hull
   centroid (the current one's on the last segment) at ``correction_speed_fraction`` of the speed
   (``mode="correct"``): the centroid lies on the reference, deep inside both hulls.
4. **Goal.** Within ``goal_tolerance_m`` of the end (by the estimate's arc length), the command is zero
   speed (``mode="stop"``); ``done`` once the estimated speed is below ``stopped_speed``.
5. **Corners** (beyond the paper; :mod:`secnav.guidance.corners`). At a vertex sharper than the rover can
   round within ``corner_tolerance_m`` at cruise, the speed follows a braking curve to the corner's speed and
   the target stays on the incoming edge's line; a rounded corner is then turned at its speed towards the
   outgoing line, and at a pivot corner the rover stops on the vertex and turns in place (``mode="pivot"``:
   zero speed, the heading-rate controller on the outgoing edge's heading) until within ``pivot_align_rad``.
   The safety check of 3. judges these commands as any other (its roll-out ends at a pivot vertex as at the
   goal). Paths whose vertices the rover rounds at cruise (every battlefield path) are guided exactly as
   without this step.

:class:`WheelController` turns ``(v_desired, dtheta)`` into left/right wheel speeds for the MuJoCo
actuators: body rate ``omega = dtheta / dt`` within ``m``, speed within ``[0, v_max]``, then the
differential-drive inverse kinematics. The environment's drive electronics apply the acceleration limits.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from secnav.estimation import motion
from secnav.estimation.motion import MotionLimits
from secnav.guidance.corners import Corner, CornerTracker, find_corners
from secnav.guidance.hull import point_in_convex_polygon
from secnav.guidance.safe_path import SafePathGeometry

Mode = Literal["follow", "correct", "pivot", "stop"]


@dataclass(frozen=True)
class GuidanceConfig:
    """Guidance parameters the paper leaves open (defaults chosen for the 1.5 m/s rover and 4 m margins)."""

    lookahead_m: float = 3.0  # pure-pursuit look-ahead: ~2 s at cruise, well under the 10 m segments
    cruise_fraction: float = 0.8  # of v_max: headroom for the heading controller's speed reduction
    heading_gain: float = 1.5  # 1/s: heading-rate command per radian of error; saturates at m beyond ~30 deg
    horizon_s: float = 1.0  # how far ahead the safety check predicts (10 control ticks)
    correction_speed_fraction: float = 0.5  # speed while steering back to the next hull's centroid
    min_speed_fraction: float = 0.25  # slowest cruise in a sharp turn, of the cruise speed
    stop_decel_fraction: float = 0.5  # of the deceleration limit d, for the stop at the goal
    goal_tolerance_m: float = 0.15  # the command becomes 0 within this arc length of the end
    stopped_speed: float = 0.02  # m/s: below this the rover counts as stopped
    max_backtrack_m: float = 2.0  # the projection searches no further back than this from the last progress
    # Corners (secnav/guidance/corners.py): where the path turns more sharply than the rover can round at cruise.
    corner_tolerance_m: float = 0.1  # how far a rounded corner may swing off the vertex; well inside a 0.5 m margin
    corner_rate_fraction: float = 0.8  # of m, the heading rate a rounded corner is planned with: headroom to steer
    pivot_align_rad: float = 0.05  # a pivot in place ends within this of the outgoing edge's heading

    # Read only where a path has corners: the summaries of paths without any stay as they were.
    CORNER_FIELDS: ClassVar[tuple[str, ...]] = ("corner_tolerance_m", "corner_rate_fraction", "pivot_align_rad")

    def __post_init__(self) -> None:
        positive = ("lookahead_m", "cruise_fraction", "heading_gain", "horizon_s", "goal_tolerance_m")
        for name in (*positive, "corner_tolerance_m", "pivot_align_rad"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GuidanceConfig.{name} must be > 0, got {getattr(self, name)}")
        fractions = ("cruise_fraction", "correction_speed_fraction", "min_speed_fraction", "stop_decel_fraction")
        for name in (*fractions, "corner_rate_fraction"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"GuidanceConfig.{name} must be in (0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class GuidanceCommand:
    """One guidance decision: the motion-model control ``(v_desired, dtheta)`` and why it was chosen."""

    v_desired: float
    dtheta: float
    segment: int
    predicted: tuple[float, float]
    safe: bool  # the predicted position lies in the current or next hull
    mode: Mode
    done: bool
    s: float  # progress along the reference, m


def path_corners(reference: np.ndarray, limits: MotionLimits, config: GuidanceConfig) -> tuple[Corner, ...]:
    """The corners of a reference that guidance tracks specially (:func:`secnav.guidance.corners.find_corners`)."""
    cruise = config.cruise_fraction * limits.v_max
    return find_corners(
        reference,
        tolerance_m=config.corner_tolerance_m,
        max_rate=limits.m,
        rate_fraction=config.corner_rate_fraction,
        cruise=cruise,
        pivot_below=config.min_speed_fraction * cruise,  # slower than the slowest turning cruise: turn in place
    )


class Guidance:
    """The paper's guidance on one safe path; call once per control tick with the estimated state."""

    def __init__(
        self, geometry: SafePathGeometry, limits: MotionLimits, dt: float, config: GuidanceConfig | None = None
    ) -> None:
        self.geometry = geometry
        self.limits = limits
        self.dt = float(dt)
        self.config = config or GuidanceConfig()
        ref = np.asarray(geometry.reference, dtype=float)
        self._ref = ref
        self._s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref, axis=0), axis=1))])
        self.length = float(self._s[-1])
        cfg = self.config
        self.corners = CornerTracker(
            path_corners(ref, limits, cfg),
            lookahead_m=cfg.lookahead_m,
            stop_decel=cfg.stop_decel_fraction * limits.d,
            arrive_m=cfg.goal_tolerance_m,
            align_rad=cfg.pivot_align_rad,
        )
        self.reset()

    def reset(self) -> None:
        self.segment = 0
        self.progress = 0.0
        self.corners.reset()

    def point_at(self, s: float) -> np.ndarray:
        s = min(max(s, 0.0), self.length)
        return np.array([np.interp(s, self._s, self._ref[:, 0]), np.interp(s, self._s, self._ref[:, 1])])

    @functools.cached_property
    def _edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The reference's edges for :meth:`_project`, computed once: start points, vectors, squared and plain
        lengths (squared floored at 1e-12)."""
        a, b = self._ref[:-1], self._ref[1:]
        ab = b - a
        seg_len2 = np.maximum((ab * ab).sum(axis=1), 1e-12)
        return a, ab, seg_len2, np.sqrt(seg_len2)

    def _project(self, xy: np.ndarray) -> float:
        """Arc length of the nearest reference point, searched from ``progress - max_backtrack_m`` on."""
        a, ab, seg_len2, seg_len = self._edges
        t = np.clip(((xy - a) * ab).sum(axis=1) / seg_len2, 0.0, 1.0)
        proj = a + t[:, None] * ab
        s = self._s[:-1] + t * seg_len
        d = np.linalg.norm(proj - xy, axis=1)
        start = self.progress - self.config.max_backtrack_m
        behind = s < start
        if behind.all():
            # Every edge starts before the search start, so it lies on the last edge, and the point projects onto
            # that edge before it: the nearest point from the search start on is the start itself (argmin over
            # all-inf distances would pick edge 0 and throw the progress back to the path's beginning).
            return float(start)
        d[behind] = np.inf
        return float(s[int(np.argmin(d))])

    def __call__(self, state: np.ndarray) -> GuidanceCommand:
        cfg = self.config
        x, y, theta, v = (float(c) for c in state)
        xy = np.array([x, y])
        s = self._project(xy)
        self.progress = max(self.progress, s)
        seg = self.geometry.segment_for_arc_length(s)
        self.segment = max(self.segment, seg)
        remaining = self.length - s
        if remaining <= cfg.goal_tolerance_m:
            done = abs(v) < cfg.stopped_speed
            return GuidanceCommand(0.0, 0.0, self.segment, (x, y), True, "stop", done, s)

        target = self.point_at(s + cfg.lookahead_m)
        if s + cfg.lookahead_m >= self.length:
            target = self.point_at(self.length)
        advice = self.corners(xy, theta, s)
        mode: Mode = "follow"
        if advice is not None and advice.pivot_error is not None:  # turn in place at a sharp corner
            v_des, dtheta, err, mode = 0.0, self._turn(advice.pivot_error), advice.pivot_error, "pivot"
        else:
            if advice is not None and advice.target is not None:
                target = advice.target
            v_des, dtheta, err = self._steer(xy, theta, target, remaining)
            if advice is not None:
                v_des = min(v_des, advice.speed_cap)
        stop_in = remaining if advice is None else min(remaining, advice.stop_in_m)
        predicted = self._predict(state, v_des, dtheta, err, stop_in)
        hulls = self.geometry.segments
        nxt = self.segment + 1 if self.segment + 1 < len(hulls) else None
        safe = point_in_convex_polygon(predicted, hulls[self.segment].hull) or (
            nxt is not None and point_in_convex_polygon(predicted, hulls[nxt].hull)
        )
        if not safe:
            # ComputeNewControlInput: head for the next hull's centroid, slower.
            centroid = np.asarray(hulls[nxt if nxt is not None else self.segment].centroid, dtype=float)
            v_des, dtheta, _ = self._steer(xy, theta, centroid, remaining)
            v_des *= cfg.correction_speed_fraction
            mode = "correct"
        return GuidanceCommand(
            v_des, dtheta, self.segment, (float(predicted[0]), float(predicted[1])), safe, mode, False, s
        )

    def _steer(self, xy: np.ndarray, theta: float, target: np.ndarray, remaining: float) -> tuple[float, float, float]:
        cfg, lim = self.config, self.limits
        heading = math.atan2(target[1] - xy[1], target[0] - xy[0])
        err = float(motion.wrap_angle(heading - theta))
        dtheta = self._turn(err)
        cruise = cfg.cruise_fraction * lim.v_max
        v_des = cruise * max(cfg.min_speed_fraction, math.cos(err))
        v_des = min(v_des, math.sqrt(2.0 * cfg.stop_decel_fraction * lim.d * max(remaining, 0.0)))
        return v_des, dtheta, err

    def _turn(self, err: float) -> float:
        """The heading change this tick for a heading error: proportional, within the maneuverability."""
        bound = self.limits.m * self.dt
        return min(max(self.config.heading_gain * err * self.dt, -bound), bound)

    def _predict(self, state: np.ndarray, v_des: float, dtheta: float, err: float, remaining: float) -> np.ndarray:
        # The roll-out ends where the rover will stop: at the goal (beyond it the last hull's cap ends) or at a
        # corner it pivots at (``remaining`` is then the distance to that vertex).
        s = np.asarray(state, dtype=float).copy()
        left, travelled = abs(err), 0.0
        for _ in range(max(1, round(self.config.horizon_s / self.dt))):
            turn = math.copysign(min(abs(dtheta), left), dtheta)
            left -= abs(turn)
            nxt = motion.step(s, (v_des, turn), self.limits, self.dt)
            travelled += float(np.hypot(nxt[0] - s[0], nxt[1] - s[1]))
            if travelled > remaining:
                break
            s = nxt
        return s[:2]


class WheelController:
    """``(v_desired, dtheta)`` -> left/right wheel speeds (rad/s) of a differential-drive rover."""

    def __init__(self, wheel_radius_m: float, track_m: float, limits: MotionLimits, dt: float) -> None:
        if not (wheel_radius_m > 0 and track_m > 0 and dt > 0):
            raise ValueError("wheel_radius_m, track_m and dt must be > 0")
        self.r, self.track, self.limits, self.dt = wheel_radius_m, track_m, limits, dt

    def __call__(self, v_desired: float, dtheta: float) -> np.ndarray:
        lim = self.limits
        v = min(max(float(v_desired), 0.0), lim.v_max)
        omega = min(max(float(dtheta) / self.dt, -lim.m), lim.m)
        half = omega * self.track / 2.0
        return np.array([(v - half) / self.r, (v + half) / self.r])
