"""Rendered, auto-labelled YOLO dataset of the scenario's landmarks (``secnav dataset``).

``python -m secnav.datagen --scenario sim/scenes/battlefield.yaml --images 1000 --out out/dataset``
renders left-camera views of the battlefield from the rover's mast and labels every landmark from
MuJoCo's segmentation render, occlusion included. The output is the standard Ultralytics layout::

    out/images/{train,val,test}/<split>_<index>.jpg   JPEG, quality 92 (Ultralytics reads .jpg)
    out/labels/{train,val,test}/<split>_<index>.txt   one ``cls cx cy w h`` line per box, normalised,
                                                      6 decimals; an empty file for no box
    out/data.yaml     path (absolute), train/val/test (relative to path), nc, names (class order)
    out/manifest.json seed, scenario, resolution, counts per split and class, skipped boxes by
                      reason, thresholds, randomisation ranges, generator version, timing
    out/poses.csv     per image: rover pose, camera position, lighting and image effects
    out/boxes.csv     per candidate box: landmark id, pixel box, visible / silhouette pixels,
                      range, and ``kept`` or the reason it was skipped

How the labels are made
-----------------------
For each image the scene is updated once and rendered twice with the same ``mjvScene``: RGB, then
segmentation (per-pixel geom id). A landmark's *visible* pixels give its tight box
(``x_min .. x_max + 1`` by ``y_min .. y_max + 1`` in pixel-edge coordinates). Its *unoccluded*
silhouette comes from extra segmentation passes in which only landmark geoms are drawn (they are
moved to a spare geom group for the pass): landmarks whose projected extents do not overlap share
one pass, so a typical image needs one or two passes of a few milliseconds. A candidate is skipped
as

- ``too_far``: the landmark is farther than the label range (default 1.5 x the camera's detection range);
- ``too_small``: the visible box is under ``8 px`` on its shorter side or ``60 px`` in area at
  640x480 (both scaled with the image size: linearly and quadratically);
- ``occluded``: visible pixels / unoccluded silhouette pixels < 0.35 (terrain, obstacles and other
  landmarks all occlude; the image border does not count, as the silhouette is clipped too);
- ``truncated``: less than 25 % of the width or of the height of the landmark's projected extent
  (its mesh's convex hull projected with ``K`` and the camera pose, near-plane clipped) lies inside
  the image: a sliver at the border (a big landmark cut on two sides by a close view is kept);
- ``hidden``: not a box at all, counted for information: a landmark whose projected extent is in
  the image and large enough but that has no visible pixel.

Poses and appearance
--------------------
Image ``i`` of split ``s`` draws everything (pose, lighting, effects) from its own generator,
``default_rng(SeedSequence(seed).spawn(4)[s].spawn(n_s)[i])``; child 3 seeds the noise bank. Poses
(:class:`PoseSampler`): 60 % near a safe path (arc length uniform, lateral offset up to 1.25 margins,
heading along the path +-40 deg), 20 % anywhere in bounds looking at a random landmark within the
camera's range (+-hfov/2), 20 % at a class-balanced landmark from a log-uniform range of 3-60 m
(+-hfov/2), always at mast height, with the rover pitched +-3 deg and rolled +-2 deg as on uneven
ground; poses within a rover clearance of a landmark footprint or an obstacle are redrawn.
Lighting and appearance (:data:`LIGHTING_BANDS`, :data:`SHARED_RANGES`): sun azimuth, elevation, colour temperature and
intensity, headlight ambient and diffuse, sky gradient colours (re-uploaded skybox texture), ground
tint, optional haze (fog), then image noise, blur and a JPEG round trip.

The ``train`` and ``val`` splits share one lighting distribution (``val`` has its own poses). The
held-out ``test`` split has its own poses and *edge lighting*: sun elevation, colour temperature,
sun intensity, ambient and headlight are all drawn from bands disjoint from the train ones (low
dusk sun or near-zenith sun, warm or cold light, dim or glaring), see :data:`LIGHTING_BANDS`.

Speed: one ``mujoco.Renderer`` on the left camera serves every image and pass; landmarks whose
projected hull misses the image are left out of the scene (frustum culling; MuJoCo draws every
geom); the world is recompiled with a 64 px gradient skybox so that re-colouring it costs little;
image effects, JPEG encoding and file writes run on a worker thread while the next view renders.
"""

from __future__ import annotations

import argparse
import colorsys
import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from secnav.cli.common import parse_resolution
from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.scenario import Scenario, landmark_footprint_radius, load_scenario
from secnav.files import atomic_write_bytes, atomic_write_text
from secnav.world import rover as rover_parts  # also sets MUJOCO_GL before mujoco is imported

# isort: off
import mujoco  # after secnav.world, which sets MUJOCO_GL before mujoco reads it
# isort: on

GENERATOR = "secnav.datagen"
GENERATOR_VERSION = "1.0"
SPLITS: tuple[str, ...] = ("train", "val", "test")
DEFAULT_SPLIT = (0.8, 0.1, 0.1)
DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "battlefield.yaml"
JPEG_QUALITY = 92
IMAGE_SUFFIX = ".jpg"

# Box filters at the reference resolution 640x480; scaled with sqrt(W * H / (640 * 480)).
REFERENCE_PIXELS = 640 * 480
MIN_BOX_SIDE_PX = 8.0
MIN_BOX_AREA_PX = 60.0
MIN_VISIBLE_FRACTION = 0.35
MIN_IN_FRAME_FRACTION = 0.25
SKIP_REASONS: tuple[str, ...] = ("too_small", "occluded", "truncated", "hidden", "too_far")
LABEL_RANGE_FACTOR = 1.5  # default label range: this times the camera's detection range (max_range_m)

# Poses
POSE_MODES: tuple[str, ...] = ("path", "free", "landmark")
POSE_MIX = (0.6, 0.2, 0.2)
PATH_HEADING_JITTER_DEG = 40.0
PATH_LATERAL_MARGINS = 1.25  # lateral offset from the reference, in corridor half-widths
LANDMARK_RANGE_M = (3.0, 60.0)
ROVER_CLEARANCE_M = 0.8  # the rover's footprint radius (0.6 m) plus a little
MAX_PITCH_DEG = 3.0
MAX_ROLL_DEG = 2.0
BOUNDS_INSET_M = 1.0

Band = tuple[tuple[float, float], ...]  # a union of closed intervals

LIGHTING_BANDS: dict[str, dict[str, Band]] = {
    # Drawn uniformly over the union of the intervals. Train (and val) and test are disjoint in
    # every parameter listed here.
    "train": {
        "sun_elevation_deg": ((25.0, 75.0),),
        "sun_temperature_k": ((4500.0, 7500.0),),
        "sun_intensity": ((0.55, 0.9),),
        "ambient": ((0.25, 0.4),),
        "headlight": ((0.2, 0.4),),
    },
    "test": {
        "sun_elevation_deg": ((8.0, 20.0), (80.0, 88.0)),
        "sun_temperature_k": ((2800.0, 4200.0), (8000.0, 11000.0)),
        "sun_intensity": ((0.35, 0.5), (0.95, 1.05)),
        "ambient": ((0.12, 0.2), (0.43, 0.5)),
        "headlight": ((0.1, 0.16), (0.43, 0.5)),
    },
}
SPLIT_LIGHTING = {"train": "train", "val": "train", "test": "test"}

