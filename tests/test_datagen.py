"""The YOLO dataset generator: layout, labels that match an independent segmentation, seeding, splits."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml
from conftest import PROVING_GROUND

from secnav import datagen as dg
from secnav.cli import main as secnav_main
from secnav.datagen import dataset as dataset_module
from secnav.datagen import poses as pose_sampling
from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.geometry import wrap_angle
from secnav.description.scenario import Landmark
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

RES = (160, 120)
N = 12
SPLIT = (0.5, 0.25, 0.25)  # 6 / 3 / 3: enough test images to check their lighting


def _make(out: Path, seed: int, **kw) -> dg.DatasetSummary:
    return dg.generate_dataset(PROVING_GROUND, out, N, seed=seed, split=SPLIT, resolution=RES, progress=False, **kw)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "a"
    return _make(out, seed=3)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _labels(path: Path) -> list[tuple[int, float, float, float, float]]:
    out = []
    for line in path.read_text().splitlines():
        c, *box = line.split()
        assert all(len(v.split(".")[1]) == 6 for v in box), line
        out.append((int(c), *(float(v) for v in box)))
    return out


def test_layout_data_yaml_and_manifest(dataset):
    out = dataset.out_dir
    assert dataset.images == {"train": 6, "val": 3, "test": 3}
    for split, n in dataset.images.items():
        images = sorted((out / "images" / split).iterdir())
        labels = sorted((out / "labels" / split).iterdir())
        assert len(images) == n and len(labels) == n
        assert [p.stem for p in images] == [p.stem for p in labels]
        assert all(p.suffix == ".jpg" for p in images) and all(p.suffix == ".txt" for p in labels)
    data = yaml.safe_load((out / "data.yaml").read_text())
    assert data["path"] == str(out)
    assert (data["train"], data["val"], data["test"]) == ("images/train", "images/val", "images/test")
    assert data["names"] == list(LANDMARK_CLASSES) and data["nc"] == len(LANDMARK_CLASSES)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 3 and manifest["resolution"] == list(RES)
    assert {s: manifest["splits"][s]["images"] for s in dg.SPLITS} == dataset.images
    assert set(manifest["skipped"]) == set(dg.SKIP_REASONS)
    bands = manifest["randomisation"]["lighting_bands"]  # the manifest alone tells which bands were used
    assert {k: {p: [tuple(iv) for iv in b] for p, b in v.items()} for k, v in bands.items()} == {
        k: {p: list(b) for p, b in v.items()} for k, v in dg.LIGHTING_BANDS.items()
    }
    poses = _rows(out / "poses.csv")
    assert [r["image"] for r in poses] == [p.stem for s in dg.SPLITS for p in sorted((out / "images" / s).iterdir())]
    kept = [r for r in _rows(out / "boxes.csv") if r["status"] == "kept"]
    assert len(kept) == sum(dataset.boxes.values()) == sum(manifest["per_class"].values()) > 0
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")], "temporary folders left behind"


def test_images_are_valid_jpegs(dataset):
    from PIL import Image

    for path in (dataset.out_dir / "images" / "train").iterdir():
        assert path.read_bytes()[-2:] == b"\xff\xd9"  # what Ultralytics checks for corrupt JPEGs
        with Image.open(path) as im:
            assert im.format == "JPEG" and im.size == RES and im.mode == "RGB"


def test_every_label_line_is_a_valid_yolo_box(dataset):
    n = 0
    for path in (dataset.out_dir / "labels").glob("*/*.txt"):
        for c, cx, cy, w, h in _labels(path):
            n += 1
            assert 0 <= c < len(LANDMARK_CLASSES)
            assert 0 < w <= 1 and 0 < h <= 1 and 0 < cx < 1 and 0 < cy < 1
            assert cx - w / 2 >= -1e-6 and cx + w / 2 <= 1 + 1e-6
            assert cy - h / 2 >= -1e-6 and cy + h / 2 <= 1 + 1e-6
    assert n == sum(dataset.boxes.values())


def test_boxes_tightly_bound_an_independent_segmentation(dataset):
    """Re-render each recorded pose with StereoRig and check every box against the landmark's pixels."""
    out = dataset.out_dir
    from secnav.description.scenario import load_scenario

    scenario = load_scenario(PROVING_GROUND)
    scenario = dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, resolution=RES))
    world = build_world(scenario)
    model, data = world.model, mujoco.MjData(world.model)
    boxes = _rows(out / "boxes.csv")
    jnt = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "rover/root")]
    th = dg.Thresholds.for_resolution(*RES)
    checked = 0
    with StereoRig(model) as rig:
        for pose in _rows(out / "poses.csv"):
            qpos = start_qpos(model, scenario, (float(pose["x"]), float(pose["y"]), float(pose["heading_rad"])))
            qpos[jnt + 2 : jnt + 7] = [float(pose[k]) for k in ("qpos_z", "qw", "qx", "qy", "qz")]
            data.qpos[:] = qpos
            mujoco.mj_forward(model, data)
            np.testing.assert_allclose(
                data.cam_xpos[rig.camera_id("left")], [float(pose[f"camera_{a}"]) for a in "xyz"], atol=1e-6
            )
            seg = rig.render_segmentation(data)
            mine = {r["landmark"]: r for r in boxes if r["image"] == pose["image"]}
            expected_lines = []
            for lm in scenario.landmarks:
                mask = (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & (seg[..., 0] == world.geom_id(f"landmark/{lm.id}"))
                if not mask.any():
                    assert lm.id not in mine or mine[lm.id]["status"] == "hidden"
                    continue
                rows, cols = np.nonzero(mask)
                box = (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
                w, h = box[2] - box[0], box[3] - box[1]
                if min(w, h) >= th.min_side_px and w * h >= th.min_area_px:
                    assert lm.id in mine, f"{pose['image']}: {lm.id} visible in {w}x{h} px but not a candidate"
                if lm.id not in mine:
                    continue
                r = mine[lm.id]
                assert tuple(int(r[k]) for k in ("x_min", "y_min", "x_max", "y_max")) == box
                assert int(r["visible_px"]) == mask.sum()
                assert int(r["class_index"]) == LANDMARK_CLASSES.index(lm.cls)
                checked += 1
                if r["status"] == "kept":
                    W, H = RES
                    expected_lines.append(
                        (
                            LANDMARK_CLASSES.index(lm.cls),
                            (box[0] + box[2]) / 2 / W,
                            (box[1] + box[3]) / 2 / H,
                            w / W,
                            h / H,
                        )
                    )
            split = pose["split"]
            got = _labels(out / "labels" / split / f"{pose['image']}.txt")
            assert len(got) == len(expected_lines)
            for g, e in zip(sorted(got), sorted(expected_lines), strict=True):
                assert g[0] == e[0] and g[1:] == pytest.approx(e[1:], abs=1e-6)
    assert checked >= 5


@pytest.fixture(scope="module")
def occlusion_world(flat_ground):
    """A hangar in front of a bunker, seen from 15 m; a tower off to the side."""

    def make(bunker_y: float, with_hangar: bool = True):
        lms = [Landmark("B", "bunker", (55.0, bunker_y)), Landmark("T", "tower", (70.0, 70.0))]
        if with_hangar:
            lms.insert(0, Landmark("H", "hangar", (40.0, 40.0)))
        camera = dataclasses.replace(flat_ground.camera, resolution=RES)
        s = dataclasses.replace(flat_ground, landmarks=tuple(lms), obstacles=(), hazards=(), camera=camera)
        return build_world(s)

    return make


VIEW = dg.ViewPose(25.0, 40.0, 0.0)


def test_landmark_hidden_behind_another_gets_no_box(occlusion_world):
    with dg.Labeller(occlusion_world(40.0)) as lab:
        view = lab.render_view(VIEW)
    assert {b.landmark for b in view.boxes} == {"H", "T"}
    (hidden,) = [b for b in view.skipped if b.landmark == "B"]
    assert hidden.reason == "hidden" and hidden.visible_px == 0


def test_landmarks_beyond_the_label_range_are_skipped(occlusion_world):
    # From (25, 40): the hangar is 15 m away, the tower ~54 m.
    with dg.Labeller(occlusion_world(40.0), label_range_m=30.0) as lab:
        view = lab.render_view(VIEW)
    assert {b.landmark for b in view.boxes} == {"H"}
    (far,) = [b for b in view.skipped if b.landmark == "T"]
    assert far.reason == "too_far" and far.range_m > 30.0


@pytest.mark.parametrize("bunker_y,expect", [(43.0, "occluded"), (45.0, "kept")])
def test_visible_fraction_uses_the_unoccluded_silhouette(occlusion_world, bunker_y, expect):
    with dg.Labeller(occlusion_world(bunker_y)) as lab:
        view = lab.render_view(VIEW)
    (b,) = [b for b in [*view.boxes, *view.skipped] if b.landmark == "B"]
    assert (b.reason or "kept") == expect
    assert 0 < b.visible_px < b.silhouette_px
    # The silhouette equals the bunker's pixels in a world without the hangar.
    alone = occlusion_world(bunker_y, with_hangar=False)
    data = mujoco.MjData(alone.model)
    data.qpos[:] = dg.view_qpos(alone.model, alone.scenario, VIEW)
    mujoco.mj_forward(alone.model, data)
    with StereoRig(alone.model) as rig:
        seg = rig.render_segmentation(data)
    bunker = (seg[..., 0] == alone.geom_id("landmark/B")) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
    assert b.silhouette_px == bunker.sum()


def test_same_seed_gives_identical_files(dataset, tmp_path):
    again = _make(tmp_path / "b", seed=3)
    a, b = dataset.out_dir, again.out_dir
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "manifest.json")
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name != "manifest.json")
    for rel in files:
        if rel.name == "data.yaml":
            continue  # holds the absolute path
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def test_different_seed_gives_different_poses(dataset, tmp_path):
    other = _make(tmp_path / "c", seed=4)
    xy = lambda out: [(r["x"], r["y"], r["heading_rad"]) for r in _rows(out / "poses.csv")]  # noqa: E731
    a, b = xy(dataset.out_dir), xy(other.out_dir)
    assert len(a) == len(b) and not set(a) & set(b)


