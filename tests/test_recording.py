"""secnav.recording: a short episode to an .rrd file, read back with rerun's own reader and CLI."""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import BATTLEFIELD, PROVING_GROUND

from secnav.description.scenario import load_scenario
from secnav.estimation.motion import MotionLimits
from secnav.guidance.controller import Guidance
from secnav.guidance.safe_path import build_safe_path
from secnav.perception.rig import RigCalibration
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.recording import Recorder, covariance_ellipse, make_recording_id, view

TICKS = 30
CAPTURE_TICKS = (5, 15, 25)  # the last one by a blind sensor: no fix
W, H = 64, 48


@pytest.fixture(scope="module")
def setup():
    scenario = load_scenario(BATTLEFIELD)
    geometry = build_safe_path(scenario.safe_paths[0])
    rig = RigCalibration.from_camera((W, H), 60.0, 0.3)
    return scenario, geometry, rig


@pytest.fixture(scope="module")
def sensors(setup):
    """The sensor model (real LanBLoc results without rendering), and a blind one that never detects."""
    scenario, _, rig = setup
    params = load_sensor_model()
    blind = dataclasses.replace(params, p_detect=tuple(0.0 for _ in params.p_detect))
    return SensorModel(scenario, params, rig), SensorModel(scenario, blind, rig)


def _with_disparity(result):
    """The result with a disparity over its first box, as the rendered pipeline has one."""
    disparity = np.full((H, W), np.nan, dtype=np.float32)
    for obs in result.observations[:1]:
        x0, y0, x1, y1 = (int(v) for v in obs.detection.box)
        disparity[y0 : y1 + 1, x0 : x1 + 1] = 4.0
    return dataclasses.replace(result, disparity=disparity)


def _episode(rec: Recorder, scenario, geometry, sensors) -> dict:
    """Logs a 30-tick drive along the first safe path with real guidance commands and 3 sensor-model captures."""
    rng = np.random.default_rng(7)
    guidance = Guidance(geometry, MotionLimits.from_limits(scenario.rover.limits), scenario.timing.control_dt)
    rec.log_static()
    x0, y0, th0 = scenario.safe_paths[0].start_pose
    segments, results = [], []
    for tick in range(TICKS):
        t = tick * scenario.timing.control_dt
        truth = (x0 + 0.5 * tick * math.cos(th0), y0 + 0.5 * tick * math.sin(th0), th0)
        estimate = np.array([truth[0] + 0.1, truth[1] - 0.1, th0 + 0.01, 1.0])
        cmd = guidance(estimate)
        segments.append(cmd.segment)
        rec.log_tick(
            tick,
            t,
            truth,
            estimate,
            estimate_cov=np.diag([0.04, 0.09, 0.001, 0.01]),
            command=cmd,
            wheel_speeds=np.array([6.0, 6.5]),
            ape_m=0.14,
            margin_m=float(geometry.signed_distance(np.array(truth[:2]))),
        )
        if tick in CAPTURE_TICKS:
            left = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            right = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            sensor = sensors[1] if tick == CAPTURE_TICKS[-1] else sensors[0]
            result = _with_disparity(sensor.observe(truth, rng, prior=truth))
            results.append(result)
            rec.log_capture(tick, t, left, right, result=result, truth=truth)
    return {"segments": segments, "results": results}


def _temporal_rows(path: Path) -> tuple[set[str], Counter]:
    """Entity paths in the recording, and non-null temporal values per (entity, component column)."""
    from rerun.chunk import RrdReader

    entities: set[str] = set()
    rows: Counter = Counter()
    for chunk in RrdReader(path).stream():
        entity = chunk.entity_path.lstrip("/")
        entities.add(entity)
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                col = batch.column(name)
                rows[entity, name] += len(col) - col.null_count
    return entities, rows


@pytest.fixture(scope="module")
def recorded(setup, sensors, tmp_path_factory):
    scenario, geometry, rig = setup
    path = tmp_path_factory.mktemp("rec") / "sub" / "ep.rrd"
    with Recorder(scenario, geometry, rig, record_path=path, recording_id="ep-0") as rec:
        assert rec.enabled
        logged = _episode(rec, scenario, geometry, sensors)
    assert not rec.enabled
    rec.close()  # idempotent
    return path, logged, rec