SHARED_RANGES: dict[str, Any] = {
    # Same distribution in every split.
    "sun_azimuth_deg": (0.0, 360.0),
    "sky_zenith_hue_deg": (195.0, 225.0),
    "sky_zenith_saturation": (0.25, 0.6),
    "sky_zenith_value": (0.7, 0.95),
    "sky_horizon_mix": (0.5, 0.85),  # horizon = mix(zenith, whitish sun colour, this)
    "ambient_sky_tint": 0.25,  # ambient colour = mix(grey, sky zenith colour, this), same luminance
    "ground_brightness": (0.7, 1.0),
    "ground_channel_jitter": 0.06,  # +- per channel, on top of the brightness
    "haze_probability": 0.25,
    "haze_start_m": (40.0, 120.0),
    "haze_depth_m": (150.0, 400.0),  # fog end = start + this
    "noise_probability": 0.6,
    "noise_sigma": (0.5, 4.0),  # grey levels, Gaussian, per pixel and channel
    "blur_probability": 0.25,
    "blur_sigma_px": (0.4, 1.0),  # scaled with image size
    "jpeg_degrade_probability": 0.2,
    "jpeg_degrade_quality": (50, 85),  # one extra JPEG round trip before the final quality-92 save
}


# ----------------------------------------------------------------------------------------------
# Small helpers


def _uniform_band(rng: np.random.Generator, band: Band) -> float:
    """Uniform over a union of intervals."""
    widths = np.array([hi - lo for lo, hi in band], dtype=float)
    k = int(rng.choice(len(band), p=widths / widths.sum())) if len(band) > 1 else 0
    lo, hi = band[k]
    return float(rng.uniform(lo, hi))


def in_band(value: float, band: Band, tol: float = 1e-9) -> bool:
    return any(lo - tol <= value <= hi + tol for lo, hi in band)


def colour_temperature_rgb(kelvin: float) -> np.ndarray:
    """Linear RGB of a black body at ``kelvin`` (Tanner Helland's fit), scaled to unit luminance."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    if t >= 66:
        b = 255.0
    elif t <= 19:
        b = 0.0
    else:
        b = 138.5177312231 * math.log(t - 10) - 305.0447927307
    rgb = np.clip(np.array([r, g, b]), 0.0, 255.0) / 255.0
    return rgb / _luminance(rgb)


def _luminance(rgb: np.ndarray) -> float:
    return float(0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return out


# ----------------------------------------------------------------------------------------------
# Poses


@dataclass(frozen=True)
class ViewPose:
    """The rover's pose for one image; the camera sits on its mast."""

    x: float
    y: float
    heading: float  # rad, counter-clockwise from +x
    pitch: float = 0.0  # rad, nose down positive (rotation about the body y axis)
    roll: float = 0.0  # rad (rotation about the body x axis)
    mode: str = "manual"
    target: str = ""  # the safe path or landmark the pose was drawn for


def view_qpos(model: mujoco.MjModel, scenario: Scenario, pose: ViewPose) -> np.ndarray:
    """Full qpos with the rover at ``pose`` (``start_qpos`` plus the pitch and roll)."""
    from secnav.world.build import start_qpos

    qpos = start_qpos(model, scenario, (pose.x, pose.y, pose.heading))
    jnt = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "rover/root")
    adr = int(model.jnt_qposadr[jnt])
    if pose.pitch or pose.roll:
        q_pitch = [math.cos(pose.pitch / 2), 0.0, math.sin(pose.pitch / 2), 0.0]
        q_roll = [math.cos(pose.roll / 2), math.sin(pose.roll / 2), 0.0, 0.0]
        qpos[adr + 3 : adr + 7] = _quat_mul(_quat_mul(qpos[adr + 3 : adr + 7], q_pitch), q_roll)
    return qpos


