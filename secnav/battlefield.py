"""The paper's battlefield, generated from a seed.

Sapkota & Madria ("Trajectory Dataset") set up a 200 x 200 battlefield, mapped their 34 landmarks
onto it, clustered them, and generated ground-truth trajectories that pass through the centroids of
successive landmark clusters ("from Cluster 6 to Cluster 10", stepwise); the safe path is that
trajectory with a navigable margin on both sides. Everything else (where the clusters are, how many
landmarks each holds, which cluster sequences, the margin, the segment length, hazards, obstacles,
the rover's limits) the paper leaves open: every such choice is a field of
:class:`BattlefieldParams`, with the reason for its value.

The generator is pure and deterministic: all randomness comes from one
``numpy.random.default_rng(params.seed)`` and nothing is read from disk, so the same parameters give
the same scenario and ``python -m secnav.battlefield`` rewrites ``sim/scenes/battlefield.yaml``
byte for byte.

Stages (a stage that fails drops the attempt, and the next attempt starts from a new tour, up to
``max_attempts``; the generator carries on with the same random stream):

1. the tour: cluster 1's centroid near the south-west corner, then a self-avoiding random walk of
   legs of ``leg_length_m`` turning at most ``max_turn_deg`` (depth-first with backtracking), the
   centroids at least ``cluster_min_spacing_m`` apart and spread over the four quarters of the map;
   the clusters are numbered along it;
2. the paths: each path class is a list of (first, last) cluster numbers; a path follows the tour
   from its first to its last cluster through the centroids in between, corners rounded by Chaikin
   corner cutting. All paths go the same way along the tour, so every leg is driven in one direction
   and the landmarks can be placed to be seen from it;
3. landmarks: 3-4 per cluster, each in a ring around its centroid, nearer to it than to any other
   centroid and off every corridor. A greedy maximum-coverage placement, then one-at-a-time moves
   (hill climbing that also drifts along plateaus), until the visibility guarantee holds: from every
   point every ``visibility_step_m`` along every path, at least ``min_visible`` landmarks in range
   with a clear 2-D sight line, and at least ``min_visible`` of them inside the camera's horizontal
   field of view looking along the path;
4. classes: a backtracking colouring, unique within a cluster, two landmarks of one class at least
   ``same_class_min_separation_m`` apart, every class used ``class_uses`` times;
5. hazards and obstacles off the corridors (some close to their edges); an obstacle is only kept if
   the visibility guarantee still holds with it.

The in-view half of the guarantee is tight: 34 landmarks, a 60 m range and a 75 deg field of view
leave about two landmarks per view cone on average, so the placement has to line them up along the
paths. About one layout in four meets it within ``max_repairs`` moves (the first attempts of seeds
0-26: 7 of 26); the others end 2-25 sample points short (of ~1300), each still seeing 2 landmarks in
view and 4 or more in range, most within 12 m of a centroid where a path starts, ends or turns. So
a seed takes a few attempts of ~3-8 s each (30 attempts all failing is a ~1e-4 event); the default
seed succeeds at its first.

:class:`BattlefieldError` is raised when no map meets all guarantees within the caps.
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.scenario import (
    HAZARD_KINDS,
    Camera,
    Circle,
    Hazard,
    Landmark,
    Obstacle,
    Rover,
    RoverLimits,
    SafePath,
    Scenario,
    Terrain,
    Timing,
)
from secnav.files import atomic_write_text

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "battlefield.yaml"
GENERATOR_VERSION = 1


class BattlefieldError(RuntimeError):
    """No battlefield meeting all guarantees was found within the attempt caps."""


def _p(default: Any, why: str) -> Any:
    return field(default=default, metadata={"why": why})


@dataclass(frozen=True)
class BattlefieldParams:
    """Every parameter of the battlefield that the paper leaves open, each with the reason for its value.

    The reasons (``dataclasses.fields(BattlefieldParams)[i].metadata["why"]``) are written as comments
    into the scenario's ``generator.params`` section.
    """

    seed: int = _p(13, "default seed: meets every guarantee at the first attempt (~3 s); many seeds need several")
    name: str = _p("battlefield", "scenario name")
    map_size_m: float = _p(200.0, "paper: a '200*200 grid space' battlefield, read as metres")
    # ---- clusters and landmarks
    n_landmarks: int = _p(34, "paper: the 34 real-world landmark instances of MSTlandmarkv1")
    n_clusters: int = _p(10, "paper's figures go 'from Cluster 6 to Cluster 10': 10 clusters of 3-4 landmarks")
    cluster_min_spacing_m: float = _p(
        45.0, "least distance between two centroids: the clusters stay distinct (a landmark is nearest its own)"
    )
    cluster_edge_margin_m: float = _p(20.0, "centroids this far inside the map edge, so their rings fit on the map")
    min_clusters_per_quadrant: int = _p(
        2, "each quarter of the map holds at least 2 centroids: the clusters spread over it"
    )
    ring_radius_m: tuple[float, float] = _p(
        (10.0, 28.0),
        "distance of a landmark from its cluster centroid (and it is nearer to its own centroid than to any"
        " other): room to clear the corridors through the centroid and still stand in the view of the paths"
        " arriving at and leaving it; 22 m was too tight for the in-view guarantee",
    )
    landmark_footprint_bound_m: float = _p(
        4.0,
        "upper bound of the landmark assets' footprint radii (secnav.world.assets.MAX_FOOTPRINT_RADIUS_M;"
        " a test checks the manifest); every clearance and sight line uses it",
    )
    landmark_corridor_clearance_m: float = _p(
        1.5, "gap between a landmark's footprint and the corridor edge: landmarks are solid bodies"
    )
    landmark_min_spacing_m: float = _p(
        10.0, "least distance between two landmarks: two footprint bounds plus a 2 m gap"
    )
    same_class_min_separation_m: float = _p(
        121.0,
        "two landmarks of one class are more than 2 x max_range_m apart, so no point has two of them in"
        " range and a detection's class names the landmark. Feasible because the tour rings the map; measured"
        " on layouts that meet the visibility guarantee: 112 m always, 121 m in 5 of 7, 125 m in 3 of 7",
    )
    class_uses: tuple[int, int] = _p(
        (2, 3), "each class is used 2-3 times (34 landmarks, 12 classes): every class is on the map, none dominates"
    )
    # ---- visibility guarantee
    min_visible: int = _p(3, "paper: at least 3 landmarks within detectable range, so trilateration is possible")
    visibility_step_m: float = _p(1.0, "the guarantee is checked at points this far apart along every path")
    # ---- camera (the paper: 2560x1440 cameras, 10-40 cm baseline)
    baseline_m: float = _p(0.30, "paper: adjustable 10-40 cm baseline; 30 cm keeps stereo range errors small")
    resolution: tuple[int, int] = _p((640, 480), "rendering cost: a 640x480 stereo pair renders in ~20 ms")
    fovy_deg: float = _p(60.0, "vertical field of view; horizontal: 2 atan(tan(30 deg) 4/3) = 75.2 deg")
    rate_hz: float = _p(5.0, "stereo capture + LanBLoc rate: a fix every 0.3 m at 1.5 m/s")
    mast_height_m: float = _p(1.5, "camera height on the rover's mast")
    max_range_m: float = _p(
        60.0, "detection range: farther landmarks are too small to detect reliably and stereo range errors grow"
    )
    # ---- the tour and the paths
    tour_start_corner: tuple[float, float] = _p(
        (0.0, 0.0), "cluster 1 lies near this corner (south-west) and the tour numbers the clusters from there"
    )
    start_spread_m: float = _p(20.0, "cluster 1 is within this distance of the corner's inner square")
    leg_length_m: tuple[float, float] = _p(
        (45.0, 60.0), "distance between successive centroids: the next cluster's landmarks come into range early"
    )
    max_turn_deg: float = _p(
        50.0, "largest heading change at a centroid: the views before and after a corner overlap (hfov 75 deg)"
    )
    edge_centroid_clearance_m: float = _p(
        30.0, "a tour leg passes no other centroid closer than this, so it does not cut through that cluster"
    )
    class_paths: tuple[tuple[tuple[int, int], ...], ...] = _p(
        (
            ((1, 2), (1, 3), (1, 4), (1, 5), (1, 6), (1, 7)),
            ((5, 6), (5, 7), (5, 8), (5, 9), (5, 10)),
            ((3, 4), (3, 5), (3, 6), (3, 7), (3, 8), (3, 9)),
        ),
        "paper's figures: 3 path classes with 6, 5 and 6 paths, as (first, last) clusters along the tour. Each"
        " class leaves its own start cluster (1, 5, 3) through 2, 3, ... clusters, so its paths differ in length;"
        " pc2-p5 runs stepwise through the paper's 'Cluster 6 to Cluster 10'",
    )
    shortest_path_m: tuple[float, float] = _p(
        (40.0, 60.0), "the first path of class 1 (clusters 1-2) has this length: a short path for fast tests"
    )
    chaikin_iterations: int = _p(
        2, "Chaikin corner cutting of the centroid polyline: curvature radius > 5 m, easy at 0.8 rad/s and 1.5 m/s"
    )
    margin_m: float = _p(
        4.0, "corridor half-width: a 0.8 m wide rover with ~0.3 m localisation error has > 3 m on each side"
    )
    segment_length_m: float = _p(
        10.0, "guidance segment length (one convex hull each): ~7 s at 1.5 m/s, several fixes per segment"
    )
    # ---- hazards (drawn on the ground, not collidable) and obstacles (colliding bodies)
    n_hazards: int = _p(10, "enough no-go zones to make it a battlefield without crowding the corridors")
    hazard_circle_fraction: float = _p(0.4, "share of circular hazards (craters, fires); the rest are polygons")
    hazard_vertices: tuple[int, int] = _p((5, 9), "vertices of an irregular hazard polygon (star-shaped, so simple)")
    hazard_diameter_m: tuple[float, float] = _p((4.0, 12.0), "hazard size across")
    n_obstacles: int = _p(15, "rocks, wrecks and barriers")
    obstacle_cylinder_fraction: float = _p(
        0.5, "share of cylinders (rocks, drums); the rest are boxes (wrecks, barriers)"
    )
    obstacle_size_m: tuple[float, float] = _p((1.0, 3.0), "obstacle length and width (box) or diameter (cylinder)")
    obstacle_height_m: tuple[float, float] = _p((0.8, 2.5), "obstacle height: some below, some above the 1.5 m camera")
    near_fraction: float = _p(
        0.5, "share of hazards and obstacles placed close to a corridor edge: the safety check matters"
    )
    near_gap_m: tuple[float, float] = _p((1.0, 6.0), "gap to the corridor edge of the 'near' hazards and obstacles")
    corridor_gap_m: float = _p(1.0, "least gap between any hazard or obstacle and any corridor edge")
    object_gap_m: float = _p(1.0, "least gap between two hazards/obstacles, or one and a landmark footprint")
    # ---- rover: a small UGV (the paper gives no values)
    v_max: float = _p(1.5, "cruising speed of a small UGV (a patrol's walking pace)")
    accel: float = _p(0.5, "acceleration capability a: 0 to v_max in 3 s")
    decel: float = _p(1.0, "deceleration capability d: stops from v_max within 1.2 m")
    max_heading_rate: float = _p(0.8, "maneuverability m, the largest heading rate: turning radius 1.9 m at v_max")
    wheel_radius_m: float = _p(0.15, "rover default")
    track_m: float = _p(0.60, "rover default; with its wheels the rover is ~0.8 m wide")
    mass_kg: float = _p(40.0, "rover default")
    encoder_ticks_per_rev: int = _p(4096, "rover default")
    # ---- terrain and timing
    terrain_amplitude_m: float = _p(0.0, "flat ground: the paper's method is 2-D")
    terrain_wavelength_m: float = _p(60.0, "terrain default (no effect while flat)")
    texture_repeat_m: float = _p(6.0, "ground texture tile: texture for stereo matching on the ground")
    physics_dt: float = _p(0.002, "500 Hz physics")
    control_dt: float = _p(0.1, "10 Hz control and EKF predict")
    # ---- search caps
    max_attempts: int = _p(30, "fresh tours (layouts) tried before giving up with BattlefieldError")
    ring_candidates: int = _p(300, "random places per cluster ring the greedy landmark placement chooses from")
    greedy_top_k: int = _p(24, "best candidates (by estimated gain) evaluated exactly at each greedy step")
    repair_pool: int = _p(1500, "random ring places per cluster drawn once per layout for the landmark moves")
    repair_clusters: int = _p(4, "a move takes a landmark of one of the clusters nearest the short point")
    repair_tries: int = _p(4, "places evaluated per landmark move (the best one is taken)")
    max_repairs: int = _p(3000, "landmark moves tried per layout to meet the visibility guarantee")

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view of the camera (square pixels)."""
        w, h = self.resolution
        return math.degrees(2 * math.atan(math.tan(math.radians(self.fovy_deg) / 2) * w / h))

    @property
    def landmark_corridor_distance_m(self) -> float:
        """Least distance from a landmark's position to any reference polyline."""
        return self.margin_m + self.landmark_footprint_bound_m + self.landmark_corridor_clearance_m

    def to_mapping(self) -> dict[str, Any]:
        """The parameters as plain YAML values (tuples become lists)."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> BattlefieldParams:
        """Parameters from a mapping such as a scenario's ``generator.params``; unknown keys are an error."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"unknown battlefield parameter(s): {', '.join(unknown)}")
        return cls(**{name: _like(known[name].default, value) for name, value in values.items()})


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _like(default: Any, value: Any) -> Any:
    """``value`` (from YAML) converted to the type of ``default`` (lists to tuples, ints to floats)."""
    if isinstance(default, tuple):
        inner = default[0] if default else None
        return tuple(_like(inner, v) for v in value)
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


