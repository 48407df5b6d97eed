"""The generator: the stages in order, attempt after attempt, and the scenario they assemble.

All randomness comes from one ``numpy.random.default_rng(params.seed)`` and nothing is read from disk, so
the same parameters give the same scenario. A stage that fails drops the attempt and the next one starts
from a new tour, on the same random stream, up to ``max_attempts``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from secnav.battlefield.classes import assign_classes
from secnav.battlefield.hazards_and_obstacles import place_hazards_and_obstacles
from secnav.battlefield.landmarks import place_landmarks
from secnav.battlefield.layout import Layout, LayoutRejectedError
from secnav.battlefield.params import GENERATOR_MODULE, GENERATOR_VERSION, BattlefieldError, BattlefieldParams
from secnav.battlefield.paths import reference_paths
from secnav.battlefield.tour import draw_tour
from secnav.battlefield.visibility import visibility_report
from secnav.description.scenario import (
    Camera,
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
            cent = draw_tour(rng, p)
            lay = Layout(cent, reference_paths(cent, p))
            place_landmarks(rng, lay, p)
            classes = assign_classes(rng, lay, p)
            hazards, obstacles = place_hazards_and_obstacles(rng, lay, p)
        except LayoutRejectedError as why:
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


def _landmark_records(
    rng: np.random.Generator, lay: Layout, classes: list[str]
) -> tuple[list[Landmark], list[dict[str, Any]]]:
    """The landmarks, cluster by cluster and counter-clockwise from east around each centroid, with random
    yaws; and the clusters' records for ``generator.clusters``."""
    assert lay.lm_xy is not None and lay.lm_cluster is not None
    landmarks: list[Landmark] = []
    clusters = []
    for c, centre in enumerate(lay.centroids):
        members = np.nonzero(lay.lm_cluster == c)[0]
        members = sorted(members, key=lambda i: math.atan2(lay.lm_xy[i, 1] - centre[1], lay.lm_xy[i, 0] - centre[0]))
        ids = []
        for i in members:
            lid = f"c{c + 1:02d}-{classes[i]}"
            yaw = round(float(rng.uniform(-np.pi, np.pi)), 4)
            landmarks.append(Landmark(lid, classes[i], (float(lay.lm_xy[i, 0]), float(lay.lm_xy[i, 1])), yaw))
            ids.append(lid)
        clusters.append({"id": c + 1, "centroid": [float(centre[0]), float(centre[1])], "landmarks": ids})
    return landmarks, clusters


def _rover(p: BattlefieldParams, first_path: SafePath) -> Rover:
    x0, y0, th0 = first_path.start_pose
    return Rover(
        start=(x0, y0, round(th0, 6)),
        limits=RoverLimits(v_max=p.v_max, a=p.accel, d=p.decel, m=p.max_heading_rate),
        wheel_radius_m=p.wheel_radius_m,
        track_m=p.track_m,
        mass_kg=p.mass_kg,
        encoder_ticks_per_rev=p.encoder_ticks_per_rev,
    )


def _assemble(
    rng: np.random.Generator,
    p: BattlefieldParams,
    lay: Layout,
    classes: list[str],
    hazards: list[Hazard],
    obstacles: list[Obstacle],
) -> Scenario:
    landmarks, clusters = _landmark_records(rng, lay, classes)
    safe_paths = tuple(
        SafePath(pid, k, tuple((float(x), float(y)) for x, y in line), p.margin_m, p.segment_length_m)
        for pid, k, line, _ in lay.paths
    )
    scenario = Scenario(
        name=p.name,
        seed=p.seed,
        bounds=(0.0, 0.0, p.map_size_m, p.map_size_m),
        landmarks=tuple(landmarks),
        hazards=tuple(hazards),
        obstacles=tuple(obstacles),
        safe_paths=safe_paths,
        rover=_rover(p, safe_paths[0]),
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
        "module": GENERATOR_MODULE,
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
    return _with_generator(scenario, generator)


def _with_generator(scenario: Scenario, generator: Mapping[str, Any]) -> Scenario:
    # Stored as the loader stores it: the top-level items, sorted by key.
    return replace(scenario, generator=tuple(sorted((str(k), v) for k, v in generator.items())))
