"""Procedural landmark meshes and textures for the battlefield.

``secnav assets`` regenerates, deterministically from a seed, everything under
``sim/assets/`` that describes how the world *looks*:

- ``landmarks/<class>.obj``: one mesh per landmark class, built from trimesh primitives, with
  per-face-corner texture coordinates from a box (triplanar) projection in metres;
- ``textures/<class>.png``: one 512x512 RGB texture per class, a distinct palette with strong
  detail at every scale (stereo matching needs texture in every 7x7 pixel window);
- ``textures/ground.png`` (1024x1024, tileable) and ``textures/hazard.png`` (tileable stripes);
- ``landmarks/manifest.json``: class order, files and sizes, read back by :func:`load_manifest`.

Mesh frame: origin at the centre of the footprint on the ground, z = 0 is the ground contact, +z is
up and +x is the landmark's front (yaw 0). The origin is the centre of the main body (a tower's
axis, the tank's hull); an annex or the tank's barrel may reach further to one side, but every
landmark fits in a circle of :data:`MAX_FOOTPRINT_RADIUS_M` around its origin. Texture
coordinates are in texture repeats (metres divided by the class's ``uv_metres_per_repeat``), so a
material needs ``texrepeat = (1, 1)`` and ``texuniform = False``.

Geometry does not depend on the seed (it is the class contract the detector is trained on);
the seed drives the textures. The same seed gives byte-identical files.
"""

from __future__ import annotations

import io
import itertools
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from secnav.description.catalog import (
    GENERATOR,
    LANDMARK_CLASSES,
    MANIFEST_RELPATH,
    MAX_FOOTPRINT_RADIUS_M,
    LandmarkAsset,
    clear_manifest_cache,
)
from secnav.files import atomic_write_bytes

LANDMARK_TEXTURE_SIZE = 512
GROUND_TEXTURE_SIZE = 1024
HAZARD_TEXTURE_SIZE = 512
MAX_FACES = 6000

# Metres of surface covered by one texture repeat. Most classes use 2 m (about 4 mm per texel);
# banded classes use more so that their colour bands have a plausible height.
UV_METRES_PER_REPEAT: dict[str, float] = {name: 2.0 for name in LANDMARK_CLASSES} | {
    "mast": 3.0,
    "lighthouse": 4.0,
}
GROUND_METRES_PER_REPEAT = 6.0
HAZARD_METRES_PER_REPEAT = 4.0

# Decimal places written to the OBJ: 0.1 mm for positions and 1e-4 repeats for UVs is far below
# anything a camera sees, and a fixed format keeps regeneration byte-identical.
_OBJ_DECIMALS = 4

# Seed-stream keys, so that each texture's random numbers do not depend on generation order.
_GROUND_STREAM = 1000
_HAZARD_STREAM = 1001


# ---------------------------------------------------------------------------------------------
# Mesh primitives (all in metres, z up)
# ---------------------------------------------------------------------------------------------

Point = Sequence[float]


def _box(lo: Point, hi: Point) -> trimesh.Trimesh:
    """Axis-aligned box from its min and max corners."""
    return trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))


def _hull(points: np.ndarray | Sequence[Point]) -> trimesh.Trimesh:
    """Convex hull of points: frustums, wedges, prisms and pyramids with outward normals."""
    return trimesh.convex.convex_hull(np.asarray(points, dtype=float))


def _ring(r: float, z: float, sections: int, phase: float = 0.0, xy: Point = (0.0, 0.0)) -> np.ndarray:
    ang = phase + 2.0 * np.pi * np.arange(sections) / sections
    return np.column_stack([xy[0] + r * np.cos(ang), xy[1] + r * np.sin(ang), np.full(sections, float(z))])


def _frustum(
    r0: float,
    r1: float,
    z0: float,
    z1: float,
    sections: int = 24,
    phase: float = 0.0,
    xy: Point = (0.0, 0.0),
) -> trimesh.Trimesh:
    """Vertical (truncated) cone, cylinder (r0 == r1) or cone (r1 == 0) from z0 to z1."""
    top = _ring(r1, z1, sections, phase, xy) if r1 > 0 else np.array([[xy[0], xy[1], z1]])
    return _hull(np.vstack([_ring(r0, z0, sections, phase, xy), top]))


def _square_frustum(h0: float, h1: float, z0: float, z1: float) -> trimesh.Trimesh:
    """Square frustum (pyramid if h1 == 0) with half-widths h0, h1, sides facing +-x and +-y."""
    return _frustum(h0 * math.sqrt(2.0), h1 * math.sqrt(2.0), z0, z1, 4, phase=np.pi / 4)


def _strut(p0: Point, p1: Point, r: float, sections: int = 6) -> trimesh.Trimesh:
    """Cylinder between two points (beams, legs, braces, barrels)."""
    seg = np.array([p0, p1], dtype=float)
    return trimesh.creation.cylinder(radius=r, segment=seg, sections=sections)


def _dome(rx: float, ry: float, rz: float, z0: float, count: int = 24) -> trimesh.Trimesh:
    """Upper half-ellipsoid standing on z0: a sphere whose lower half is flattened onto z0.

    Flattening (instead of cutting) keeps the shell closed without any boolean operation.
    """
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[count, count])
    v = sphere.vertices * np.array([rx, ry, rz])
    v[:, 2] = np.maximum(v[:, 2], 0.0) + z0
    return trimesh.Trimesh(vertices=v, faces=sphere.faces, process=False)


def _ellipsoid(center: Point, radii: Point, count: int = 24) -> trimesh.Trimesh:
    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[count, count])
    v = sphere.vertices * np.asarray(radii, dtype=float) + np.asarray(center, dtype=float)
    return trimesh.Trimesh(vertices=v, faces=sphere.faces, process=False)


def _dish(radius: float, depth: float, thickness: float, sections: int = 32, rings: int = 5) -> trimesh.Trimesh:
    """Closed parabolic dish, concave side towards +z, vertex of the paraboloid at the origin."""
    radii = radius * np.arange(1, rings + 1) / rings
    verts = [np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, -thickness]])]
    for r in radii:
        z = depth * (r / radius) ** 2
        verts.append(_ring(r, z, sections))
    for r in radii:
        z = depth * (r / radius) ** 2 - thickness
        verts.append(_ring(r, z, sections))
    v = np.vstack(verts)

    def front(i: int, k: int) -> int:  # vertex index of ring i, sector k, concave side
        return 2 + i * sections + (k % sections)

    def back(i: int, k: int) -> int:
        return 2 + (rings + i) * sections + (k % sections)

    faces = []
    for k in range(sections):
        faces.append((0, front(0, k), front(0, k + 1)))
        faces.append((1, back(0, k + 1), back(0, k)))
        for i in range(rings - 1):
            a, b = front(i, k), front(i, k + 1)
            c, d = front(i + 1, k), front(i + 1, k + 1)
            faces += [(a, c, d), (a, d, b)]
            a, b = back(i, k), back(i, k + 1)
            c, d = back(i + 1, k), back(i + 1, k + 1)
            faces += [(a, d, c), (a, b, d)]
        a, b = front(rings - 1, k), front(rings - 1, k + 1)
        c, d = back(rings - 1, k), back(rings - 1, k + 1)
        faces += [(a, c, d), (a, d, b)]
    mesh = trimesh.Trimesh(vertices=v, faces=np.array(faces), process=False)
    mesh.fix_normals()
    return mesh