# ----------------------------------------------------------------------------------------------
# Geometry helpers


def _seg_point_dist(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to segments ``a``-``b`` (broadcast; last axis is x, y)."""
    ax, ay = a[..., 0], a[..., 1]
    abx, aby = b[..., 0] - ax, b[..., 1] - ay
    acx, acy = c[..., 0] - ax, c[..., 1] - ay
    t = np.clip((acx * abx + acy * aby) / np.maximum(abx * abx + aby * aby, 1e-18), 0.0, 1.0)
    return np.hypot(acx - t * abx, acy - t * aby)


def _points_to_polylines(points: np.ndarray, polylines: Sequence[np.ndarray]) -> np.ndarray:
    """Least distance from each point (N, 2) to any of the polylines."""
    seg_a = np.concatenate([p[:-1] for p in polylines])
    seg_b = np.concatenate([p[1:] for p in polylines])
    pts = np.asarray(points, dtype=float).reshape(-1, 1, 2)
    return _seg_point_dist(seg_a[None], seg_b[None], pts).min(axis=1)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def _segments_cross(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Whether segments p1-p2 and q1-q2 properly intersect (broadcast)."""
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def _turn(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Absolute heading change (rad) at b on the way a -> b -> c."""
    u, v = b - a, c - b
    return abs(math.atan2(u[0] * v[1] - u[1] * v[0], u[0] * v[0] + u[1] * v[1]))


def _angle_off(bearing: np.ndarray, heading: np.ndarray) -> np.ndarray:
    return np.abs((bearing - heading + np.pi) % (2 * np.pi) - np.pi)


def _round(x: Any, nd: int = 2) -> np.ndarray:
    return np.round(np.asarray(x, dtype=float), nd) + 0.0  # + 0.0 turns -0.0 into 0.0


def chaikin(points: Sequence[Sequence[float]], iterations: int) -> np.ndarray:
    """Chaikin corner cutting of an open polyline, keeping its first and last points."""
    pts = np.asarray(points, dtype=float)
    for _ in range(iterations):
        a, b = pts[:-1], pts[1:]
        inner = np.stack([0.75 * a + 0.25 * b, 0.25 * a + 0.75 * b], axis=1).reshape(-1, 2)
        pts = np.concatenate([pts[:1], inner, pts[-1:]])
    return pts


def _drop_collinear(pts: np.ndarray) -> np.ndarray:
    """Without the vertices that lie within 2 cm of the line through their neighbours (rounding noise)."""
    keep = [0]
    for i in range(1, len(pts) - 1):
        a, b, c = pts[keep[-1]], pts[i], pts[i + 1]
        off_line = abs(_cross(a, b, c)) / max(float(np.hypot(*(c - a))), 1e-9)
        if off_line > 0.02 or np.dot(b - a, c - b) <= 0:
            keep.append(i)
    keep.append(len(pts) - 1)
    return pts[keep]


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


# ----------------------------------------------------------------------------------------------
# Visibility


@dataclass(frozen=True)
class _Blockers:
    """2-D sight-line blockers: discs (landmark footprints, cylinders) and segments (box edges)."""

    disc_c: np.ndarray  # (K, 2)
    disc_r: np.ndarray  # (K,)
    disc_owner: np.ndarray  # (K,) the landmark a disc belongs to, -1 for an obstacle
    edge_a: np.ndarray  # (E, 2)
    edge_b: np.ndarray  # (E, 2)


def _blockers(lm_xy: np.ndarray, lm_r: np.ndarray, obstacles: Sequence[Obstacle]) -> _Blockers:
    disc_c = [np.asarray(lm_xy, dtype=float).reshape(-1, 2)]
    disc_r = [np.asarray(lm_r, dtype=float).reshape(-1)]
    owner = [np.arange(len(disc_r[0]))]
    edge_a: list[np.ndarray] = []
    edge_b: list[np.ndarray] = []
    for o in obstacles:
        if o.shape == "cylinder":
            disc_c.append(np.array([o.position], dtype=float))
            disc_r.append(np.array([o.size[0]]))
            owner.append(np.array([-1]))
        else:
            poly = np.asarray(o.outline(), dtype=float)
            edge_a.append(poly)
            edge_b.append(np.roll(poly, -1, axis=0))
    return _Blockers(
        disc_c=np.concatenate(disc_c),
        disc_r=np.concatenate(disc_r),
        disc_owner=np.concatenate(owner),
        edge_a=np.concatenate(edge_a) if edge_a else np.zeros((0, 2)),
        edge_b=np.concatenate(edge_b) if edge_b else np.zeros((0, 2)),
    )


def _visible_counts(
    xy: np.ndarray, heading: np.ndarray, lm_xy: np.ndarray, blockers: _Blockers, max_range: float, half_fov: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per point: landmarks in range with a clear sight line ("omni"), and those of them in the FOV."""
    rel = lm_xy[None, :, :] - xy[:, None, :]
    pi, lj = np.nonzero(np.hypot(rel[..., 0], rel[..., 1]) <= max_range)
    a, b = xy[pi], lm_xy[lj]
    clear = np.ones(len(pi), dtype=bool)
    if len(blockers.disc_r):
        d = _seg_point_dist(a[:, None, :], b[:, None, :], blockers.disc_c[None, :, :])
        hit = (d < blockers.disc_r[None, :]) & (blockers.disc_owner[None, :] != lj[:, None])
        clear &= ~hit.any(axis=1)
    if len(blockers.edge_a):
        sel = np.nonzero(clear)[0]
        crossed = _segments_cross(
            a[sel, None, :], b[sel, None, :], blockers.edge_a[None, :, :], blockers.edge_b[None, :, :]
        ).any(axis=1)
        clear[sel[crossed]] = False
    infov = clear & (_angle_off(np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0]), heading[pi]) <= half_fov)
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
    if footprint_radius is None:
        from secnav.description.scenario import landmark_footprint_radius

        footprint_radius = landmark_footprint_radius
    if callable(footprint_radius):
        radii = np.array([footprint_radius(lm) for lm in scenario.landmarks], dtype=float)
    else:
        radii = np.full(len(scenario.landmarks), float(footprint_radius))
    cam = scenario.camera
    w, h = cam.resolution
    half_fov = math.atan(math.tan(math.radians(cam.fovy_deg) / 2) * w / h)
    lm_xy = np.array([lm.position for lm in scenario.landmarks], dtype=float)
    blockers = _blockers(lm_xy, radii, scenario.obstacles)
    out: dict[str, Any] = {"paths": {}, "hfov_deg": math.degrees(2 * half_fov)}
    for sp in scenario.safe_paths:
        xy, hd = resample(sp.points, step_m)
        omni, fov = _visible_counts(xy, hd, lm_xy, blockers, cam.max_range_m, half_fov)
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