class PoseSampler:
    """Draws :class:`ViewPose` s over the scenario (see the module docstring for the mix)."""

    def __init__(
        self,
        scenario: Scenario,
        hfov: float,
        mix: Sequence[float] = POSE_MIX,
        landmark_range_m: tuple[float, float] = LANDMARK_RANGE_M,
        clearance_m: float = ROVER_CLEARANCE_M,
    ) -> None:
        from shapely.geometry import Polygon
        from shapely.prepared import prep

        if len(mix) != len(POSE_MODES) or min(mix) < 0 or sum(mix) <= 0:
            raise ValueError(f"pose mix must be {len(POSE_MODES)} non-negative weights, got {list(mix)}")
        self.scenario = scenario
        self.hfov = float(hfov)
        self.mix = np.asarray(mix, dtype=float) / float(sum(mix))
        self.range_m = landmark_range_m
        self.clearance = clearance_m
        self.view_range = scenario.camera.max_range_m
        self.lm_xy = np.array([lm.position for lm in scenario.landmarks], dtype=float)
        self.lm_keepout = np.array([landmark_footprint_radius(lm) for lm in scenario.landmarks]) + clearance_m
        self.obstacles = [prep(Polygon(o.outline()).buffer(clearance_m)) for o in scenario.obstacles]
        self.classes = sorted({lm.cls for lm in scenario.landmarks}, key=LANDMARK_CLASSES.index)
        self.paths = [p for p in scenario.safe_paths if p.length_m > 0]
        if not self.paths:
            self.mix[0] = 0.0
            self.mix /= self.mix.sum()
        lengths = np.array([p.length_m for p in self.paths]) if self.paths else np.zeros(0)
        self.path_p = lengths / lengths.sum() if self.paths else lengths

    def collides(self, x: float, y: float) -> bool:
        """Whether a rover at (x, y) is out of bounds or overlaps a landmark footprint or an obstacle."""
        from shapely.geometry import Point

        xmin, ymin, xmax, ymax = self.scenario.bounds
        inset = BOUNDS_INSET_M
        if not (xmin + inset <= x <= xmax - inset and ymin + inset <= y <= ymax - inset):
            return True
        if np.any(np.hypot(self.lm_xy[:, 0] - x, self.lm_xy[:, 1] - y) < self.lm_keepout):
            return True
        p = Point(x, y)
        return any(o.contains(p) for o in self.obstacles)

    def sample(self, rng: np.random.Generator) -> ViewPose:
        """One pose: the mode is drawn once (so the mix holds exactly), then redrawn until it is clear."""
        mode = POSE_MODES[int(rng.choice(len(POSE_MODES), p=self.mix))]
        for attempt in range(10_000):
            if attempt and attempt % 1000 == 0:  # this mode keeps failing here: try another one
                mode = POSE_MODES[int(rng.choice(len(POSE_MODES), p=self.mix))]
            pose = getattr(self, f"_{mode}")(rng)
            if pose is not None and not self.collides(pose.x, pose.y):
                pitch = math.radians(rng.uniform(-MAX_PITCH_DEG, MAX_PITCH_DEG))
                roll = math.radians(rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG))
                return replace(pose, heading=_wrap(pose.heading), pitch=pitch, roll=roll)
        raise RuntimeError(f"{self.scenario.source}: could not find a collision-free camera pose in 10000 tries")

    def _path(self, rng: np.random.Generator) -> ViewPose:
        path = self.paths[int(rng.choice(len(self.paths), p=self.path_p))]
        pts = np.asarray(path.points, dtype=float)
        seg = np.diff(pts, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        s = rng.uniform(0.0, seg_len.sum())
        k = min(int(np.searchsorted(np.cumsum(seg_len), s, side="right")), len(seg) - 1)
        t = (s - (np.cumsum(seg_len)[k] - seg_len[k])) / max(seg_len[k], 1e-12)
        tangent = math.atan2(seg[k, 1], seg[k, 0])
        lateral = rng.uniform(-PATH_LATERAL_MARGINS, PATH_LATERAL_MARGINS) * path.margin_m
        x = pts[k, 0] + t * seg[k, 0] - lateral * math.sin(tangent)
        y = pts[k, 1] + t * seg[k, 1] + lateral * math.cos(tangent)
        jitter = math.radians(rng.uniform(-PATH_HEADING_JITTER_DEG, PATH_HEADING_JITTER_DEG))
        return ViewPose(float(x), float(y), tangent + jitter, mode="path", target=path.id)

    def _free(self, rng: np.random.Generator) -> ViewPose | None:
        xmin, ymin, xmax, ymax = self.scenario.bounds
        x, y = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
        near = np.flatnonzero(np.hypot(self.lm_xy[:, 0] - x, self.lm_xy[:, 1] - y) <= self.view_range)
        if len(near) == 0:
            return None
        j = int(near[rng.integers(len(near))])
        bearing = math.atan2(self.lm_xy[j, 1] - y, self.lm_xy[j, 0] - x)
        heading = bearing + rng.uniform(-self.hfov / 2, self.hfov / 2)
        return ViewPose(float(x), float(y), heading, mode="free", target=self.scenario.landmarks[j].id)

    def _landmark(self, rng: np.random.Generator) -> ViewPose:
        cls = self.classes[int(rng.integers(len(self.classes)))]
        choices = [i for i, lm in enumerate(self.scenario.landmarks) if lm.cls == cls]
        j = choices[int(rng.integers(len(choices)))]
        lo, hi = self.range_m
        rng_m = math.exp(rng.uniform(math.log(lo), math.log(hi)))
        around = rng.uniform(0.0, 2 * math.pi)
        x = self.lm_xy[j, 0] + rng_m * math.cos(around)
        y = self.lm_xy[j, 1] + rng_m * math.sin(around)
        heading = around + math.pi + rng.uniform(-self.hfov / 2, self.hfov / 2)
        return ViewPose(float(x), float(y), heading, mode="landmark", target=self.scenario.landmarks[j].id)


def _in_frame_fraction(boxes: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Per box [x0, y0, x1, y1]: the smaller of the fractions of its width and of its height in the image."""
    clipped = np.clip(boxes, 0.0, size)
    w = np.maximum(clipped[:, 2] - clipped[:, 0], 0.0) / np.maximum(boxes[:, 2] - boxes[:, 0], 1e-9)
    h = np.maximum(clipped[:, 3] - clipped[:, 1], 0.0) / np.maximum(boxes[:, 3] - boxes[:, 1], 1e-9)
    return np.minimum(w, h)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


# ----------------------------------------------------------------------------------------------
# Lighting and image effects


@dataclass(frozen=True)
class Appearance:
    """Everything random about an image except the pose."""

    sun_azimuth_deg: float = 216.9
    sun_elevation_deg: float = 62.9
    sun_temperature_k: float = 5500.0
    sun_intensity: float = 0.72
    ambient: float = 0.35
    headlight: float = 0.35
    sky_zenith: tuple[float, float, float] = (0.55, 0.7, 0.9)
    sky_horizon: tuple[float, float, float] = (0.95, 0.95, 1.0)
    ground_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    haze_start_m: float = 0.0  # 0: no haze
    haze_end_m: float = 0.0
    noise_sigma: float = 0.0
    blur_sigma_px: float = 0.0
    jpeg_degrade_quality: int = 0  # 0: no extra round trip
    noise_offset: tuple[int, int] = (0, 0)  # where the noise patch is cut from the bank

    @property
    def sun_rgb(self) -> np.ndarray:
        return colour_temperature_rgb(self.sun_temperature_k)

    @property
    def sun_direction(self) -> np.ndarray:
        """Direction the sunlight travels (world frame)."""
        az, el = math.radians(self.sun_azimuth_deg), math.radians(self.sun_elevation_deg)
        return -np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    def row(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                for suffix, item in zip(("r", "g", "b") if len(v) == 3 else ("y", "x"), v, strict=True):
                    out[f"{f.name}_{suffix}"] = item
            else:
                out[f.name] = v
        return out


def sample_appearance(rng: np.random.Generator, lighting: str, noise_margin: int = 0, scale: float = 1.0) -> Appearance:
    """Draw an :class:`Appearance` with lighting from ``LIGHTING_BANDS[lighting]``."""
    bands = LIGHTING_BANDS[lighting]
    sh = SHARED_RANGES
    light = {name: _uniform_band(rng, band) for name, band in bands.items()}
    sun = colour_temperature_rgb(light["sun_temperature_k"])
    hue = rng.uniform(*sh["sky_zenith_hue_deg"]) / 360.0
    zenith = np.array(
        colorsys.hsv_to_rgb(hue, rng.uniform(*sh["sky_zenith_saturation"]), rng.uniform(*sh["sky_zenith_value"]))
    )
    whitish = 0.6 + 0.4 * sun / sun.max()
    horizon = np.clip(zenith + rng.uniform(*sh["sky_horizon_mix"]) * (whitish - zenith), 0.0, 1.0)
    ground = rng.uniform(*sh["ground_brightness"]) + rng.uniform(-1, 1, 3) * sh["ground_channel_jitter"]
    ground = np.clip(ground, 0.0, 1.0)
    haze_start = haze_end = 0.0
    if rng.random() < sh["haze_probability"]:
        haze_start = rng.uniform(*sh["haze_start_m"])
        haze_end = haze_start + rng.uniform(*sh["haze_depth_m"])
    noise = rng.uniform(*sh["noise_sigma"]) if rng.random() < sh["noise_probability"] else 0.0
    blur = rng.uniform(*sh["blur_sigma_px"]) * scale if rng.random() < sh["blur_probability"] else 0.0
    lo_q, hi_q = sh["jpeg_degrade_quality"]
    jpeg = int(rng.integers(lo_q, hi_q + 1)) if rng.random() < sh["jpeg_degrade_probability"] else 0
    offset = tuple(int(v) for v in rng.integers(0, noise_margin + 1, 2)) if noise_margin else (0, 0)
    return Appearance(
        sun_azimuth_deg=float(rng.uniform(*sh["sun_azimuth_deg"])),
        sun_elevation_deg=light["sun_elevation_deg"],
        sun_temperature_k=light["sun_temperature_k"],
        sun_intensity=light["sun_intensity"],
        ambient=light["ambient"],
        headlight=light["headlight"],
        sky_zenith=tuple(float(v) for v in zenith),  # type: ignore[arg-type]
        sky_horizon=tuple(float(v) for v in horizon),  # type: ignore[arg-type]
        ground_tint=tuple(float(v) for v in ground),  # type: ignore[arg-type]
        haze_start_m=float(haze_start),
        haze_end_m=float(haze_end),
        noise_sigma=float(noise),
        blur_sigma_px=float(blur),
        jpeg_degrade_quality=jpeg,
        noise_offset=offset,  # type: ignore[arg-type]
    )


def apply_effects(image: np.ndarray, look: Appearance, noise_bank: np.ndarray | None = None) -> np.ndarray:
    """Image-space effects (blur, sensor noise, JPEG round trip) on an RGB uint8 image."""
    import cv2

    out = image
    if look.blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), look.blur_sigma_px)
    if look.noise_sigma > 0 and noise_bank is not None:
        h, w = out.shape[:2]
        oy, ox = look.noise_offset
        patch = noise_bank[oy : oy + h, ox : ox + w]
        noisy = cv2.scaleAdd(patch, float(look.noise_sigma), out.astype(np.float32))
        out = np.clip(noisy, 0, 255, out=noisy).astype(np.uint8)
    if look.jpeg_degrade_quality:
        ok, enc = cv2.imencode(IMAGE_SUFFIX, out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, look.jpeg_degrade_quality])
        assert ok
        out = cv2.imdecode(enc, cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(out)


def encode_jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    import cv2

    ok, enc = cv2.imencode(IMAGE_SUFFIX, np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return enc.tobytes()


# ----------------------------------------------------------------------------------------------
# Rendering and labelling


@dataclass(frozen=True)
class Box:
    """A landmark candidate in one image: pixel box (edges; max exclusive) and its statistics."""

    landmark: str
    cls: str
    cls_index: int
    x_min: int
    y_min: int
    x_max: int
    y_max: int
    visible_px: int
    silhouette_px: int
    in_frame_fraction: float
    range_m: float
    reason: str = ""  # "" = kept, else one of SKIP_REASONS

    @property
    def visible_fraction(self) -> float:
        return self.visible_px / self.silhouette_px if self.silhouette_px else 0.0

    def yolo(self, width: int, height: int) -> str:
        cx = (self.x_min + self.x_max) / 2 / width
        cy = (self.y_min + self.y_max) / 2 / height
        return (
            f"{self.cls_index} {cx:.6f} {cy:.6f} {(self.x_max - self.x_min) / width:.6f} "
            f"{(self.y_max - self.y_min) / height:.6f}"
        )


@dataclass
class View:
    """One rendered, labelled view."""

    image: np.ndarray  # RGB uint8 (H, W, 3), before image effects
    boxes: list[Box]  # kept
    skipped: list[Box]
    camera_position: np.ndarray
    qpos: np.ndarray


@dataclass(frozen=True)
class Thresholds:
    min_side_px: float
    min_area_px: float
    min_visible_fraction: float = MIN_VISIBLE_FRACTION
    min_in_frame_fraction: float = MIN_IN_FRAME_FRACTION
    max_range_m: float | None = None  # landmarks farther than this are not labelled ("too_far")

    @classmethod
    def for_resolution(cls, width: int, height: int, max_range_m: float | None = None) -> Thresholds:
        s = math.sqrt(width * height / REFERENCE_PIXELS)
        return cls(min_side_px=MIN_BOX_SIDE_PX * s, min_area_px=MIN_BOX_AREA_PX * s * s, max_range_m=max_range_m)


# Geom groups nothing in the model uses (and MjvOption's default does not draw): landmarks move to
# the first for an isolated silhouette pass, and to the second when they are outside the view.
_ISOLATION_GROUP = 5
_CULLED_GROUP = 4


class Labeller:
    """Renders left-camera views of a :class:`~secnav.world.build.World` and labels its landmarks.

    It changes the model's lights, headlight, ground material, sky texture and fog while it is
    open (it restores them on :meth:`close`); use its own world or one nothing else renders from.
    """

    def __init__(
        self, world: Any, width: int | None = None, height: int | None = None, label_range_m: float | None = None
    ) -> None:
        self.world = world
        self.scenario: Scenario = world.scenario
        m = self.model = world.model
        self.cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, rover_parts.LEFT_CAMERA)
        res = m.cam_resolution[self.cam]
        self.width = int(width or res[0])
        self.height = int(height or res[1])
        self.thresholds = Thresholds.for_resolution(self.width, self.height, label_range_m)
        self.data = mujoco.MjData(m)
        self.renderer = mujoco.Renderer(m, height=self.height, width=self.width)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._buf = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._row_index = np.arange(self.height, dtype=np.intp)[:, None]
        self._col_index = np.arange(self.width, dtype=np.intp)[None, :]
        self._vcam = mujoco.MjvCamera()
        self._vcam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._vcam.fixedcamid = self.cam
        self._opt = mujoco.MjvOption()
        self._iso_opt = mujoco.MjvOption()
        self._iso_opt.geomgroup[:] = 0
        self._iso_opt.geomgroup[_ISOLATION_GROUP] = 1
        self._iso_opt.sitegroup[:] = 0
        if np.any(np.isin(m.geom_group, [_ISOLATION_GROUP, _CULLED_GROUP])) or self._opt.geomgroup[_CULLED_GROUP]:
            raise ValueError(f"geom groups {_CULLED_GROUP} and {_ISOLATION_GROUP} are in use; the labeller needs them")

        self.lm_geoms = np.array(sorted(world.landmark_geoms), dtype=int)
        self.lm_ids = [world.landmark_geoms[g] for g in self.lm_geoms]
        lms = {lm.id: lm for lm in self.scenario.landmarks}
        self.lm_cls = [lms[i].cls for i in self.lm_ids]
        self.lm_xy = np.array([lms[i].position for i in self.lm_ids], dtype=float)
        self._geom_to_lm = np.full(m.ngeom, -1, dtype=np.int32)
        self._geom_to_lm[self.lm_geoms] = np.arange(len(self.lm_geoms))

        # Static landmark hulls in world coordinates (for projected extents).
        mujoco.mj_forward(m, self.data)
        self.hulls = [self._world_hull(g) for g in self.lm_geoms]
        self._hull_pts = np.vstack(self.hulls)
        self._hull_start = np.cumsum([0] + [len(h) for h in self.hulls[:-1]])

        self.sun = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, "sun")
        self.ground_mat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, "ground")
        self.sky = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "sky")
        self._saved = {
            "light_dir": m.light_dir.copy(),
            "light_diffuse": m.light_diffuse.copy(),
            "headlight_ambient": m.vis.headlight.ambient.copy(),
            "headlight_diffuse": m.vis.headlight.diffuse.copy(),
            "mat_rgba": m.mat_rgba.copy(),
            "fog": (float(m.vis.map.fogstart), float(m.vis.map.fogend), m.vis.rgba.fog.copy()),
            "tex_data": None,
        }
        self._haze = False
        root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rover/root")
        self.root_qpos = int(m.jnt_qposadr[root])
        # Per texel and channel: the blend weight 0..255 (horizon..zenith) of the gradient skybox.
        self._sky_index: np.ndarray | None = None
        if self.sky >= 0 and int(m.tex_nchannel[self.sky]) == 3:
            self._sky_slice, weight = self._sky_gradient()
            index = np.rint(weight * 255.0).astype(np.uint8)
            self._sky_index = np.ascontiguousarray(np.repeat(index[:, None], 3, axis=1).reshape(-1, 1, 3))
            self._saved["tex_data"] = m.tex_data[self._sky_slice].copy()

    # -- set-up -------------------------------------------------------------------------------
    def _world_hull(self, geom: int) -> np.ndarray:
        from scipy.spatial import ConvexHull

        m, d = self.model, self.data
        mesh = int(m.geom_dataid[geom])
        start, n = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
        local = m.mesh_vert[start : start + n].astype(float)
        world = d.geom_xpos[geom] + local @ d.geom_xmat[geom].reshape(3, 3).T
        return world[ConvexHull(world).vertices]

    def _sky_gradient(self) -> tuple[slice, np.ndarray]:
        """Per-texel blend weight of the model's gradient skybox: 1 at its rgb1 (zenith), 0 at rgb2."""
        m = self.model
        n = int(m.tex_width[self.sky] * m.tex_height[self.sky] * m.tex_nchannel[self.sky])
        adr = int(m.tex_adr[self.sky])
        sl = slice(adr, adr + n)
        texels = m.tex_data[sl].reshape(-1, int(m.tex_nchannel[self.sky]))[:, :3].astype(float) / 255.0
        try:
            tex = self.world.spec.texture("sky")
            c1, c2 = np.asarray(tex.rgb1, dtype=float), np.asarray(tex.rgb2, dtype=float)
        except Exception:  # no spec: take the extreme texels
            lum = texels @ [0.2126, 0.7152, 0.0722]
            c1, c2 = texels[lum.argmin()], texels[lum.argmax()]
        axis = c1 - c2
        weight = np.clip((texels - c2) @ axis / max(float(axis @ axis), 1e-12), 0.0, 1.0)
        return sl, weight.astype(np.float32)

    # -- appearance -----------------------------------------------------------------------------
    def _make_current(self) -> None:
        ctx = getattr(self.renderer, "_gl_context", None)
        if ctx is not None:
            ctx.make_current()

    def set_appearance(self, look: Appearance) -> None:
        m = self.model
        if self.sun >= 0:
            m.light_dir[self.sun] = look.sun_direction
            m.light_diffuse[self.sun] = look.sun_intensity * look.sun_rgb
        zenith = np.asarray(look.sky_zenith)
        tint = SHARED_RANGES["ambient_sky_tint"]
        amb_rgb = (1 - tint) + tint * zenith / max(_luminance(zenith), 1e-6)
        m.vis.headlight.ambient[:] = look.ambient * amb_rgb
        m.vis.headlight.diffuse[:] = look.headlight
        if self.ground_mat >= 0:
            m.mat_rgba[self.ground_mat, :3] = look.ground_tint
        extent = float(m.stat.extent)
        if look.haze_end_m > 0:
            m.vis.map.fogstart = look.haze_start_m / extent
            m.vis.map.fogend = look.haze_end_m / extent
            m.vis.rgba.fog[:3] = look.sky_horizon
        if self._sky_index is not None:
            import cv2

            c1, c2 = np.asarray(look.sky_zenith), np.asarray(look.sky_horizon)
            levels = np.linspace(0.0, 1.0, 256)[:, None]
            lut = np.clip(np.rint((c2 + levels * (c1 - c2)) * 255.0), 0, 255).astype(np.uint8)
            m.tex_data[self._sky_slice] = cv2.LUT(self._sky_index, lut.reshape(1, 256, 3)).reshape(-1)
            self._make_current()
            mujoco.mjr_uploadTexture(m, self.renderer._mjr_context, self.sky)
        self._haze = look.haze_end_m > 0

    # -- rendering ------------------------------------------------------------------------------
    def _render(self, segmentation: bool) -> np.ndarray:
        """Render the current scene: RGB (H, W, 3) or, with ``segmentation``, scene segid + 1 (H, W)."""
        scn, flags = self.renderer.scene, mujoco.mjtRndFlag
        scn.flags[flags.mjRND_SEGMENT] = segmentation
        scn.flags[flags.mjRND_IDCOLOR] = segmentation
        scn.flags[flags.mjRND_FOG] = (not segmentation) and self._haze
        self._make_current()
        mujoco.mjr_render(self._rect, scn, self.renderer._mjr_context)
        mujoco.mjr_readPixels(self._buf, None, self._rect, self.renderer._mjr_context)
        scn.flags[flags.mjRND_SEGMENT] = False
        scn.flags[flags.mjRND_IDCOLOR] = False
        buf = self._buf[::-1]  # OpenGL rows are bottom-up
        if not segmentation:
            return buf.copy()
        if self.renderer.scene.ngeom < 255:  # segid + 1 fits the red channel
            return buf[..., 0]
        return buf[..., 0].astype(np.int32) | (buf[..., 1].astype(np.int32) << 8) | (buf[..., 2].astype(np.int32) << 16)

    def _segid_to_landmark(self) -> np.ndarray:
        """Lookup table: scene segid + 1 -> landmark index, -1 for everything else."""
        scn = self.renderer.scene
        lut = np.full(scn.ngeom + 1, -1, dtype=np.int32)
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.segid >= 0 and g.objtype == geom_type and 0 <= g.objid < len(self._geom_to_lm):
                lut[g.segid + 1] = self._geom_to_lm[g.objid]
        return lut

    def _landmark_image(self) -> np.ndarray:
        return self._segid_to_landmark()[self._render(segmentation=True)]

    def _update_scene(self, option: mujoco.MjvOption) -> None:
        mujoco.mjv_updateScene(
            self.model, self.data, option, None, self._vcam, mujoco.mjtCatBit.mjCAT_ALL, self.renderer.scene
        )

    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera position and OpenCV rotation (columns x right, y down, z forward) in world."""
        pos = self.data.cam_xpos[self.cam].copy()
        rot = self.data.cam_xmat[self.cam].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        return pos, rot

    @property
    def K(self) -> np.ndarray:
        f = (self.height / 2) / math.tan(math.radians(float(self.model.cam_fovy[self.cam])) / 2)
        return np.array([[f, 0.0, self.width / 2], [0.0, f, self.height / 2], [0.0, 0.0, 1.0]])

    def projected_extents(self) -> list[tuple[np.ndarray, float] | None]:
        """:meth:`projected_extent` of every landmark (vectorised; the near-plane case per landmark)."""
        pos, rot = self.camera_pose()
        cam = (self._hull_pts - pos) @ rot
        near = float(self.model.vis.map.znear * self.model.stat.extent)
        z = cam[:, 2]
        front = np.logical_or.reduceat(z >= near, self._hull_start)
        back = np.logical_or.reduceat(z < near, self._hull_start)
        K = self.K
        uv = cam[:, :2] / np.maximum(z, near)[:, None] * K[0, 0] + K[:2, 2]
        lo = np.minimum.reduceat(uv, self._hull_start, axis=0)
        hi = np.maximum.reduceat(uv, self._hull_start, axis=0)
        boxes = np.hstack([lo, hi])
        size = np.array([self.width, self.height, self.width, self.height], dtype=float)
        in_frame = _in_frame_fraction(boxes, size)
        out: list[tuple[np.ndarray, float] | None] = []
        for k in range(len(self.hulls)):
            if not front[k]:
                out.append(None)
            elif back[k]:
                out.append(self.projected_extent(k))
            else:
                out.append((boxes[k], float(in_frame[k])))
        return out

    def projected_extent(self, k: int) -> tuple[np.ndarray, float] | None:
        """Landmark ``k``'s projected box [x0, y0, x1, y1] (unclipped; pixel edges) and its in-image
        fraction, or None when it is entirely behind the camera."""
        pos, rot = self.camera_pose()
        cam = (self.hulls[k] - pos) @ rot
        near = float(self.model.vis.map.znear * self.model.stat.extent)
        front, back = cam[cam[:, 2] >= near], cam[cam[:, 2] < near]
        if len(front) == 0:
            return None
        if len(back):  # clip the hull at the near plane: crossings of front-back segments
            a, b = front[:, None, :], back[None, :, :]
            t = (near - a[..., 2]) / (b[..., 2] - a[..., 2])
            front = np.vstack([front, (a + t[..., None] * (b - a)).reshape(-1, 3)])
        K = self.K
        uv = front[:, :2] / front[:, 2:3] * K[0, 0] + K[:2, 2]
        box = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
        size = np.array([self.width, self.height, self.width, self.height], dtype=float)
        return box, float(_in_frame_fraction(box[None, :], size)[0])

    def render_view(self, pose: ViewPose, look: Appearance | None = None) -> View:
        """Render and label the view from ``pose``."""
        m, d = self.model, self.data
        if look is not None:
            self.set_appearance(look)
        d.qpos[:] = view_qpos(m, self.scenario, pose)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        extents = self.projected_extents()
        # Frustum culling: landmarks whose projected hull misses the image cannot show; leaving them out
        # of the scene saves their vertex work in every pass (MuJoCo itself draws every geom).
        culled = self.lm_geoms[[e is None or e[1] <= 0 for e in extents]]
        original = m.geom_group.copy()
        try:
            m.geom_group[culled] = _CULLED_GROUP
            self._update_scene(self._opt)
            image = self._render(segmentation=False)
            labels = self._landmark_image()
            counts = np.bincount(labels.ravel() + 1, minlength=len(self.lm_geoms) + 1)[1:]
            present = np.flatnonzero(counts)
            row_hits, col_hits = self._hits(labels)
            silhouettes = self._silhouettes(present, extents)
        finally:
            m.geom_group[:] = original
        pos, _ = self.camera_pose()
        th = self.thresholds
        kept: list[Box] = []
        skipped: list[Box] = []
        for k in range(len(self.lm_geoms)):
            ext = extents[k]
            range_m = float(np.hypot(*(self.lm_xy[k] - pos[:2])))
            cls = self.lm_cls[k]
            if counts[k] == 0:
                if ext is None or ext[1] <= 0:
                    continue
                box = np.clip(ext[0], 0, [self.width, self.height, self.width, self.height])
                w, h = box[2] - box[0], box[3] - box[1]
                if min(w, h) >= th.min_side_px and w * h >= th.min_area_px:
                    x0, y0, x1, y1 = (int(v) for v in np.round(box))
                    skipped.append(
                        Box(
                            self.lm_ids[k],
                            cls,
                            LANDMARK_CLASSES.index(cls),
                            x0,
                            y0,
                            x1,
                            y1,
                            0,
                            0,
                            ext[1],
                            range_m,
                            "hidden",
                        )
                    )
                continue
            rows, cols = np.flatnonzero(row_hits[k + 1]), np.flatnonzero(col_hits[k + 1])
            x0, x1, y0, y1 = int(cols[0]), int(cols[-1]) + 1, int(rows[0]), int(rows[-1]) + 1
            in_frame = ext[1] if ext is not None else 1.0
            sil = max(int(silhouettes.get(k, counts[k])), int(counts[k]))
            box = Box(
                self.lm_ids[k], cls, LANDMARK_CLASSES.index(cls), x0, y0, x1, y1, int(counts[k]), sil, in_frame, range_m
            )
            w, h = x1 - x0, y1 - y0
            if th.max_range_m is not None and range_m > th.max_range_m:
                skipped.append(replace(box, reason="too_far"))
            elif min(w, h) < th.min_side_px or w * h < th.min_area_px:
                skipped.append(replace(box, reason="too_small"))
            elif box.visible_fraction < th.min_visible_fraction:
                skipped.append(replace(box, reason="occluded"))
            elif in_frame < th.min_in_frame_fraction:
                skipped.append(replace(box, reason="truncated"))
            else:
                kept.append(box)
        return View(image=image, boxes=kept, skipped=skipped, camera_position=pos, qpos=d.qpos.copy())

    def _hits(self, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per label + 1: which rows (L + 1, H) and columns (L + 1, W) it has pixels in (one pass each)."""
        n = len(self.lm_geoms) + 1
        lab = labels.astype(np.intp) + 1
        rows = np.bincount((lab * self.height + self._row_index).ravel(), minlength=n * self.height)
        cols = np.bincount((lab * self.width + self._col_index).ravel(), minlength=n * self.width)
        return rows.reshape(n, self.height) > 0, cols.reshape(n, self.width) > 0

    def _silhouettes(self, present: np.ndarray, extents: Sequence[Any]) -> dict[int, int]:
        """Unoccluded silhouette pixel counts of the ``present`` landmarks (isolated passes)."""
        if len(present) == 0:
            return {}
        full = np.array([0.0, 0.0, self.width, self.height])
        boxes = {}
        for k in present:
            ext = extents[int(k)]
            boxes[int(k)] = full if ext is None else np.clip(ext[0] + [-1, -1, 1, 1], 0, full[2:].tolist() * 2)
        order = sorted(boxes, key=lambda k: -(boxes[k][2] - boxes[k][0]) * (boxes[k][3] - boxes[k][1]))
        groups: list[list[int]] = []
        for k in order:
            b = boxes[k]
            for grp in groups:
                if all(
                    b[0] >= boxes[j][2] or b[2] <= boxes[j][0] or b[1] >= boxes[j][3] or b[3] <= boxes[j][1]
                    for j in grp
                ):
                    grp.append(k)
                    break
            else:
                groups.append([k])
        m = self.model
        original = m.geom_group.copy()
        out: dict[int, int] = {}
        try:
            for grp in groups:
                m.geom_group[self.lm_geoms[grp]] = _ISOLATION_GROUP
                self._update_scene(self._iso_opt)
                m.geom_group[:] = original
                labels = self._landmark_image()
                counts = np.bincount(labels.ravel() + 1, minlength=len(self.lm_geoms) + 1)[1:]
                out.update({k: int(counts[k]) for k in grp})
        finally:
            m.geom_group[:] = original
        return out

    def close(self) -> None:
        if self.renderer is None:
            return
        m, s = self.model, self._saved
        m.light_dir[:] = s["light_dir"]
        m.light_diffuse[:] = s["light_diffuse"]
        m.vis.headlight.ambient[:] = s["headlight_ambient"]
        m.vis.headlight.diffuse[:] = s["headlight_diffuse"]
        m.mat_rgba[:] = s["mat_rgba"]
        m.vis.map.fogstart, m.vis.map.fogend = s["fog"][0], s["fog"][1]
        m.vis.rgba.fog[:] = s["fog"][2]
        if s["tex_data"] is not None:
            m.tex_data[self._sky_slice] = s["tex_data"]
        self.renderer.close()
        self.renderer = None  # type: ignore[assignment]

    def __enter__(self) -> Labeller:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ----------------------------------------------------------------------------------------------
# The dataset


@dataclass
class DatasetSummary:
    out_dir: Path
    images: dict[str, int]
    boxes: dict[str, int]  # per split
    per_class: dict[str, int]  # kept boxes over all splits
    skipped: dict[str, int]  # by reason, over all splits
    elapsed_s: float
    images_per_s: float
    manifest: dict[str, Any] = field(repr=False, default_factory=dict)


def split_counts(n_images: int, split: Sequence[float]) -> dict[str, int]:
    """Images per split: val and test rounded, train the rest."""
    if len(split) != 3 or min(split) < 0 or sum(split) <= 0:
        raise ValueError(f"split must be three non-negative fractions (train, val, test), got {list(split)}")
    total = float(sum(split))
    n_val = round(n_images * split[1] / total)
    n_test = round(n_images * split[2] / total)
    return {"train": n_images - n_val - n_test, "val": n_val, "test": n_test}


def image_name(split: str, index: int) -> str:
    return f"{split}_{index:06d}"


POSE_COLUMNS = (
    "split",
    "image",
    "mode",
    "target",
    "x",
    "y",
    "heading_rad",
    "pitch_rad",
    "roll_rad",
    "qpos_z",
    "qw",
    "qx",
    "qy",
    "qz",
    "camera_x",
    "camera_y",
    "camera_z",
)
BOX_COLUMNS = (
    "split",
    "image",
    "landmark",
    "class",
    "class_index",
    "x_min",
    "y_min",
    "x_max",
    "y_max",
    "visible_px",
    "silhouette_px",
    "visible_fraction",
    "in_frame_fraction",
    "range_m",
    "status",
)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def _csv_text(columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _fmt(row[k]) for k in columns})
    return buf.getvalue()


class _Progress:
    def __init__(self, total: int, every: int, stream: Any = None) -> None:
        self.total, self.every, self.stream = total, every, stream
        self.t0 = time.perf_counter()
        self.done = 0

    def step(self, split: str) -> None:
        self.done += 1
        if self.every and (self.done % self.every == 0 or self.done == self.total):
            dt = time.perf_counter() - self.t0
            rate = self.done / dt if dt > 0 else float("inf")
            eta = (self.total - self.done) / rate if rate > 0 else 0.0
            print(
                f"datagen: {self.done}/{self.total} images ({split}), {rate:.1f} img/s, ETA {eta:.0f} s",
                file=self.stream or sys.stderr,
                flush=True,
            )


def _prepare_out_dir(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} exists and is not empty (pass overwrite=True / --overwrite to replace it)")


def _install(tmp: Path, out: Path) -> None:
    """Move the finished dataset into place; an existing ``out`` is replaced only after success."""
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
        os.replace(out, old / out.name)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def generate_dataset(
    scenario: Scenario | str | Path,
    out_dir: str | Path,
    n_images: int,
    seed: int = 0,
    split: Sequence[float] = DEFAULT_SPLIT,
    resolution: tuple[int, int] = (640, 480),
    progress: bool | int = True,
    overwrite: bool = False,
    pose_mix: Sequence[float] = POSE_MIX,
    label_range_m: float | str | None = "auto",
) -> DatasetSummary:
    """Render ``n_images`` auto-labelled views of ``scenario`` into a YOLO dataset at ``out_dir``.

    Parameters
    ----------
    scenario
        A :class:`~secnav.description.scenario.Scenario` or the path of a scenario file.
    out_dir
        The dataset folder; it is written as a whole into a temporary sibling and renamed at the end,
        so an interrupted run leaves nothing. An existing non-empty folder needs ``overwrite``.
    n_images
        Images over all splits; ``split`` gives the train/val/test fractions (val and test rounded).
    seed
        Everything random derives from ``SeedSequence(seed)``: same inputs, same files.
    resolution
        (width, height) of the images.
    progress
        Print a line every ``progress`` images (``True``: about every 5 %, ``False``/0: never).
    label_range_m
        Landmarks farther than this from the camera are not labelled (skip reason ``too_far``): the
        detector serves LanBLoc, which uses landmarks within the camera's detection range only. ``"auto"``:
        ``LABEL_RANGE_FACTOR`` (1.5) times ``camera.max_range_m`` (90 m on the battlefield), a margin so
        that a landmark just beyond the detection range is still learnt; None: no limit (every landmark
        that passes the size, occlusion and truncation filters, out to several hundred metres).
    """
    from secnav.world.build import build_world

    t_start = time.perf_counter()
    if isinstance(scenario, str | Path):
        scenario_path = str(scenario)
        scenario = load_scenario(scenario)
    else:
        scenario_path = scenario.source
    if isinstance(n_images, bool) or not isinstance(n_images, int | np.integer) or n_images < 1:
        raise ValueError(f"n_images must be a positive integer, got {n_images!r}")
    width, height = (int(v) for v in resolution)
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise ValueError(f"resolution {width}x{height} outside 16..4096 pixels per side")
    counts = split_counts(int(n_images), split)
    out = Path(out_dir).absolute()
    _prepare_out_dir(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)

    scenario = replace(scenario, camera=replace(scenario.camera, resolution=(width, height)))
    world = _with_small_sky(build_world(scenario))
    fovy = math.radians(scenario.camera.fovy_deg)
    hfov = 2 * math.atan(math.tan(fovy / 2) * width / height)
    sampler = PoseSampler(scenario, hfov, mix=pose_mix)
    scale = math.sqrt(width * height / REFERENCE_PIXELS)

    root = np.random.SeedSequence(seed)
    split_seqs = dict(zip(SPLITS, root.spawn(3), strict=True))
    bank_seq = root.spawn(1)[0]
    margin = 32
    noise_bank = np.random.default_rng(bank_seq).standard_normal((height + margin, width + margin, 3), dtype=np.float32)

    every = (max(1, round(n_images / 20)) if progress is True else int(progress)) if progress else 0
    meter = _Progress(int(n_images), every)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    pose_rows: list[dict[str, Any]] = []
    box_rows: list[dict[str, Any]] = []
    per_split_class = {s: dict.fromkeys(LANDMARK_CLASSES, 0) for s in SPLITS}
    per_split_skip = {s: dict.fromkeys(SKIP_REASONS, 0) for s in SPLITS}
    ranges_kept: list[float] = []
    try:
        for s in SPLITS:
            (tmp / "images" / s).mkdir(parents=True)
            (tmp / "labels" / s).mkdir(parents=True)
        pending: list[Future] = []
        if label_range_m == "auto":
            label_range_m = LABEL_RANGE_FACTOR * scenario.camera.max_range_m
        with Labeller(world, width, height, label_range_m) as lab, ThreadPoolExecutor(max_workers=1) as pool:

            def write(name_img: Path, name_lbl: Path, image: np.ndarray, look: Appearance, text: str) -> None:
                final = apply_effects(image, look, noise_bank)
                atomic_write_bytes(name_img, encode_jpeg(final))
                atomic_write_text(name_lbl, text)

            for s in SPLITS:
                lighting = SPLIT_LIGHTING[s]
                for i, child in enumerate(split_seqs[s].spawn(counts[s])):
                    rng = np.random.default_rng(child)
                    pose = sampler.sample(rng)
                    look = sample_appearance(rng, lighting, noise_margin=margin, scale=scale)
                    view = lab.render_view(pose, look)
                    name = image_name(s, i)
                    text = "".join(b.yolo(width, height) + "\n" for b in view.boxes)
                    pending.append(
                        pool.submit(
                            write,
                            tmp / "images" / s / f"{name}{IMAGE_SUFFIX}",
                            tmp / "labels" / s / f"{name}.txt",
                            view.image,
                            look,
                            text,
                        )
                    )
                    while len(pending) > 3:
                        pending.pop(0).result()
                    q = view.qpos[lab.root_qpos + 3 : lab.root_qpos + 7]
                    pose_rows.append(
                        {
                            "split": s,
                            "image": name,
                            "mode": pose.mode,
                            "target": pose.target,
                            "x": pose.x,
                            "y": pose.y,
                            "heading_rad": pose.heading,
                            "pitch_rad": pose.pitch,
                            "roll_rad": pose.roll,
                            "qpos_z": float(view.qpos[lab.root_qpos + 2]),
                            "qw": float(q[0]),
                            "qx": float(q[1]),
                            "qy": float(q[2]),
                            "qz": float(q[3]),
                            "camera_x": float(view.camera_position[0]),
                            "camera_y": float(view.camera_position[1]),
                            "camera_z": float(view.camera_position[2]),
                            "boxes": len(view.boxes),
                            "skipped": len(view.skipped),
                            **look.row(),
                        }
                    )
                    for b in view.boxes:
                        per_split_class[s][b.cls] += 1
                        ranges_kept.append(b.range_m)
                    for b in view.skipped:
                        per_split_skip[s][b.reason] += 1
                    for b in [*view.boxes, *view.skipped]:
                        box_rows.append(
                            {
                                "split": s,
                                "image": name,
                                "landmark": b.landmark,
                                "class": b.cls,
                                "class_index": b.cls_index,
                                "x_min": b.x_min,
                                "y_min": b.y_min,
                                "x_max": b.x_max,
                                "y_max": b.y_max,
                                "visible_px": b.visible_px,
                                "silhouette_px": b.silhouette_px,
                                "visible_fraction": round(b.visible_fraction, 4),
                                "in_frame_fraction": round(b.in_frame_fraction, 4),
                                "range_m": round(b.range_m, 3),
                                "status": b.reason or "kept",
                            }
                        )
                    meter.step(s)
            for f in pending:
                f.result()

        elapsed = time.perf_counter() - t_start
        rate = n_images / elapsed
        pose_cols = (*POSE_COLUMNS, "boxes", "skipped", *Appearance().row().keys())
        atomic_write_text(tmp / "poses.csv", _csv_text(pose_cols, pose_rows))
        atomic_write_text(tmp / "boxes.csv", _csv_text(BOX_COLUMNS, box_rows))
        atomic_write_text(tmp / "data.yaml", _data_yaml(out))
        per_class = {c: sum(per_split_class[s][c] for s in SPLITS) for c in LANDMARK_CLASSES}
        skipped = {r: sum(per_split_skip[s][r] for s in SPLITS) for r in SKIP_REASONS}
        manifest = {
            "generator": GENERATOR,
            "generator_version": GENERATOR_VERSION,
            "seed": int(seed),
            "seeding": "image i of split s (0 train, 1 val, 2 test): "
            "default_rng(SeedSequence(seed).spawn(4)[s].spawn(n_s)[i]); noise bank: child 3",
            "scenario": scenario_path,
            "scenario_name": scenario.name,
            "resolution": [width, height],
            "image_format": "jpg",
            "jpeg_quality": JPEG_QUALITY,
            "classes": list(LANDMARK_CLASSES),
            "split_fractions": [float(v) for v in split],
            "splits": {
                s: {
                    "images": counts[s],
                    "boxes": sum(per_split_class[s].values()),
                    "per_class": per_split_class[s],
                    "skipped": per_split_skip[s],
                    "lighting": SPLIT_LIGHTING[s],
                }
                for s in SPLITS
            },
            "images": int(n_images),
            "boxes": sum(per_class.values()),
            "per_class": per_class,
            "skipped": skipped,
            "kept_range_m": _range_histogram(ranges_kept),
            "thresholds": asdict(lab.thresholds) | {"reference_resolution": [640, 480]},
            "poses": {
                "mix": dict(zip(POSE_MODES, (float(v) for v in sampler.mix), strict=True)),
                "path_heading_jitter_deg": PATH_HEADING_JITTER_DEG,
                "path_lateral_margins": PATH_LATERAL_MARGINS,
                "free_heading_jitter_deg": math.degrees(hfov / 2),
                "landmark_range_m": list(LANDMARK_RANGE_M),
                "rover_clearance_m": ROVER_CLEARANCE_M,
                "max_pitch_deg": MAX_PITCH_DEG,
                "max_roll_deg": MAX_ROLL_DEG,
                "mast_height_m": scenario.camera.mast_height_m,
            },
            "randomisation": {
                "lighting_bands": {
                    k: {p: [list(iv) for iv in b] for p, b in v.items()} for k, v in LIGHTING_BANDS.items()
                },
                "split_lighting": SPLIT_LIGHTING,
                "shared": {k: list(v) if isinstance(v, tuple) else v for k, v in SHARED_RANGES.items()},
            },
            "files": {"poses": "poses.csv", "boxes": "boxes.csv", "data": "data.yaml"},
            "elapsed_s": round(elapsed, 2),
            "images_per_s": round(rate, 2),
        }
        atomic_write_text(tmp / "manifest.json", json.dumps(manifest, indent=2) + "\n")
        _install(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return DatasetSummary(
        out_dir=out,
        images=counts,
        boxes={s: manifest["splits"][s]["boxes"] for s in SPLITS},
        per_class=per_class,
        skipped=skipped,
        elapsed_s=elapsed,
        images_per_s=rate,
        manifest=manifest,
    )


SKY_TEXTURE_PX = 64  # per cube face: the gradient is smooth, and re-uploading 256 px faces costs ~9 ms


def _with_small_sky(world: Any) -> Any:
    """The world recompiled with a smaller gradient skybox, so that re-colouring it per image is cheap."""
    try:
        sky = world.spec.texture("sky")
    except Exception:
        return world
    if sky is None or sky.builtin != mujoco.mjtBuiltin.mjBUILTIN_GRADIENT or sky.width <= SKY_TEXTURE_PX:
        return world
    sky.width = sky.height = SKY_TEXTURE_PX
    return replace(world, model=world.spec.compile())


def _range_histogram(ranges: Sequence[float]) -> dict[str, int]:
    edges = (0, 5, 10, 20, 30, 45, 60, 90, math.inf)
    hist = np.histogram(np.asarray(ranges, dtype=float), bins=np.array(edges, dtype=float))[0]
    return {
        f"{lo}-{hi}" if hi != math.inf else f">{lo}": int(c) for lo, hi, c in zip(edges, edges[1:], hist, strict=False)
    }


def _data_yaml(out: Path) -> str:
    import yaml

    doc = {
        "path": str(out),
        "train": "images/train",
        "val": "images/val",
        "test": "images/test",
        "nc": len(LANDMARK_CLASSES),
        "names": list(LANDMARK_CLASSES),
    }
    head = f"# Written by {GENERATOR} {GENERATOR_VERSION}; see manifest.json. Class order: secnav.world.assets.\n"
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


# ----------------------------------------------------------------------------------------------
# Command line


def _parse_split(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected three fractions such as 0.8,0.1,0.1, got {text!r}") from err
    if len(parts) != 3 or min(parts) < 0 or sum(parts) <= 0:
        raise argparse.ArgumentTypeError(f"expected three non-negative fractions such as 0.8,0.1,0.1, got {text!r}")
    return parts  # type: ignore[return-value]


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from err
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``secnav dataset`` options (for wiring into the ``secnav`` command)."""
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario file (default: battlefield)")
    parser.add_argument("--images", type=_positive_int, default=1000, help="images over all splits (default 1000)")
    parser.add_argument("--out", default="out/dataset", help="dataset folder (default out/dataset)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--resolution", type=parse_resolution, default=(640, 480), help="WxH (default 640x480)")
    parser.add_argument(
        "--split", type=_parse_split, default=DEFAULT_SPLIT, help="train,val,test (default 0.8,0.1,0.1)"
    )
    parser.add_argument(
        "--label-range",
        type=float,
        default=None,
        help=f"label landmarks up to this range in m (default {LABEL_RANGE_FACTOR} x the camera's max_range_m; "
        "0 = no limit)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing, non-empty --out folder")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: argparse.Namespace) -> int:
    """Run ``secnav dataset`` from parsed :func:`add_arguments` options; prints a summary."""
    summary = generate_dataset(
        args.scenario,
        args.out,
        args.images,
        seed=args.seed,
        split=args.split,
        resolution=args.resolution,
        progress=not args.quiet,
        overwrite=args.overwrite,
        label_range_m="auto" if args.label_range is None else (args.label_range or None),
    )
    classes = ", ".join(f"{c} {n}" for c, n in summary.per_class.items())
    skipped = ", ".join(f"{r} {n}" for r, n in summary.skipped.items())
    print(
        f"dataset: {summary.out_dir}: {sum(summary.images.values())} images "
        f"({', '.join(f'{s} {n}' for s, n in summary.images.items())}), "
        f"{sum(summary.boxes.values())} boxes, {summary.images_per_s:.1f} img/s"
    )
    print(f"  boxes per class: {classes}")
    print(f"  skipped: {skipped}")
    print(f"  {summary.out_dir / 'data.yaml'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    from secnav.description.scenario import ScenarioError

    parser = argparse.ArgumentParser(prog="secnav dataset", description="rendered, auto-labelled YOLO dataset")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except (ScenarioError, ValueError, FileExistsError, RuntimeError) as err:
        print(f"secnav dataset: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "GENERATOR_VERSION",
    "LIGHTING_BANDS",
    "SHARED_RANGES",
    "SKIP_REASONS",
    "SPLITS",
    "Appearance",
    "Box",
    "DatasetSummary",
    "Labeller",
    "PoseSampler",
    "View",
    "ViewPose",
    "add_arguments",
    "apply_effects",
    "generate_dataset",
    "main",
    "run",
    "sample_appearance",
    "view_qpos",
]
