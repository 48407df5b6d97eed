"""Where the rover stands for each dataset image: :class:`ViewPose`, :class:`PoseSampler`, :func:`view_qpos`.

Poses mix three modes: 60 % near a safe path (arc length uniform, lateral offset up to 1.25 margins,
heading along the path +-40 deg), 20 % anywhere in bounds looking at a random landmark within the
camera's range (+-hfov/2), 20 % at a class-balanced landmark from a log-uniform range of 3-60 m
(+-hfov/2). The camera is always at mast height, with the rover pitched +-3 deg and rolled +-2 deg as
on uneven ground; poses within a rover clearance of a landmark footprint or an obstacle are redrawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.geometry import wrap_angle_mod
from secnav.description.scenario import Scenario, landmark_footprint_radius
from secnav.world.build import root_qpos_address, start_qpos

POSE_MODES: tuple[str, ...] = ("path", "free", "landmark")
POSE_MIX = (0.6, 0.2, 0.2)
PATH_HEADING_JITTER_DEG = 40.0
PATH_LATERAL_MARGINS = 1.25  # lateral offset from the reference, in corridor half-widths
LANDMARK_RANGE_M = (3.0, 60.0)
ROVER_CLEARANCE_M = 0.8  # the rover's footprint radius (0.6 m) plus a little
MAX_PITCH_DEG = 3.0
MAX_ROLL_DEG = 2.0
BOUNDS_INSET_M = 1.0
MAX_TRIES = 10_000
TRIES_PER_MODE = 1_000  # a mode that keeps failing here gives way to a fresh draw of the mode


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


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return out


def view_qpos(model: mujoco.MjModel, scenario: Scenario, pose: ViewPose) -> np.ndarray:
    """Full qpos with the rover at ``pose`` (``start_qpos`` plus the pitch and roll)."""
    qpos = start_qpos(model, scenario, (pose.x, pose.y, pose.heading))
    adr = root_qpos_address(model)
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
        mode = self._draw_mode(rng)
        for attempt in range(MAX_TRIES):
            if attempt and attempt % TRIES_PER_MODE == 0:
                mode = self._draw_mode(rng)
            pose = getattr(self, f"_{mode}")(rng)
            if pose is not None and not self.collides(pose.x, pose.y):
                pitch = math.radians(rng.uniform(-MAX_PITCH_DEG, MAX_PITCH_DEG))
                roll = math.radians(rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG))
                return replace(pose, heading=wrap_angle_mod(pose.heading), pitch=pitch, roll=roll)
        raise RuntimeError(f"{self.scenario.source}: could not find a collision-free camera pose in {MAX_TRIES} tries")

    def _draw_mode(self, rng: np.random.Generator) -> str:
        return POSE_MODES[int(rng.choice(len(POSE_MODES), p=self.mix))]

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