class _Sights:
    """Incremental visibility of the landmarks from the distinct sample points of all paths.

    ``cutby[k][q, j]`` says whether landmark k's footprint disc (radius: the bound) cuts the sight line
    from point q to landmark j; ``blocked`` is their sum over k != j. Moving one landmark only touches
    the points within reach of its old or new place: its own column, and its effect as a blocker on
    the other columns. Obstacles are not included (they come later; see :func:`_guarantee_holds`).
    """

    def __init__(self, xy: np.ndarray, hd: np.ndarray, pos: np.ndarray, p: BattlefieldParams) -> None:
        self.xy, self.hd, self.p = xy, hd, p
        self.r2 = p.landmark_footprint_bound_m**2
        self.reach2 = (p.max_range_m + p.landmark_footprint_bound_m) ** 2
        self.half_fov = math.radians(p.hfov_deg) / 2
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
        cx = disc[0] - self.xy[rows, 0:1]
        cy = disc[1] - self.xy[rows, 1:2]
        t = np.clip((cx * vx + cy * vy) / np.maximum(vx * vx + vy * vy, 1e-18), 0.0, 1.0)
        return (cx - t * vx) ** 2 + (cy - t * vy) ** 2 < self.r2

    def _geometry(self, rows: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        inrange = vx * vx + vy * vy <= self.p.max_range_m**2
        return inrange, _angle_off(np.arctan2(vy, vx), self.hd[rows, None]) <= self.half_fov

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
        t = np.clip((cx * ux + cy * uy) / np.maximum(ux * ux + uy * uy, 1e-18), 0.0, 1.0)
        col = (cx - t * ux) ** 2 + (cy - t * uy) ** 2 < self.r2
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


# ----------------------------------------------------------------------------------------------
# Generation


class _RetryError(Exception):
    """This attempt failed at a stage (the message names it); start a new layout."""


@dataclass
class _Layout:
    """Working state of one attempt."""

    centroids: np.ndarray  # (C, 2), in tour order (cluster number = index + 1)
    paths: list[tuple[str, int, np.ndarray, list[int]]]  # (id, class, polyline, cluster numbers)
    lm_xy: np.ndarray | None = None  # (N, 2)
    lm_cluster: np.ndarray | None = None  # (N,) cluster index


def _tour(rng: np.random.Generator, p: BattlefieldParams) -> np.ndarray:
    """The cluster centroids in tour order: a self-avoiding random walk with bounded turns.

    Cluster 1 is placed near ``tour_start_corner``; each next centroid is one leg of
    ``leg_length_m`` away, turning at most ``max_turn_deg``, at least ``cluster_min_spacing_m`` from
    every earlier centroid, without crossing the tour so far or passing another centroid closer than
    ``edge_centroid_clearance_m``; a dead end backtracks (depth-first). The walk must leave at least
    ``min_clusters_per_quadrant`` centroids in each quadrant of the map, so the clusters spread over it.
    """
    lo, hi = p.cluster_edge_margin_m, p.map_size_m - p.cluster_edge_margin_m
    max_turn = math.radians(p.max_turn_deg)
    corner = np.asarray(p.tour_start_corner, dtype=float)
    inward = math.atan2(p.map_size_m / 2 - corner[1], p.map_size_m / 2 - corner[0])
    budget = [4000]
    half = p.map_size_m / 2

    def quadrants_ok(pts: list[np.ndarray]) -> bool:
        counts = np.zeros(4, dtype=int)
        for q in pts:
            counts[int(q[0] >= half) + 2 * int(q[1] >= half)] += 1
        missing = np.maximum(p.min_clusters_per_quadrant - counts, 0).sum()
        return missing <= p.n_clusters - len(pts)

    def ok(pts: list[np.ndarray], nxt: np.ndarray) -> bool:
        if nxt.min() < lo or nxt.max() > hi:
            return False
        arr = np.array(pts)
        if np.hypot(*(arr - nxt).T).min() < p.cluster_min_spacing_m:
            return False
        cur = arr[-1]
        # Earlier centroids must be clear of the new leg, and the new centroid clear of earlier legs.
        if len(arr) >= 2 and _seg_point_dist(cur, nxt, arr[:-1]).min() < p.edge_centroid_clearance_m:
            return False
        if len(arr) >= 3 and _seg_point_dist(arr[:-2], arr[1:-1], nxt[None]).min() < p.edge_centroid_clearance_m:
            return False
        if len(arr) >= 3 and _segments_cross(arr[:-2], arr[1:-1], cur[None], nxt[None]).any():
            return False
        return quadrants_ok([*pts, nxt])

    def extend(pts: list[np.ndarray], heading: float) -> list[np.ndarray] | None:
        budget[0] -= 1
        if len(pts) == p.n_clusters:
            return pts
        if budget[0] < 0:
            return None
        first = len(pts) == 1
        n_try = 12
        turns = rng.uniform(-np.pi, np.pi, n_try) if first else rng.uniform(-max_turn, max_turn, n_try)
        legs = rng.uniform(*(p.shortest_path_m if first else p.leg_length_m), n_try)
        for turn, leg in zip(turns, legs, strict=True):
            h = heading + turn
            nxt = _round(pts[-1] + leg * np.array([math.cos(h), math.sin(h)]))
            if ok(pts, nxt):
                found = extend([*pts, nxt], h)
                if found is not None:
                    return found
        return None

    for _ in range(20):
        inside = corner < half
        start = _round(np.where(inside, lo, hi) + np.where(inside, 1.0, -1.0) * rng.uniform(0, p.start_spread_m, 2))
        found = extend([start], inward)
        if found is not None:
            return np.array(found)
    raise _RetryError("tour")


def _paths(cent: np.ndarray, p: BattlefieldParams) -> list[tuple[str, int, np.ndarray, list[int]]]:
    """The reference polylines of every path class (``cent`` in tour order)."""
    from shapely.geometry import LineString

    curvature_max = p.max_heading_rate / p.v_max
    paths = []
    for k, spans in enumerate(p.class_paths):
        for j, (first, last) in enumerate(spans):
            if not 1 <= first < last <= len(cent):
                raise BattlefieldError(
                    f"class_paths[{k}][{j}] = {(first, last)} is not a span of clusters 1..{len(cent)}"
                )
            clusters = list(range(first, last + 1))
            line = _drop_collinear(_round(chaikin(cent[first - 1 : last], p.chaikin_iterations)))
            if not LineString(line).is_simple:
                raise _RetryError("path crosses itself")
            # Discrete curvature: turn angle over the mean of the two adjacent edges.
            for i in range(1, len(line) - 1):
                e = 0.5 * (math.dist(line[i], line[i - 1]) + math.dist(line[i + 1], line[i]))
                if _turn(line[i - 1], line[i], line[i + 1]) / e > curvature_max:
                    raise _RetryError("path too sharp for the rover")
            paths.append((f"pc{k + 1}-p{j + 1}", k + 1, line, clusters))
    first_line = paths[0][2]
    length = float(np.sum(np.hypot(*np.diff(first_line, axis=0).T)))
    if not p.shortest_path_m[0] <= length <= p.shortest_path_m[1]:
        raise _RetryError("shortest path length")
    return paths


def _allowed(
    xy: np.ndarray, c: int, centroids: np.ndarray, p: BattlefieldParams, polylines: list[np.ndarray]
) -> np.ndarray:
    """Which places (K, 2) may hold a landmark of cluster c: on the map (footprint included), off
    every corridor, and nearer to c's centroid than to any other (so the clusters stay apart)."""
    lim = p.landmark_footprint_bound_m + 1.0
    ok = np.all((xy >= lim) & (xy <= p.map_size_m - lim), axis=1)
    d = np.sum((xy[:, None, :] - centroids[None, :, :]) ** 2, axis=2)
    ok &= np.argmin(d, axis=1) == c
    return ok & (_points_to_polylines(xy, polylines) >= p.landmark_corridor_distance_m)


def _ring(rng: np.random.Generator, centre: np.ndarray, p: BattlefieldParams, n: int) -> np.ndarray:
    """``n`` random positions, uniform over the annulus around ``centre``."""
    r_lo, r_hi = p.ring_radius_m
    ang = rng.uniform(-np.pi, np.pi, n)
    rad = np.sqrt(rng.uniform(r_lo**2, r_hi**2, n))
    return _round(centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1))


