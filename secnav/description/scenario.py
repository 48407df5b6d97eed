"""Scenario files: schema as frozen dataclasses, YAML loading with precise errors.

Every error names the file, the field (as a path such as ``landmarks[3].position``) and what
was expected, so a user can fix a hand-edited scenario without reading this code.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from secnav.description.catalog import LANDMARK_CLASSES, scaled_footprint_radius_m
from secnav.description.faults import FaultSpec, FaultSpecError, check_fault_set, fault_from_items, parse_fault
from secnav.description.geometry import rectangle, regular_polygon
from secnav.description.messages import one_line, shown

Point = tuple[float, float]

HAZARD_KINDS = ("minefield", "fire", "contamination", "ambush", "crater", "flood")
OBSTACLE_SHAPES = ("box", "cylinder")

# Limits that keep a hostile file from exhausting memory or time before anything is built (docs/design.md,
# "Scenario file"): the terrain is a 1 m height grid over the bounds, every landmark and obstacle is a MuJoCo
# body, and the corridor check is (paths x blockers) shapely operations.
MAX_FILE_BYTES = 8 << 20
MAX_COORD_M = 100_000.0  # |x|, |y| of any point: MuJoCo renders in float32 (mm steps at 100 km)
MAX_SIDE_M = 2_000.0  # width and height of the bounds
MAX_ITEMS = 1_000  # landmarks, hazards, obstacles, safe paths: each list
MAX_POINTS = 10_000  # vertices of one path or polygon
MAX_SEED = 2**32 - 1  # the range every seed consumer (numpy, torch, OpenCV) accepts
MIN_RATE_HZ = 0.01  # camera rate: below it the capture interval is no longer a sane number of ticks
# Ids name MuJoCo objects (C strings: a NUL would truncate them) and Rerun entities ("/" would nest them).
ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
MAX_NAME_CHARS = 200


class ScenarioError(ValueError):
    """A scenario file is invalid. ``str(err)`` is one line: ``file: field: message``."""

    def __init__(self, file: str, field: str, message: str) -> None:
        # Any of the three may quote the hostile input itself: keep the message one printable line.
        self.file = one_line(str(file))
        self.field = one_line(str(field))
        self.message = one_line(str(message))
        super().__init__(f"{self.file}: {self.field}: {self.message}")


@dataclass(frozen=True)
class Circle:
    center: Point
    radius: float


@dataclass(frozen=True)
class Landmark:
    id: str
    cls: str  # `class` in YAML; also the detector's class name
    position: Point
    yaw: float = 0.0
    size: float | None = None  # height in metres; None keeps the asset's own height


@dataclass(frozen=True)
class Hazard:
    """A no-go zone; drawn on the ground, not collidable (the rover *could* drive in)."""

    id: str
    kind: str
    polygon: tuple[Point, ...] | None = None
    circle: Circle | None = None

    def outline(self, segments: int = 32) -> tuple[Point, ...]:
        """Polygon outline (a circle becomes a regular ``segments``-gon)."""
        if self.polygon is not None:
            return self.polygon
        assert self.circle is not None
        return regular_polygon(self.circle.center, self.circle.radius, segments)


@dataclass(frozen=True)
class Obstacle:
    """A colliding body. ``size`` is [length, width, height] for a box, [radius, height] for a cylinder."""

    id: str
    shape: str
    position: Point
    size: tuple[float, ...]
    yaw: float = 0.0

    @property
    def height(self) -> float:
        return self.size[-1]

    def outline(self, segments: int = 24) -> tuple[Point, ...]:
        if self.shape == "cylinder":
            return regular_polygon(self.position, self.size[0], segments)
        return rectangle(self.position, self.size[0], self.size[1], self.yaw)


@dataclass(frozen=True)
class SafePath:
    id: str
    path_class: int
    points: tuple[Point, ...]  # the reference polyline
    margin_m: float  # half-width of the corridor on each side of the reference
    segment_length_m: float  # arc length of one guidance segment (one convex hull each)

    @property
    def length_m(self) -> float:
        return sum(math.dist(a, b) for a, b in zip(self.points, self.points[1:], strict=False))

    @property
    def start_pose(self) -> tuple[float, float, float]:
        (x0, y0), (x1, y1) = self.points[0], self.points[1]
        return x0, y0, math.atan2(y1 - y0, x1 - x0)


@dataclass(frozen=True)
class RoverLimits:
    """The paper's motion-model limits."""

    v_max: float  # m/s
    a: float  # acceleration capability, m/s^2
    d: float  # deceleration capability, m/s^2
    m: float  # maneuverability: maximum heading rate, rad/s


