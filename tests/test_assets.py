"""Tests for the procedural landmark meshes and textures (secnav.world.assets)."""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy import ndimage

from secnav.description.catalog import LANDMARK_CLASSES, MANIFEST_RELPATH, load_manifest
from secnav.description.resources import ASSETS_DIR
from secnav.world import assets

EXPECTED_CLASSES = (
    "tower",
    "tank",
    "silo",
    "mast",
    "bunker",
    "monument",
    "water_tower",
    "lighthouse",
    "chimney",
    "radar",
    "windmill",
    "hangar",
)
MANIFEST = ASSETS_DIR / MANIFEST_RELPATH
TEXTURES = sorted((ASSETS_DIR / "textures").glob("*.png"))


@pytest.fixture(scope="module")
def manifest() -> dict:
    return json.loads(MANIFEST.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory: pytest.TempPathFactory, manifest: dict) -> Path:
    out = tmp_path_factory.mktemp("assets")
    assets.generate_assets(out, seed=manifest["seed"])
    return out


def test_class_order_is_the_contract(manifest: dict) -> None:
    assert LANDMARK_CLASSES == EXPECTED_CLASSES
    assert [e["class"] for e in manifest["landmarks"]] == list(EXPECTED_CLASSES)
    assert [e["index"] for e in manifest["landmarks"]] == list(range(12))
    assert isinstance(manifest["seed"], int)
    for e in manifest["landmarks"]:
        for key in ("mesh", "texture", "height_m", "footprint_radius_m", "bbox_min", "bbox_max", "faces"):
            assert key in e, (e["class"], key)
        assert (ASSETS_DIR / e["mesh"]).is_file()
        assert (ASSETS_DIR / e["texture"]).is_file()


def test_load_manifest_matches_file(manifest: dict) -> None:
    loaded = load_manifest()
    assert tuple(loaded) == EXPECTED_CLASSES
    for e in manifest["landmarks"]:
        a = loaded[e["class"]]
        assert isinstance(a, assets.LandmarkAsset)
        assert a.index == e["index"]
        assert a.mesh_path == ASSETS_DIR / e["mesh"]
        assert a.texture_path == ASSETS_DIR / e["texture"]
        assert a.height_m == e["height_m"]
        assert a.footprint_radius_m == e["footprint_radius_m"]


def test_sizes_are_plausible(manifest: dict) -> None:
    for e in manifest["landmarks"]:
        lo, hi = np.array(e["bbox_min"]), np.array(e["bbox_max"])
        assert 3.0 <= e["height_m"] <= 12.0, e["class"]
        assert e["height_m"] == pytest.approx(hi[2])
        assert lo[2] == 0.0, f"{e['class']} must stand on z = 0"
        assert 0 < e["faces"] <= assets.MAX_FACES, e["class"]
        assert e["footprint_radius_m"] <= assets.MAX_FOOTPRINT_RADIUS_M, e["class"]
        # The footprint circle (around the origin) contains the bbox's extreme x and y
        # and is contained in the circle through the bbox corners.
        extreme = max(abs(lo[0]), abs(lo[1]), abs(hi[0]), abs(hi[1]))
        corner = np.hypot(max(abs(lo[0]), abs(hi[0])), max(abs(lo[1]), abs(hi[1])))
        assert extreme - 1e-3 <= e["footprint_radius_m"] <= corner + 1e-3, e["class"]


def test_meshes_load_in_mujoco_with_texcoords(manifest: dict) -> None:
    spec = mujoco.MjSpec()
    for e in manifest["landmarks"]:
        name = e["class"]
        spec.add_texture(name=name, type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(ASSETS_DIR / e["texture"]))
        mat = spec.add_material(name=name, texrepeat=[1, 1], texuniform=False)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        spec.add_mesh(name=name, file=str(ASSETS_DIR / e["mesh"]))
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, material=name)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for e in manifest["landmarks"]:
        mid, gid = model.mesh(e["class"]).id, model.geom(e["class"]).id
        assert model.mesh_texcoordnum[mid] > 0, e["class"]
        assert model.mesh_facenum[mid] == e["faces"], e["class"]
        # MuJoCo recentres meshes on their inertial frame; the geom must still place the
        # mesh in the landmark frame (ground contact at z = 0, top at height_m).
        a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        world = model.mesh_vert[a : a + n] @ data.geom_xmat[gid].reshape(3, 3).T + data.geom_xpos[gid]
        assert world[:, 2].min() == pytest.approx(0.0, abs=1e-3), e["class"]
        assert world[:, 2].max() == pytest.approx(e["height_m"], abs=1e-3), e["class"]