def test_test_split_lighting_is_outside_the_train_ranges(dataset):
    train, test = dg.LIGHTING_BANDS["train"], dg.LIGHTING_BANDS["test"]
    rows = _rows(dataset.out_dir / "poses.csv")
    assert {r["split"] for r in rows} == set(dg.SPLITS)
    for r in rows:
        for name in train:
            v = float(r[name])
            if r["split"] == "test":
                assert not dg.in_band(v, train[name]) and dg.in_band(v, test[name]), (r["image"], name, v)
            else:
                assert dg.in_band(v, train[name]), (r["image"], name, v)


def test_lighting_bands_are_disjoint_and_sampled_inside():
    rng = np.random.default_rng(0)
    for name, band in dg.LIGHTING_BANDS["train"].items():
        for lo, hi in dg.LIGHTING_BANDS["test"][name]:
            assert all(hi < a or lo > b for a, b in band), name
    for lighting in ("train", "test"):
        for _ in range(300):
            look = dg.sample_appearance(rng, lighting, noise_margin=32)
            for name, band in dg.LIGHTING_BANDS[lighting].items():
                assert dg.in_band(getattr(look, name), band)
            assert all(0 <= v <= 1 for v in (*look.sky_zenith, *look.sky_horizon, *look.ground_tint))
            assert look.haze_end_m == 0 or look.haze_end_m > look.haze_start_m > 0


