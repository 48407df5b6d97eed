"""Stage 5, hazards (no-go zones on the ground) and obstacles (colliding bodies), off the corridors.

The first ``near_fraction`` of each lie close to a corridor edge, so the safety check matters; an
obstacle is only kept if the visibility guarantee still holds with it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from secnav.battlefield.layout import Layout, LayoutRejectedError
from secnav.battlefield.params import BattlefieldParams
from secnav.battlefield.polylines import resample, round_cm
from secnav.battlefield.visibility import guarantee_holds
from secnav.description.scenario import HAZARD_KINDS, Circle, Hazard, Obstacle

_TRIES = 2000  # random places tried per hazard or obstacle before the layout is dropped


class _Clearance:
    """What a new hazard or obstacle must keep clear of: the map's edge, the corridors, the hazards and
    obstacles placed so far, and the landmarks' footprints (at the bound)."""

    def __init__(self, lay: Layout, p: BattlefieldParams) -> None:
        from shapely.geometry import LineString, Polygon
        from shapely.geometry import Point as SPoint
        from shapely.ops import unary_union

        assert lay.lm_xy is not None
        self.p = p
        self.references = unary_union([LineString(line) for line in lay.polylines])
        self.lm_discs = [SPoint(xy).buffer(p.landmark_footprint_bound_m) for xy in lay.lm_xy]
        self.placed: list[Any] = []
        size = p.map_size_m
        self.field_box = Polygon([(0, 0), (size, 0), (size, size), (0, size)])
        self.samples = [resample(line, 1.0) for line in lay.polylines]

    def near_spot(self, rng: np.random.Generator, extent: float) -> np.ndarray:
        """A centre ``extent`` + a near gap beyond the corridor edge, beside a random path point."""
        xy, hd = self.samples[int(rng.integers(len(self.samples)))]
        i = int(rng.integers(len(xy)))
        side = 1.0 if rng.random() < 0.5 else -1.0
        normal = side * np.array([-math.sin(hd[i]), math.cos(hd[i])])
        return xy[i] + normal * (self.p.margin_m + rng.uniform(*self.p.near_gap_m) + extent)

    def acceptable(self, shape: Any, near: bool) -> bool:
        p = self.p
        if not self.field_box.contains(shape):
            return False
        gap = self.references.distance(shape) - p.margin_m
        if gap < p.corridor_gap_m or (near and gap > p.near_gap_m[1]):
            return False
        return not any(shape.distance(q) < p.object_gap_m for q in (*self.placed, *self.lm_discs))


def _star_polygon(rng: np.random.Generator, centre: np.ndarray, p: BattlefieldParams) -> np.ndarray:
    """An irregular polygon, star-shaped about ``centre`` (angles strictly increase), so simple."""
    n = int(rng.integers(p.hazard_vertices[0], p.hazard_vertices[1] + 1))
    radius = rng.uniform(*p.hazard_diameter_m) / 2
    ang = rng.uniform(-np.pi, np.pi) + 2 * np.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
    rad = radius * rng.uniform(0.55, 1.0, n)
    return round_cm(centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1))


def _draw_hazard(
    rng: np.random.Generator, clr: _Clearance, p: BattlefieldParams, hid: str, kind: str, is_circle: bool, near: bool
) -> Hazard | None:
    """One random hazard, or None if its polygon came out degenerate."""
    from shapely.geometry import Polygon

    if is_circle:
        radius = round(float(rng.uniform(*p.hazard_diameter_m) / 2), 2)
        centre = round_cm(clr.near_spot(rng, radius) if near else rng.uniform(0, p.map_size_m, 2))
        return Hazard(hid, kind, circle=Circle((float(centre[0]), float(centre[1])), radius))
    centre = clr.near_spot(rng, p.hazard_diameter_m[1] / 2) if near else rng.uniform(0, p.map_size_m, 2)
    poly = _star_polygon(rng, centre, p)
    if len({tuple(v) for v in poly.tolist()}) < len(poly) or not Polygon(poly).exterior.is_simple:
        return None
    return Hazard(hid, kind, polygon=tuple((float(x), float(y)) for x, y in poly))


def _place_hazards(rng: np.random.Generator, clr: _Clearance, p: BattlefieldParams) -> list[Hazard]:
    from shapely.geometry import Polygon

    hazards: list[Hazard] = []
    n_near = round(p.n_hazards * p.near_fraction)
    for h in range(p.n_hazards):
        near = h < n_near
        kind = HAZARD_KINDS[int(rng.integers(len(HAZARD_KINDS)))]
        is_circle = rng.random() < p.hazard_circle_fraction
        for _ in range(_TRIES):
            hazard = _draw_hazard(rng, clr, p, f"hz{h + 1:02d}", kind, is_circle, near)
            if hazard is None:
                continue
            shape = Polygon(hazard.outline(64))
            if clr.acceptable(shape, near):
                clr.placed.append(shape)
                hazards.append(hazard)
                break
        else:
            raise LayoutRejectedError("hazards")
    return hazards


def _draw_obstacle(
    rng: np.random.Generator, clr: _Clearance, p: BattlefieldParams, oid: str, near: bool
) -> tuple[Obstacle, Any]:
    """One random obstacle and its footprint (a shapely shape)."""
    from shapely.geometry import Point as SPoint
    from shapely.geometry import Polygon

    height = round(float(rng.uniform(*p.obstacle_height_m)), 2)
    if rng.random() < p.obstacle_cylinder_fraction:
        radius = round(float(rng.uniform(*p.obstacle_size_m) / 2), 2)
        shape_name, dims, extent, yaw = "cylinder", (radius, height), radius, 0.0
    else:
        length = round(float(rng.uniform(*p.obstacle_size_m)), 2)
        width = round(float(rng.uniform(*p.obstacle_size_m)), 2)
        yaw = round(float(rng.uniform(-np.pi, np.pi)), 4)
        shape_name, dims, extent = "box", (length, width, height), math.hypot(length, width) / 2
    centre = round_cm(clr.near_spot(rng, extent) if near else rng.uniform(0, p.map_size_m, 2))
    obstacle = Obstacle(oid, shape_name, (float(centre[0]), float(centre[1])), dims, yaw)
    if shape_name == "cylinder":
        return obstacle, SPoint(obstacle.position).buffer(dims[0], 64)
    return obstacle, Polygon(obstacle.outline())


def _place_obstacles(rng: np.random.Generator, clr: _Clearance, lay: Layout, p: BattlefieldParams) -> list[Obstacle]:
    obstacles: list[Obstacle] = []
    n_near = round(p.n_obstacles * p.near_fraction)
    for j in range(p.n_obstacles):
        near = j < n_near
        for _ in range(_TRIES):
            obstacle, shape = _draw_obstacle(rng, clr, p, f"ob{j + 1:02d}", near)
            if clr.acceptable(shape, near) and guarantee_holds(lay, p, [*obstacles, obstacle]):
                clr.placed.append(shape)
                obstacles.append(obstacle)
                break
        else:
            raise LayoutRejectedError("obstacles")
    return obstacles


def place_hazards_and_obstacles(
    rng: np.random.Generator, lay: Layout, p: BattlefieldParams
) -> tuple[list[Hazard], list[Obstacle]]:
    """Hazards, then obstacles, off the corridors, the first ``near_fraction`` of each near an edge.

    Raises :class:`LayoutRejectedError` when one of them finds no place within its tries.
    """
    clr = _Clearance(lay, p)
    hazards = _place_hazards(rng, clr, p)
    return hazards, _place_obstacles(rng, clr, lay, p)
