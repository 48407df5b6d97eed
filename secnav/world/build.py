"""Scenario -> ``mujoco.MjSpec`` -> ``MjModel``: ground, landmarks, hazards, obstacles and the rover.

Names in the compiled model follow the scenario: ``landmark/<id>``, ``hazard/<id>``,
``obstacle/<id>``; rover parts are named in :mod:`secnav.world.rover`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import shapely
from shapely.geometry import Polygon

from secnav.description.catalog import load_manifest
from secnav.description.resources import ASSETS_DIR
from secnav.description.scenario import Scenario
from secnav.world import geom_groups, terrain
from secnav.world import rover as rover_parts

GROUND = "ground"
GROUND_BORDER_M = 40.0
GROUND_GRID_M = 10.0  # ground beyond the map, so the horizon is not the edge of the world
HAZARD_LIFT_M = 0.01  # hazard overlays float this far above the ground (no z-fighting)
HAZARD_THICKNESS_M = 0.02
HAZARD_RGBA = {
    "minefield": (0.95, 0.2, 0.1, 0.55),
    "fire": (1.0, 0.45, 0.0, 0.55),
    "contamination": (0.6, 0.9, 0.1, 0.55),
    "ambush": (0.8, 0.1, 0.6, 0.55),
    "crater": (0.35, 0.25, 0.2, 0.6),
    "flood": (0.1, 0.4, 0.95, 0.55),
}
# Depth buffer range: MuJoCo scales znear/zfar by the model extent. 0.05 m to 500 m keeps depth
# quantisation at 60 m near 2 mm with a 24-bit buffer.
EXTENT_M = 100.0
ZNEAR_M = 0.05
ZFAR_M = 500.0


@dataclass(frozen=True)
class World:
    """A compiled world and the ids the rest of the testbed needs."""

    scenario: Scenario
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    rover: rover_parts.RoverGeometry
    landmark_geoms: dict[int, str]  # geom id -> landmark id
    start_qpos: np.ndarray

    def geom_id(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)


def yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def build_spec(scenario: Scenario, assets_dir: Path = ASSETS_DIR) -> mujoco.MjSpec:
    """Build (but do not compile) the MuJoCo spec of ``scenario``."""
    spec = mujoco.MjSpec()
    spec.modelname = scenario.name
    spec.option.timestep = scenario.timing.physics_dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _visual(spec, scenario)
    _ground(spec, scenario, assets_dir)
    _landmarks(spec, scenario, assets_dir)
    _hazards(spec, scenario, assets_dir)
    _obstacles(spec, scenario)
    rover_parts.add_rover(spec, scenario.rover, scenario.camera)
    return spec


def build_world(
    scenario: Scenario, assets_dir: Path = ASSETS_DIR, extend: Callable[[mujoco.MjSpec], None] | None = None
) -> World:
    """Compile ``scenario`` into a :class:`World`; ``extend`` may add to the spec first (the faults' decoys)."""
    spec = build_spec(scenario, assets_dir)
    if extend is not None:
        extend(spec)
    model = spec.compile()
    landmark_geoms = {
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"landmark/{lm.id}"): lm.id for lm in scenario.landmarks
    }
    return World(
        scenario=scenario,
        spec=spec,
        model=model,
        rover=rover_parts.geometry(scenario.rover),
        landmark_geoms=landmark_geoms,
        start_qpos=start_qpos(model, scenario, scenario.rover.start),
    )


def start_qpos(model: mujoco.MjModel, scenario: Scenario, pose: tuple[float, float, float]) -> np.ndarray:
    """Full qpos with the rover at planar ``pose`` resting on the ground, wheels at zero."""
    qpos = model.qpos0.copy()
    x, y, theta = pose
    z = float(terrain.height(scenario, x, y)) + scenario.rover.wheel_radius_m + 0.002
    adr = root_qpos_address(model)
    qpos[adr : adr + 7] = [x, y, z, *yaw_quat(theta)]
    return qpos


def root_qpos_address(model: mujoco.MjModel) -> int:
    """Index in qpos of the rover's free joint: position (3) then orientation quaternion (4)."""
    return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, rover_parts.ROOT_JOINT)])