def _sample_points(lay: _Layout, p: BattlefieldParams) -> tuple[np.ndarray, np.ndarray]:
    """The distinct (position, heading) sample points of all paths."""
    samples = [resample(path[2], p.visibility_step_m) for path in lay.paths]
    xy = np.concatenate([s[0] for s in samples])
    hd = np.concatenate([s[1] for s in samples])
    _, first = np.unique(np.round(np.column_stack([xy, hd]), 6), axis=0, return_index=True)
    first = np.sort(first)
    return xy[first], hd[first]


class _Coverage:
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
        self.l2 = np.maximum(self.dx**2 + self.dy**2, 1e-18)
        self.starts = np.searchsorted(pk, np.arange(len(cxy) + 1))
        self.inview = _angle_off(np.arctan2(self.dy, self.dx), hd[pq]) <= math.radians(p.hfov_deg) / 2
        self.cut = np.zeros(len(pq), dtype=np.int16)
        self.r2 = p.landmark_footprint_bound_m**2
        self.placed: list[int] = []
        self.placed_pairs = np.zeros(0, dtype=np.intp)
        self.omni = np.zeros(len(xy), dtype=np.int64)
        self.fov = np.zeros(len(xy), dtype=np.int64)

    def _cuts(self, k: int, pairs: np.ndarray | None = None) -> np.ndarray:
        """Indices of the pairs (all, or among the given ones) that candidate k's footprint cuts."""
        if pairs is None:  # only the sight lines from points within reach can be cut
            near = (
                np.sum((self.xy - self.cxy[k]) ** 2, axis=1)
                <= (self.p.max_range_m + self.p.landmark_footprint_bound_m) ** 2
            )
            pairs = np.nonzero(near[self.pq])[0]
        sel = pairs
        q = self.pq[sel]
        cx, cy = self.cxy[k, 0] - self.xy[q, 0], self.cxy[k, 1] - self.xy[q, 1]
        dx, dy = self.dx[sel], self.dy[sel]
        t = np.clip((cx * dx + cy * dy) / self.l2[sel], 0.0, 1.0)
        hit = (cx - t * dx) ** 2 + (cy - t * dy) ** 2 < self.r2
        return pairs[hit & (self.pk[sel] != k)]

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