def test_uvs_are_metric_and_unstretched() -> None:
    box = trimesh.creation.box(extents=(4.0, 6.0, 8.0))
    verts, faces, uv = assets.unmerged_triplanar_uv(box, metres_per_repeat=2.0)
    assert verts.shape == (3 * len(box.faces), 3) and uv.shape == (3 * len(box.faces), 2)
    assert np.array_equal(faces, np.arange(verts.shape[0]).reshape(-1, 3))
    tri_xyz, tri_uv = verts[faces], uv[faces]
    area_xyz = 0.5 * np.linalg.norm(np.cross(tri_xyz[:, 1] - tri_xyz[:, 0], tri_xyz[:, 2] - tri_xyz[:, 0]), axis=1)
    e1, e2 = tri_uv[:, 1] - tri_uv[:, 0], tri_uv[:, 2] - tri_uv[:, 0]
    area_uv = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    # Axis-aligned faces: UV area is exactly metric area / (2 m)^2, i.e. no stretch.
    np.testing.assert_allclose(area_uv, area_xyz / 4.0, rtol=1e-9)


def _detail_problems(rgb: np.ndarray) -> list[str]:
    """Why a texture would starve stereo matching of texture (empty list: fine)."""
    grey = np.asarray(Image.fromarray(rgb).convert("L"), dtype=float)
    problems = []
    lap = ndimage.laplace(grey, mode="wrap").std()
    if lap < 5.0:
        problems.append(f"Laplacian std {lap:.1f} < 5")
    n = grey.shape[0] // 32
    tiles = grey[: n * 32, : n * 32].reshape(n, 32, n, 32).std(axis=(1, 3))
    if tiles.min() < 3.0:
        problems.append(f"flat 32x32 tile (std {tiles.min():.1f} < 3)")
    # Far view: a camera pixel at ~40 m covers ~16 texels; each 7x7 window of such pixels
    # must still vary, or SGBM has nothing to match.
    k = 16
    m = grey.shape[0] // k
    far = grey[: m * k, : m * k].reshape(m, k, m, k).mean(axis=(1, 3))
    mu = ndimage.uniform_filter(far, 7, mode="wrap")
    sd = np.sqrt(np.maximum(ndimage.uniform_filter(far**2, 7, mode="wrap") - mu**2, 0.0))
    if sd.min() < 2.5:
        problems.append(f"flat 7x7 window at 16x minification (std {sd.min():.1f} < 2.5)")
    return problems


@pytest.mark.parametrize("path", TEXTURES, ids=[p.stem for p in TEXTURES])
def test_textures_have_detail_everywhere(path: Path) -> None:
    img = Image.open(path)
    assert img.mode == "RGB"
    expected = 1024 if path.stem == "ground" else 512
    assert img.size == (expected, expected)
    assert _detail_problems(np.asarray(img)) == []


def test_texture_set_is_complete() -> None:
    names = {p.stem for p in TEXTURES}
    assert names >= set(EXPECTED_CLASSES) | {"ground", "hazard"}


def test_detail_check_rejects_flat_textures() -> None:
    flat = np.full((512, 512, 3), (90, 110, 60), dtype=np.uint8)
    assert _detail_problems(flat)
    rng = np.random.default_rng(0)
    dither = np.clip(flat.astype(int) + rng.integers(-1, 2, flat.shape), 0, 255).astype(np.uint8)
    assert _detail_problems(dither)


