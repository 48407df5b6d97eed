"""The generated battlefield: reproducibility, structure, and its guarantees, checked independently.

The geometric checks here use shapely and the asset manifest's footprints, not the generator's own
(numpy, footprint-bound) code, so a bug in one does not hide in the other.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import shapely
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon, box

from secnav import battlefield as bf
from secnav.cli import main as secnav_main
from secnav.description.catalog import LANDMARK_CLASSES, load_manifest
from secnav.description.resources import PROJECT_ROOT as REPO
from secnav.description.scenario import Scenario, landmark_footprint_radius, load_scenario, scenario_from_dict

COMMITTED = REPO / "sim" / "scenes" / "battlefield.yaml"
# A second seed known to yield a valid map at its first attempt (most seeds need several; see the
# package docstring of secnav.battlefield).
OTHER_SEED = 12


# ----------------------------------------------------------------------------------------------
# Independent checks


def _hfov(s: Scenario) -> float:
    w, h = s.camera.resolution
    return 2 * math.atan(math.tan(math.radians(s.camera.fovy_deg) / 2) * w / h)


def _samples(points: tuple, step: float = 1.0) -> list[tuple[float, float, float]]:
    """(x, y, heading) every ``step`` m along a polyline, both ends included; the heading is that of
    the segment the point lies on (at a vertex the one that starts there, at the end the last one)."""
    line = LineString(points)
    cum = np.concatenate([[0.0], np.cumsum([math.dist(a, b) for a, b in itertools.pairwise(points)])])
    dists = list(np.arange(0.0, line.length + 1e-9, step))
    if line.length - dists[-1] > 1e-9:
        dists.append(line.length)
    out = []
    for d in dists:
        seg = min(int(np.searchsorted(cum, d, side="right")) - 1, len(points) - 2)
        (x0, y0), (x1, y1) = points[seg], points[seg + 1]
        pt = line.interpolate(d)
        out.append((pt.x, pt.y, math.atan2(y1 - y0, x1 - x0)))
    return out


def visible_counts(s: Scenario, step: float = 1.0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per path: landmarks in range with a clear sight line, and those inside the horizontal FOV."""
    lm_xy = np.array([lm.position for lm in s.landmarks])
    discs = [Point(lm.position).buffer(landmark_footprint_radius(lm)) for lm in s.landmarks]
    blockers = discs + [Polygon(o.outline()) for o in s.obstacles]
    owner = list(range(len(discs))) + [-1] * len(s.obstacles)
    tree = shapely.STRtree(blockers)
    half = _hfov(s) / 2
    out = {}
    for sp in s.safe_paths:
        omni, fov = [], []
        for x, y, heading in _samples(sp.points, step):
            d = np.hypot(lm_xy[:, 0] - x, lm_xy[:, 1] - y)
            idx = np.nonzero(d <= s.camera.max_range_m)[0]
            lines = shapely.linestrings([[(x, y), tuple(lm_xy[j])] for j in idx])
            hit_line, hit_blocker = tree.query(lines, predicate="intersects")
            blocked = {int(idx[a]) for a, b in zip(hit_line, hit_blocker, strict=True) if owner[b] != idx[a]}
            clear = [j for j in idx if int(j) not in blocked]
            off = [
                abs((math.atan2(lm_xy[j, 1] - y, lm_xy[j, 0] - x) - heading + math.pi) % (2 * math.pi) - math.pi)
                for j in clear
            ]
            omni.append(len(clear))
            fov.append(sum(o <= half for o in off))
        out[sp.id] = (np.array(omni), np.array(fov))
    return out