def test_pose_sampler_covers_paths_and_landmarks_without_collisions(proving_ground):
    hfov = 2 * math.atan(math.tan(math.radians(30)) * 4 / 3)
    sampler = dg.PoseSampler(proving_ground, hfov)
    rng = np.random.default_rng(1)
    poses = [sampler.sample(rng) for _ in range(1500)]
    modes = [p.mode for p in poses]
    for mode, share in zip(dg.POSE_MODES, dg.POSE_MIX, strict=True):
        assert abs(modes.count(mode) / len(poses) - share) < 0.05, mode
    path = proving_ground.safe_paths[0]
    pts = np.asarray(path.points)
    seg_dir = np.arctan2(*np.diff(pts, axis=0)[:, ::-1].T)
    lms = {lm.id: lm for lm in proving_ground.landmarks}
    near_misses = 0
    for p in poses:
        assert not sampler.collides(p.x, p.y)
        assert abs(p.pitch) <= math.radians(pose_sampling.MAX_PITCH_DEG)
        assert abs(p.roll) <= math.radians(pose_sampling.MAX_ROLL_DEG)
        if p.mode == "path":
            d = [_seg_dist((p.x, p.y), a, b) for a, b in itertools.pairwise(pts)]
            assert min(d) <= pose_sampling.PATH_LATERAL_MARGINS * path.margin_m + 1e-6
            off = abs(wrap_angle(p.heading - seg_dir[int(np.argmin(d))]))
            # Near a bend the nearest segment may not be the one the pose was drawn on.
            near_misses += off > math.radians(pose_sampling.PATH_HEADING_JITTER_DEG) + 1e-6
        else:
            lm = lms[p.target]
            bearing = math.atan2(lm.position[1] - p.y, lm.position[0] - p.x)
            assert abs(wrap_angle(p.heading - bearing)) <= hfov / 2 + 1e-9
            dist = math.dist(lm.position, (p.x, p.y))
            if p.mode == "landmark":
                assert pose_sampling.LANDMARK_RANGE_M[0] - 1e-9 <= dist <= pose_sampling.LANDMARK_RANGE_M[1] + 1e-9
            else:
                assert dist <= proving_ground.camera.max_range_m
    assert near_misses < 0.05 * modes.count("path")