def test_landmark_palettes_are_distinct() -> None:
    means = np.array(
        [np.asarray(Image.open(ASSETS_DIR / f"textures/{n}.png"), float).mean(axis=(0, 1)) for n in EXPECTED_CLASSES]
    )
    d = np.linalg.norm(means[:, None] - means[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    assert d.min() > 8.0, "two classes share nearly the same mean colour"


@pytest.mark.parametrize("name", ["ground", "hazard"])
def test_ground_and_hazard_tile_seamlessly(name: str) -> None:
    img = np.asarray(Image.open(ASSETS_DIR / f"textures/{name}.png"), dtype=float)
    for a in (img, img.transpose(1, 0, 2)):
        seam = np.abs(a[0] - a[-1]).mean()
        inside = np.abs(a[1:] - a[:-1]).mean()
        assert seam < 1.5 * inside, f"{name}: wrap-around seam {seam:.1f} vs {inside:.1f}"


def test_regeneration_is_byte_identical(regenerated: Path) -> None:
    committed = sorted(p.relative_to(ASSETS_DIR) for p in (ASSETS_DIR / "landmarks").iterdir())
    committed += sorted(p.relative_to(ASSETS_DIR) for p in (ASSETS_DIR / "textures").iterdir())
    fresh = sorted(p.relative_to(regenerated) for p in regenerated.rglob("*") if p.is_file())
    assert sorted(committed) == fresh
    for rel in fresh:
        new, old = (regenerated / rel).read_bytes(), (ASSETS_DIR / rel).read_bytes()
        if rel.suffix == ".png" and new != old:
            same_pixels = np.array_equal(
                np.asarray(Image.open(regenerated / rel)), np.asarray(Image.open(ASSETS_DIR / rel))
            )
            pytest.fail(f"{rel} differs from a regeneration (pixels equal: {same_pixels}); run secnav assets")
        assert new == old, f"{rel} differs from a regeneration; run secnav assets"


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="OpenBLAS x86 kernel names")
def test_the_meshes_do_not_depend_on_the_blas_kernel(tmp_path: Path, manifest: dict) -> None:
    # OpenBLAS picks its kernels by CPU, and their last bits differ: the committed meshes came from a SkylakeX
    # kernel and an AMD (Zen) machine broke the windmill's 45-degree ties the other way. Prescott is the
    # oldest x86-64 kernel, so this runs everywhere; the meshes must not change.
    script = "import sys; from secnav.world import assets; assets.generate_assets(sys.argv[1], seed=int(sys.argv[2]))"
    env = {**os.environ, "OPENBLAS_CORETYPE": "Prescott"}
    subprocess.run([sys.executable, "-c", script, str(tmp_path), str(manifest["seed"])], check=True, env=env)
    for mesh in sorted((ASSETS_DIR / "landmarks").glob("*.obj")):
        assert (tmp_path / "landmarks" / mesh.name).read_bytes() == mesh.read_bytes(), mesh.name


def test_generate_returns_assets_in_out_dir(regenerated: Path) -> None:
    loaded = load_manifest(regenerated)
    assert tuple(loaded) == EXPECTED_CLASSES
    assert all(a.mesh_path.is_file() and a.mesh_path.is_relative_to(regenerated) for a in loaded.values())
    assert not list(regenerated.rglob("*.tmp")), "atomic writes left temporary files"


def test_different_seed_changes_textures_not_meshes() -> None:
    a = assets.landmark_texture("tank", seed=0, size=256)
    b = assets.landmark_texture("tank", seed=1, size=256)
    assert a.shape == (256, 256, 3) and not np.array_equal(a, b)
    np.testing.assert_array_equal(a, assets.landmark_texture("tank", seed=0, size=256))


def test_load_manifest_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"manifest\.json"):
        load_manifest(tmp_path)
    bad = tmp_path / MANIFEST_RELPATH
    bad.parent.mkdir(parents=True)
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(ValueError, match=re.escape(str(bad))):
        load_manifest(tmp_path)
    bad.write_text(json.dumps({"landmarks": [{"class": "tower"}]}), encoding="utf-8")
    with pytest.raises(ValueError, match="manifest"):
        load_manifest(tmp_path)