def check_guarantees(s: Scenario, p: bf.BattlefieldParams) -> None:
    """Everything the generator promises, checked with shapely."""
    gen = dict(s.generator)
    clusters = {c["id"]: c for c in gen["clusters"]}
    # Counts and classes.
    assert len(s.landmarks) == p.n_landmarks
    assert len(clusters) == p.n_clusters
    for k, spans in enumerate(p.class_paths, start=1):
        assert [sp.id for sp in s.safe_paths if sp.path_class == k] == [f"pc{k}-p{j}" for j in range(1, len(spans) + 1)]
    member = {}
    for c in clusters.values():
        assert 3 <= len(c["landmarks"]) <= 4
        classes = [s.landmark(lid).cls for lid in c["landmarks"]]
        assert len(set(classes)) == len(classes), f"cluster {c['id']} repeats a class: {classes}"
        for lid in c["landmarks"]:
            member[lid] = c["id"]
            r = math.dist(s.landmark(lid).position, c["centroid"])
            assert p.ring_radius_m[0] - 0.01 <= r <= p.ring_radius_m[1] + 0.01
    assert sorted(member) == sorted(lm.id for lm in s.landmarks)
    for a in s.landmarks:
        for b in s.landmarks:
            if a.id < b.id and a.cls == b.cls:
                assert math.dist(a.position, b.position) >= p.same_class_min_separation_m
    uses = {cls: sum(lm.cls == cls for lm in s.landmarks) for cls in LANDMARK_CLASSES}
    assert all(p.class_uses[0] <= n <= p.class_uses[1] for n in uses.values()), uses
    # Paths start and end at cluster centroids, through the centroids of successive clusters.
    for sp in s.safe_paths:
        first, *_, last = gen["paths"][sp.id]
        assert math.dist(sp.points[0], clusters[first]["centroid"]) < 1e-6
        assert math.dist(sp.points[-1], clusters[last]["centroid"]) < 1e-6
        assert sp.margin_m == p.margin_m and sp.segment_length_m == p.segment_length_m
    first_path = s.safe_paths[0]
    assert p.shortest_path_m[0] <= first_path.length_m <= p.shortest_path_m[1]
    # The rover can follow every path: discrete curvature below m / v_max.
    for sp in s.safe_paths:
        pts = np.array(sp.points)
        for i in range(1, len(pts) - 1):
            u, v = pts[i] - pts[i - 1], pts[i + 1] - pts[i]
            turn = abs(math.atan2(u[0] * v[1] - u[1] * v[0], u @ v))
            mean_edge = (np.hypot(*u) + np.hypot(*v)) / 2
            assert turn / mean_edge <= s.rover.limits.m / s.rover.limits.v_max
    # Nothing solid or hazardous inside a corridor; everything on the map.
    field = box(*s.bounds)
    shapes = [(f"hazard {h.id}", Polygon(h.outline())) for h in s.hazards]
    shapes += [(f"obstacle {o.id}", Polygon(o.outline())) for o in s.obstacles]
    shapes += [(f"landmark {lm.id}", Point(lm.position).buffer(landmark_footprint_radius(lm))) for lm in s.landmarks]
    for sp in s.safe_paths:
        corridor = LineString(sp.points).buffer(sp.margin_m)
        assert field.contains(LineString(sp.points))
        for what, shape in shapes:
            assert not corridor.intersects(shape), f"{what} is inside the corridor of {sp.id}"
    for what, shape in shapes:
        assert field.contains(shape), f"{what} leaves the map"
    for i, (wa, a) in enumerate(shapes):
        for wb, b in shapes[i + 1 :]:
            assert not a.intersects(b), f"{wa} overlaps {wb}"
    # The visibility guarantee, every metre of every path.
    for pid, (omni, fov) in visible_counts(s, p.visibility_step_m).items():
        assert omni.min() >= p.min_visible, f"{pid}: only {omni.min()} landmarks in range"
        assert fov.min() >= p.min_visible, f"{pid}: only {fov.min()} landmarks in view at point {int(fov.argmin())}"


# ----------------------------------------------------------------------------------------------
# Fixtures


@pytest.fixture(scope="module")
def generated() -> tuple[bf.GenerationResult, str]:
    result = bf.generate_with_stats(bf.BattlefieldParams())
    return result, bf.to_yaml(result.scenario, bf.BattlefieldParams())


@pytest.fixture(scope="module")
def committed() -> Scenario:
    return load_scenario(COMMITTED)


# ----------------------------------------------------------------------------------------------
# Reproducibility


def test_generated_default_equals_committed_file(generated):
    _, text = generated
    assert text == COMMITTED.read_text(encoding="utf-8"), (
        "sim/scenes/battlefield.yaml is stale: run `secnav battlefield`"
    )


def test_the_command_regenerates_the_file_byte_identically(tmp_path, generated):
    _, text = generated
    out = tmp_path / "scenes" / "battlefield.yaml"
    assert secnav_main(["battlefield", "--out", str(out)]) == 0
    assert out.read_bytes() == COMMITTED.read_bytes() == text.encode("utf-8")
    assert [f.name for f in out.parent.iterdir()] == ["battlefield.yaml"]  # no temp file left behind


def test_the_default_seed_succeeds_at_its_first_attempt(generated):
    result, _ = generated
    assert result.attempts == 1 and result.failed_stages == {}


def test_generated_scenario_equals_the_loaded_file(generated, committed):
    result, _ = generated
    s = result.scenario
    for name in ("name", "seed", "bounds", "landmarks", "hazards", "obstacles", "safe_paths", "rover", "camera"):
        assert getattr(committed, name) == getattr(s, name), name
    assert committed.terrain == s.terrain and committed.timing == s.timing
    assert dict(committed.generator) == dict(s.generator)