def _seg_dist(p, a, b):
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def test_interrupted_run_leaves_nothing(tmp_path, monkeypatch):
    calls = []
    real = dataset_module.encode_jpeg

    def flaky(image, quality=dg.JPEG_QUALITY):
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(image, quality)

    monkeypatch.setattr(dataset_module, "encode_jpeg", flaky)
    with pytest.raises(KeyboardInterrupt):
        _make(tmp_path / "ds", seed=0)
    assert list(tmp_path.iterdir()) == []


def test_existing_output_needs_overwrite(tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        dg.generate_dataset(PROVING_GROUND, out, 2, resolution=RES, progress=False)
    assert (out / "keep.txt").exists()
    dg.generate_dataset(PROVING_GROUND, out, 2, resolution=RES, progress=False, overwrite=True)
    assert not (out / "keep.txt").exists() and (out / "data.yaml").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_command_line(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["dataset", "--scenario", str(PROVING_GROUND), "--images", "3", "--out", str(out), "--resolution", "160x120"]
    assert secnav_main([*argv, "--seed", "5", "--split", "1,1,1"]) == 0
    printed = capsys.readouterr()
    assert "3 images (train 1, val 1, test 1)" in printed.out
    assert "images: 3/3 (100%)" in printed.err  # progress on stderr (secnav.progress lines: not a terminal)
    assert json.loads((out / "manifest.json").read_text())["seed"] == 5
    assert secnav_main(argv) == 2  # exists, not empty
    assert "error" in capsys.readouterr().err
    assert secnav_main(["dataset", "--scenario", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "x")]) == 2
    for bad in (["--resolution", "640"], ["--images", "0"], ["--split", "0.8,0.2"]):
        with pytest.raises(SystemExit) as exc:
            secnav_main(["dataset", *bad])
        assert exc.value.code == 2