def test_file_verifies_and_is_complete(recorded):
    path, _, rec = recorded
    assert path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["ep.rrd"]  # the temp file was renamed
    out = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr

    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    (store,) = reader.recordings()
    assert store.application_id == "secnav"
    assert store.recording_id == rec.recording_id == make_recording_id("ep-0")
    assert reader.blueprints(), "the default blueprint is in the file"


def test_entities_and_counts(recorded):
    path, logged, _ = recorded
    n_ok = sum(r.ok for r in logged["results"])
    assert 0 < n_ok < len(CAPTURE_TICKS)  # the drive has both kinds of capture
    entities, rows = _temporal_rows(path)
    expected = {
        "world",
        "world/terrain",
        "world/landmarks",
        "world/hazards",
        "world/safe_path/reference",
        "world/safe_path/corridor",
        "world/safe_path/hulls",
        "world/safe_path/active_hull",
        "world/rover",
        "world/rover/body",
        "world/rover/camera/left",
        "world/rover/camera/right",
        "world/rover/camera/left/detections",
        "world/rover/camera/left/depth",
        "world/estimate",
        "world/estimate/covariance",
        "world/trajectory/truth",
        "world/trajectory/estimate",
        "world/fixes",
        "world/fix",
        "world/fix/covariance",
        "world/rover_to_landmarks",
        "world/guidance/predicted",
        "metrics/ape_m",
        "metrics/margin_m",
        "control/v_desired",
        "control/dtheta",
        "control/wheel_left",
        "control/wheel_right",
        "log/lanbloc",
    }
    assert expected <= entities, expected - entities
    assert rows["world/rover", "Transform3D:translation"] == TICKS
    assert rows["world/rover/camera/left", "EncodedImage:blob"] == len(CAPTURE_TICKS)
    assert rows["world/rover/camera/right", "EncodedImage:blob"] == len(CAPTURE_TICKS)
    assert rows["world/rover/camera/left/detections", "Boxes2D:half_sizes"] == len(CAPTURE_TICKS)
    assert rows["world/rover/camera/left/depth", "DepthImage:buffer"] == len(CAPTURE_TICKS)
    assert rows["world/fixes", "Points3D:positions"] == n_ok
    assert rows["log/lanbloc", "TextLog:text"] == len(CAPTURE_TICKS)
    assert rows["metrics/ape_m", "Scalars:scalars"] == TICKS
    assert rows["control/v_desired", "Scalars:scalars"] == TICKS
    assert rows["world/guidance/predicted", "Points3D:positions"] == TICKS
    # one piece of track per tick (the views show them all up to the cursor through their time ranges)
    assert rows["world/trajectory/truth", "LineStrips3D:strips"] == TICKS
    assert rows["world/trajectory/estimate", "LineStrips3D:strips"] == TICKS
    # the active hull is re-logged when guidance moves on to the next segment
    assert rows["world/safe_path/active_hull", "LineStrips3D:strips"] == len(set(logged["segments"])) > 1


def test_recording_off_is_a_no_op(setup, sensors, tmp_path):
    scenario, geometry, rig = setup
    rec = Recorder(scenario, geometry, rig, record_path=None, connect=None)
    assert not rec.enabled and rec.stream is None
    rec.log_static()
    rec.log_tick(0, 0.0, (0, 0, 0), (0, 0, 0))
    pose = scenario.safe_paths[0].start_pose
    result = sensors[0].observe(pose, np.random.default_rng(0), prior=pose)
    rec.log_capture(0, 0.0, np.zeros((H, W, 3), np.uint8), None, result=result)
    rec.close()
    assert rec.stream is None and rec._truth_xy == []


def test_recording_ids_differ(setup, tmp_path):
    scenario, geometry, rig = setup
    a = Recorder(scenario, geometry, rig, record_path=tmp_path / "a.rrd")
    b = Recorder(scenario, geometry, rig, record_path=tmp_path / "b.rrd")
    assert a.recording_id != b.recording_id
    assert a.stream.get_recording_id() == a.recording_id
    a.close()
    b.close()
    assert make_recording_id("x") == make_recording_id("x") != make_recording_id("y")
    u = "12345678-1234-5678-1234-567812345678"
    assert make_recording_id(u) == u