def test_params_are_recorded_and_round_trip(committed):
    assert bf.params_of(committed) == bf.BattlefieldParams()
    with pytest.raises(ValueError, match="unknown battlefield parameter"):
        bf.BattlefieldParams.from_mapping({"bogus": 1})


def test_every_parameter_has_a_reason():
    from dataclasses import fields

    for f in fields(bf.BattlefieldParams):
        assert len(f.metadata.get("why", "")) > 10, f.name


def test_another_seed_gives_a_different_valid_map(committed):
    p = bf.BattlefieldParams(seed=OTHER_SEED)
    s = bf.generate(p)
    text = bf.to_yaml(s, p)
    assert text != COMMITTED.read_text(encoding="utf-8")
    loaded = scenario_from_dict(yaml.safe_load(text), "other.yaml")
    assert loaded.landmarks == s.landmarks and loaded.safe_paths == s.safe_paths
    assert [lm.position for lm in loaded.landmarks] != [lm.position for lm in committed.landmarks]
    check_guarantees(loaded, p)


# ----------------------------------------------------------------------------------------------
# The committed map


def test_committed_map_meets_every_guarantee(committed):
    check_guarantees(committed, bf.BattlefieldParams())


def test_committed_map_structure(committed):
    s = committed
    p = bf.params_of(s)
    assert s.bounds == (0.0, 0.0, p.map_size_m, p.map_size_m)
    assert [sum(sp.path_class == k for sp in s.safe_paths) for k in (1, 2, 3)] == [len(c) for c in p.class_paths]
    lengths = {sp.id: sp.length_m for sp in s.safe_paths}
    for k in (1, 2, 3):  # the paths of a class have different lengths
        ls = [lengths[sp.id] for sp in s.safe_paths if sp.path_class == k]
        assert ls == sorted(ls) and len(set(ls)) == len(ls)
    x, y, th = s.path("pc1-p1").start_pose
    assert s.rover.start[:2] == (x, y) and abs(s.rover.start[2] - th) < 1e-6
    # Each parameter lands in the scenario field it names.
    lim = s.rover.limits
    assert (lim.v_max, lim.a, lim.d, lim.m) == (p.v_max, p.accel, p.decel, p.max_heading_rate)
    cam = s.camera
    assert (cam.baseline_m, cam.resolution, cam.fovy_deg, cam.rate_hz, cam.mast_height_m, cam.max_range_m) == (
        p.baseline_m,
        p.resolution,
        p.fovy_deg,
        p.rate_hz,
        p.mast_height_m,
        p.max_range_m,
    )
    assert (s.terrain.amplitude_m, s.terrain.wavelength_m, s.terrain.texture_repeat_m) == (
        p.terrain_amplitude_m,
        p.terrain_wavelength_m,
        p.texture_repeat_m,
    )
    assert (s.timing.physics_dt, s.timing.control_dt) == (p.physics_dt, p.control_dt)
    assert (len(s.hazards), len(s.obstacles)) == (p.n_hazards, p.n_obstacles)
    assert any(h.circle for h in s.hazards) and any(h.polygon for h in s.hazards)
    assert {o.shape for o in s.obstacles} == {"box", "cylinder"}
    stats = dict(s.generator)["stats"]
    assert stats["same_class_separation_m"] == round(bf.same_class_separation(s), 2)


def test_some_hazards_and_obstacles_are_close_to_a_corridor(committed):
    s = committed
    refs = shapely.union_all([LineString(sp.points) for sp in s.safe_paths])
    margin = s.safe_paths[0].margin_m
    gaps = [refs.distance(Polygon(h.outline())) - margin for h in s.hazards]
    gaps += [refs.distance(Polygon(o.outline())) - margin for o in s.obstacles]
    assert min(gaps) >= 1.0 - 0.05
    assert sum(g <= 6.0 for g in gaps) >= 8


def test_visibility_report_agrees_with_the_independent_check(committed):
    rep = bf.visibility_report(committed)
    counts = visible_counts(committed)
    assert set(rep["paths"]) == set(counts)
    for pid, (omni, fov) in counts.items():
        assert rep["paths"][pid]["min_omni"] == omni.min()
        assert rep["paths"][pid]["min_fov"] == fov.min()
        assert rep["paths"][pid]["points"] == len(omni)
    assert rep["min_omni"] >= 3 and rep["min_fov"] >= 3
    assert rep["hfov_deg"] == pytest.approx(math.degrees(_hfov(committed)))


