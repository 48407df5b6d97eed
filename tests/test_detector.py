"""The committed detector: ONNX runtime path, its equality with ultralytics, class by class, offline."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.resources import DETECTOR_WEIGHTS
from secnav.description.resources import PROJECT_ROOT as ROOT
from secnav.description.scenario import load_scenario
from secnav.perception.detector import DetectorInfo, OnnxDetector, decode, letterbox
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

# find_spec, not importorskip: importing ultralytics before secnav.perception.offline.configure() would probe the
# network and write ~/.config/Ultralytics.
needs_ultralytics = pytest.mark.skipif(
    importlib.util.find_spec("ultralytics") is None, reason="the ultralytics backend needs the train extra"
)
SCENARIO = load_scenario(ROOT / "sim/scenes/battlefield.yaml")


@pytest.fixture(scope="module")
def detector():
    return OnnxDetector()


@pytest.fixture(scope="module")
def world():
    return build_world(SCENARIO)


def view_of(world, landmark, distance: float = 20.0):
    """Left image and true box of ``landmark`` seen from ``distance`` m, from the side away from other landmarks."""
    others = np.array([lm.position for lm in SCENARIO.landmarks if lm.id != landmark.id])
    p = np.array(landmark.position)
    best, best_clear = None, -1.0
    for a in np.linspace(-math.pi, math.pi, 24, endpoint=False):
        cam = p + distance * np.array([math.cos(a), math.sin(a)])
        # Clearance: how far the nearest other landmark is from the line of sight (and not behind the camera).
        d = p - cam
        t = np.clip(((others - cam) @ d) / (d @ d), 0, 1)
        clear = np.min(np.linalg.norm(cam + t[:, None] * d - others, axis=1))
        lo, hi = SCENARIO.bounds[:2], SCENARIO.bounds[2:]
        if clear > best_clear and all(lo[i] + 2 < cam[i] < hi[i] - 2 for i in range(2)):
            best, best_clear = cam, clear
    heading = math.atan2(p[1] - best[1], p[0] - best[0])
    data = mujoco.MjData(world.model)
    data.qpos[:] = start_qpos(world.model, SCENARIO, (float(best[0]), float(best[1]), heading))
    mujoco.mj_forward(world.model, data)
    with StereoRig(world.model) as rig:
        left, _ = rig.render(data)
        seg = rig.render_segmentation(data)
    geoms = [g for g, lid in world.landmark_geoms.items() if lid == landmark.id]
    mask = np.isin(seg[..., 0], geoms) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
    ys, xs = np.nonzero(mask)
    return left, (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)


def iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_weights_metadata_is_complete_and_small():
    info = json.loads(DETECTOR_WEIGHTS.with_suffix(".json").read_text())
    assert tuple(info["classes"]) == LANDMARK_CLASSES
    assert DETECTOR_WEIGHTS.stat().st_size <= 15 * 1024 * 1024
    for key in ("command", "dataset", "metrics", "training", "imgsz"):
        assert key in info
    assert info["metrics"]["test"]["map50"] > 0.9


@pytest.mark.parametrize("cls", LANDMARK_CLASSES)
def test_detector_finds_each_landmark_class(detector, world, cls):
    landmark = next(lm for lm in SCENARIO.landmarks if lm.cls == cls)
    left, true_box = view_of(world, landmark)
    dets = detector(left)
    ours = [d for d in dets if d.cls == cls]
    assert ours, f"{cls} not detected; got {[(d.cls, round(d.score, 2)) for d in dets]}"
    best = max(ours, key=lambda d: iou(d.box, true_box))
    assert iou(best.box, true_box) > 0.6, f"{cls}: box {best.box} vs true {true_box}"


def test_letterbox_and_decode_undo_each_other():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    canvas, scale, (left, top) = letterbox(img, 320)
    assert canvas.shape == (320, 320, 3) and scale == 0.5 and (left, top) == (0, 40)
    assert (canvas[:40] == 114).all() and (canvas[-40:] == 114).all()
    # Two boxes of class 2 overlapping (NMS keeps the better), one of class 5 under the threshold.
    out = np.zeros((1, 4 + 12, 3), dtype=np.float32)
    out[0, :4, 0] = [100, 140, 40, 60]  # cx, cy, w, h in canvas pixels
    out[0, :4, 1] = [102, 141, 40, 60]
    out[0, :4, 2] = [250, 200, 30, 30]
    out[0, 4 + 2, 0], out[0, 4 + 2, 1], out[0, 4 + 5, 2] = 0.9, 0.8, 0.1
    dets = decode(out, LANDMARK_CLASSES, scale, (left, top), (480, 640), conf=0.25, iou=0.6)
    assert len(dets) == 1 and dets[0].cls == LANDMARK_CLASSES[2] and dets[0].score == pytest.approx(0.9)
    assert dets[0].box == pytest.approx(((100 - 20) * 2, (140 - 30 - 40) * 2, (100 + 20) * 2, (140 + 30 - 40) * 2))


def test_detector_rejects_bad_images(detector):
    with pytest.raises(ValueError, match="RGB uint8"):
        detector(np.zeros((48, 64), dtype=np.uint8))
    with pytest.raises(ValueError, match="RGB uint8"):
        detector(np.zeros((48, 64, 3), dtype=np.float32))


def test_missing_metadata_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"landmarks\.json"):
        DetectorInfo.load(tmp_path / "landmarks.onnx")
    (tmp_path / "w.json").write_text(json.dumps({"classes": ["a"], "imgsz": 7}))
    with pytest.raises(ValueError, match="imgsz"):
        DetectorInfo.load(tmp_path / "w.onnx")


@needs_ultralytics
def test_ultralytics_backend_gives_the_same_boxes(detector, world, tmp_path):
    # In a fresh process: importing torchvision after MuJoCo has made an EGL context segfaults (measured with
    # torch 2.14.1 / torchvision 0.29.1 / Mesa EGL), and this process has rendered.
    views = []
    for cls in ("windmill", "bunker", "mast"):
        landmark = next(lm for lm in SCENARIO.landmarks if lm.cls == cls)
        left, _ = view_of(world, landmark, 30.0)
        views.append(left)
    np.save(tmp_path / "views.npy", np.stack(views))
    script = textwrap.dedent(
        f"""
        import json
        import numpy as np
        from secnav.perception.detector import UltralyticsDetector
        det = UltralyticsDetector()
        out = [[(d.cls, list(d.box), d.score) for d in det(v)] for v in np.load({str(tmp_path / "views.npy")!r})]
        print(json.dumps(out))
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    theirs = json.loads(proc.stdout.strip().splitlines()[-1])
    assert sum(len(t) for t in theirs) >= 3
    for view, b in zip(views, theirs, strict=True):
        a = detector(view)
        assert [d.cls for d in a] == [c for c, _, _ in b]
        for da, (_, box, score) in zip(a, b, strict=True):
            assert da.box == pytest.approx(box, abs=0.5)
            assert da.score == pytest.approx(score, abs=0.01)


