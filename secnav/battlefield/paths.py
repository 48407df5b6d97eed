"""Stage 2, the paths: every path class's reference polylines along the tour, corners rounded."""

from __future__ import annotations

import math

import numpy as np

from secnav.battlefield.layout import LayoutRejectedError, PathRecord
from secnav.battlefield.params import BattlefieldParams
from secnav.battlefield.polylines import chaikin, drop_collinear, round_cm, turn_angle


def reference_paths(cent: np.ndarray, p: BattlefieldParams) -> list[PathRecord]:
    """The reference polylines of every path class (``cent`` in tour order), ids ``pc<class>-p<n>``.

    Raises :class:`LayoutRejectedError` when a path crosses itself, turns more sharply than the rover can
    follow, or the first path's length is outside ``shortest_path_m``.
    """
    from shapely.geometry import LineString

    curvature_max = p.max_heading_rate / p.v_max
    paths = []
    for k, spans in enumerate(p.class_paths):
        for j, (first, last) in enumerate(spans):
            line = drop_collinear(round_cm(chaikin(cent[first - 1 : last], p.chaikin_iterations)))
            if not LineString(line).is_simple:
                raise LayoutRejectedError("path crosses itself")
            # Discrete curvature: turn angle over the mean of the two adjacent edges.
            for i in range(1, len(line) - 1):
                e = 0.5 * (math.dist(line[i], line[i - 1]) + math.dist(line[i + 1], line[i]))
                if turn_angle(line[i - 1], line[i], line[i + 1]) / e > curvature_max:
                    raise LayoutRejectedError("path too sharp for the rover")
            paths.append((f"pc{k + 1}-p{j + 1}", k + 1, line, list(range(first, last + 1))))
    first_line = paths[0][2]
    length = float(np.sum(np.hypot(*np.diff(first_line, axis=0).T)))
    if not p.shortest_path_m[0] <= length <= p.shortest_path_m[1]:
        raise LayoutRejectedError("shortest path length")
    return paths
