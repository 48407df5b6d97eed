"""The generator's parameters: every choice the paper leaves open, each with the reason for its value.

:class:`BattlefieldParams` is frozen; the reasons (``dataclasses.fields(BattlefieldParams)[i].metadata["why"]``)
are written as comments into the scenario's ``generator.params`` section, and :func:`params_of` reads the
parameters back from a generated scenario.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from secnav.description.camera import horizontal_fov_rad
from secnav.description.catalog import LANDMARK_CLASSES, MAX_FOOTPRINT_RADIUS_M
from secnav.description.scenario import Scenario

GENERATOR_MODULE = "secnav.battlefield"
"""The ``generator.module`` a generated scenario records."""
GENERATOR_VERSION = 1


class BattlefieldError(RuntimeError):
    """Parameters no battlefield can meet, or no battlefield meeting all guarantees within the attempt caps."""


def _p(default: Any, why: str) -> Any:
    return field(default=default, metadata={"why": why})


@dataclass(frozen=True)
class BattlefieldParams:
    """Every parameter of the battlefield that the paper leaves open, each with the reason for its value.

    Construction rejects parameters no layout can meet (:class:`BattlefieldError`).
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
        MAX_FOOTPRINT_RADIUS_M,
        "upper bound of the landmark assets' footprint radii (secnav.description.catalog.MAX_FOOTPRINT_RADIUS_M;"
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

    def __post_init__(self) -> None:
        self._validate()

    def _validate(self) -> None:
        """Reject parameters that no layout can meet, before any layout is tried."""
        for k, spans in enumerate(self.class_paths):
            for j, (first, last) in enumerate(spans):
                if not 1 <= first < last <= self.n_clusters:
                    raise BattlefieldError(
                        f"class_paths[{k}][{j}] = {(first, last)} is not a span of clusters 1..{self.n_clusters}"
                    )
        if self.n_landmarks // self.n_clusters < self.min_visible:
            raise BattlefieldError(
                f"{self.n_landmarks} landmarks in {self.n_clusters} clusters leave fewer than {self.min_visible} in one"
            )
        n_cls = len(LANDMARK_CLASSES)
        lo_use, hi_use = self.class_uses
        if not n_cls * lo_use <= self.n_landmarks <= n_cls * hi_use:
            raise BattlefieldError(
                f"{self.n_landmarks} landmarks cannot use each of {n_cls} classes {lo_use}-{hi_use} times"
            )

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view of the camera (square pixels)."""
        w, h = self.resolution
        return math.degrees(horizontal_fov_rad(w, h, self.fovy_deg))

    @property
    def half_fov_rad(self) -> float:
        """Half the horizontal field of view, as the layout stages use it.

        Derived from :attr:`hfov_deg` (through degrees, not from :func:`horizontal_fov_rad` directly): the
        round trip can differ in the last bit, and the committed layouts were generated with this value.
        """
        return math.radians(self.hfov_deg) / 2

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


def params_of(scenario: Scenario) -> BattlefieldParams:
    """The generator parameters recorded in a generated scenario (its ``generator.params``)."""
    gen = dict(scenario.generator)
    if gen.get("module") != GENERATOR_MODULE or not isinstance(gen.get("params"), Mapping):
        raise ValueError(f"{scenario.source}: not written by {GENERATOR_MODULE} (no generator.params)")
    return BattlefieldParams.from_mapping(gen["params"])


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
