"""Sharp corners of a safe path: where pure pursuit would cut them, and how the rover tracks them instead.

Pure pursuit aims at the reference ``lookahead_m`` ahead; on a polyline with a sharp vertex (a hand-written
path, not Chaikin-rounded) that point jumps round the corner and the rover drives the chord, up to a metre
inside a 90 degree corner. This module decides, from the path's geometry and the rover's limits alone, which
vertices need more than pure pursuit and what the rover does there.

**Which vertices.** A vertex turning by ``phi`` may be rounded by an arc tangent to both edges. Two things bound
the arc's radius ``R``: it may swing at most ``tolerance_m`` off the vertex, ``R (1 / cos(phi/2) - 1) <=
tolerance_m``, and its tangent length ``R tan(phi/2)`` may use at most half of either edge (so that the arcs
of consecutive vertices do not overlap: on a densely sampled curve of radius rho this gives ``R = rho``, the
curvature bound). Following the arc at heading rate ``rate_fraction * m`` allows the speed
``v = rate_fraction * m * R`` there. A vertex is a **corner** when that speed is below the cruise speed:
elsewhere the rover already rounds the vertex within the tolerance at cruise, and guidance is unchanged.
(The battlefield's Chaikin-rounded paths turn at most 13 degrees per vertex on 11 m edges: ``R`` = 16 m,
``v`` = 10 m/s, so none of their vertices is a corner and their episodes are the same as before.)

**What the rover does.** Approaching a corner the speed follows the braking curve to the corner's speed
(``sqrt(v_c^2 + 2 a_stop s_left)``, the deceleration the goal stop uses), and the pure-pursuit target stays
on the incoming edge's line, extended past the vertex if need be, so the rover does not cut in early:
- a **rounded** corner (``v_c`` at least the slowest turning speed, ``min_speed_fraction`` of cruise) is turned
  at its speed from the arc's start ``R tan(phi/2)`` before the vertex, aiming at the outgoing line
  ``lookahead_m`` beyond the rover's own foot point on it, until the arc's end;
- a **pivot** corner (slower than that: the turn is too sharp to round at any useful speed) is driven to
  the vertex, where the rover stops and turns in place (it is differential drive) until its heading is within
  ``pivot_align_rad`` of the outgoing edge, then carries on.

Everything here is plain geometry on numpy arrays; the paper's safety check (the predicted position inside the
current or next hull) still judges every command (:mod:`secnav.guidance.controller`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from secnav.description.geometry import wrap_angle

__all__ = ["Corner", "CornerAdvice", "CornerTracker", "find_corners"]

_MIN_TURN_RAD = 1e-6  # a straighter vertex has no corner at all (and 1/cos - 1 would vanish)


@dataclass(frozen=True, eq=False)
class Corner:
    """One vertex of the reference that needs corner tracking (equality is identity: the fields are arrays)."""

    vertex: int  # index into the reference
    s: float  # arc length of the vertex along the reference
    point: np.ndarray  # the vertex
    turn_rad: float  # signed heading change, + left
    radius_m: float  # the rounding arc's radius
    speed: float  # m/s through the corner: rate_fraction * m * radius_m (0 for a pivot)
    pivot: bool  # stop at the vertex and turn in place
    incoming: np.ndarray  # unit direction of the edge into the vertex
    outgoing: np.ndarray  # unit direction of the edge out of it

    @property
    def tangent_m(self) -> float:
        """Distance from the vertex to where the rounding arc starts (and ends): 0 for a pivot."""
        return 0.0 if self.pivot else self.radius_m * math.tan(abs(self.turn_rad) / 2.0)


def find_corners(
    reference: ArrayLike,
    *,
    tolerance_m: float,
    max_rate: float,
    rate_fraction: float,
    cruise: float,
    pivot_below: float,
) -> tuple[Corner, ...]:
    """The vertices of ``reference`` that the rover cannot round within ``tolerance_m`` at ``cruise``.

    ``max_rate`` is the rover's maneuverability ``m`` (rad/s), ``pivot_below`` the speed under which a corner is
    pivoted rather than rounded. The rule is the module docstring's.
    """
    ref = np.asarray(reference, dtype=float)
    edges = np.diff(ref, axis=0)
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    s_vertex = np.concatenate([[0.0], np.cumsum(lengths)])
    corners: list[Corner] = []
    for i in range(1, len(ref) - 1):
        u_in, u_out = edges[i - 1] / lengths[i - 1], edges[i] / lengths[i]
        turn = math.atan2(u_in[0] * u_out[1] - u_in[1] * u_out[0], float(u_in @ u_out))
        half = abs(turn) / 2.0
        if half < _MIN_TURN_RAD:
            continue
        r_tol = tolerance_m / (1.0 / math.cos(half) - 1.0) if half < math.pi / 2 else 0.0
        r_edge = 0.5 * min(lengths[i - 1], lengths[i]) / math.tan(half) if half < math.pi / 2 else 0.0
        radius = min(r_tol, r_edge)
        speed = rate_fraction * max_rate * radius
        if speed >= cruise:
            continue
        pivot = speed < pivot_below
        corners.append(
            Corner(
                vertex=i,
                s=float(s_vertex[i]),
                point=ref[i].copy(),
                turn_rad=float(turn),
                radius_m=float(radius),
                speed=0.0 if pivot else float(speed),
                pivot=pivot,
                incoming=u_in,
                outgoing=u_out,
            )
        )
    return tuple(corners)


@dataclass(frozen=True)
class CornerAdvice:
    """What corner tracking asks of guidance this tick.

    ``target``: the point pure pursuit should aim at instead of the reference ``lookahead_m`` ahead (None:
    keep it); ``speed_cap``: the most the rover may drive now (m/s); ``stop_in_m``: the arc length to the vertex
    where the rover will stop to pivot (inf: none ahead), where the safety check's roll-out ends as it does at
    the goal; ``pivot_error``: when pivoting, the heading error to the outgoing edge (the command is then zero
    speed and a turn in place), else None.
    """

    target: np.ndarray | None
    speed_cap: float
    stop_in_m: float = math.inf
    pivot_error: float | None = None


class CornerTracker:
    """Corner state along one path: which corner comes next and whether the rover is pivoting at it.

    Corners are passed in order and never revisited, like guidance's progress: a rounded corner once the
    rover's arc length is past the end of its arc, a pivot corner once the rover has turned to the outgoing
    edge (or has got a lookahead beyond the vertex without pivoting, e.g. after a large correction of the
    estimate, when turning back would be worse than carrying on).
    """

    def __init__(
        self, corners: tuple[Corner, ...], *, lookahead_m: float, stop_decel: float, arrive_m: float, align_rad: float
    ) -> None:
        self.corners = corners
        self.lookahead_m, self.stop_decel = float(lookahead_m), float(stop_decel)
        self.arrive_m, self.align_rad = float(arrive_m), float(align_rad)
        self.reset()

    def reset(self) -> None:
        self.next = 0
        self.pivoting = False

    def __call__(self, xy: np.ndarray, theta: float, s: float) -> CornerAdvice | None:
        """Advice for the rover at ``xy`` (estimate), heading ``theta``, arc length ``s``; None: no corner near."""
        self._advance(theta, s)
        if self.next >= len(self.corners):
            return None
        c = self.corners[self.next]
        if self.pivoting:
            error = float(wrap_angle(math.atan2(c.outgoing[1], c.outgoing[0]) - theta))
            return CornerAdvice(None, 0.0, 0.0, error)
        cap = self._speed_cap(s)
        stop_in = max(c.s - s, 0.0) if c.pivot else math.inf
        if s + self.lookahead_m <= c.s - c.tangent_m:  # the lookahead has not reached the corner yet
            return CornerAdvice(None, cap, stop_in)
        if s < c.s - c.tangent_m:  # on the way in: stay on the incoming edge's line
            target = c.point + c.incoming * (s + self.lookahead_m - c.s)
        else:  # on the arc: the outgoing line, lookahead_m beyond the rover's foot point on it
            along = float((xy - c.point) @ c.outgoing)
            target = c.point + c.outgoing * (max(along, 0.0) + self.lookahead_m)
        return CornerAdvice(target, cap, stop_in)

    def _advance(self, theta: float, s: float) -> None:
        while self.next < len(self.corners):
            c = self.corners[self.next]
            if c.pivot:
                if self.pivoting:
                    heading = math.atan2(c.outgoing[1], c.outgoing[0])
                    if abs(float(wrap_angle(heading - theta))) > self.align_rad:
                        return
                elif s < c.s + self.lookahead_m:
                    self.pivoting = s >= c.s - self.arrive_m
                    return
            elif s <= c.s + c.tangent_m:
                return
            self.next += 1
            self.pivoting = False

    def _speed_cap(self, s: float) -> float:
        """The braking curve to each corner ahead, ``sqrt(v_c^2 + 2 a (s_start - s))``: the smallest of them."""
        cap = math.inf
        for c in self.corners[self.next :]:
            left = max(c.s - c.tangent_m - s, 0.0)
            cap = min(cap, math.sqrt(c.speed * c.speed + 2.0 * self.stop_decel * left))
        return cap