def _transformed(mesh: trimesh.Trimesh, matrix: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(matrix)
    return out


def _rotation(angle: float, axis: Point, point: Point = (0.0, 0.0, 0.0)) -> np.ndarray:
    return trimesh.transformations.rotation_matrix(angle, np.asarray(axis, float), point)


def _translation(offset: Point) -> np.ndarray:
    return trimesh.transformations.translation_matrix(np.asarray(offset, dtype=float))


# ---------------------------------------------------------------------------------------------
# Landmark builders. Each returns a list of closed parts; overlaps are fine for rendering.
# ---------------------------------------------------------------------------------------------


def _braced_legs(
    base: float,
    top: float,
    z_top: float,
    leg: tuple[float, int],
    levels: list[float],
    brace_r: float,
    ring_levels: list[float],
) -> list[trimesh.Trimesh]:
    """Four splayed square-set legs (half-spacing ``base`` at the ground, ``top`` at ``z_top``),
    X braces between successive ``levels`` and horizontal rings at ``ring_levels``."""
    corners = [(1, 1), (1, -1), (-1, -1), (-1, 1)]

    def at(sx: int, sy: int, z: float) -> tuple[float, float, float]:
        w = base + (top - base) * z / z_top
        return (sx * w, sy * w, z)

    parts = [_strut(at(sx, sy, 0.0), at(sx, sy, z_top), *leg) for sx, sy in corners]
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        for z0, z1 in itertools.pairwise(levels):
            parts.append(_strut(at(*a, z0), at(*b, z1), brace_r))
            parts.append(_strut(at(*b, z0), at(*a, z1), brace_r))
        for z in ring_levels:
            parts.append(_strut(at(*a, z), at(*b, z), 0.08))
    return parts


def _build_tower() -> list[trimesh.Trimesh]:
    """Square watch tower: four splayed legs with X bracing, a railed platform and a cabin."""
    corners = [(1, 1), (1, -1), (-1, -1), (-1, 1)]
    parts = _braced_legs(1.8, 1.35, 6.0, (0.16, 8), [0.3, 3.0, 5.9], 0.07, [3.0])
    parts.append(_box((-2.0, -2.0, 5.9), (2.0, 2.0, 6.15)))  # platform
    # Cabin: solid walls, a recessed window band (dark in shadow) and corner posts.
    parts.append(_box((-1.4, -1.4, 6.15), (1.4, 1.4, 7.2)))
    parts.append(_box((-1.2, -1.2, 7.2), (1.2, 1.2, 7.9)))
    for sx, sy in corners:
        parts.append(_box((sx * 1.4 - 0.12, sy * 1.4 - 0.12, 7.2), (sx * 1.4 + 0.12, sy * 1.4 + 0.12, 7.9)))
    parts.append(_box((-1.4, -1.4, 7.9), (1.4, 1.4, 8.3)))
    # Roof overhangs and caps get a rim with some thickness: a knife-edge rim is thinner than a
    # pixel at range, drops out of the rasterised silhouette and makes boxes and masks ragged.
    parts.append(_square_frustum(1.85, 1.85, 8.15, 8.3))  # eaves
    parts.append(_square_frustum(1.85, 0.0, 8.3, 9.5))  # pyramid roof
    # Railing round the platform: posts and a top rail.
    rail = 1.92
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        pa = (a[0] * rail, a[1] * rail, 7.05)
        pb = (b[0] * rail, b[1] * rail, 7.05)
        parts.append(_strut(pa, pb, 0.07, 4))
        for t in (0.0, 0.5):
            x = a[0] * rail + (b[0] - a[0]) * rail * t
            y = a[1] * rail + (b[1] - a[1]) * rail * t
            parts.append(_strut((x, y, 6.15), (x, y, 7.05), 0.07, 4))
    # Ladder up the back (-x) side, standing on a footing.
    parts.append(_box((-2.15, -0.5, 0.0), (-1.75, 0.5, 0.2)))
    for y in (-0.3, 0.3):
        parts.append(_strut((-1.95, y, 0.0), (-1.5, y, 5.9), 0.06, 4))
    for k in range(1, 15):
        z = k * 0.4
        x = -1.95 + 0.45 * z / 5.9
        parts.append(_strut((x, -0.3, z), (x, 0.3, z), 0.05, 4))
    return parts


def _build_tank() -> list[trimesh.Trimesh]:
    """Main battle tank: tracks with road wheels, sloped hull, turret, barrel, cupola.

    Compact (a 5.9 m hull, the barrel ending 3.95 m ahead of the centre) to respect
    :data:`MAX_FOOTPRINT_RADIUS_M`, and 3 m tall so it is not lost behind the others.
    """
    parts = []
    profile = []  # track run in (x, z): front idler raised, flat ground contact
    for cx, cz, r in ((2.55, 0.7, 0.42), (-2.65, 0.66, 0.46)):
        ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        profile += [(cx + r * math.cos(a), cz + r * math.sin(a)) for a in ang]
    profile += [(2.0, 0.0), (-2.15, 0.0)]
    for s in (-1, 1):
        y_in, y_out = s * 1.1, s * 1.75
        parts.append(_hull([(x, y, z) for x, z in profile for y in (y_in, y_out)]))
        for x in np.linspace(-2.05, 1.95, 5):
            y0, y1 = s * 1.73, s * 1.83
            parts.append(_strut((x, y0, 0.42), (x, y1, 0.42), 0.36, 14))
            parts.append(_strut((x, y1, 0.42), (x, y1 + s * 0.05, 0.42), 0.12, 8))  # hubs
    parts.append(_box((-2.7, -1.1, 0.4), (2.6, 1.1, 1.2)))  # lower hull between the tracks
    hull_pts = []
    for y in (-1.88, 1.88):
        hull_pts += [(-2.9, y, 1.0), (-2.9, y, 1.45), (1.7, y, 1.45)]
    for y in (-1.7, 1.7):
        hull_pts += [(3.0, y, 0.95), (2.75, y, 0.75)]
    parts.append(_hull(hull_pts))  # upper hull with fenders and a sloped glacis
    bottom = [(1.1, 0.85), (0.4, 1.5), (-1.9, 1.5), (-2.35, 1.05)]
    top = [(0.9, 0.7), (0.3, 1.3), (-1.8, 1.35), (-2.2, 0.95)]
    turret = [(x, s * y, 1.45) for x, y in bottom for s in (-1, 1)]
    turret += [(x, s * y, 2.45) for x, y in top for s in (-1, 1)]
    parts.append(_hull(turret))
    parts.append(_box((0.95, -0.45, 1.6), (1.5, 0.45, 2.3)))  # mantlet
    parts.append(_strut((1.45, 0, 1.95), (3.75, 0, 1.95), 0.11, 12))  # barrel
    parts.append(_strut((2.4, 0, 1.95), (2.85, 0, 1.95), 0.18, 12))  # fume extractor
    parts.append(_strut((3.7, 0, 1.95), (3.95, 0, 1.95), 0.16, 12))  # muzzle brake
    parts.append(_box((-2.75, -1.2, 1.6), (-2.2, 1.2, 2.15)))  # rear stowage basket
    parts.append(_frustum(0.45, 0.4, 2.4, 2.8, 14, xy=(-0.9, 0.6)))  # commander's cupola
    parts.append(_box((-0.85, 0.45, 2.8), (-0.45, 0.75, 3.05)))  # machine-gun mount
    parts.append(_strut((-0.65, 0.6, 2.95), (0.3, 0.6, 2.95), 0.06, 6))
    parts.append(_frustum(0.32, 0.3, 2.4, 2.6, 12, xy=(-0.8, -0.65)))  # loader's hatch
    for s in (-1, 1):  # smoke dischargers
        for k in range(3):
            y = s * (0.95 + 0.12 * k)
            parts.append(_strut((0.3, y, 2.15), (0.62, y, 2.3), 0.06, 6))
    return parts


def _build_silo() -> list[trimesh.Trimesh]:
    """Tall storage silo: plinth, hooped cylinder, dome with vent, ladder and a pump house."""
    parts = [
        _frustum(2.75, 2.75, 0.0, 0.4, 40),
        _frustum(2.4, 2.4, 0.4, 9.2, 40),
        _dome(2.45, 2.45, 1.3, 9.2, 24),
        _frustum(0.45, 0.3, 10.3, 10.9, 12),
        _frustum(0.62, 0.62, 10.8, 10.92, 12),  # vent cap with a rim
        _frustum(0.62, 0.0, 10.92, 11.2, 12),
    ]
    for z in (2.5, 5.0, 7.5):
        parts.append(_frustum(2.55, 2.55, z, z + 0.18, 40))
    for y in (-0.25, 0.25):  # ladder on the front
        parts.append(_strut((2.6, y, 0.4), (2.6, y, 9.6), 0.06, 4))
    for k in range(1, 16):
        z = 0.4 + 0.6 * k
        parts.append(_strut((2.6, -0.25, z), (2.6, 0.25, z), 0.05, 4))
    for z in (3.2, 5.6, 8.0):  # safety cage hoops
        parts.append(_strut((2.55, -0.4, z), (2.95, -0.4, z), 0.05, 4))
        parts.append(_strut((2.55, 0.4, z), (2.95, 0.4, z), 0.05, 4))
        parts.append(_strut((2.95, -0.4, z), (2.95, 0.4, z), 0.05, 4))
    parts.append(_box((-3.5, -1.1, 0.0), (-2.0, 1.1, 2.3)))  # pump house
    roof = [(-3.62, y, z) for y in (-1.22, 1.22) for z in (2.3, 2.5)]
    parts.append(_hull([*roof, (-2.0, -1.22, 2.9), (-2.0, 1.22, 2.9)]))
    parts.append(_strut((-2.9, 0.0, 2.6), (-1.2, 0.0, 8.8), 0.25, 10))  # filling pipe
    return parts


def _build_mast() -> list[trimesh.Trimesh]:
    """Triangular lattice radio mast with X bracing, panel antennas, a dish and a whip."""
    parts = []
    r0, r1, z1, levels = 1.35, 0.5, 10.4, 8
    angles = [0.0, 2 * np.pi / 3, 4 * np.pi / 3]  # one leg at the front (+x)

    def leg(i: int, z: float) -> tuple[float, float, float]:
        r = r0 + (r1 - r0) * z / z1
        return (r * math.cos(angles[i]), r * math.sin(angles[i]), z)

    for i in range(3):
        parts.append(_strut(leg(i, 0.0), leg(i, z1), 0.11, 8))
    zs = np.linspace(0.2, z1, levels + 1)
    for i in range(3):
        j = (i + 1) % 3
        for z0, za in itertools.pairwise(zs):
            parts.append(_strut(leg(i, z0), leg(j, za), 0.06))
            parts.append(_strut(leg(j, z0), leg(i, za), 0.06))
            parts.append(_strut(leg(i, za), leg(j, za), 0.06))
    parts.append(_frustum(0.95, 0.95, z1, z1 + 0.12, 6))  # top platform
    parts.append(_frustum(0.1, 0.07, z1, 11.65, 8))  # whip antenna
    parts.append(_ellipsoid((0.0, 0.0, 11.68), (0.13, 0.13, 0.13), 8))  # warning beacon
    for k in range(3):  # sector panel antennas
        a = angles[k] + np.pi / 3
        c = np.array([0.75 * math.cos(a), 0.75 * math.sin(a)])
        t = np.array([-math.sin(a), math.cos(a)]) * 0.16
        n = c / np.linalg.norm(c) * 0.07
        pts = [(*(c + sx * t + sn * n), z) for sx in (-1, 1) for sn in (-1, 1) for z in (9.3, 10.7)]
        parts.append(_hull(pts))
    parts.append(_strut((0.55, 0.0, 7.6), (0.95, 0.0, 7.6), 0.5, 20))  # microwave dish (front)
    parts.append(_box((-1.6, -0.6, 0.0), (-0.7, 0.6, 1.5)))  # equipment cabinet
    parts.append(_box((-1.75, -0.75, 1.5), (-0.55, 0.75, 1.62)))
    return parts


def _build_bunker() -> list[trimesh.Trimesh]:
    """Low, wide concrete bunker: earth berm, firing slit on the front, sloped armoured roof."""
    berm = [(x, y, 0.0) for x in (-2.5, 2.5) for y in (-3.0, 3.0)]
    berm += [(x, y, 0.8) for x in (-2.1, 2.1) for y in (-2.6, 2.6)]
    roof = [(x, y, 1.75) for x in (-2.2, 2.3) for y in (-2.7, 2.7)]
    roof += [(2.3, y, 2.05) for y in (-2.7, 2.7)] + [(-2.2, y, 3.0) for y in (-2.7, 2.7)]
    return [
        _hull(berm),
        _box((-2.1, -2.6, 0.0), (2.1, 2.6, 1.3)),
        # Firing slit: the wall behind it is set back 0.9 m, so it reads as a recess.
        _box((-2.1, -2.6, 1.3), (1.2, 2.6, 1.75)),
        _box((1.1, 1.9, 1.3), (2.1, 2.6, 1.75)),
        _box((1.1, -2.6, 1.3), (2.1, -1.9, 1.75)),
        _box((1.1, -0.25, 1.3), (2.1, 0.25, 1.75)),  # mullion splits the slit in two
        _hull(roof),
        _frustum(0.15, 0.15, 2.6, 3.25, 10, xy=(-1.5, 1.8)),  # periscope / vent
        _frustum(0.24, 0.24, 3.2, 3.35, 10, xy=(-1.5, 1.8)),  # vent cap
        _box((-2.8, -0.8, 0.0), (-2.1, 0.8, 1.8)),  # rear entrance block
    ]


def _build_monument() -> list[trimesh.Trimesh]:
    """Obelisk with a pyramidion on a stepped plinth and a die."""
    return [
        _box((-2.2, -2.2, 0.0), (2.2, 2.2, 0.4)),
        _box((-1.8, -1.8, 0.4), (1.8, 1.8, 0.8)),
        _box((-1.4, -1.4, 0.8), (1.4, 1.4, 1.2)),
        _box((-1.0, -1.0, 1.2), (1.0, 1.0, 2.8)),
        _box((-1.15, -1.15, 2.8), (1.15, 1.15, 3.0)),
        _square_frustum(0.75, 0.45, 3.0, 10.6),
        _square_frustum(0.45, 0.0, 10.6, 11.5),
    ]


def _build_water_tower() -> list[trimesh.Trimesh]:
    """Spherical water tank on four braced legs, with riser pipe, balcony and finial."""
    parts = _braced_legs(2.5, 1.35, 7.2, (0.17, 10), [0.3, 2.6, 5.0], 0.06, [2.6, 5.0])
    parts.append(_frustum(0.45, 0.45, 0.0, 6.8, 16))  # riser
    parts.append(_ellipsoid((0.0, 0.0, 8.7), (2.35, 2.35, 2.2), 28))  # tank
    parts.append(_frustum(2.75, 2.75, 8.55, 8.65, 32))  # balcony at the equator
    parts.append(_frustum(0.4, 0.0, 10.7, 11.6, 10))  # finial
    return parts


def _build_lighthouse() -> list[trimesh.Trimesh]:
    """Tapered round tower with a gallery, a lantern room, a conical roof and a vent ball."""
    return [
        _frustum(2.3, 2.3, 0.0, 0.6, 8, phase=np.pi / 8),  # octagonal plinth
        _frustum(1.8, 1.15, 0.6, 8.4, 32),
        _frustum(1.8, 1.8, 8.4, 8.6, 32),  # gallery deck
        _frustum(1.75, 1.75, 8.6, 9.15, 32),  # gallery parapet (solid, reads as a rail)
        _frustum(0.95, 0.95, 9.15, 10.35, 12),  # lantern room
        _frustum(1.2, 1.2, 10.2, 10.35, 16),  # lantern roof rim
        _frustum(1.2, 0.0, 10.35, 11.15, 16),  # lantern roof
        _ellipsoid((0.0, 0.0, 11.3), (0.25, 0.25, 0.25), 10),  # vent ball
        _box((1.25, -0.5, 0.6), (1.85, 0.5, 2.6)),  # door porch on the front
    ]


def _build_chimney() -> list[trimesh.Trimesh]:
    """Tall tapered factory chimney on a square base block next to a low boiler house."""
    parts = [
        _box((-2.0, -2.0, 0.0), (2.0, 2.0, 2.8)),
        _box((-2.2, -2.2, 2.8), (2.2, 2.2, 3.1)),
        _frustum(1.15, 0.72, 3.1, 11.45, 28),
        _frustum(0.95, 0.95, 11.3, 11.8, 28),  # corbelled crown
        _box((-3.5, -1.35, 0.0), (-2.0, 1.35, 2.0)),  # boiler house
        _hull([(x, y, 2.0) for x in (-3.6, -2.0) for y in (-1.45, 1.45)] + [(x, 0.0, 2.7) for x in (-3.6, -2.0)]),
    ]
    for z in (6.0, 9.0):
        r = 1.15 + (0.72 - 1.15) * (z - 3.1) / (11.45 - 3.1) + 0.07
        parts.append(_frustum(r, r, z, z + 0.22, 28))
    return parts


def _build_radar() -> list[trimesh.Trimesh]:
    """Radar: equipment shelter, pedestal and yoke, parabolic dish tilted up towards +x."""
    parts = [
        _box((-1.7, -1.4, 0.0), (1.7, 1.4, 2.4)),  # shelter
        _box((-1.8, -1.5, 2.4), (1.8, 1.5, 2.5)),
        _frustum(0.55, 0.45, 2.5, 3.6, 16),  # pedestal
        _frustum(0.85, 0.85, 3.6, 3.9, 20),  # bearing ring
        _box((-2.6, -0.5, 0.0), (-1.7, 0.5, 2.0)),  # generator box at the back
    ]
    for s in (-1, 1):  # yoke arms
        parts.append(_box((-0.25, s * 0.75 - 0.12, 3.9), (0.25, s * 0.75 + 0.12, 5.1)))
    dish_center = np.array([0.35, 0.0, 5.0])
    elevation = np.radians(30.0)
    # The dish is built facing +z; tilt it so its axis points to +x, 30 degrees above horizon.
    tilt = _translation(dish_center) @ _rotation(np.pi / 2 - elevation, (0, 1, 0))
    parts.append(_transformed(_dish(2.5, 0.7, 0.08, 32, 5), tilt))
    focal = 2.5**2 / (4 * 0.7)
    horn = _frustum(0.2, 0.12, focal - 0.35, focal + 0.1, 10)
    parts.append(_transformed(horn, tilt))
    for k in range(3):  # feed struts from the rim to the horn
        a = 2 * np.pi * k / 3 + np.pi / 2
        rim = (2.2 * math.cos(a), 2.2 * math.sin(a), 0.7 * (2.2 / 2.5) ** 2)
        parts.append(_transformed(_strut(rim, (0, 0, focal - 0.3), 0.06, 4), tilt))
    parts.append(_transformed(_box((-0.5, -0.5, -0.7), (0.5, 0.5, -0.08)), tilt))  # back box
    return parts


def _build_windmill() -> list[trimesh.Trimesh]:
    """Tower windmill: octagonal tapered body, stage, boat cap and four lattice sails in an X."""
    hub = np.array([2.1, 0.0, 7.65])
    parts = [
        _frustum(2.9, 2.9, 0.0, 0.5, 8, phase=np.pi / 8),
        _frustum(2.6, 1.55, 0.5, 7.0, 8, phase=np.pi / 8),
        _frustum(2.95, 2.95, 3.0, 3.15, 8, phase=np.pi / 8),  # stage
        _dome(1.8, 1.7, 1.3, 6.95, 20),  # cap
        _strut((0.9, 0, 7.65), (1.95, 0, 7.65), 0.22, 10),  # windshaft
        _strut((1.75, 0, 7.65), (2.2, 0, 7.65), 0.42, 12),  # hub
        _box((1.6, -0.6, 0.5), (2.45, 0.6, 2.6)),  # door porch on the front
        _strut((-1.4, 0.0, 7.3), (-3.85, 0.0, 0.9), 0.12, 6),  # tail pole
    ]
    front = np.array([0.05, 0.0, 0.0])  # sail frames sit just in front of the stocks
    for k in range(4):
        a = np.pi / 4 + k * np.pi / 2  # sails in an X so the lowest tip stays above ground
        d = np.array([0.0, math.cos(a), math.sin(a)])
        side = np.array([0.0, -math.sin(a), math.cos(a)])
        parts.append(_strut(hub, hub + 3.75 * d, 0.1, 6))  # stock
        # Sail frame: two rails and cross bars, offset to the trailing side of the stock.
        for off in (0.22, 0.9):
            parts.append(_strut(hub + 0.8 * d + off * side + front, hub + 3.6 * d + off * side + front, 0.05, 4))
        for t in np.linspace(0.8, 3.6, 6):
            parts.append(_strut(hub + t * d + front, hub + t * d + 0.9 * side + front, 0.05, 4))
        # Half the sail clothed, so the blade reads as a solid shape from far away.
        c = hub + 2.2 * d + 0.56 * side + np.array([0.08, 0, 0])
        pts = [
            c + sd * 1.35 * d + ss * 0.32 * side + sx * np.array([0.02, 0, 0])
            for sd in (-1, 1)
            for ss in (-1, 1)
            for sx in (-1, 1)
        ]
        parts.append(_hull(pts))
    return parts


def _build_hangar() -> list[trimesh.Trimesh]:
    """Quonset (Nissen) hut: half-cylinder shell on a slab, ribs, front doors, ridge ventilators."""
    slab_top, radius, x0, x1 = 0.25, 2.8, -2.45, 2.4

    def half_cylinder(r: float, xa: float, xb: float, sections: int) -> trimesh.Trimesh:
        cyl = _strut((xa, 0.0, slab_top), (xb, 0.0, slab_top), r, sections)
        v = cyl.vertices.copy()
        v[:, 2] = np.maximum(v[:, 2], slab_top)  # flatten the lower half onto the slab
        return trimesh.Trimesh(vertices=v, faces=cyl.faces, process=False)

    parts = [
        _box((-2.6, -2.95, 0.0), (2.6, 2.95, slab_top)),
        half_cylinder(radius, x0, x1, 32),
    ]
    for x in np.linspace(x0 + 0.1, x1 - 0.1, 5):
        parts.append(half_cylinder(radius + 0.1, x - 0.08, x + 0.08, 32))
    parts.append(_box((x1, -1.4, slab_top), (x1 + 0.15, 1.4, 2.3)))  # double doors
    parts.append(_box((x1, -1.55, 2.3), (x1 + 0.2, 1.55, 2.5)))  # door header
    parts.append(_box((x1, -0.05, slab_top), (x1 + 0.19, 0.05, 2.3)))  # door split
    parts.append(_box((x0 - 0.12, -0.5, slab_top), (x0, 0.5, 1.9)))  # back door
    top = radius + slab_top
    for x in (-1.5, 0.0, 1.5):  # ridge ventilators
        parts.append(_frustum(0.24, 0.24, top - 0.2, top + 0.4, 10, xy=(x, 0)))
        parts.append(_frustum(0.36, 0.36, top + 0.36, top + 0.46, 10, xy=(x, 0)))
        parts.append(_frustum(0.36, 0.0, top + 0.46, top + 0.62, 10, xy=(x, 0)))
    return parts


_BUILDERS: dict[str, Callable[[], list[trimesh.Trimesh]]] = {
    "tower": _build_tower,
    "tank": _build_tank,
    "silo": _build_silo,
    "mast": _build_mast,
    "bunker": _build_bunker,
    "monument": _build_monument,
    "water_tower": _build_water_tower,
    "lighthouse": _build_lighthouse,
    "chimney": _build_chimney,
    "radar": _build_radar,
    "windmill": _build_windmill,
    "hangar": _build_hangar,
}


def build_landmark_mesh(name: str) -> trimesh.Trimesh:
    """The landmark mesh of one class, in the landmark frame (z = 0 on the ground, +x front).

    Raises
    ------
    KeyError
        If ``name`` is not one of :data:`LANDMARK_CLASSES`.
    """
    if name not in _BUILDERS:
        raise KeyError(f"unknown landmark class {name!r}; expected one of {LANDMARK_CLASSES}")
    mesh = trimesh.util.concatenate(_BUILDERS[name]())
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    # Guarantee ground contact at exactly z = 0 even if a part dips a hair below it.
    mesh.apply_translation((0.0, 0.0, -float(mesh.bounds[0, 2])))
    return mesh


# ---------------------------------------------------------------------------------------------
# Texture coordinates and OBJ output
# ---------------------------------------------------------------------------------------------


def unmerged_triplanar_uv(mesh: trimesh.Trimesh, metres_per_repeat: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Un-merge a mesh (each face its own three vertices) and box-project UVs per face.

    Each face is projected onto the coordinate plane most facing it (the dominant axis of its
    normal), with the sign chosen so the texture is not mirrored seen from outside. UVs are in
    metres / ``metres_per_repeat``, so the texture keeps the same scale on every part and is
    never stretched by more than 1/cos(45 deg) on slopes.

    Returns
    -------
    vertices : (3F, 3) float array
    faces : (F, 3) int array, ``faces[i] == (3i, 3i+1, 3i+2)``
    uv : (3F, 2) float array, one texture coordinate per vertex
    """
    tri = np.asarray(mesh.triangles, dtype=float)  # (F, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    # Faces at 45 degrees between two axes (the windmill's sails) tie; numpy's SIMD paths (AVX-512 or not,
    # version to version) differ in the last bits, which broke the tie differently from machine to machine.
    # Rounded, the tie is exact and argmax takes the first axis everywhere.
    axis = np.argmax(np.round(np.abs(normal) / length, 9), axis=1)
    sign = np.where(normal[np.arange(len(tri)), axis] < 0, -1.0, 1.0)[:, None]
    x, y, z = tri[..., 0], tri[..., 1], tri[..., 2]
    u = np.where(axis[:, None] == 0, sign * y, np.where(axis[:, None] == 1, -sign * x, x))
    v = np.where(axis[:, None] == 2, sign * y, z)
    uv = np.stack([u, v], axis=-1) / float(metres_per_repeat)
    n = len(tri)
    return tri.reshape(-1, 3), np.arange(3 * n).reshape(n, 3), uv.reshape(-1, 2)


def _fmt_rows(prefix: str, rows: np.ndarray) -> list[str]:
    # "+ 0.0" turns -0.0 into 0.0 so the same geometry always prints the same digits.
    rows = np.round(rows, _OBJ_DECIMALS) + 0.0
    f = f"{{:.{_OBJ_DECIMALS}f}}"
    return [prefix + " " + " ".join(f.format(c) for c in row) for row in rows.tolist()]


def _obj_text(name: str, mesh: trimesh.Trimesh, metres_per_repeat: float) -> tuple[str, dict]:
    """OBJ text (positions shared, one ``vt`` per face corner) and the written mesh's stats.

    Writing shared positions with per-corner ``vt`` indices (``f v/vt``) is equivalent to an
    un-merged mesh for MuJoCo (it keeps ``mesh_facetexcoord`` per corner) but about 3x smaller,
    and lets MuJoCo's normal generation keep curved parts smooth and sharp edges sharp.
    """
    verts, faces, uv = unmerged_triplanar_uv(mesh, metres_per_repeat)
    scale = 10.0**_OBJ_DECIMALS
    vq = np.round(verts * scale).astype(np.int64)
    uq = np.round(uv * scale).astype(np.int64)
    pos, vidx = np.unique(vq, axis=0, return_inverse=True)
    tex, tidx = np.unique(uq, axis=0, return_inverse=True)
    fv = vidx.reshape(-1)[faces]
    ft = tidx.reshape(-1)[faces]
    # Rounding can collapse slivers; MuJoCo rejects faces with repeated vertices.
    keep = (fv[:, 0] != fv[:, 1]) & (fv[:, 1] != fv[:, 2]) & (fv[:, 0] != fv[:, 2])
    fv, ft = fv[keep] + 1, ft[keep] + 1
    lines = [f"# {name}: generated by {GENERATOR}; UV 1 repeat = {metres_per_repeat:g} m", f"o {name}"]
    lines += _fmt_rows("v", pos / scale)
    lines += _fmt_rows("vt", tex / scale)
    lines += [f"f {a}/{ta} {b}/{tb} {c}/{tc}" for (a, b, c), (ta, tb, tc) in zip(fv.tolist(), ft.tolist(), strict=True)]
    p = pos / scale
    stats = {
        "faces": len(fv),
        "bbox_min": [round(float(c), 4) for c in p.min(axis=0)],
        "bbox_max": [round(float(c), 4) for c in p.max(axis=0)],
        "height_m": round(float(p[:, 2].max()), 4),
        "footprint_radius_m": round(float(np.hypot(p[:, 0], p[:, 1]).max()), 4),
    }
    return "\n".join(lines) + "\n", stats


# ---------------------------------------------------------------------------------------------
# Procedural textures. Everything is periodic (tileable) so repeats show no seams. Detail sits
# mostly at 4-256 texel wavelengths: with 2 m per repeat a texel is ~4 mm, and a camera pixel
# at 10-40 m covers 6-25 texels, so finer detail would be averaged away by mipmapping.
# ---------------------------------------------------------------------------------------------


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(stream)])


def _upsample_axis0(grid: np.ndarray, size: int) -> np.ndarray:
    """Periodic Catmull-Rom interpolation of ``grid``'s rows to ``size`` rows (4 taps each)."""
    n = grid.shape[0]
    t = (np.arange(size) + 0.5) * n / size - 0.5
    i0 = np.floor(t).astype(int)
    f = (t - i0)[:, None]
    taps = (
        (-f + 2 * f**2 - f**3) / 2,
        (2 - 5 * f**2 + 3 * f**3) / 2,
        (f + 4 * f**2 - 3 * f**3) / 2,
        (-(f**2) + f**3) / 2,
    )
    return sum(tap * grid[(i0 - 1 + k) % n] for k, tap in enumerate(taps))


def _upsample(grid: np.ndarray, size: int) -> np.ndarray:
    """Periodic cubic upsampling of a (cy, cx) grid to (size, size), one axis at a time.

    Wrapping the interpolation taps makes the result tile exactly. Plain element-wise
    arithmetic (no BLAS) keeps the bytes identical across machines and thread counts.
    """
    return _upsample_axis0(_upsample_axis0(grid, size).T, size).T


def _normalise(a: np.ndarray) -> np.ndarray:
    a = a - a.mean()
    return a / (a.std() + 1e-12)


def _noise(rng: np.random.Generator, size: int, cells: int, cells_y: int | None = None) -> np.ndarray:
    """Tileable value noise, zero mean and unit std; ``cells`` must divide ``size``."""
    return _normalise(_upsample(rng.random((cells_y or cells, cells)), size))


def _fbm(
    rng: np.random.Generator,
    size: int,
    cells: int,
    octaves: int,
    gain: float = 0.55,
    cells_y: int | None = None,
) -> np.ndarray:
    """Tileable fractal noise: octaves of value noise doubling in frequency, unit std."""
    total = np.zeros((size, size))
    cy = cells_y or cells
    for k in range(octaves):
        # Above size/2 cells the octave is sub-texel detail that mipmapping averages away.
        cx_k, cy_k = min(cells << k, size // 2), min(cy << k, size // 2)
        total += gain**k * _noise(rng, size, cx_k, cy_k)
    return _normalise(total)


def _worley(rng: np.random.Generator, size: int, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Tileable cellular noise: distance to the nearest feature point (in cell units) and its id.

    One random feature point per cell; ``cells`` must divide ``size``. Pixels are handled as
    (cell row, pixel in cell, cell column, pixel in cell) blocks so each of the 9 neighbour
    cells is a broadcast, not a per-pixel gather.
    """
    if size % cells:
        raise ValueError(f"worley: {cells} cells do not divide {size} pixels")
    k = size // cells
    pts = rng.random((cells, cells, 2))
    local = (np.arange(k) + 0.5) / k
    ly, lx = local[None, :, None, None], local[None, None, None, :]
    cell = np.arange(cells)
    best = np.full((cells, k, cells, k), np.inf)
    best_id = np.zeros((cells, k, cells, k), dtype=np.int64)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            p = np.roll(pts, shift=(-dy, -dx), axis=(0, 1))  # p[i, j] = pts[i + dy, j + dx]
            fy = (dy + p[..., 1])[:, None, :, None]
            fx = (dx + p[..., 0])[:, None, :, None]
            d2 = (lx - fx) ** 2 + (ly - fy) ** 2
            ids = ((cell[:, None] + dy) % cells) * cells + (cell[None, :] + dx) % cells
            closer = d2 < best
            best = np.where(closer, d2, best)
            best_id = np.where(closer, ids[:, None, :, None], best_id)
    return np.sqrt(best).reshape(size, size), best_id.reshape(size, size)


def _coords(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel row (v) and column (u) index grids."""
    return np.meshgrid(np.arange(size), np.arange(size), indexing="ij")


def _lines(coord: np.ndarray, period: int, width: float) -> np.ndarray:
    """Soft periodic line mask (1 on the line) across ``coord``."""
    d = np.abs(((coord + period / 2) % period) - period / 2)
    return np.clip(width / 2 + 0.5 - d, 0.0, 1.0)


def _dots(size: int, period: int, radius: float, offset_rows: bool = False) -> np.ndarray:
    """Soft dots on a regular (optionally staggered) lattice: rivets, bolts, perforations."""
    v, u = _coords(size)
    shift = ((v // period) % 2) * (period / 2) if offset_rows else 0.0
    du = ((u + shift) % period) - period / 2
    dv = (v % period) - period / 2
    return np.clip(radius + 0.5 - np.hypot(du, dv), 0.0, 1.0)


def _bricks(size: int, width: int, height: int, mortar: float):
    """Running-bond courses: mortar mask (1 = joint), per-brick id and in-brick row position."""
    v, u = _coords(size)
    row = v // height
    shifted = u + (row % 2) * (width // 2)
    col = (shifted // width) % (size // width)
    joint = np.maximum(_lines(v, height, mortar), _lines(shifted, width, mortar))
    return joint, row * (size // width) + col, (v % height) / height


def _mix(a, b, t: np.ndarray) -> np.ndarray:
    """Blend colour (or image) a to b by t in [0, 1] per pixel."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return a + (b - a) * np.clip(t, 0.0, 1.0)[..., None]


def _shade(img: np.ndarray, factor: np.ndarray) -> np.ndarray:
    return img * factor[..., None]


def _finish(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Add a little additive fine noise and quantise to uint8.

    The patterns above are mostly multiplicative, which leaves dark areas (black camouflage,
    shadowed joints) nearly flat in absolute terms; an additive 4-16 texel noise floor gives
    every 7x7 pixel window something for stereo matching to lock on to.
    """
    img = img + 0.035 * _fbm(rng, img.shape[0], 32, 3)[..., None]
    # Soft shoulder and toe instead of a hard clip, so bright whites and deep blacks keep
    # their detail instead of saturating into flat patches.
    hi, lo, knee = 0.88, 0.06, 0.12
    img = np.where(img > hi, hi + knee * np.tanh((img - hi) / knee), img)
    img = np.where(img < lo, lo - lo * np.tanh((lo - img) / lo), img)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def _texture_tower(rng: np.random.Generator, s: int) -> np.ndarray:
    """Weathered dark-brown vertical planks with grain, knots, gaps and nails."""
    v, u = _coords(s)
    plank_w = 48  # ~19 cm
    plank = (u // plank_w) % (s // plank_w + 1)
    tone = rng.uniform(-0.18, 0.18, s // plank_w + 1)[plank]
    grain = _fbm(rng, s, 64, 3, cells_y=4)  # streaks along the plank (v)
    knots, _ = _worley(rng, s, 8)
    img = _mix((0.40, 0.26, 0.14), (0.55, 0.38, 0.22), 0.5 + 0.25 * grain)
    img = _shade(img, 1.0 + tone + 0.18 * _fbm(rng, s, 16, 4))
    img = _shade(img, 1.0 - 0.45 * np.clip(0.12 - knots, 0, 1) / 0.12)
    img = _shade(img, 1.0 - 0.7 * _lines(u, plank_w, 3))  # gaps
    img = _shade(img, 1.0 - 0.5 * _lines(v, 128, 4) * (_lines(u, plank_w, 40) < 0.5))  # battens
    nails = _dots(s, 24, 2.2) * (_lines(v, 128, 14) > 0) * (_lines(u + 12, plank_w, 30) > 0)
    return _mix(img, (0.12, 0.12, 0.12), nails)


def _texture_tank(rng: np.random.Generator, s: int) -> np.ndarray:
    """Olive / dark green / brown / black disruptive camouflage on armour panels with rivets."""
    camo = _fbm(rng, s, 4, 4, gain=0.5)
    colours = np.array([(0.16, 0.20, 0.10), (0.34, 0.37, 0.18), (0.40, 0.31, 0.18), (0.09, 0.09, 0.07)])
    second = _fbm(rng, s, 4, 4, gain=0.5)
    cls = np.where(camo > 0.35, 0, np.where(camo > -0.45, 1, 2))
    cls = np.where((second > 0.9) & (cls != 1), 3, cls)
    img = colours[cls]
    img = _shade(img, 1.0 + 0.16 * _fbm(rng, s, 16, 4) + 0.08 * _noise(rng, s, 128))
    v, u = _coords(s)
    panels = np.maximum(_lines(u, 128, 3), _lines(v + 40, 128, 3))
    img = _shade(img, 1.0 - 0.5 * panels)
    rivet = _dots(s, 16, 2.0) * (np.maximum(_lines(u + 8, 128, 6), _lines(v + 48, 128, 6)) > 0)
    img = _mix(img, img * 1.6, rivet)
    mud, _ = _worley(rng, s, 16)
    return _mix(img, (0.36, 0.30, 0.22), 0.7 * (mud < 0.18) * (_noise(rng, s, 8) > 0.3))


def _texture_silo(rng: np.random.Generator, s: int) -> np.ndarray:
    """Off-white galvanised corrugated steel with bolted seams, grime and vertical rust streaks."""
    v, u = _coords(s)
    img = np.ones((s, s, 3)) * np.array([0.76, 0.76, 0.74])
    img = _shade(img, 1.0 + 0.10 * _fbm(rng, s, 8, 5) + 0.07 * np.sin(2 * np.pi * u / 32))
    streak = _fbm(rng, s, 32, 3, cells_y=2) + 0.6 * _noise(rng, s, 4)
    rust = np.clip((streak - 0.6) / 0.9, 0.0, 1.0)
    img = _mix(img, (0.52, 0.27, 0.12), 0.85 * rust * (0.8 + 0.2 * _noise(rng, s, 64)))
    grime = np.clip(_fbm(rng, s, 4, 5) - 0.2, 0, None)
    img = _shade(img, 1.0 - 0.25 * grime)
    img = _shade(img, 1.0 - 0.45 * _lines(v, 128, 3))  # ring seams
    bolts = _dots(s, 16, 2.0) * (_lines(v + 8, 128, 8) > 0)
    return _mix(img, (0.35, 0.33, 0.30), bolts)


def _texture_mast(rng: np.random.Generator, s: int) -> np.ndarray:
    """International-orange and white aviation bands on weathered painted steel."""
    v, _u = _coords(s)
    band = np.clip(np.abs(((v + s / 4) % (s / 2)) - s / 4) - s / 8 + 1.0, 0.0, 1.0)
    img = _mix((0.76, 0.76, 0.73), (0.88, 0.31, 0.04), band)
    img = _shade(img, 1.0 + 0.12 * _fbm(rng, s, 8, 5) + 0.08 * _noise(rng, s, 64))
    chips, _ = _worley(rng, s, 32)
    img = _mix(img, (0.35, 0.22, 0.14), (chips < 0.16) * (_noise(rng, s, 8) > 0.9))
    img = _shade(img, 1.0 - 0.35 * _lines(v, 64, 3))  # bolted section joints
    return _shade(img, 1.0 - 0.3 * np.clip(_fbm(rng, s, 16, 2, cells_y=2) - 0.8, 0, None))


def _texture_bunker(rng: np.random.Generator, s: int) -> np.ndarray:
    """Cast concrete: formwork boards, exposed aggregate, pockmarks and water stains."""
    v, _u = _coords(s)
    board_h = 64  # ~25 cm formwork boards
    board = v // board_h
    tone = rng.uniform(-0.07, 0.07, s // board_h)[board]
    img = np.ones((s, s, 3)) * np.array([0.55, 0.55, 0.52])
    img = _shade(img, 1.0 + tone + 0.12 * _fbm(rng, s, 8, 5))
    stones, sid = _worley(rng, s, 64)
    stone_tone = rng.uniform(0.55, 1.35, 64 * 64)[sid]
    img = _mix(img, img * stone_tone[..., None], 0.85 * (stones < 0.33))
    pits, _ = _worley(rng, s, 32)
    img = _shade(img, 1.0 - 0.5 * (pits < 0.09))
    img = _shade(img, 1.0 - 0.35 * _lines(v, board_h, 2.5))
    stain = np.clip(_fbm(rng, s, 16, 3, cells_y=2), 0, None)
    return _shade(img, 1.0 - 0.12 * stain)


def _texture_monument(rng: np.random.Generator, s: int) -> np.ndarray:
    """Sandstone ashlar: large coursed blocks, bedding layers, speckle and weathering."""
    joint, bid, _ = _bricks(s, 256, 128, 5)
    tone = rng.uniform(-0.12, 0.12, bid.max() + 1)[bid]
    layers = _fbm(rng, s, 2, 5, cells_y=32)  # horizontal bedding planes
    img = _mix((0.72, 0.60, 0.40), (0.86, 0.75, 0.52), 0.5 + 0.3 * layers)
    img = _shade(img, 1.0 + tone + 0.12 * _fbm(rng, s, 16, 4))
    speck, _ = _worley(rng, s, 64)
    img = _shade(img, 1.0 - 0.3 * (speck < 0.15))
    img = _mix(img, (0.48, 0.43, 0.36), joint)
    return _shade(img, 1.0 - 0.2 * np.clip(_fbm(rng, s, 4, 4), 0, None))


def _texture_water_tower(rng: np.random.Generator, s: int) -> np.ndarray:
    """Sky-blue painted steel plates with weld seams, rivet rows, chipped paint and rust."""
    v, u = _coords(s)
    img = np.ones((s, s, 3)) * np.array([0.42, 0.66, 0.86])
    plate = (v // 128) * 4 + ((u + (v // 128 % 2) * 64) // 128) % 4
    tone = rng.uniform(-0.08, 0.08, 16)[plate]
    img = _shade(img, 1.0 + tone + 0.13 * _fbm(rng, s, 8, 5))
    seams = np.maximum(_lines(v, 128, 3), _lines(u + (v // 128 % 2) * 64, 128, 3))
    img = _shade(img, 1.0 - 0.5 * seams)
    rivets = _dots(s, 16, 2.0) * (_lines(v + 8, 128, 6) > 0)
    img = _mix(img, (0.85, 0.9, 0.95), rivets)
    chips, _ = _worley(rng, s, 32)
    chipped = (chips < 0.18) & (_fbm(rng, s, 8, 2) > 0.9)
    img = _mix(img, (0.45, 0.30, 0.20), chipped)
    run = np.clip(_fbm(rng, s, 32, 2, cells_y=2) - 0.8, 0, None)
    return _mix(img, (0.50, 0.32, 0.20), 0.6 * run)


def _texture_lighthouse(rng: np.random.Generator, s: int) -> np.ndarray:
    """Crimson and white bands (2 m with 4 m repeats) over rendered stone courses."""
    v, _u = _coords(s)
    band = np.clip(np.abs(((v + s / 4) % (s / 2)) - s / 4) - s / 8 + 1.0, 0.0, 1.0)
    img = _mix((0.84, 0.83, 0.79), (0.70, 0.06, 0.07), band)
    joint, bid, _ = _bricks(s, 64, 32, 3)  # ~50 x 25 cm stones
    tone = rng.uniform(-0.07, 0.07, bid.max() + 1)[bid]
    img = _shade(img, 1.0 + tone + 0.16 * _fbm(rng, s, 8, 5) - 0.3 * joint)
    salt, _ = _worley(rng, s, 32)
    img = _shade(img, 1.0 - 0.2 * (salt < 0.15))
    drip = np.clip(_fbm(rng, s, 32, 3, cells_y=2) - 0.7, 0, None)
    return _shade(img, 1.0 - 0.25 * drip)


def _texture_chimney(rng: np.random.Generator, s: int) -> np.ndarray:
    """Red-brown bricks in running bond with pale mortar and soot that darkens in patches."""
    joint, bid, _ = _bricks(s, 64, 16, 3)  # 25 x 6 cm bricks
    n = bid.max() + 1
    palette = np.array([(0.55, 0.20, 0.12), (0.45, 0.16, 0.10), (0.62, 0.28, 0.16), (0.35, 0.14, 0.09)])
    img = palette[rng.integers(0, len(palette), n)][bid]
    img = _shade(img, 1.0 + rng.uniform(-0.12, 0.12, n)[bid] + 0.1 * _fbm(rng, s, 32, 3))
    img = _mix(img, (0.68, 0.64, 0.58), joint)
    soot = np.clip(_fbm(rng, s, 4, 5) + 0.2, 0, None)
    return _shade(img, 1.0 - 0.3 * np.clip(soot, 0, 1.5) / 1.5)


def _texture_radar(rng: np.random.Generator, s: int) -> np.ndarray:
    """Slate-blue military panels with pale panel lines, perforation dots and stencil bars."""
    v, u = _coords(s)
    panel = (v // 128) * 4 + (u // 128)
    img = np.ones((s, s, 3)) * np.array([0.22, 0.29, 0.42])
    img = _shade(img, 1.0 + rng.uniform(-0.15, 0.15, 16)[panel] + 0.15 * _fbm(rng, s, 8, 5))
    perf = _dots(s, 12, 2.3, offset_rows=True)
    img = _shade(img, 1.0 - 0.45 * perf)
    lines = np.maximum(_lines(u, 128, 4), _lines(v, 128, 4))
    img = _mix(img, (0.78, 0.80, 0.82), 0.8 * lines)
    stencil = ((v % 128) > 20) & ((v % 128) < 30) & ((u % 256) > 30) & ((u % 256) < 110)
    img = _mix(img, (0.92, 0.78, 0.12), stencil)
    return _shade(img, 1.0 - 0.15 * np.clip(_fbm(rng, s, 4, 4), 0, None))


def _texture_windmill(rng: np.random.Generator, s: int) -> np.ndarray:
    """Green-painted wooden shingles: staggered courses, per-shingle tone, shadowed lower edges."""
    joint, bid, row_pos = _bricks(s, 64, 32, 2.5)
    n = bid.max() + 1
    img = _mix((0.14, 0.36, 0.20), (0.28, 0.55, 0.30), rng.random(n)[bid])
    img = _shade(img, 1.0 - 0.35 * row_pos**2 + 0.12 * _fbm(rng, s, 64, 2, cells_y=8))
    img = _shade(img, 1.0 - 0.5 * joint + 0.08 * _fbm(rng, s, 8, 4))
    lichen = np.clip(_fbm(rng, s, 4, 5) - 0.8, 0, 1)
    return _mix(img, (0.55, 0.60, 0.35), 0.5 * lichen)


def _texture_hangar(rng: np.random.Generator, s: int) -> np.ndarray:
    """Silver corrugated sheet metal: ribs, sheet laps, fasteners, rust patches and dirt."""
    v, u = _coords(s)
    ribs = np.sin(2 * np.pi * u / 32)
    img = np.ones((s, s, 3)) * np.array([0.62, 0.65, 0.68])
    img = _shade(img, 1.0 + 0.18 * ribs + 0.12 * _fbm(rng, s, 8, 5))
    laps = np.maximum(_lines(u, 256, 4), _lines(v, 256, 4))
    img = _shade(img, 1.0 - 0.4 * laps)
    fasteners = _dots(s, 32, 2.2) * (_lines(v + 16, 128, 8) > 0)
    img = _mix(img, (0.25, 0.25, 0.25), fasteners)
    rust = np.clip(_fbm(rng, s, 4, 5) - 0.9, 0, None) * (1.0 + 0.5 * _noise(rng, s, 64))
    img = _mix(img, (0.50, 0.30, 0.16), np.clip(rust, 0, 1))
    return _shade(img, 1.0 - 0.2 * np.clip(_fbm(rng, s, 16, 2, cells_y=2), 0, None))


_TEXTURES: dict[str, Callable[[np.random.Generator, int], np.ndarray]] = {
    "tower": _texture_tower,
    "tank": _texture_tank,
    "silo": _texture_silo,
    "mast": _texture_mast,
    "bunker": _texture_bunker,
    "monument": _texture_monument,
    "water_tower": _texture_water_tower,
    "lighthouse": _texture_lighthouse,
    "chimney": _texture_chimney,
    "radar": _texture_radar,
    "windmill": _texture_windmill,
    "hangar": _texture_hangar,
}


def landmark_texture(name: str, seed: int = 0, size: int = LANDMARK_TEXTURE_SIZE) -> np.ndarray:
    """The (size, size, 3) uint8 RGB texture of one landmark class; size a multiple of 256."""
    if name not in _TEXTURES:
        raise KeyError(f"unknown landmark class {name!r}; expected one of {LANDMARK_CLASSES}")
    rng = _rng(seed, LANDMARK_CLASSES.index(name))
    return _finish(_TEXTURES[name](rng, size), rng)


def ground_texture(seed: int = 0, size: int = GROUND_TEXTURE_SIZE) -> np.ndarray:
    """Tileable dirt / dry grass / green grass / gravel ground, (size, size, 3) uint8 RGB."""
    rng = _rng(seed, _GROUND_STREAM)
    s = size
    zone = _fbm(rng, s, 2, 4, gain=0.6)  # large patches of grass and dirt
    zone2 = _fbm(rng, s, 4, 3)
    dirt = _mix((0.42, 0.33, 0.23), (0.56, 0.46, 0.33), 0.5 + 0.3 * _fbm(rng, s, 16, 4))
    dry = _mix((0.48, 0.45, 0.26), (0.62, 0.58, 0.36), 0.5 + 0.3 * _fbm(rng, s, 32, 3))
    green = _mix((0.20, 0.30, 0.12), (0.34, 0.44, 0.18), 0.5 + 0.3 * _fbm(rng, s, 32, 3))
    blades = _fbm(rng, s, 256, 2, cells_y=64)  # short strokes of grass
    dry = _shade(dry, 1.0 + 0.15 * blades)
    green = _shade(green, 1.0 + 0.2 * blades)
    img = _mix(dirt, dry, (zone + 0.3) / 0.5)
    img = _mix(img, green, (zone2 - 0.2) / 0.5 * (zone > -0.3))
    img = _shade(img, 1.0 + 0.16 * _fbm(rng, s, 8, 6))
    gravel, gid = _worley(rng, s, 128)  # ~5 cm pebbles
    n = 128 * 128
    pebble = rng.uniform(0.35, 0.75, n)[gid]
    patch = np.clip(0.35 + 0.6 * _fbm(rng, s, 4, 3) - np.clip(zone2, 0, None), 0.0, 1.0)
    stones = (gravel < 0.36) * patch * (rng.random(n)[gid] < 0.8)
    img = _mix(img, np.stack([pebble, pebble * 0.97, pebble * 0.92], -1), stones)
    img = _shade(img, 1.0 - 0.35 * np.clip(0.45 - gravel, 0, 0.09) / 0.09 * (stones == 0) * patch)
    rocks, _ = _worley(rng, s, 16)  # rare larger stones
    img = _mix(img, (0.50, 0.49, 0.46), (rocks < 0.1) * (1.0 + 0.2 * _noise(rng, s, 256)))
    img = img + 0.03 * _fbm(rng, s, 64, 3)[..., None]  # grit, also in the darkest grass
    return _finish(img, rng)


def hazard_texture(seed: int = 0, size: int = HAZARD_TEXTURE_SIZE) -> np.ndarray:
    """Tileable yellow/black diagonal hazard stripes with grime and scratches, uint8 RGB."""
    rng = _rng(seed, _HAZARD_STREAM)
    s = size
    v, u = _coords(s)
    period = s // 4  # divides size, so diagonal stripes tile seamlessly
    phase = (u + v) % period
    stripe = np.clip(np.abs(phase - period / 2) - period / 4 + 1.0, 0.0, 1.0)
    img = _mix((0.08, 0.08, 0.07), (0.95, 0.78, 0.08), stripe)
    img = _shade(img, 1.0 + 0.18 * _fbm(rng, s, 8, 5))
    scratches = _fbm(rng, s, 128, 1, cells_y=4)
    img = _mix(img, (0.55, 0.52, 0.45), 0.5 * np.clip(scratches - 1.5, 0, 1))
    spots, _ = _worley(rng, s, 32)
    return _finish(_mix(img, (0.30, 0.25, 0.18), 0.7 * (spots < 0.15)), rng)


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def _png_bytes(rgb: np.ndarray) -> bytes:
    # Pillow writes no time chunk unless asked, so equal pixels give equal bytes.
    buf = io.BytesIO()
    Image.fromarray(rgb, mode="RGB").save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def generate_assets(out_dir: Path, seed: int = 0) -> dict[str, LandmarkAsset]:
    """Generate all meshes, textures and the manifest under ``out_dir``.

    Parameters
    ----------
    out_dir
        Asset root (``sim/assets`` for the committed files); ``landmarks/`` and ``textures/``
        are created inside it.
    seed
        Texture seed. Meshes do not depend on it.

    Returns
    -------
    dict
        Class name -> :class:`LandmarkAsset`, in :data:`LANDMARK_CLASSES` order.
    """
    out_dir = Path(out_dir)
    entries = []
    assets: dict[str, LandmarkAsset] = {}
    for index, name in enumerate(LANDMARK_CLASSES):
        mesh_rel, tex_rel = f"landmarks/{name}.obj", f"textures/{name}.png"
        mpr = UV_METRES_PER_REPEAT[name]
        text, stats = _obj_text(name, build_landmark_mesh(name), mpr)
        if stats["faces"] > MAX_FACES:
            raise RuntimeError(f"{name}: {stats['faces']} faces exceeds the budget of {MAX_FACES}")
        if stats["footprint_radius_m"] > MAX_FOOTPRINT_RADIUS_M:
            raise RuntimeError(
                f"{name}: footprint radius {stats['footprint_radius_m']} m exceeds {MAX_FOOTPRINT_RADIUS_M} m"
            )
        atomic_write_bytes(out_dir / mesh_rel, text.encode("ascii"))
        atomic_write_bytes(out_dir / tex_rel, _png_bytes(landmark_texture(name, seed)))
        entries.append(
            {
                "class": name,
                "index": index,
                "mesh": mesh_rel,
                "texture": tex_rel,
                "uv_metres_per_repeat": mpr,
                **stats,
            }
        )
        assets[name] = LandmarkAsset(
            name=name,
            index=index,
            mesh_path=out_dir / mesh_rel,
            texture_path=out_dir / tex_rel,
            height_m=stats["height_m"],
            footprint_radius_m=stats["footprint_radius_m"],
        )
    atomic_write_bytes(out_dir / "textures/ground.png", _png_bytes(ground_texture(seed)))
    atomic_write_bytes(out_dir / "textures/hazard.png", _png_bytes(hazard_texture(seed)))
    manifest = {
        "generator": GENERATOR,
        "seed": int(seed),
        "ground": {"texture": "textures/ground.png", "metres_per_repeat": GROUND_METRES_PER_REPEAT},
        "hazard": {"texture": "textures/hazard.png", "metres_per_repeat": HAZARD_METRES_PER_REPEAT},
        "landmarks": entries,
    }
    text = json.dumps(manifest, indent=2) + "\n"
    atomic_write_bytes(out_dir / MANIFEST_RELPATH, text.encode("utf-8"))
    clear_manifest_cache()
    return assets