def test_visibility_report_flags_short_points(committed):
    # One straight path east, three landmarks beside its middle: in view from the start, behind at the end.
    from dataclasses import replace

    from secnav.description.scenario import Landmark, SafePath

    path = SafePath("p", 1, ((10.0, 100.0), (100.0, 100.0)), 2.0, 10.0)
    spots = [("tower", (60.0, 112.0)), ("mast", (60.0, 88.0)), ("radar", (65.0, 120.0))]
    lms = tuple(Landmark(f"l{i}", cls, xy, 0.0) for i, (cls, xy) in enumerate(spots))
    tiny = replace(committed, landmarks=lms, hazards=(), obstacles=(), safe_paths=(path,))
    r = bf.visibility_report(tiny, footprint_radius=2.0)["paths"]["p"]
    assert r["points"] == 91 and r["min_fov"] == 0
    short_x = [x for x, _, _, _ in r["short"]]
    assert short_x and min(short_x) > 30.0 and 100.0 in short_x
    assert 10.0 not in short_x


def test_footprint_bound_covers_the_assets():
    bound = bf.BattlefieldParams().landmark_footprint_bound_m
    for name, asset in load_manifest().items():
        assert asset.footprint_radius_m <= bound, f"{name}: raise landmark_footprint_bound_m and regenerate"


# ----------------------------------------------------------------------------------------------
# Pieces


def test_chaikin_keeps_the_ends_and_rounds_corners():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    out = bf.chaikin(pts, 2)
    assert np.allclose(out[0], pts[0]) and np.allclose(out[-1], pts[-1])
    assert len(out) == 12  # 3 points -> 1 + 2 x 2 + 1 = 6 points -> 1 + 2 x 5 + 1 = 12
    assert not any(np.allclose(q, pts[1]) for q in out)  # the corner is cut


def test_resample_spacing_and_headings():
    xy, hd = bf.resample([(0.0, 0.0), (2.5, 0.0), (2.5, 2.0)], 1.0)
    assert len(xy) == 6  # 0, 1, 2, 3, 4 and the end at 4.5
    assert np.allclose(xy[-1], (2.5, 2.0)) and np.allclose(xy[3], (2.5, 0.5))
    assert np.allclose(hd[:3], 0.0) and np.allclose(hd[3:], math.pi / 2)


def test_the_command_rejects_a_negative_seed(capsys):
    with pytest.raises(SystemExit) as stop:  # refused by argparse, as every bad option is
        secnav_main(["battlefield", "--seed", "-1", "--out", "/nonexistent/x.yaml"])
    assert stop.value.code == 2
    assert "--seed" in capsys.readouterr().err


@pytest.mark.parametrize(
    "change",
    [
        {"class_paths": (((1, 2), (1, 11)),)},  # a span past the last of the 10 clusters
        {"class_paths": (((3, 3),),)},  # a path from a cluster to itself
        {"n_landmarks": 29},  # 2 landmarks in one of 10 clusters: fewer than min_visible
        {"n_landmarks": 40, "class_uses": (2, 3)},  # 12 classes cannot be used 40 times at most 3 each
        {"n_landmarks": 34, "class_uses": (3, 4)},  # ... nor 34 times at least 3 each
    ],
)
def test_parameters_no_layout_can_meet_are_rejected(change):
    with pytest.raises(bf.BattlefieldError):
        bf.BattlefieldParams(**change)


def test_write_is_atomic_on_failure(tmp_path, monkeypatch, committed):
    out = tmp_path / "b.yaml"
    out.write_text("old\n")

    def boom(*_a, **_k):
        raise OSError("disk full")

    import secnav.files

    monkeypatch.setattr(secnav.files.os, "replace", boom)
    with pytest.raises(OSError):
        bf.write(out, bf.params_of(committed), committed)
    assert out.read_text() == "old\n"
    assert [f.name for f in tmp_path.iterdir()] == ["b.yaml"]


# ----------------------------------------------------------------------------------------------
# Any seed: a valid map or the documented error


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(min_value=0, max_value=2**31 - 1))
def test_any_seed_gives_a_valid_map_or_the_documented_error(seed):
    p = bf.BattlefieldParams(seed=seed, max_attempts=1)  # one layout: ~8 s, about one in four succeeds
    try:
        s = bf.generate(p)
    except bf.BattlefieldError as err:
        assert f"seed {seed}" in str(err) and "attempts" in str(err)
        return
    loaded = scenario_from_dict(yaml.safe_load(bf.to_yaml(s, p)), f"seed{seed}.yaml")
    check_guarantees(loaded, p)