@needs_ultralytics
def test_ultralytics_predicts_without_any_network(tmp_path, world):
    landmark = next(lm for lm in SCENARIO.landmarks if lm.cls == "radar")
    left, _ = view_of(world, landmark)
    np.save(tmp_path / "left.npy", left)
    script = textwrap.dedent(
        f"""
        import socket
        calls = []
        def blocked(*args, **kwargs):
            calls.append(args)
            raise OSError("network blocked by the test")
        socket.socket.connect = blocked
        socket.socket.connect_ex = blocked
        socket.create_connection = blocked
        socket.getaddrinfo = blocked
        import numpy as np
        from secnav.perception.detector import UltralyticsDetector
        det = UltralyticsDetector()
        dets = det(np.load({str(tmp_path / "left.npy")!r}))
        print("classes", sorted({{d.cls for d in dets}}))
        print("network calls", len(calls))
        """
    )
    env = {**os.environ, "HOME": str(tmp_path / "home"), "XDG_CONFIG_HOME": str(tmp_path / "xdg")}
    env.pop("YOLO_OFFLINE", None)
    env.pop("YOLO_CONFIG_DIR", None)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "network calls 0" in proc.stdout, proc.stdout
    assert "radar" in proc.stdout
    # No ultralytics settings outside the project (onnxruntime keeps a device id under ~/.cache/Microsoft).
    written = [p for d in ("home", "xdg") for p in (tmp_path / d).rglob("*")]
    assert not [p for p in written if "ltralytics" in str(p.relative_to(tmp_path))], written
