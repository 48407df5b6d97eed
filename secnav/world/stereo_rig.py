"""The stereo rig: two off-screen cameras on the rover's mast, rendered with ``mujoco.Renderer``.

Intrinsics follow MuJoCo's pinhole: square pixels, principal point at the image centre,
``f = (H / 2) / tan(fovy / 2)``. Camera poses are MuJoCo's: the optical axis is the camera's -z,
+y is image-up, so the OpenCV camera frame (x right, y down, z forward) is ``R @ diag(1, -1, -1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from secnav.description.camera import intrinsics
from secnav.world import rover as rover_parts

# OpenCV/pinhole convention from MuJoCo's camera frame: flip y and z.
CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])
# Landmarks and obstacles (geom group 1) outside the view are moved to this group, which MuJoCo's
# default visual options do not draw: llvmpipe pays for every triangle, even behind the camera.
CULLED_GROUP = 5
STATIC_GROUP = 1


@dataclass(frozen=True)
class CameraPose:
    """A camera's world pose: ``position`` and ``rotation`` (columns = camera x, y, z axes, MuJoCo)."""

    position: np.ndarray
    rotation: np.ndarray

    @property
    def rotation_cv(self) -> np.ndarray:
        """Rotation whose columns are the OpenCV camera axes (x right, y down, z forward) in world."""
        return self.rotation @ CV_FROM_MJ

    def world_to_pixel(self, K: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points (N, 3) to pixels (N, 2) (u right, v down, pixel centres at +0.5); also z-depth."""
        pts = np.atleast_2d(points)
        cam = (pts - self.position) @ self.rotation_cv
        z = cam[:, 2]
        uv = (cam[:, :2] / z[:, None]) @ K[:2, :2].T + K[:2, 2]
        return uv, z


class StereoRig:
    """Renders the rover's left/right cameras; use as a context manager or call :meth:`close`.

    One ``mujoco.Renderer`` serves both cameras and all render modes, so a rig owns exactly one
    GL context.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int | None = None,
        height: int | None = None,
        left: str = rover_parts.LEFT_CAMERA,
        right: str = rover_parts.RIGHT_CAMERA,
    ) -> None:
        self.model = model
        self._left = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, left)
        self._right = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, right)
        if self._left < 0 or self._right < 0:
            raise ValueError(f"model has no cameras named {left!r} and {right!r}")
        res = model.cam_resolution[self._left]
        self.width = int(width if width is not None else res[0])
        self.height = int(height if height is not None else res[1])
        self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        self._camera_names = {"left": left, "right": right}
        self._static = np.flatnonzero(model.geom_group == STATIC_GROUP)

    # -- geometry ---------------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.width, self.height, float(self.model.cam_fovy[self._left]))

    @property
    def focal_px(self) -> float:
        return float(self.K[0, 0])

    @property
    def baseline(self) -> float:
        """Distance between the two optical centres, in metres."""
        return float(np.linalg.norm(self.model.cam_pos[self._left] - self.model.cam_pos[self._right]))

    def set_baseline(self, baseline_m: float) -> None:
        """Slide the right camera along the bar; the left (reference) camera does not move."""
        if not 0.0 < baseline_m <= 2.0:
            raise ValueError(f"baseline_m must be in (0, 2] m, got {baseline_m}")
        direction = np.array([0.0, -1.0, 0.0])  # the right camera sits on the rover's -y side
        self.model.cam_pos[self._right] = self.model.cam_pos[self._left] + baseline_m * direction

    def camera_id(self, side: str) -> int:
        return {"left": self._left, "right": self._right}[side]

    def pose(self, data: mujoco.MjData, side: str = "left") -> CameraPose:
        """World pose of a camera (needs ``mj_forward``/``mj_step`` to have run on ``data``)."""
        cid = self.camera_id(side)
        return CameraPose(data.cam_xpos[cid].copy(), data.cam_xmat[cid].reshape(3, 3).copy())

    # -- rendering --------------------------------------------------------------------------
    def _update(self, data: mujoco.MjData, side: str) -> None:
        self._renderer.update_scene(data, camera=self.camera_id(side))

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Left and right RGB images, uint8 (H, W, 3)."""
        hidden = self._outside_view(data)
        groups = self.model.geom_group[hidden].copy()
        self.model.geom_group[hidden] = CULLED_GROUP
        try:
            self._update(data, "left")
            left = self._renderer.render().copy()
            self._update(data, "right")
            right = self._renderer.render().copy()
        finally:
            self.model.geom_group[hidden] = groups
        return left, right

    def _outside_view(self, data: mujoco.MjData) -> np.ndarray:
        """Ids of static geoms whose bounding spheres lie wholly outside both cameras' frusta."""
        if self._static.size == 0:
            return self._static
        pose = self.pose(data, "left")
        # Test against the left camera's frustum with spheres grown by the baseline: it covers the right one.
        centres = (data.geom_xpos[self._static] - pose.position) @ pose.rotation_cv
        radius = self.model.geom_rbound[self._static] + self.baseline
        fx, fy = self.K[0, 0], self.K[1, 1]
        outside = centres[:, 2] < -radius
        for half, f, axis in ((self.width / 2, fx, 0), (self.height / 2, fy, 1)):
            a = math.atan2(half, f)
            c, s = math.cos(a), math.sin(a)
            for sign in (1.0, -1.0):  # the two side planes: z sin(a) - (+-u) cos(a) >= 0 inside
                outside |= centres[:, 2] * s - sign * centres[:, axis] * c < -radius
        return self._static[outside]

    def render_depth(self, data: mujoco.MjData, side: str = "left") -> np.ndarray:
        """Ground-truth z-depth (along the optical axis) in metres, float32 (H, W)."""
        self._renderer.enable_depth_rendering()
        try:
            self._update(data, side)
            return self._renderer.render().astype(np.float32)
        finally:
            self._renderer.disable_depth_rendering()

    def render_segmentation(self, data: mujoco.MjData, side: str = "left") -> np.ndarray:
        """Per-pixel (object id, object type), int32 (H, W, 2); id -1 where nothing was hit."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._update(data, side)
            return self._renderer.render().copy()
        finally:
            self._renderer.disable_segmentation_rendering()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> StereoRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