def _place_landmarks(
    rng: np.random.Generator, lay: _Layout, p: BattlefieldParams, xy: np.ndarray, hd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Landmark places that give every sample point ``min_visible`` landmarks in range and in view.

    Greedy maximum coverage: candidates are random allowed places in every cluster's ring; the
    landmarks are added one at a time, each at the candidate that most reduces the total shortfall
    (the best few by estimated gain are evaluated exactly), keeping every cluster at
    ``n_landmarks // n_clusters`` or one more. Returns positions and cluster indices, by cluster.
    """
    polylines = [path[2] for path in lay.paths]
    n_c = len(lay.centroids)
    lo, extra = divmod(p.n_landmarks, n_c)
    if lo < p.min_visible:
        raise BattlefieldError(f"{p.n_landmarks} landmarks in {n_c} clusters leave fewer than {p.min_visible} in one")
    hi = lo + (1 if extra else 0)
    cand, cand_c = [], []
    for c in range(n_c):
        ring = _ring(rng, lay.centroids[c], p, p.ring_candidates)
        ring = ring[_allowed(ring, c, lay.centroids, p, polylines)]
        if len(ring) < lo:
            raise _RetryError("landmark ring")
        cand.append(ring)
        cand_c.append(np.full(len(ring), c))
    cxy = np.concatenate(cand)
    ccl = np.concatenate(cand_c)
    cov = _Coverage(xy, hd, cxy, p)
    jitter = rng.uniform(0, 0.5, len(cxy))
    count = np.zeros(n_c, dtype=int)

    def spaced(exclude: int | None = None) -> np.ndarray:
        ok = np.ones(len(cxy), dtype=bool)
        for j in cov.placed:
            if j != exclude:
                ok &= np.sum((cxy - cxy[j]) ** 2, axis=1) >= p.landmark_min_spacing_m**2
        return ok

    def best_of(allowed: np.ndarray) -> int:
        gain = cov.gains() + jitter
        gain[~allowed] = -np.inf
        top = [int(k) for k in np.argsort(-gain, kind="stable")[: p.greedy_top_k] if np.isfinite(gain[k])]
        if not top:
            raise _RetryError("landmark ring")
        scored = [(int(cov.deficit(*cov.counts_with(k)).sum()), -gain[k], k) for k in top]
        return min(scored)[2]

    for _ in range(p.n_landmarks):
        n_extra = int(np.sum(count > lo))
        room = count < (hi if n_extra < extra else lo)
        if np.maximum(lo - count, 0).sum() >= p.n_landmarks - len(cov.placed):
            room = count < lo
        k = best_of(spaced() & room[ccl])
        cov.add(k)
        count[ccl[k]] += 1
    placed = np.array(cov.placed)
    order = np.argsort(ccl[placed], kind="stable")
    return cxy[placed[order]], ccl[placed[order]]


def _landmarks(rng: np.random.Generator, lay: _Layout, p: BattlefieldParams) -> None:
    """Place the landmarks (:func:`_place_landmarks`), then move them one at a time until the
    visibility guarantee holds; a layout where it still fails is dropped.

    A move picks a sample point q that sees too few landmarks, a cluster within reach of it and one
    of that cluster's landmarks not in q's view, and evaluates a few allowed places of the cluster's
    ring inside q's view (from a pool drawn once per layout); the best is kept if the total shortfall
    does not grow (so the search also drifts along plateaus).
    """
    polylines = [path[2] for path in lay.paths]
    xy, hd = _sample_points(lay, p)
    pos, cluster = _place_landmarks(rng, lay, p, xy, hd)
    st = _Sights(xy, hd, pos, p)
    pool = []
    for c in range(len(lay.centroids)):
        ring = _ring(rng, lay.centroids[c], p, p.repair_pool)
        pool.append(ring[_allowed(ring, c, lay.centroids, p, polylines)])
    reach = p.max_range_m + p.ring_radius_m[1]
    for _ in range(p.max_repairs):
        bad = np.nonzero(st.deficit)[0]
        if not len(bad):
            break
        q = int(bad[int(rng.integers(len(bad)))])
        dist_c = np.hypot(*(lay.centroids - xy[q]).T)
        near = [int(c) for c in np.argsort(dist_c, kind="stable")[: p.repair_clusters] if dist_c[c] <= reach]
        c = near[int(rng.integers(len(near)))]
        rel = pool[c] - xy[q]
        idx = np.nonzero(
            (rel[:, 0] ** 2 + rel[:, 1] ** 2 <= p.max_range_m**2)
            & (_angle_off(np.arctan2(rel[:, 1], rel[:, 0]), hd[q]) <= st.half_fov)
        )[0]
        members = np.nonzero((cluster == c) & ~st.seen_in_view(q))[0]
        if not len(idx) or not len(members):
            continue
        i = int(members[int(rng.integers(len(members)))])
        others = np.delete(st.pos, i, axis=0)
        best: tuple | None = None
        tried = 0
        for k in rng.permutation(idx):
            if np.sum((others - pool[c][k]) ** 2, axis=1).min() < p.landmark_min_spacing_m**2:
                continue
            delta, update = st.evaluate(i, pool[c][k])
            if best is None or delta < best[0]:
                best = (delta, update)
            tried += 1
            if tried == p.repair_tries:
                break
        if best is not None and best[0] <= 0:
            st.apply(best[1])
    lay.lm_xy, lay.lm_cluster = st.pos, cluster
    if st.deficit.any():
        raise _RetryError("visibility")


def _guarantee_holds(lay: _Layout, p: BattlefieldParams, obstacles: Sequence[Obstacle]) -> bool:
    """The visibility guarantee, with obstacles, at every distinct sample point."""
    assert lay.lm_xy is not None
    xy, hd = _sample_points(lay, p)
    blockers = _blockers(lay.lm_xy, np.full(len(lay.lm_xy), p.landmark_footprint_bound_m), obstacles)
    omni, fov = _visible_counts(xy, hd, lay.lm_xy, blockers, p.max_range_m, math.radians(p.hfov_deg) / 2)
    return bool(omni.min() >= p.min_visible and fov.min() >= p.min_visible)


def _assign_classes(rng: np.random.Generator, lay: _Layout, p: BattlefieldParams) -> list[str]:
    """Classes for the landmarks: unique within a cluster, two of one class at least
    ``same_class_min_separation_m`` apart, each class used ``class_uses`` times (DSATUR backtracking)."""
    assert lay.lm_xy is not None and lay.lm_cluster is not None
    n = len(lay.lm_xy)
    n_cls = len(LANDMARK_CLASSES)
    lo_use, hi_use = p.class_uses
    if not n_cls * lo_use <= n <= n_cls * hi_use:
        raise BattlefieldError(f"{n} landmarks cannot use each of {n_cls} classes {lo_use}-{hi_use} times")
    d = np.hypot(*(lay.lm_xy[:, None] - lay.lm_xy[None]).transpose(2, 0, 1))
    conflict = (d < p.same_class_min_separation_m) | (lay.lm_cluster[:, None] == lay.lm_cluster[None, :])
    np.fill_diagonal(conflict, False)
    nbrs = [np.nonzero(conflict[i])[0] for i in range(n)]
    colour = -np.ones(n, dtype=int)
    uses = np.zeros(n_cls, dtype=int)
    pref = [rng.permutation(n_cls) for _ in range(n)]
    budget = [100_000]

    def solve(left: int) -> bool:
        budget[0] -= 1
        if left == 0:
            return True
        if budget[0] < 0 or np.maximum(lo_use - uses, 0).sum() > left:
            return False
        best, best_opts = -1, None
        for i in range(n):  # DSATUR: the uncoloured landmark with the fewest allowed classes
            if colour[i] >= 0:
                continue
            taken = set(colour[nbrs[i]].tolist())
            opts = [int(c) for c in pref[i] if c not in taken and uses[c] < hi_use]
            if best_opts is None or len(opts) < len(best_opts):
                best, best_opts = i, opts
                if not opts:
                    return False
        assert best_opts is not None
        for c in sorted(best_opts, key=lambda c: uses[c]):  # least-used classes first
            colour[best] = c
            uses[c] += 1
            if solve(left - 1):
                return True
            colour[best] = -1
            uses[c] -= 1
        return False

    if not solve(n):
        raise _RetryError("classes")
    return [LANDMARK_CLASSES[c] for c in colour]


def _star_polygon(rng: np.random.Generator, centre: np.ndarray, p: BattlefieldParams) -> np.ndarray:
    """An irregular polygon, star-shaped about ``centre`` (angles strictly increase), so simple."""
    n = int(rng.integers(p.hazard_vertices[0], p.hazard_vertices[1] + 1))
    radius = rng.uniform(*p.hazard_diameter_m) / 2
    ang = rng.uniform(-np.pi, np.pi) + 2 * np.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
    rad = radius * rng.uniform(0.55, 1.0, n)
    return _round(centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1))


def _objects(rng: np.random.Generator, lay: _Layout, p: BattlefieldParams) -> tuple[list[Hazard], list[Obstacle]]:
    """Hazards and obstacles off the corridors, the first ``near_fraction`` of each near an edge."""
    from shapely.geometry import LineString, Polygon
    from shapely.geometry import Point as SPoint
    from shapely.ops import unary_union

    assert lay.lm_xy is not None
    references = unary_union([LineString(path[2]) for path in lay.paths])
    lm_discs = [SPoint(xy).buffer(p.landmark_footprint_bound_m) for xy in lay.lm_xy]
    placed: list[Any] = []
    size = p.map_size_m
    field_box = Polygon([(0, 0), (size, 0), (size, size), (0, size)])
    samples = [resample(path[2], 1.0) for path in lay.paths]

    def near_spot(extent: float) -> np.ndarray:
        """A centre ``extent`` + a near gap beyond the corridor edge, beside a random path point."""
        xy, hd = samples[int(rng.integers(len(samples)))]
        i = int(rng.integers(len(xy)))
        side = 1.0 if rng.random() < 0.5 else -1.0
        normal = side * np.array([-math.sin(hd[i]), math.cos(hd[i])])
        return xy[i] + normal * (p.margin_m + rng.uniform(*p.near_gap_m) + extent)

    def acceptable(shape: Any, near: bool) -> bool:
        if not field_box.contains(shape):
            return False
        gap = references.distance(shape) - p.margin_m
        if gap < p.corridor_gap_m or (near and gap > p.near_gap_m[1]):
            return False
        return not any(shape.distance(q) < p.object_gap_m for q in (*placed, *lm_discs))

    hazards: list[Hazard] = []
    n_near = round(p.n_hazards * p.near_fraction)
    for h in range(p.n_hazards):
        near = h < n_near
        kind = HAZARD_KINDS[int(rng.integers(len(HAZARD_KINDS)))]
        is_circle = rng.random() < p.hazard_circle_fraction
        for _ in range(2000):
            hid = f"hz{h + 1:02d}"
            if is_circle:
                radius = round(float(rng.uniform(*p.hazard_diameter_m) / 2), 2)
                centre = _round(near_spot(radius) if near else rng.uniform(0, size, 2))
                hazard = Hazard(hid, kind, circle=Circle((float(centre[0]), float(centre[1])), radius))
            else:
                centre = near_spot(p.hazard_diameter_m[1] / 2) if near else rng.uniform(0, size, 2)
                poly = _star_polygon(rng, centre, p)
                if len({tuple(v) for v in poly.tolist()}) < len(poly) or not Polygon(poly).exterior.is_simple:
                    continue
                hazard = Hazard(hid, kind, polygon=tuple((float(x), float(y)) for x, y in poly))
            shape = Polygon(hazard.outline(64))
            if acceptable(shape, near):
                placed.append(shape)
                hazards.append(hazard)
                break
        else:
            raise _RetryError("hazards")

    obstacles: list[Obstacle] = []
    n_near = round(p.n_obstacles * p.near_fraction)
    for j in range(p.n_obstacles):
        near = j < n_near
        for _ in range(2000):
            height = round(float(rng.uniform(*p.obstacle_height_m)), 2)
            if rng.random() < p.obstacle_cylinder_fraction:
                radius = round(float(rng.uniform(*p.obstacle_size_m) / 2), 2)
                shape_name, dims, extent, yaw = "cylinder", (radius, height), radius, 0.0
            else:
                length = round(float(rng.uniform(*p.obstacle_size_m)), 2)
                width = round(float(rng.uniform(*p.obstacle_size_m)), 2)
                yaw = round(float(rng.uniform(-np.pi, np.pi)), 4)
                shape_name, dims, extent = "box", (length, width, height), math.hypot(length, width) / 2
            centre = _round(near_spot(extent) if near else rng.uniform(0, size, 2))
            obstacle = Obstacle(f"ob{j + 1:02d}", shape_name, (float(centre[0]), float(centre[1])), dims, yaw)
            shape = (
                SPoint(obstacle.position).buffer(dims[0], 64)
                if shape_name == "cylinder"
                else Polygon(obstacle.outline())
            )
            if acceptable(shape, near) and _guarantee_holds(lay, p, [*obstacles, obstacle]):
                placed.append(shape)
                obstacles.append(obstacle)
                break
        else:
            raise _RetryError("obstacles")
    return hazards, obstacles


@dataclass(frozen=True)
class GenerationResult:
    """A generated scenario with how it came about."""

    scenario: Scenario
    attempts: int  # layouts tried, this one included
    failed_stages: dict[str, int]  # why the earlier attempts were dropped
    seconds: float


def generate_with_stats(params: BattlefieldParams | None = None) -> GenerationResult:
    """Like :func:`generate`, with the attempts it took."""
    p = params or BattlefieldParams()
    t0 = time.perf_counter()
    rng = np.random.default_rng(p.seed)
    failed: dict[str, int] = {}
    for attempt in range(1, p.max_attempts + 1):
        try:
            cent = _tour(rng, p)
            lay = _Layout(cent, _paths(cent, p))
            _landmarks(rng, lay, p)
            classes = _assign_classes(rng, lay, p)
            hazards, obstacles = _objects(rng, lay, p)
        except _RetryError as why:
            failed[str(why)] = failed.get(str(why), 0) + 1
            continue
        scenario = _assemble(rng, p, lay, classes, hazards, obstacles)
        return GenerationResult(scenario, attempt, dict(sorted(failed.items())), time.perf_counter() - t0)
    summary = ", ".join(f"{k} x{v}" for k, v in sorted(failed.items()))
    raise BattlefieldError(
        f"seed {p.seed}: no battlefield met all guarantees in {p.max_attempts} attempts (failed stages: {summary});"
        " try another seed or relax the parameters"
    )


def generate(params: BattlefieldParams | None = None) -> Scenario:
    """The battlefield for ``params`` (the defaults if None).

    Raises
    ------
    BattlefieldError
        If no map meets every guarantee within ``max_attempts`` layouts.
    """
    return generate_with_stats(params).scenario


def same_class_separation(scenario: Scenario) -> float:
    """Least distance between two landmarks of the same class (inf if all classes differ)."""
    best = math.inf
    lms = scenario.landmarks
    for a in range(len(lms)):
        for b in range(a + 1, len(lms)):
            if lms[a].cls == lms[b].cls:
                best = min(best, math.dist(lms[a].position, lms[b].position))
    return best


def _assemble(
    rng: np.random.Generator,
    p: BattlefieldParams,
    lay: _Layout,
    classes: list[str],
    hazards: list[Hazard],
    obstacles: list[Obstacle],
) -> Scenario:
    assert lay.lm_xy is not None and lay.lm_cluster is not None
    landmarks: list[Landmark] = []
    clusters = []
    for c, centre in enumerate(lay.centroids):
        members = np.nonzero(lay.lm_cluster == c)[0]
        # Counter-clockwise from east around the centroid.
        members = sorted(members, key=lambda i: math.atan2(lay.lm_xy[i, 1] - centre[1], lay.lm_xy[i, 0] - centre[0]))
        ids = []
        for i in members:
            lid = f"c{c + 1:02d}-{classes[i]}"
            yaw = round(float(rng.uniform(-np.pi, np.pi)), 4)
            landmarks.append(Landmark(lid, classes[i], (float(lay.lm_xy[i, 0]), float(lay.lm_xy[i, 1])), yaw))
            ids.append(lid)
        clusters.append({"id": c + 1, "centroid": [float(centre[0]), float(centre[1])], "landmarks": ids})
    safe_paths = tuple(
        SafePath(pid, k, tuple((float(x), float(y)) for x, y in line), p.margin_m, p.segment_length_m)
        for pid, k, line, _ in lay.paths
    )
    x0, y0, th0 = safe_paths[0].start_pose
    rover = Rover(
        start=(x0, y0, round(th0, 6)),
        limits=RoverLimits(v_max=p.v_max, a=p.accel, d=p.decel, m=p.max_heading_rate),
        wheel_radius_m=p.wheel_radius_m,
        track_m=p.track_m,
        mass_kg=p.mass_kg,
        encoder_ticks_per_rev=p.encoder_ticks_per_rev,
    )
    scenario = Scenario(
        name=p.name,
        seed=p.seed,
        bounds=(0.0, 0.0, p.map_size_m, p.map_size_m),
        landmarks=tuple(landmarks),
        hazards=tuple(hazards),
        obstacles=tuple(obstacles),
        safe_paths=safe_paths,
        rover=rover,
        camera=Camera(
            baseline_m=p.baseline_m,
            resolution=(p.resolution[0], p.resolution[1]),
            fovy_deg=p.fovy_deg,
            rate_hz=p.rate_hz,
            mast_height_m=p.mast_height_m,
            max_range_m=p.max_range_m,
        ),
        terrain=Terrain(
            amplitude_m=p.terrain_amplitude_m, wavelength_m=p.terrain_wavelength_m, texture_repeat_m=p.texture_repeat_m
        ),
        timing=Timing(physics_dt=p.physics_dt, control_dt=p.control_dt),
    )
    rep = visibility_report(scenario, p.landmark_footprint_bound_m, p.visibility_step_m, p.min_visible)
    generator = {
        "module": "secnav.battlefield",
        "version": GENERATOR_VERSION,
        "params": p.to_mapping(),
        "clusters": clusters,
        "paths": {pid: cl for pid, _, _, cl in lay.paths},
        "stats": {
            "same_class_separation_m": round(same_class_separation(scenario), 2),
            "min_landmarks_in_range": rep["min_omni"],
            "min_landmarks_in_view": rep["min_fov"],
            "path_lengths_m": {sp.id: round(sp.length_m, 2) for sp in safe_paths},
        },
    }
    return _replace_generator(scenario, generator)


def _replace_generator(scenario: Scenario, generator: Mapping[str, Any]) -> Scenario:
    from dataclasses import replace

    # Stored as the loader stores it: the top-level items, sorted by key.
    return replace(scenario, generator=tuple(sorted((str(k), v) for k, v in generator.items())))


def params_of(scenario: Scenario) -> BattlefieldParams:
    """The generator parameters recorded in a generated scenario (its ``generator.params``)."""
    gen = dict(scenario.generator)
    if gen.get("module") != "secnav.battlefield" or not isinstance(gen.get("params"), Mapping):
        raise ValueError(f"{scenario.source}: not written by secnav.battlefield (no generator.params)")
    return BattlefieldParams.from_mapping(gen["params"])


# ----------------------------------------------------------------------------------------------
# YAML writer


def _num(x: float | int, nd: int | None = None) -> str:
    """A number as YAML 1.1 (PyYAML) reads it back: fixed decimals, or the shortest repr."""
    if isinstance(x, bool):
        raise TypeError("not a number: bool")
    if isinstance(x, int | np.integer):
        return str(int(x))
    x = float(x)
    if nd is not None:
        text = f"{x:.{nd}f}"
        return text[1:] if text.startswith("-") and float(text) == 0 else text
    text = repr(x)
    if not math.isfinite(x) or "e" in text:
        raise ValueError(f"cannot write {x!r} as a plain YAML float")
    return text


def _scalar(v: Any) -> str:
    if isinstance(v, str):
        plain = v.replace("_", "").replace("-", "").replace(".", "").isalnum() and not v[0].isdigit()
        reserved = v.lower() in ("true", "false", "yes", "no", "on", "off", "null", "y", "n", "~")
        return v if plain and not reserved else '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    return _num(v)


def _flow(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_flow(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{k}: {_flow(x)}" for k, x in v.items()) + "}"
    return _scalar(v)


def _pt(xy: Sequence[float]) -> str:
    return f"[{_num(xy[0], 2)}, {_num(xy[1], 2)}]"


def _point_list(key: str, points: Sequence[Sequence[float]], indent: str, per_line: int = 6) -> list[str]:
    """``key: [[x, y], ...]`` in flow style, on one line if short, else wrapped ``per_line`` points a line."""
    if len(points) <= per_line:
        return [f"{indent}{key}: [{', '.join(_pt(q) for q in points)}]"]
    rows = [", ".join(_pt(q) for q in points[i : i + per_line]) for i in range(0, len(points), per_line)]
    return [
        f"{indent}{key}: [",
        *(f"{indent}    {row}{',' if i < len(rows) - 1 else ''}" for i, row in enumerate(rows)),
        f"{indent}  ]",
    ]


def _comment(text: str, indent: str = "", width: int = 110) -> list[str]:
    out = []
    for para in text.split("\n"):
        lead = len(para) - len(para.lstrip(" "))
        wrapped = textwrap.wrap(para, width=width - len(indent) - 2, subsequent_indent=" " * lead) or [""]
        out += [
            f"{indent}# {' ' * lead if i == 0 and lead else ''}{w.strip() if i == 0 else w}".rstrip()
            for i, w in enumerate(wrapped)
        ]
    return out


def to_yaml(scenario: Scenario, params: BattlefieldParams) -> str:
    """The scenario as commented YAML (flow style for points); it loads back to an equal scenario."""
    p, s = params, scenario
    gen = dict(s.generator)
    stats = gen["stats"]
    path_clusters = gen["paths"]
    rep = visibility_report(s, p.landmark_footprint_bound_m, p.visibility_step_m, p.min_visible)
    L: list[str] = []
    L += _comment(
        f"secnav battlefield: the paper's {p.map_size_m:g} m x {p.map_size_m:g} m test area (Sapkota & Madria,"
        f" 'Trajectory Dataset'): {len(s.landmarks)} landmarks in {p.n_clusters} clusters, {len(s.safe_paths)}"
        f" safe paths in {len(p.class_paths)} path classes through the centroids of successive clusters,"
        f" {len(s.hazards)} hazards and {len(s.obstacles)} obstacles off the paths. Frame: x east, y north,"
        " metres, angles in rad counter-clockwise from +x.\n"
        f"GENERATED by secnav/battlefield.py from seed {p.seed}; do not edit by hand. Regenerate with\n"
        f"    python -m secnav.battlefield --seed {p.seed} --out sim/scenes/battlefield.yaml\n"
        "Every parameter the paper leaves open is listed, with the reason for its value, under"
        " generator.params at the end of this file; the key ones are repeated where they are used."
    )
    L.append("")
    L.append(f"name: {_scalar(s.name)}")
    L.append(f"seed: {s.seed}")
    L += _comment(f"map_size_m {p.map_size_m:g}: the paper's '200*200 grid space', read as metres.")
    L.append("bounds: [" + ", ".join(_num(b, 1) for b in s.bounds) + "]")
    L.append("")
    L += _comment(
        f"Landmarks: {len(s.landmarks)} (the paper's MSTlandmarkv1 instances); id = c<cluster>-<class>. {p.n_clusters}"
        f" clusters of 3-4, numbered along the tour that all paths follow; each landmark is"
        f" {p.ring_radius_m[0]:g}-{p.ring_radius_m[1]:g} m from its cluster centroid (ring_radius_m) and"
        f" >= {p.landmark_corridor_distance_m:g} m from every reference path: margin_m {p.margin_m:g} +"
        f" footprint bound {p.landmark_footprint_bound_m:g} + clearance {p.landmark_corridor_clearance_m:g}"
        " (landmarks are solid). Identity from class: the classes in a cluster differ, and two landmarks of one"
        f" class are >= same_class_min_separation_m {p.same_class_min_separation_m:g} m apart (here"
        f" {stats['same_class_separation_m']:g} m). yaw in rad; no size = the asset's own height."
    )
    L.append("landmarks:")
    by_id = {lm.id: lm for lm in s.landmarks}
    for cl in gen["clusters"]:
        L.append(f"  # cluster {cl['id']}: centroid {_pt(cl['centroid'])}")
        for lid in cl["landmarks"]:
            lm = by_id[lid]
            L.append(f"  - {{id: {lm.id}, class: {lm.cls}, position: {_pt(lm.position)}, yaw: {_num(lm.yaw, 4)}}}")
    L.append("")
    L += _comment(
        "Hazards: no-go zones drawn on the ground (not collidable). The first"
        f" {round(p.n_hazards * p.near_fraction)} lie {p.near_gap_m[0]:g}-{p.near_gap_m[1]:g} m outside a corridor"
        f" edge (near_gap_m), so the safety check matters; all are >= corridor_gap_m {p.corridor_gap_m:g} m outside"
        f" every corridor. Polygons are star-shaped, {p.hazard_vertices[0]}-{p.hazard_vertices[1]} vertices,"
        f" {p.hazard_diameter_m[0]:g}-{p.hazard_diameter_m[1]:g} m across."
    )
    L.append("hazards:")
    for h in s.hazards:
        if h.circle is not None:
            L.append(
                f"  - {{id: {h.id}, kind: {h.kind}, circle: {{center: {_pt(h.circle.center)},"
                f" radius: {_num(h.circle.radius, 2)}}}}}"
            )
        else:
            assert h.polygon is not None
            L.append(f"  - id: {h.id}")
            L.append(f"    kind: {h.kind}")
            L += _point_list("polygon", h.polygon, "    ")
    L.append("")
    L += _comment(
        "Obstacles: colliding rocks, wrecks and barriers; size = [length, width, height] for a box, [radius, height]"
        f" for a cylinder ({p.obstacle_size_m[0]:g}-{p.obstacle_size_m[1]:g} m across,"
        f" {p.obstacle_height_m[0]:g}-{p.obstacle_height_m[1]:g} m high). The first"
        f" {round(p.n_obstacles * p.near_fraction)} lie {p.near_gap_m[0]:g}-{p.near_gap_m[1]:g} m outside a corridor"
        " edge. None blocks a sight line the visibility guarantee needs."
    )
    L.append("obstacles:")
    for o in s.obstacles:
        size = ", ".join(_num(v, 2) for v in o.size)
        yaw = f", yaw: {_num(o.yaw, 4)}" if o.shape == "box" else ""
        L.append(f"  - {{id: {o.id}, shape: {o.shape}, position: {_pt(o.position)}, size: [{size}]{yaw}}}")
    L.append("")
    L += _comment(
        "Safe paths: reference trajectories through the centroids of successive clusters along the tour"
        f" 1 -> 2 -> ... -> {p.n_clusters}, all driven in that direction, corners rounded by chaikin_iterations"
        f" {p.chaikin_iterations} (first and last points kept); margin_m {p.margin_m:g} on each side (0.8 m wide"
        f" rover, ~0.3 m localisation error); segment_length_m {p.segment_length_m:g} (one convex hull each)."
        " Class k (class_paths) leaves its own start cluster ("
        + ", ".join(f"class {k + 1}: cluster {spans[0][0]}" for k, spans in enumerate(p.class_paths))
        + ") through 2, 3, ... clusters, so its paths differ in length; the paper's stepwise 'Cluster 6 to"
        " Cluster 10' lies on pc2-p5.\n"
        f"Visibility guarantee (every {p.visibility_step_m:g} m): >= {p.min_visible} landmarks within max_range_m"
        f" {p.max_range_m:g} with a clear 2-D sight line (obstacles and other landmarks' footprints block), and >="
        f" {p.min_visible} of them inside the {p.hfov_deg:.1f} deg horizontal field of view looking along the path."
        f" Minima over all paths: {rep['min_omni']} in range, {rep['min_fov']} in view."
    )
    L.append("safe_paths:")
    for sp in s.safe_paths:
        r = rep["paths"][sp.id]
        L.append(
            f"  # {sp.id}: clusters {path_clusters[sp.id][0]}..{path_clusters[sp.id][-1]}, {sp.length_m:.1f} m;"
            f" fewest landmarks in range {r['min_omni']}, in view {r['min_fov']}"
        )
        L.append(f"  - id: {sp.id}")
        L.append(f"    path_class: {sp.path_class}")
        L.append(f"    margin_m: {_num(sp.margin_m)}")
        L.append(f"    segment_length_m: {_num(sp.segment_length_m)}")
        L += _point_list("points", sp.points, "    ")
    L.append("")
    rv = s.rover
    L += _comment(
        "Rover: a small UGV (the paper gives no values). start = the first point of pc1-p1, heading along its first"
        f" edge. limits: v_max {p.v_max:g} m/s, a {p.accel:g} m/s^2, d {p.decel:g} m/s^2, m (maneuverability,"
        f" largest heading rate) {p.max_heading_rate:g} rad/s, i.e. a {p.v_max / p.max_heading_rate:.2f} m turning"
        " radius at v_max."
    )
    L.append("rover:")
    L.append(f"  start: [{_num(rv.start[0], 2)}, {_num(rv.start[1], 2)}, {_num(rv.start[2], 6)}]")
    lim = rv.limits
    L.append(f"  limits: {{v_max: {_num(lim.v_max)}, a: {_num(lim.a)}, d: {_num(lim.d)}, m: {_num(lim.m)}}}")
    L.append(f"  wheel_radius_m: {_num(rv.wheel_radius_m)}")
    L.append(f"  track_m: {_num(rv.track_m)}")
    L.append(f"  mass_kg: {_num(rv.mass_kg)}")
    L.append(f"  encoder_ticks_per_rev: {rv.encoder_ticks_per_rev}")
    L.append("")
    cam = s.camera
    L += _comment(
        f"Stereo camera: baseline {p.baseline_m:g} m (paper: 10-40 cm), {cam.resolution[0]}x{cam.resolution[1]},"
        f" fovy {p.fovy_deg:g} deg (hfov {p.hfov_deg:.1f} deg), {p.rate_hz:g} Hz, on a {p.mast_height_m:g} m mast;"
        f" max_range_m {p.max_range_m:g}: the detection range of the visibility guarantee."
    )
    L.append("camera:")
    L.append(f"  baseline_m: {_num(cam.baseline_m)}")
    L.append(f"  resolution: [{cam.resolution[0]}, {cam.resolution[1]}]")
    L.append(f"  fovy_deg: {_num(cam.fovy_deg)}")
    L.append(f"  rate_hz: {_num(cam.rate_hz)}")
    L.append(f"  mast_height_m: {_num(cam.mast_height_m)}")
    L.append(f"  max_range_m: {_num(cam.max_range_m)}")
    L.append("")
    L += _comment("Terrain: flat (the paper's method is 2-D); the ground texture tile gives stereo something to match.")
    L.append("terrain:")
    L.append(f"  amplitude_m: {_num(s.terrain.amplitude_m)}")
    L.append(f"  wavelength_m: {_num(s.terrain.wavelength_m)}")
    L.append(f"  texture_repeat_m: {_num(s.terrain.texture_repeat_m)}")
    L.append("")
    L += _comment("Timing: 500 Hz physics, 10 Hz control and EKF predict.")
    L.append("timing:")
    L.append(f"  physics_dt: {_num(s.timing.physics_dt)}")
    L.append(f"  control_dt: {_num(s.timing.control_dt)}")
    L.append("")
    L += _comment(
        "Provenance. generator.params: every generator parameter (secnav.battlefield.BattlefieldParams) with the"
        " reason for its value; generating with them reproduces this file byte for byte. clusters, paths (the"
        " cluster numbers each path goes through) and stats are derived, for readers and tests."
    )
    L.append("generator:")
    L.append(f"  module: {gen['module']}")
    L.append(f"  version: {gen['version']}")
    L.append("  params:")
    why = {f.name: f.metadata["why"] for f in fields(BattlefieldParams)}
    for key, value in gen["params"].items():
        L += _comment(why[key], "    ")
        if isinstance(value, list) and len(_flow(value)) > 100:
            L.append(f"    {key}:")
            L += [f"      - {_flow(v)}" for v in value]
        else:
            L.append(f"    {key}: {_flow(value)}")
    L.append("  clusters:")
    L += [f"    - {_flow(cl)}" for cl in gen["clusters"]]
    L.append("  paths:")
    L += [f"    {pid}: {_flow(cl)}" for pid, cl in path_clusters.items()]
    L.append("  stats:")
    for key, value in stats.items():
        if isinstance(value, Mapping):
            L.append(f"    {key}:")
            L += [f"      {k}: {_flow(v)}" for k, v in value.items()]
        else:
            L.append(f"    {key}: {_flow(value)}")
    return "\n".join(L) + "\n"


def write(path: str | Path, params: BattlefieldParams | None = None, scenario: Scenario | None = None) -> Scenario:
    """Generate (unless ``scenario`` is given) and write the battlefield atomically; returns the scenario."""
    params = params or BattlefieldParams()
    scenario = scenario if scenario is not None else generate(params)
    text = to_yaml(scenario, params)
    atomic_write_text(path, text)
    return scenario


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m secnav.battlefield [--seed N] [--out FILE]``."""
    parser = argparse.ArgumentParser(
        prog="python -m secnav.battlefield", description="Generate the paper-style battlefield scenario (YAML)."
    )
    parser.add_argument(
        "--seed", type=int, default=BattlefieldParams().seed, help="generator seed (default %(default)s)"
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output file (default %(default)s)")
    args = parser.parse_args(argv)
    if args.seed < 0:
        print("battlefield: --seed must be >= 0", file=sys.stderr)
        return 2
    params = BattlefieldParams(seed=args.seed)
    try:
        result = generate_with_stats(params)
        write(args.out, params, result.scenario)
    except (BattlefieldError, OSError) as err:
        print(f"battlefield: {err}", file=sys.stderr)
        return 1
    s = result.scenario
    stats = dict(s.generator)["stats"]
    print(
        f"wrote {args.out}: seed {params.seed}, {len(s.landmarks)} landmarks, {len(s.safe_paths)} paths,"
        f" {len(s.hazards)} hazards, {len(s.obstacles)} obstacles; fewest landmarks in range"
        f" {stats['min_landmarks_in_range']}, in view {stats['min_landmarks_in_view']}; same-class separation"
        f" {stats['same_class_separation_m']:g} m; attempt {result.attempts}, {result.seconds:.1f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