def _visual(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    # Shadows and MSAA cost ~13x the render time of a stereo pair on a CPU (docs/world.md).
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    w, h = scenario.camera.resolution
    spec.visual.global_.offwidth = w
    spec.visual.global_.offheight = h
    spec.stat.extent = EXTENT_M
    xmin, ymin, xmax, ymax = scenario.bounds
    spec.stat.center = [(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0]
    spec.visual.map.znear = ZNEAR_M / EXTENT_M
    spec.visual.map.zfar = ZFAR_M / EXTENT_M
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.55, 0.7, 0.9],
        rgb2=[0.95, 0.95, 1.0],
        width=32,  # a smooth gradient: 32 px looks the same as 256 and fills faster on llvmpipe
        height=32,
    )
    spec.worldbody.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        dir=[-0.4, -0.3, -1.0],
        diffuse=[0.75, 0.72, 0.68],
        specular=[0.1, 0.1, 0.1],
        castshadow=False,
    )


def _ground(spec: mujoco.MjSpec, scenario: Scenario, assets_dir: Path) -> None:
    spec.add_texture(
        name="ground", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(assets_dir / "textures" / "ground.png")
    )
    rep = 1.0 / scenario.terrain.texture_repeat_m
    mat = spec.add_material(name="ground", texrepeat=[rep, rep], texuniform=True, specular=0.05, shininess=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "ground"
    xmin, ymin, xmax, ymax = scenario.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    if scenario.terrain.amplitude_m == 0.0:
        half_x = (xmax - xmin) / 2 + GROUND_BORDER_M
        half_y = (ymax - ymin) / 2 + GROUND_BORDER_M
        spec.worldbody.add_geom(
            name=GROUND,
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            # size[2] is the plane's rendering grid: 1 m cells drew 78 000 quads (~6 ms per image on
            # llvmpipe); lighting is directional, so 10 m cells look the same.
            size=[half_x, half_y, GROUND_GRID_M],
            pos=[cx, cy, 0.0],
            material="ground",
        )
        return
    xs, ys, heights = terrain.heightfield_grid(scenario)
    lo, hi = float(heights.min()), float(heights.max())
    span = max(hi - lo, 1e-6)
    hf = spec.add_hfield(name="terrain", nrow=heights.shape[0], ncol=heights.shape[1])
    # size = (radius_x, radius_y, elevation_z, base_z); data in [0, 1] scales elevation_z.
    hf.size = [(xs[-1] - xs[0]) / 2, (ys[-1] - ys[0]) / 2, span, 1.0]
    hf.userdata = ((heights - lo) / span).flatten().tolist()
    spec.worldbody.add_geom(
        name=GROUND,
        type=mujoco.mjtGeom.mjGEOM_HFIELD,
        hfieldname="terrain",
        pos=[(xs[0] + xs[-1]) / 2, (ys[0] + ys[-1]) / 2, lo],
        material="ground",
    )


def _landmarks(spec: mujoco.MjSpec, scenario: Scenario, assets_dir: Path) -> None:
    manifest = load_manifest(assets_dir)
    meshes: set[str] = set()
    for cls in sorted({lm.cls for lm in scenario.landmarks}):
        asset = manifest[cls]
        spec.add_texture(name=f"landmark/{cls}", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(asset.texture_path))
        mat = spec.add_material(name=f"landmark/{cls}", specular=0.15, shininess=0.2)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"landmark/{cls}"
    for lm in scenario.landmarks:
        asset = manifest[lm.cls]
        scale = 1.0 if lm.size is None else lm.size / asset.height_m
        mesh_name = f"landmark/{lm.cls}" if scale == 1.0 else f"landmark/{lm.cls}@{scale:.4f}"
        if mesh_name not in meshes:
            spec.add_mesh(name=mesh_name, file=str(asset.mesh_path), scale=[scale] * 3)
            meshes.add(mesh_name)
        x, y = lm.position
        spec.worldbody.add_geom(
            name=f"landmark/{lm.id}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh_name,
            material=f"landmark/{lm.cls}",
            pos=[x, y, float(terrain.height(scenario, x, y))],
            quat=yaw_quat(lm.yaw),
            group=geom_groups.STATIC,
        )


def _hazards(spec: mujoco.MjSpec, scenario: Scenario, assets_dir: Path) -> None:
    if not scenario.hazards:
        return
    spec.add_texture(
        name="hazard", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(assets_dir / "textures" / "hazard.png")
    )
    for kind, rgba in HAZARD_RGBA.items():
        mat = spec.add_material(name=f"hazard/{kind}", rgba=list(rgba), texrepeat=[0.5, 0.5], texuniform=True)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "hazard"
    for hz in scenario.hazards:
        outline = np.asarray(hz.outline(), dtype=float)
        ground = terrain.height(scenario, outline[:, 0], outline[:, 1])
        z0 = float(ground.min()) + HAZARD_LIFT_M
        z1 = float(ground.max()) + HAZARD_LIFT_M + HAZARD_THICKNESS_M
        common = dict(
            name=f"hazard/{hz.id}", material=f"hazard/{hz.kind}", contype=0, conaffinity=0, group=geom_groups.HAZARD
        )  # drawn, never collided with
        if hz.circle is not None:
            (cx, cy), r = hz.circle.center, hz.circle.radius
            spec.worldbody.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, (z1 - z0) / 2, 0], pos=[cx, cy, (z0 + z1) / 2], **common
            )
            continue
        verts, faces = _prism(outline, z0, z1)
        spec.add_mesh(name=f"hazard/{hz.id}", uservert=verts.flatten().tolist(), userface=faces.flatten().tolist())
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"hazard/{hz.id}", **common)