@dataclass(frozen=True)
class Rover:
    start: tuple[float, float, float]  # x, y, heading (rad)
    limits: RoverLimits
    wheel_radius_m: float = 0.15
    track_m: float = 0.60  # distance between the wheel contact points
    mass_kg: float = 40.0
    encoder_ticks_per_rev: int = 4096


@dataclass(frozen=True)
class Camera:
    baseline_m: float = 0.30
    resolution: tuple[int, int] = (640, 480)  # width, height
    fovy_deg: float = 60.0
    rate_hz: float = 5.0
    mast_height_m: float = 1.5
    max_range_m: float = 60.0  # detection range: landmarks farther away are not used


@dataclass(frozen=True)
class Terrain:
    amplitude_m: float = 0.0  # peak height of the gentle hills; 0 = flat plane
    wavelength_m: float = 60.0  # dominant horizontal scale of the hills
    texture_repeat_m: float = 6.0  # ground texture tile size


@dataclass(frozen=True)
class Timing:
    physics_dt: float = 0.002
    control_dt: float = 0.1

    @property
    def substeps(self) -> int:
        return round(self.control_dt / self.physics_dt)


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
    landmarks: tuple[Landmark, ...]
    hazards: tuple[Hazard, ...]
    obstacles: tuple[Obstacle, ...]
    safe_paths: tuple[SafePath, ...]
    rover: Rover
    camera: Camera = field(default_factory=Camera)
    terrain: Terrain = field(default_factory=Terrain)
    timing: Timing = field(default_factory=Timing)
    # Provenance: the generator's parameters (secnav.battlefield validates them when regenerating).
    generator: tuple[tuple[str, Any], ...] = ()
    # Faults and attacks injected into every episode of the scene (docs/faults.md); `secnav run --fault` adds more.
    faults: tuple[FaultSpec, ...] = ()
    source: str = "<memory>"  # the file this came from, for messages

    def path(self, path_id: str) -> SafePath:
        for p in self.safe_paths:
            if p.id == path_id:
                return p
        known = ", ".join(p.id for p in self.safe_paths)
        raise ScenarioError(self.source, "safe_paths", f"no path with id {path_id!r}; known: {known}")

    def landmark(self, landmark_id: str) -> Landmark:
        for lm in self.landmarks:
            if lm.id == landmark_id:
                return lm
        raise KeyError(landmark_id)

    @property
    def capture_every(self) -> int:
        """Control ticks between two stereo captures."""
        return round(1.0 / (self.camera.rate_hz * self.timing.control_dt))


# ----------------------------------------------------------------------------------------------
# Loading


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML silently keeps the last of duplicate keys; a scenario must not."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:  # a list or mapping used as a key (``? [a, b]``): PyYAML would raise a TypeError
            raise yaml.constructor.ConstructorError(
                None, None, f"a key must be a plain value, got {type(key).__name__}", key_node.start_mark
            ) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


