"""Polylines of the layout: rounding to centimetres, Chaikin corner cutting, resampling by arc length."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from secnav.description.geometry import cross2, segment_point_distance


def round_cm(x: Any, nd: int = 2) -> np.ndarray:
    """Coordinates rounded as the scenario file writes them (centimetres by default), so what the
    generator checks is what the file holds."""
    return np.round(np.asarray(x, dtype=float), nd) + 0.0  # + 0.0 turns -0.0 into 0.0


def chaikin(points: Sequence[Sequence[float]], iterations: int) -> np.ndarray:
    """Chaikin corner cutting of an open polyline, keeping its first and last points."""
    pts = np.asarray(points, dtype=float)
    for _ in range(iterations):
        a, b = pts[:-1], pts[1:]
        inner = np.stack([0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b], axis=1).reshape(-1, 2)
        pts = np.concatenate([pts[:1], inner, pts[-1:]])
    return pts


def drop_collinear(pts: np.ndarray) -> np.ndarray:
    """Without the vertices that lie within 2 cm of the line through their neighbours (rounding noise)."""
    keep = [0]
    for i in range(1, len(pts) - 1):
        a, b, c = pts[keep[-1]], pts[i], pts[i + 1]
        off_line = abs(cross2(a, b, c)) / max(float(np.hypot(*(c - a))), 1e-9)
        if off_line > 0.02 or np.dot(b - a, c - b) <= 0:
            keep.append(i)
    keep.append(len(pts) - 1)
    return pts[keep]


def turn_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Absolute heading change (rad) at b on the way a -> b -> c."""
    u, v = b - a, c - b
    return abs(math.atan2(u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1]))


def resample(points: Sequence[Sequence[float]], step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step`` metres of arc length along a polyline, both ends included.

    Returns ``(xy, heading)``: positions (N, 2) and the direction (rad) of the polyline segment each
    point lies on (at a vertex, the segment that starts there; at the end, the last segment).
    """
    pts = np.asarray(points, dtype=float)
    seg = np.diff(pts, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    s = np.arange(math.floor(total / step + 1e-9) + 1) * step
    if total - s[-1] > 1e-9:
        s = np.append(s, total)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[idx]) / np.maximum(seg_len[idx], 1e-18)
    return pts[idx] + t[:, None] * seg[idx], np.arctan2(seg[idx, 1], seg[idx, 0])


def distance_to_polylines(points: np.ndarray, polylines: Sequence[np.ndarray]) -> np.ndarray:
    """Least distance from each point (N, 2) to any of the polylines."""
    seg_a = np.concatenate([p[:-1] for p in polylines])
    seg_b = np.concatenate([p[1:] for p in polylines])
    pts = np.asarray(points, dtype=float).reshape(-1, 1, 2)
    return segment_point_distance(seg_a[None], seg_b[None], pts).min(axis=1)