def test_error_leaves_no_file(setup, tmp_path):
    scenario, geometry, rig = setup
    path = tmp_path / "ep.rrd"
    with pytest.raises(RuntimeError, match="boom"), Recorder(scenario, geometry, rig, record_path=path) as rec:
        rec.log_static()
        rec.log_tick(0, 0.0, (0, 0, 0), (0, 0, 0))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_covariance_ellipse():
    e = covariance_ellipse((1.0, 2.0), np.diag([4.0, 1.0]), n_sigma=2.0, points=4)
    assert e.shape == (5, 2)
    np.testing.assert_allclose(e[-1], e[0])
    np.testing.assert_allclose(np.abs(e[:4] - (1.0, 2.0)).max(axis=0), (4.0, 2.0), atol=1e-12)
    assert covariance_ellipse((0, 0), None) is None
    assert covariance_ellipse((0, 0), np.full((2, 2), np.nan)) is None


def test_view(tmp_path, monkeypatch, capsys):
    assert view(tmp_path / "missing.rrd") == 2
    assert "no such recording" in capsys.readouterr().err
    f = tmp_path / "ep.rrd"
    f.write_bytes(b"")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert view(f) == 0
    out = capsys.readouterr().out
    assert f"rerun {f}" in out and "--serve-web" in out


def test_track_pieces_and_depth_every(setup, sensors, tmp_path):
    from rerun.chunk import RrdReader

    scenario, geometry, rig = setup
    path = tmp_path / "thin.rrd"
    pose = scenario.safe_paths[0].start_pose
    result = _with_disparity(sensors[0].observe(pose, np.random.default_rng(0), prior=pose))
    with Recorder(scenario, geometry, rig, record_path=path, depth_every=2) as rec:
        for tick in range(TICKS):
            rec.log_tick(tick, 0.1 * tick, (tick, 0.0, 0.0), (tick, 0.5, 0.0))
        for tick in CAPTURE_TICKS:
            rec.log_capture(tick, 0.1 * tick, None, None, result=result)
    _, rows = _temporal_rows(path)
    assert rows["world/rover/camera/left/depth", "DepthImage:buffer"] == 2  # captures 0 and 2
    assert rows["world/rover/camera/left/depth", "Clear:is_recursive"] == 1
    assert rows["world/rover/camera/left", "EncodedImage:blob"] == 0  # model mode: no images
    strips = []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.lstrip("/") == "world/trajectory/truth" and not chunk.is_static:
            batch = chunk.to_record_batch()
            ticks = batch.column("tick").to_pylist()
            strips += zip(ticks, batch.column("LineStrips3D:strips").to_pylist(), strict=True)
    strips.sort(key=lambda ts: ts[0])
    assert [t for t, _ in strips] == list(range(TICKS))  # one piece per tick, each a single 2-point strip
    pieces = np.asarray([np.asarray(strip[0])[:, :2] for _, strip in strips])
    # the pieces join into the whole track: tick k's piece runs from point k-1 to point k (a dot at tick 0)
    truth = np.column_stack([np.arange(TICKS), np.zeros(TICKS)])
    np.testing.assert_allclose(pieces[:, 1], truth)
    np.testing.assert_allclose(pieces[1:, 0], truth[:-1])
    np.testing.assert_allclose(pieces[0, 0], truth[0])


def _record_episode(scenario_file: Path, cfg, rrd: Path):
    from secnav.episode import configure_scenario, rig_calibration, run_episode

    scenario = load_scenario(scenario_file)
    configured = configure_scenario(scenario, cfg)
    geometry = build_safe_path(configured.path(cfg.path_id))
    rec = Recorder(configured, geometry, rig_calibration(configured), record_path=rrd)
    summary = run_episode(scenario, cfg, recorder=rec).summary
    out = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return summary, _temporal_rows(rrd)


def test_a_model_episode_recording_has_every_tick_capture_and_fix(tmp_path):
    """`secnav run --perception model --record`: the sensor model's results and the guidance commands arrive."""
    from secnav.episode import EpisodeConfig

    cfg = EpisodeConfig(path_id="pg-1", perception="model", time_limit_s=8.0)
    s, (_, rows) = _record_episode(PROVING_GROUND, cfg, tmp_path / "ep.rrd")
    assert rows["world/rover", "Transform3D:translation"] == s.ticks
    assert rows["world/guidance/predicted", "Points3D:positions"] == s.ticks
    assert rows["control/v_desired", "Scalars:scalars"] == s.ticks
    assert rows["world/rover/camera/left/detections", "Boxes2D:half_sizes"] == s.captures
    assert rows["log/lanbloc", "TextLog:text"] == s.captures
    assert rows["world/fixes", "Points3D:positions"] == s.fixes > 0
    assert rows["world/rover/camera/left", "EncodedImage:blob"] == 0  # nothing rendered


