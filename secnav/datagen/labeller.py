"""Rendering a view and labelling its landmarks from segmentation: :class:`Labeller`, :class:`Box`, :class:`View`.

For each image the scene is updated once and rendered twice: RGB, then segmentation (per-pixel geom).
A landmark's *visible* pixels give its tight box (``x_min .. x_max + 1`` by ``y_min .. y_max + 1`` in
pixel-edge coordinates). Its *unoccluded* silhouette comes from extra segmentation passes in which only
landmark geoms are drawn: landmarks whose projected extents do not overlap share one pass, so a typical
image needs one or two passes of a few milliseconds. A candidate is skipped as

- ``too_far``: the landmark is farther than the label range;
- ``too_small``: the visible box is under ``8 px`` on its shorter side or ``60 px`` in area at
  640x480 (both scaled with the image size: linearly and quadratically);
- ``occluded``: visible pixels / unoccluded silhouette pixels < 0.35 (terrain, obstacles and other
  landmarks all occlude; the image border does not count, as the silhouette is clipped too);
- ``truncated``: less than 25 % of the width or of the height of the landmark's projected extent
  (:mod:`secnav.datagen.extents`) lies inside the image: a sliver at the border (a big landmark cut on
  two sides by a close view is kept);
- ``hidden``: not a box at all, counted for information: a landmark whose projected extent is in
  the image and large enough but that has no visible pixel.

Landmarks whose projected hull misses the image are left out of the scene (MuJoCo draws every geom it is
given, and llvmpipe pays for every triangle).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from secnav.datagen.appearance import Appearance
from secnav.datagen.extents import Extent, LandmarkHulls
from secnav.datagen.poses import ViewPose, view_qpos
from secnav.datagen.scene_lighting import SceneLighting
from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.scenario import Scenario
from secnav.world import geom_groups
from secnav.world import rover as rover_parts
from secnav.world.build import World, root_qpos_address
from secnav.world.stereo_rig import StereoRig

# Box filters at the reference resolution 640x480; scaled with sqrt(W * H / (640 * 480)).
REFERENCE_RESOLUTION = (640, 480)
MIN_BOX_SIDE_PX = 8.0
MIN_BOX_AREA_PX = 60.0
MIN_VISIBLE_FRACTION = 0.35
MIN_IN_FRAME_FRACTION = 0.25
SKIP_REASONS: tuple[str, ...] = ("too_small", "occluded", "truncated", "hidden", "too_far")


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
        """The YOLO label line: class, centre and size normalised by the image size, 6 decimals."""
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
        s = resolution_scale(width, height)
        return cls(min_side_px=MIN_BOX_SIDE_PX * s, min_area_px=MIN_BOX_AREA_PX * s * s, max_range_m=max_range_m)

    def reason(self, box: Box) -> str:
        """Why ``box`` (with visible pixels) is skipped, or "" to keep it."""
        w, h = box.x_max - box.x_min, box.y_max - box.y_min
        if self.max_range_m is not None and box.range_m > self.max_range_m:
            return "too_far"
        if min(w, h) < self.min_side_px or w * h < self.min_area_px:
            return "too_small"
        if box.visible_fraction < self.min_visible_fraction:
            return "occluded"
        if box.in_frame_fraction < self.min_in_frame_fraction:
            return "truncated"
        return ""


def resolution_scale(width: int, height: int) -> float:
    """Linear size of a ``width`` x ``height`` image relative to :data:`REFERENCE_RESOLUTION`."""
    ref_w, ref_h = REFERENCE_RESOLUTION
    return math.sqrt(width * height / (ref_w * ref_h))


class Labeller:
    """Renders left-camera views of a :class:`~secnav.world.build.World` and labels its landmarks.

    It changes the model's lights, headlight, ground material, sky texture and fog while it is
    open (it restores them on :meth:`close`); use its own world or one nothing else renders from.
    """

    def __init__(
        self, world: World, width: int | None = None, height: int | None = None, label_range_m: float | None = None
    ) -> None:
        self.world = world
        self.scenario: Scenario = world.scenario
        m = self.model = world.model
        if np.any(np.isin(m.geom_group, geom_groups.RENDERER_ONLY)):
            raise ValueError(f"geom groups {geom_groups.RENDERER_ONLY} are in use; the labeller needs them free")
        res = m.cam_resolution[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, rover_parts.LEFT_CAMERA)]
        self.width = int(width or res[0])
        self.height = int(height or res[1])
        self.thresholds = Thresholds.for_resolution(self.width, self.height, label_range_m)
        self.data = mujoco.MjData(m)
        self.root_qpos = root_qpos_address(m)
        self._row_index = np.arange(self.height, dtype=np.intp)[:, None]
        self._col_index = np.arange(self.width, dtype=np.intp)[None, :]

        self.lm_geoms = np.array(sorted(world.landmark_geoms), dtype=int)
        self.lm_ids = [world.landmark_geoms[g] for g in self.lm_geoms]
        lms = {lm.id: lm for lm in self.scenario.landmarks}
        self.lm_cls = [lms[i].cls for i in self.lm_ids]
        self.lm_xy = np.array([lms[i].position for i in self.lm_ids], dtype=float)
        self._geom_to_lm = np.full(m.ngeom, -1, dtype=np.int32)
        self._geom_to_lm[self.lm_geoms] = np.arange(len(self.lm_geoms))

        mujoco.mj_forward(m, self.data)  # landmarks are static: their hulls are placed once
        self.hulls = LandmarkHulls(m, self.data, self.lm_geoms)
        self.rig = StereoRig(m, self.width, self.height)
        self.lighting = SceneLighting(world, self.rig)
        self._haze = False

    def set_appearance(self, look: Appearance) -> None:
        self.lighting.apply(look)
        self._haze = look.hazy

    def render_view(self, pose: ViewPose, look: Appearance | None = None) -> View:
        """Render and label the view from ``pose`` (in ``look``, or the appearance last set)."""
        if look is not None:
            self.set_appearance(look)
        m, d = self.model, self.data
        d.qpos[:] = view_qpos(m, self.scenario, pose)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        camera = self.rig.pose(d, "left")
        extents = self.hulls.project(camera, self.rig.K, self.rig.near_clip_m, self.width, self.height)
        # Frustum culling: landmarks whose projected hull misses the image cannot show; leaving them out
        # of the scene saves their vertex work in every pass.
        culled = self.lm_geoms[[e is None or e.in_frame <= 0 for e in extents]]
        self.rig.update_scene(d, "left", hide=culled)
        image = self.rig.render_rgb(fog=self._haze)
        labels = self.rig.render_geom_labels(self._geom_to_lm)
        counts = np.bincount(labels.ravel() + 1, minlength=len(self.lm_geoms) + 1)[1:]
        row_hits, col_hits = self._hits(labels)
        silhouettes = self._silhouettes(np.flatnonzero(counts), extents)
        kept: list[Box] = []
        skipped: list[Box] = []
        for k in range(len(self.lm_geoms)):
            range_m = float(np.hypot(*(self.lm_xy[k] - camera.position[:2])))
            if counts[k] == 0:
                box = self._hidden_box(k, extents[k], range_m)
            else:
                rows, cols = np.flatnonzero(row_hits[k + 1]), np.flatnonzero(col_hits[k + 1])
                sil = max(int(silhouettes.get(k, counts[k])), int(counts[k]))
                box = self._visible_box(k, extents[k], (rows, cols), int(counts[k]), sil, range_m)
            if box is not None:
                (skipped if box.reason else kept).append(box)
        return View(image=image, boxes=kept, skipped=skipped, camera_position=camera.position, qpos=d.qpos.copy())

    def _box(self, k: int, edges: Sequence[int], visible: int, silhouette: int, in_frame: float, range_m: float) -> Box:
        cls = self.lm_cls[k]
        x0, y0, x1, y1 = edges
        return Box(
            self.lm_ids[k], cls, LANDMARK_CLASSES.index(cls), x0, y0, x1, y1, visible, silhouette, in_frame, range_m
        )

    def _visible_box(
        self,
        k: int,
        extent: Extent | None,
        hits: tuple[np.ndarray, np.ndarray],
        visible: int,
        silhouette: int,
        range_m: float,
    ) -> Box:
        """Landmark ``k``'s box around its visible pixels (rows and columns ``hits``), judged by the thresholds."""
        rows, cols = hits
        edges = (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)
        in_frame = extent.in_frame if extent is not None else 1.0
        box = self._box(k, edges, visible, silhouette, in_frame, range_m)
        return replace(box, reason=self.thresholds.reason(box))

    def _hidden_box(self, k: int, extent: Extent | None, range_m: float) -> Box | None:
        """A ``hidden`` record for landmark ``k`` with no visible pixel, if its extent is in view and large enough."""
        if extent is None or extent.in_frame <= 0:
            return None
        box = np.clip(extent.box, 0, [self.width, self.height, self.width, self.height])
        w, h = box[2] - box[0], box[3] - box[1]
        th = self.thresholds
        if min(w, h) < th.min_side_px or w * h < th.min_area_px:
            return None
        edges = tuple(int(v) for v in np.round(box))
        return replace(self._box(k, edges, 0, 0, extent.in_frame, range_m), reason="hidden")

    def _hits(self, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per label + 1: which rows (L + 1, H) and columns (L + 1, W) it has pixels in (one pass each)."""
        n = len(self.lm_geoms) + 1
        lab = labels.astype(np.intp) + 1
        rows = np.bincount((lab * self.height + self._row_index).ravel(), minlength=n * self.height)
        cols = np.bincount((lab * self.width + self._col_index).ravel(), minlength=n * self.width)
        return rows.reshape(n, self.height) > 0, cols.reshape(n, self.width) > 0

    def _silhouettes(self, present: np.ndarray, extents: Sequence[Extent | None]) -> dict[int, int]:
        """Unoccluded silhouette pixel counts of the ``present`` landmarks (isolated passes)."""
        out: dict[int, int] = {}
        for group in self._isolation_groups(present, extents):
            self.rig.update_scene(self.data, "left", only=self.lm_geoms[group])
            labels = self.rig.render_geom_labels(self._geom_to_lm)
            counts = np.bincount(labels.ravel() + 1, minlength=len(self.lm_geoms) + 1)[1:]
            out.update({k: int(counts[k]) for k in group})
        return out

    def _isolation_groups(self, present: np.ndarray, extents: Sequence[Extent | None]) -> list[list[int]]:
        """The ``present`` landmarks in groups whose grown extents do not overlap, largest first (greedy)."""
        full = np.array([0.0, 0.0, self.width, self.height])
        grow = np.array([-1, -1, 1, 1])  # a pixel of margin: extents touching the same pixel are not apart
        boxes = {}
        for k in present:
            ext = extents[int(k)]
            boxes[int(k)] = full if ext is None else np.clip(ext.box + grow, 0, full[2:].tolist() * 2)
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
        return groups

    def close(self) -> None:
        if self.rig is None:
            return
        self.lighting.restore()
        self.rig.close()
        self.rig = None  # type: ignore[assignment]

    def __enter__(self) -> Labeller:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