def _prism(outline: np.ndarray, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed prism over a simple (possibly non-convex) polygon, in world coordinates."""
    poly = Polygon(outline)
    if not poly.exterior.is_ccw:
        outline = outline[::-1]
    n = len(outline)
    index = {tuple(np.round(p, 9)): i for i, p in enumerate(outline)}
    tris = shapely.constrained_delaunay_triangles(Polygon(outline))
    faces = []
    for tri in shapely.get_parts(tris):
        coords = np.asarray(tri.exterior.coords)[:3]
        ids = [index[tuple(np.round(c, 9))] for c in coords]
        if Polygon(coords).exterior.is_ccw is False:
            ids = ids[::-1]
        faces.append([i + n for i in ids])  # top, counter-clockwise seen from above
        faces.append(ids[::-1])  # bottom
    for i in range(n):
        j = (i + 1) % n
        faces.append([i, j, j + n])
        faces.append([i, j + n, i + n])
    verts = np.vstack([np.column_stack([outline, np.full(n, z0)]), np.column_stack([outline, np.full(n, z1)])])
    return verts, np.asarray(faces, dtype=int)


def _obstacles(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    if not scenario.obstacles:
        return
    spec.add_texture(
        name="obstacle",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
        mark=mujoco.mjtMark.mjMARK_RANDOM,
        random=0.35,
        rgb1=[0.42, 0.38, 0.33],
        markrgb=[0.75, 0.72, 0.66],
        width=256,
        height=256,
    )
    mat = spec.add_material(name="obstacle", texrepeat=[1.0, 1.0], texuniform=True, specular=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "obstacle"
    for ob in scenario.obstacles:
        x, y = ob.position
        ground = float(terrain.height(scenario, x, y))
        if ob.shape == "box":
            length, width, h = ob.size
            size = [length / 2, width / 2, h / 2]
            gtype = mujoco.mjtGeom.mjGEOM_BOX
        else:
            radius, h = ob.size
            size = [radius, h / 2, 0.0]
            gtype = mujoco.mjtGeom.mjGEOM_CYLINDER
        spec.worldbody.add_geom(
            name=f"obstacle/{ob.id}",
            type=gtype,
            size=size,
            pos=[x, y, ground + h / 2],
            quat=yaw_quat(ob.yaw),
            material="obstacle",
            group=geom_groups.STATIC,
        )