def test_a_rendered_episode_recording_matches_the_episode(tmp_path):
    """`secnav run --record` end to end: one row per tick, one image pair per capture, one fix log per fix."""
    from secnav.episode import EpisodeConfig

    cfg = EpisodeConfig(path_id="pc1-p1", resolution=(320, 240), time_limit_s=6.0)
    s, (entities, rows) = _record_episode(BATTLEFIELD, cfg, tmp_path / "ep.rrd")
    assert {"world/rover/camera/left/detections", "world/rover_to_landmarks"} <= entities
    assert rows["world/rover", "Transform3D:translation"] == s.ticks
    assert rows["world/guidance/predicted", "Points3D:positions"] == s.ticks
    assert rows["world/rover/camera/left", "EncodedImage:blob"] == s.captures
    assert rows["world/rover/camera/right", "EncodedImage:blob"] == s.captures
    assert rows["world/fixes", "Points3D:positions"] == s.fixes > 0
    assert rows["metrics/ape_m", "Scalars:scalars"] == s.ticks


def test_map_eye_sees_the_bounds():
    """The map's eye, a perspective camera of the assumed field of view, sees every corner of the bounds."""
    from secnav.recording import MAP_FOV_Y_DEG, map_eye

    bounds = (10.0, -20.0, 40.0, 60.0)
    aspect = 1.2
    eye = map_eye(bounds, aspect=aspect)
    position, target = np.asarray(eye["position"]), np.asarray(eye["look_target"])
    np.testing.assert_allclose(target, (25.0, 20.0, 0.0))
    height = position[2]
    half_y = math.tan(math.radians(MAP_FOV_Y_DEG) / 2)
    for x in bounds[0::2]:
        for y in bounds[1::2]:
            dx, dy = abs(x - target[0]), abs(y - target[1])
            assert dy / height <= half_y + 1e-9 and dx / height <= aspect * half_y + 1e-9
    assert eye["eye_up"] == (0.0, 1.0, 0.0)  # north up


def test_web_view_serves_the_file(recorded):
    """`secnav view --web`'s command: rerun serves the web viewer over HTTP and the recording over gRPC."""
    from secnav.recording import web_command

    path, _, _ = recorded
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    cmd, url = web_command(path, *ports)
    assert url.startswith(f"http://127.0.0.1:{ports[0]}/?url=rerun%2Bhttp")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        page = b""
        for _ in range(100):
            try:
                page = urllib.request.urlopen(url, timeout=2).read()
                break
            except OSError:
                time.sleep(0.2)
        assert b"Rerun" in page and b"<html" in page.lower()
    finally:
        os.killpg(proc.pid, signal.SIGTERM)  # the python shim and the rerun binary it started
        proc.wait(timeout=10)


def test_fault_events_are_logged_with_marks(tmp_path):
    """Each fault event is a TextLog under log/faults; one placed somewhere is also a point under world/faults."""
    from secnav.description.faults import faults_from_canonical
    from secnav.episode import EpisodeConfig

    faults = faults_from_canonical("spoof_ramp=1,at=1,landmark=L2,max=2.5;blind=1,at=2")
    cfg = EpisodeConfig(path_id="pg-1", perception="model", time_limit_s=5.0, faults=faults)
    s, (_, rows) = _record_episode(PROVING_GROUND, cfg, tmp_path / "ep.rrd")
    # The ramp: "active" and "moved 0.0 m" at 1 s, then each whole metre (1, 2); the blindness: "active" at 2 s.
    assert rows["log/faults", "TextLog:text"] == 5
    assert rows["world/faults/0_spoof_ramp", "Points3D:positions"] == 3
    assert not any(entity.startswith("world/faults/1") for entity, _ in rows)
    assert s.faults[0]["effect"]["displacement_m"] == 2.5