class _Reader:
    """Typed access to a parsed YAML tree that raises ScenarioError with the field path."""

    def __init__(self, file: str) -> None:
        self.file = file

    def fail(self, path: str, message: str) -> ScenarioError:
        return ScenarioError(self.file, path or "<top level>", message)

    def mapping(self, value: Any, path: str, required: Sequence[str], optional: Sequence[str] = ()) -> Mapping:
        if not isinstance(value, Mapping):
            raise self.fail(path, f"expected a mapping, got {_kind(value)}")
        allowed = set(required) | set(optional)
        for key in value:
            if key not in allowed:
                name = key if isinstance(key, str) and len(key) <= 60 else shown(key)
                raise self.fail(_join(path, name), f"unknown key; allowed keys: {', '.join(sorted(allowed))}")
        for key in required:
            if key not in value:
                raise self.fail(_join(path, key), "missing required key")
        return value

    def number(
        self, value: Any, path: str, lo: float = -math.inf, hi: float = math.inf, *, open_lo: bool = False
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(path, f"expected a number, got {_kind(value)}")
        try:
            v = float(value)
        except OverflowError as err:  # an integer with hundreds of digits
            raise self.fail(path, f"expected a finite number in [{lo}, {hi}], got an integer too large") from err
        if not math.isfinite(v):
            raise self.fail(path, f"expected a finite number in [{lo}, {hi}], got {v}")
        if v < lo or v > hi or (open_lo and v == lo):
            lo_txt = f"({lo}" if open_lo else f"[{lo}"
            raise self.fail(path, f"{v} is outside the allowed range {lo_txt}, {hi}]")
        return v

    def integer(self, value: Any, path: str, lo: int | None = None, hi: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, f"expected an integer, got {_kind(value)}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.fail(path, f"{shown(value)} is outside the allowed range [{lo}, {hi}]")
        return value

    def string(self, value: Any, path: str, choices: Sequence[str] | None = None) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(path, f"expected a non-empty string, got {_kind(value)}")
        if choices is not None and value not in choices:
            raise self.fail(path, f"{shown(value)} is not one of: {', '.join(choices)}")
        return value

    def ident(self, value: Any, path: str) -> str:
        text = self.string(value, path)
        if not ID_PATTERN.fullmatch(text):
            raise self.fail(
                path, f"{shown(text)}: expected 1-64 letters, digits, '_', '.' or '-', starting with a letter or digit"
            )
        return text

    def name(self, value: Any, path: str) -> str:
        text = self.string(value, path)
        if len(text) > MAX_NAME_CHARS or not text.isprintable():
            raise self.fail(path, f"{shown(text)}: expected at most {MAX_NAME_CHARS} printable characters")
        return text

    def seq(self, value: Any, path: str, min_len: int = 0, length: int | None = None, max_len: int = MAX_ITEMS) -> list:
        if not isinstance(value, list):
            raise self.fail(path, f"expected a list, got {_kind(value)}")
        if len(value) > max_len:
            raise self.fail(path, f"expected at most {max_len} items, got {len(value)}")
        if length is not None and len(value) != length:
            raise self.fail(path, f"expected a list of {length} items, got {len(value)}")
        if len(value) < min_len:
            raise self.fail(path, f"expected at least {min_len} items, got {len(value)}")
        return value

    def vector(
        self, value: Any, path: str, length: int, lo: float = -math.inf, hi: float = math.inf
    ) -> tuple[float, ...]:
        items = self.seq(value, path, length=length)
        return tuple(self.number(v, f"{path}[{i}]", lo, hi) for i, v in enumerate(items))


def _kind(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    return f"{type(value).__name__} {shown(value)}" if not isinstance(value, Mapping | list) else type(value).__name__


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file; raises :class:`ScenarioError` on any problem."""
    file = str(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)  # bounded: /dev/zero or a huge file must not fill memory
    except (OSError, ValueError) as err:  # ValueError: a NUL in the path
        raise ScenarioError(file, "<file>", f"cannot read: {getattr(err, 'strerror', None) or err}") from err
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(file, "<file>", f"larger than the {MAX_FILE_BYTES >> 20} MiB a scenario may have")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioError(file, "<file>", f"not UTF-8 text (byte {err.start}: {err.reason})") from err
    return scenario_from_dict(_parse_yaml(text, file), file)


def _parse_yaml(text: str, file: str) -> Any:
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<yaml>"
        problem = getattr(err, "problem", None) or str(err)
        raise ScenarioError(file, where, f"YAML syntax error: {problem}") from err
    except RecursionError as err:
        raise ScenarioError(file, "<yaml>", "YAML nested too deeply") from err
    except (ValueError, TypeError, OverflowError) as err:  # a tagged value PyYAML cannot build (!!int x, bad date)
        raise ScenarioError(file, "<yaml>", f"YAML value cannot be read: {err}") from err


def scenario_from_dict(tree: Any, file: str = "<memory>") -> Scenario:
    """Validate a parsed YAML tree (see :func:`load_scenario`)."""
    r = _Reader(file)
    top = r.mapping(
        tree,
        "",
        required=("name", "seed", "bounds", "landmarks", "safe_paths", "rover"),
        optional=("hazards", "obstacles", "camera", "terrain", "timing", "generator", "faults"),
    )
    name = r.name(top["name"], "name")
    seed = r.integer(top["seed"], "seed", lo=0, hi=MAX_SEED)
    bounds = r.vector(top["bounds"], "bounds", 4, -MAX_COORD_M, MAX_COORD_M)
    if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
        raise r.fail(
            "bounds", f"expected [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax, got {list(bounds)}"
        )
    if max(bounds[2] - bounds[0], bounds[3] - bounds[1]) > MAX_SIDE_M:
        raise r.fail("bounds", f"each side must be at most {MAX_SIDE_M:g} m, got {list(bounds)}")

    def point(value: Any, path: str) -> Point:
        p = r.vector(value, path, 2)
        if not (bounds[0] <= p[0] <= bounds[2] and bounds[1] <= p[1] <= bounds[3]):
            raise r.fail(path, f"point {list(p)} is outside bounds {list(bounds)}")
        return (p[0], p[1])

    landmarks = tuple(
        _landmark(r, item, f"landmarks[{i}]", point)
        for i, item in enumerate(r.seq(top["landmarks"], "landmarks", min_len=3))
    )
    hazards = tuple(
        _hazard(r, item, f"hazards[{i}]", point)
        for i, item in enumerate(r.seq(top.get("hazards", []) or [], "hazards"))
    )
    obstacles = tuple(
        _obstacle(r, item, f"obstacles[{i}]", point)
        for i, item in enumerate(r.seq(top.get("obstacles", []) or [], "obstacles"))
    )
    safe_paths = tuple(
        _safe_path(r, item, f"safe_paths[{i}]", point)
        for i, item in enumerate(r.seq(top["safe_paths"], "safe_paths", min_len=1))
    )
    timing = _timing(r, top.get("timing", {}), "timing")
    rover = _rover(r, top["rover"], "rover", point)
    camera = _camera(r, top.get("camera", {}), "camera", timing)
    terrain = _terrain(r, top.get("terrain", {}), "terrain")
    generator = top.get("generator", {}) or {}
    if not isinstance(generator, Mapping):
        raise r.fail("generator", f"expected a mapping, got {_kind(generator)}")

    scenario = Scenario(
        name=name,
        seed=seed,
        bounds=bounds,  # type: ignore[arg-type]
        landmarks=landmarks,
        hazards=hazards,
        obstacles=obstacles,
        safe_paths=safe_paths,
        rover=rover,
        camera=camera,
        terrain=terrain,
        timing=timing,
        generator=tuple(sorted((str(k), v) for k, v in generator.items())),
        faults=_faults(r, top.get("faults", []) or [], "faults", {lm.id for lm in landmarks}),
        source=file,
    )
    _check_ids(r, scenario)
    _check_geometry(r, scenario)
    return scenario


def _landmark(r: _Reader, item: Any, path: str, point) -> Landmark:
    m = r.mapping(item, path, required=("id", "class", "position"), optional=("yaw", "size"))
    size = m.get("size")
    return Landmark(
        id=r.ident(m["id"], f"{path}.id"),
        cls=r.string(m["class"], f"{path}.class", LANDMARK_CLASSES),
        position=point(m["position"], f"{path}.position"),
        yaw=r.number(m.get("yaw", 0.0), f"{path}.yaw", -2 * math.pi, 2 * math.pi),
        size=None if size is None else r.number(size, f"{path}.size", 1.0, 30.0),
    )


def _hazard(r: _Reader, item: Any, path: str, point) -> Hazard:
    m = r.mapping(item, path, required=("id", "kind"), optional=("polygon", "circle"))
    hid = r.ident(m["id"], f"{path}.id")
    kind = r.string(m["kind"], f"{path}.kind", HAZARD_KINDS)
    if ("polygon" in m) == ("circle" in m):
        raise r.fail(path, "expected exactly one of 'polygon' or 'circle'")
    if "polygon" in m:
        verts = r.seq(m["polygon"], f"{path}.polygon", min_len=3, max_len=MAX_POINTS)
        poly = tuple(point(v, f"{path}.polygon[{i}]") for i, v in enumerate(verts))
        _check_simple_polygon(r, poly, f"{path}.polygon")
        return Hazard(hid, kind, polygon=poly)
    c = r.mapping(m["circle"], f"{path}.circle", required=("center", "radius"))
    circle = Circle(
        point(c["center"], f"{path}.circle.center"),
        r.number(c["radius"], f"{path}.circle.radius", 0.0, 100.0, open_lo=True),
    )
    return Hazard(hid, kind, circle=circle)


def _check_simple_polygon(r: _Reader, poly: Sequence[Point], path: str) -> None:
    from shapely.geometry import Polygon

    for i, (a, b) in enumerate(zip(poly, [*poly[1:], poly[0]], strict=False)):
        if a == b:
            raise r.fail(f"{path}[{i}]", "repeated vertex")
    shape = Polygon(poly)
    if not shape.exterior.is_simple:
        raise r.fail(path, "polygon self-intersects (its edges cross)")
    if shape.area <= 1e-9:
        raise r.fail(path, "polygon has zero area")


def _obstacle(r: _Reader, item: Any, path: str, point) -> Obstacle:
    m = r.mapping(item, path, required=("id", "shape", "position", "size"), optional=("yaw",))
    shape = r.string(m["shape"], f"{path}.shape", OBSTACLE_SHAPES)
    n = 3 if shape == "box" else 2
    what = "[length, width, height]" if shape == "box" else "[radius, height]"
    raw = m["size"]
    if not isinstance(raw, list) or len(raw) != n:
        raise r.fail(f"{path}.size", f"a {shape} needs size {what}, got {raw!r}")
    size = tuple(r.number(v, f"{path}.size[{i}]", 0.0, 50.0, open_lo=True) for i, v in enumerate(raw))
    return Obstacle(
        id=r.ident(m["id"], f"{path}.id"),
        shape=shape,
        position=point(m["position"], f"{path}.position"),
        size=size,
        yaw=r.number(m.get("yaw", 0.0), f"{path}.yaw", -2 * math.pi, 2 * math.pi),
    )


def _safe_path(r: _Reader, item: Any, path: str, point) -> SafePath:
    m = r.mapping(item, path, required=("id", "path_class", "points", "margin_m", "segment_length_m"))
    raw = r.seq(m["points"], f"{path}.points", min_len=2, max_len=MAX_POINTS)
    pts = tuple(point(v, f"{path}.points[{i}]") for i, v in enumerate(raw))
    for i in range(1, len(pts)):
        if math.dist(pts[i - 1], pts[i]) < 1e-6:
            raise r.fail(f"{path}.points[{i}]", "repeats the previous point")
    sp = SafePath(
        id=r.ident(m["id"], f"{path}.id"),
        path_class=r.integer(m["path_class"], f"{path}.path_class", lo=1, hi=99),
        points=pts,
        margin_m=r.number(m["margin_m"], f"{path}.margin_m", 0.5, 50.0),
        segment_length_m=r.number(m["segment_length_m"], f"{path}.segment_length_m", 1.0, 500.0),
    )
    from shapely.geometry import LineString

    if not LineString(pts).is_simple:
        raise r.fail(f"{path}.points", "reference polyline crosses itself")
    return sp


def _rover(r: _Reader, item: Any, path: str, point) -> Rover:
    m = r.mapping(
        item,
        path,
        required=("start", "limits"),
        optional=("wheel_radius_m", "track_m", "mass_kg", "encoder_ticks_per_rev"),
    )
    start = r.vector(m["start"], f"{path}.start", 3)
    point(list(start[:2]), f"{path}.start")
    lim = r.mapping(m["limits"], f"{path}.limits", required=("v_max", "a", "d", "m"))
    limits = RoverLimits(
        v_max=r.number(lim["v_max"], f"{path}.limits.v_max", 0.0, 20.0, open_lo=True),
        a=r.number(lim["a"], f"{path}.limits.a", 0.0, 20.0, open_lo=True),
        d=r.number(lim["d"], f"{path}.limits.d", 0.0, 20.0, open_lo=True),
        m=r.number(lim["m"], f"{path}.limits.m", 0.0, 2 * math.pi, open_lo=True),
    )
    d = Rover(start=(start[0], start[1], start[2]), limits=limits)  # holds the optional fields' defaults
    return replace(
        d,
        wheel_radius_m=r.number(m.get("wheel_radius_m", d.wheel_radius_m), f"{path}.wheel_radius_m", 0.05, 1.0),
        track_m=r.number(m.get("track_m", d.track_m), f"{path}.track_m", 0.2, 3.0),
        mass_kg=r.number(m.get("mass_kg", d.mass_kg), f"{path}.mass_kg", 1.0, 5000.0),
        encoder_ticks_per_rev=r.integer(
            m.get("encoder_ticks_per_rev", d.encoder_ticks_per_rev), f"{path}.encoder_ticks_per_rev", 16, 1 << 20
        ),
    )


def _camera(r: _Reader, item: Any, path: str, timing: Timing) -> Camera:
    d = Camera()
    m = r.mapping(
        item or {},
        path,
        required=(),
        optional=("baseline_m", "resolution", "fovy_deg", "rate_hz", "mast_height_m", "max_range_m"),
    )
    res = m.get("resolution", list(d.resolution))
    items = r.seq(res, f"{path}.resolution", length=2)
    w = r.integer(items[0], f"{path}.resolution[0]", 16, 4096)
    h = r.integer(items[1], f"{path}.resolution[1]", 16, 4096)
    rate = r.number(m.get("rate_hz", d.rate_hz), f"{path}.rate_hz", MIN_RATE_HZ, 1.0 / timing.control_dt)
    every = 1.0 / (rate * timing.control_dt)
    if abs(every - round(every)) > 1e-6:
        raise r.fail(f"{path}.rate_hz", f"{rate} Hz does not divide the control rate {1 / timing.control_dt:g} Hz")
    return Camera(
        baseline_m=r.number(m.get("baseline_m", d.baseline_m), f"{path}.baseline_m", 0.02, 2.0),
        resolution=(w, h),
        fovy_deg=r.number(m.get("fovy_deg", d.fovy_deg), f"{path}.fovy_deg", 10.0, 150.0),
        rate_hz=rate,
        mast_height_m=r.number(m.get("mast_height_m", d.mast_height_m), f"{path}.mast_height_m", 0.3, 5.0),
        max_range_m=r.number(m.get("max_range_m", d.max_range_m), f"{path}.max_range_m", 1.0, 500.0),
    )


def _terrain(r: _Reader, item: Any, path: str) -> Terrain:
    d = Terrain()
    m = r.mapping(item or {}, path, required=(), optional=("amplitude_m", "wavelength_m", "texture_repeat_m"))
    return Terrain(
        amplitude_m=r.number(m.get("amplitude_m", d.amplitude_m), f"{path}.amplitude_m", 0.0, 5.0),
        wavelength_m=r.number(m.get("wavelength_m", d.wavelength_m), f"{path}.wavelength_m", 5.0, 1000.0),
        texture_repeat_m=r.number(
            m.get("texture_repeat_m", d.texture_repeat_m), f"{path}.texture_repeat_m", 0.5, 100.0
        ),
    )


def _timing(r: _Reader, item: Any, path: str) -> Timing:
    d = Timing()
    m = r.mapping(item or {}, path, required=(), optional=("physics_dt", "control_dt"))
    physics_dt = r.number(m.get("physics_dt", d.physics_dt), f"{path}.physics_dt", 1e-4, 0.01)
    control_dt = r.number(m.get("control_dt", d.control_dt), f"{path}.control_dt", physics_dt, 1.0)
    n = control_dt / physics_dt
    if abs(n - round(n)) > 1e-6:
        raise r.fail(f"{path}.control_dt", f"{control_dt} s is not a whole number of physics steps of {physics_dt} s")
    return Timing(physics_dt=physics_dt, control_dt=control_dt)


def _faults(r: _Reader, value: Any, path: str, landmark_ids: set[str]) -> tuple[FaultSpec, ...]:
    """The ``faults:`` list: each item the ``--fault`` string or a mapping of the same keys (docs/faults.md)."""
    out = []
    for i, item in enumerate(r.seq(value, path)):
        where = f"{path}[{i}]"
        try:
            if isinstance(item, str):
                spec = parse_fault(item)
            elif isinstance(item, Mapping):
                # YAML reads a bare `false:` key as the boolean; the fault is named "false".
                items = {("false" if k is False else str(k)): v for k, v in item.items()}
                spec = fault_from_items(items)
            else:
                raise r.fail(where, f"expected NAME=VALUE[,key=value...] or a mapping, got {_kind(item)}")
        except FaultSpecError as err:
            raise r.fail(f"{where}.{err.field}", err.message) from None
        if spec.landmark is not None and spec.landmark not in landmark_ids:
            raise r.fail(f"{where}.landmark", f"no landmark with id {spec.landmark!r}")
        out.append(spec)
    try:
        check_fault_set(out)
    except FaultSpecError as err:
        raise r.fail(path, err.message) from None
    return tuple(out)


def _check_ids(r: _Reader, s: Scenario) -> None:
    seen: dict[str, str] = {}
    for kind, items in (
        ("landmarks", s.landmarks),
        ("hazards", s.hazards),
        ("obstacles", s.obstacles),
        ("safe_paths", s.safe_paths),
    ):
        for i, item in enumerate(items):
            where = f"{kind}[{i}].id"
            if item.id in seen:
                raise r.fail(where, f"duplicate id {item.id!r} (already used by {seen[item.id]})")
            seen[item.id] = where


def landmark_footprint_radius(lm: Landmark) -> float:
    """Radius of the landmark's footprint in metres, from the landmark catalogue, scaled by ``size``."""
    return scaled_footprint_radius_m(lm.cls, lm.size)


def _check_geometry(r: _Reader, s: Scenario) -> None:
    """Safe corridors must stay clear of hazards, obstacles and landmark footprints."""
    from shapely.geometry import LineString, Polygon
    from shapely.geometry import Point as SPoint

    blockers: list[tuple[str, Any]] = [(f"hazard {h.id!r}", Polygon(h.outline())) for h in s.hazards]
    blockers += [(f"obstacle {o.id!r}", Polygon(o.outline())) for o in s.obstacles]
    blockers += [
        (f"landmark {lm.id!r}", SPoint(lm.position).buffer(landmark_footprint_radius(lm))) for lm in s.landmarks
    ]
    for i, sp in enumerate(s.safe_paths):
        corridor = LineString(sp.points).buffer(sp.margin_m)
        for what, shape in blockers:
            if corridor.intersects(shape):
                gap = LineString(sp.points).distance(shape)
                raise r.fail(
                    f"safe_paths[{i}].points",
                    f"safe path {sp.id!r} (margin {sp.margin_m} m) crosses {what}: "
                    f"it comes {gap:.2f} m from the reference",
                )
