"""The stereo rig: two off-screen cameras on the rover's mast, and the one renderer of secnav's images.

Intrinsics follow MuJoCo's pinhole: square pixels, principal point at the image centre,
``f = (H / 2) / tan(fovy / 2)``. Camera poses are MuJoCo's: the optical axis is the camera's -z,
+y is image-up, so the OpenCV camera frame (x right, y down, z forward) is ``R @ diag(1, -1, -1)``.

The rig owns its OpenGL context, ``MjrContext`` and ``MjvScene`` (the pieces ``mujoco.Renderer`` hides)
because the dataset labeller needs more than ``mujoco.Renderer`` offers: several renders of one scene
update (RGB with fog, then segmentation), scenes with chosen geoms left out or drawn alone, and texture
re-uploads after the model's texture data changed. The plain renders (:meth:`StereoRig.render`,
:meth:`~StereoRig.render_depth`, :meth:`~StereoRig.render_segmentation`) make the same OpenGL calls
``mujoco.Renderer`` makes, so their pixels are the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from secnav.description.camera import intrinsics
from secnav.world import geom_groups
from secnav.world import rover as rover_parts

# OpenCV/pinhole convention from MuJoCo's camera frame: flip y and z.
CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])
MAX_SCENE_GEOMS = 10_000  # mujoco.Renderer's default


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


def _isolation_option() -> mujoco.MjvOption:
    """Scene options that draw only geoms in :data:`~secnav.world.geom_groups.ISOLATED` (no sites either)."""
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[geom_groups.ISOLATED] = 1
    option.sitegroup[:] = 0
    return option


class StereoRig:
    """Renders the rover's left/right cameras; use as a context manager or call :meth:`close`.

    One OpenGL context serves both cameras and all render modes. The one-call renders (:meth:`render`,
    :meth:`render_depth`, :meth:`render_segmentation`) build the scene themselves; for several renders of
    one scene, call :meth:`update_scene` and then :meth:`render_rgb` and :meth:`render_geom_labels`.
    """

    _gl: mujoco.GLContext | None = None  # so that close() works on a rig whose __init__ failed
    _context: mujoco.MjrContext | None = None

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
        buffer = (int(model.vis.global_.offwidth), int(model.vis.global_.offheight))
        if self.width > buffer[0] or self.height > buffer[1]:
            raise ValueError(f"{self.width}x{self.height} exceeds the model's offscreen buffer {buffer[0]}x{buffer[1]}")
        self._camera_names = {"left": left, "right": right}
        self._static = np.flatnonzero(model.geom_group == geom_groups.STATIC)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._pixels = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._scene = mujoco.MjvScene(model=model, maxgeom=MAX_SCENE_GEOMS)
        self._options = {False: mujoco.MjvOption(), True: _isolation_option()}
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._gl = mujoco.GLContext(self.width, self.height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR

    # -- geometry ---------------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.width, self.height, float(self.model.cam_fovy[self._left]))

    @property
    def focal_px(self) -> float:
        return float(self.K[0, 0])

    @property
    def near_clip_m(self) -> float:
        """Distance of the near clipping plane: nothing closer to a camera is drawn."""
        return float(self.model.vis.map.znear * self.model.stat.extent)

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

    # -- one-call renders -------------------------------------------------------------------
    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Left and right RGB images, uint8 (H, W, 3)."""
        hidden = self._outside_view(data)
        self.update_scene(data, "left", hide=hidden)
        left = self.render_rgb()
        self.update_scene(data, "right", hide=hidden)
        return left, self.render_rgb()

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
        self.update_scene(data, side)
        # Drawn in segment mode, as mujoco.Renderer draws depth: it makes far depths more exact.
        self._draw(segment=True)
        depth = np.empty((self.height, self.width), dtype=np.float32)
        mujoco.mjr_readPixels(None, depth, self._rect, self._context)
        return self._metric_depth(depth[::-1])  # OpenGL rows are bottom-up

    def _metric_depth(self, window_z: np.ndarray) -> np.ndarray:
        """Metric z-depth from the reversed-Z depth buffer of a perspective camera (the rig's are), as
        ``mujoco.Renderer`` computes it."""
        extent = self.model.stat.extent
        znear = np.float32(self.model.vis.map.znear * extent)  # float32, as glFrustum computes
        zfar = np.float32(self.model.vis.map.zfar * extent)
        c_coef = -(zfar + znear) / (zfar - znear)
        d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)  # the reversed-Z transform of the projection
        d_coef = np.float32(-0.5) * d_coef
        return (d_coef / (window_z.astype(np.float64) + c_coef)).astype(np.float32)

    def render_segmentation(self, data: mujoco.MjData, side: str = "left") -> np.ndarray:
        """Per-pixel (object id, object type), int32 (H, W, 2); (-1, -1) where nothing was hit."""
        self.update_scene(data, side)
        segid = self._render_segment_ids()
        table = np.full((self._scene.ngeom + 1, 2), -1, dtype=np.int32)
        for g in self._scene.geoms[: self._scene.ngeom]:
            if g.segid != -1:
                table[g.segid + 1] = (g.objid, g.objtype)
        return table[segid]

    # -- one scene, several renders ----------------------------------------------------------
    def update_scene(
        self,
        data: mujoco.MjData,
        side: str = "left",
        *,
        hide: np.ndarray | None = None,
        only: np.ndarray | None = None,
    ) -> None:
        """Build the scene ``side``'s camera sees in ``data``; the ``render_*`` methods without ``data`` draw it.

        ``hide``: geom ids left out of the scene. ``only``: draw these geoms and nothing else (no terrain,
        no sites). Either moves the geoms to a free geom group for the update only; the model is unchanged
        after the call.
        """
        groups = self.model.geom_group
        touched = [np.asarray(v, dtype=np.intp).ravel() for v in (hide, only) if v is not None]
        ids = np.concatenate(touched) if touched else np.zeros(0, dtype=np.intp)
        saved = groups[ids].copy()
        try:
            if hide is not None:
                groups[hide] = geom_groups.CULLED
            if only is not None:
                groups[only] = geom_groups.ISOLATED
            self._camera.fixedcamid = self.camera_id(side)
            option = self._options[only is not None]
            scene = self._scene
            mujoco.mjv_updateScene(self.model, data, option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
        finally:
            groups[ids] = saved

    def render_rgb(self, fog: bool = False) -> np.ndarray:
        """RGB uint8 (H, W, 3) of the current scene; ``fog``: with the model's fog (``vis.map.fogstart`` ..)."""
        self._draw(segment=False, fog=fog)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        return np.flipud(self._pixels).copy()

    def render_geom_labels(self, labels: np.ndarray | None = None) -> np.ndarray:
        """Per pixel of the current scene: ``labels[g]`` where geom ``g`` is drawn (``g`` by default), else -1.

        int32 (H, W); -1 for the sky and for anything drawn that is not a geom.
        """
        segid = self._render_segment_ids()
        table = np.full(self._scene.ngeom + 1, -1, dtype=np.int32)
        geom = int(mujoco.mjtObj.mjOBJ_GEOM)
        for i in range(self._scene.ngeom):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == geom:
                table[g.segid + 1] = g.objid if labels is None else labels[g.objid]
        return table[segid]

    def upload_texture(self, texture_id: int) -> None:
        """Send texture ``texture_id`` to the GPU again, after its ``model.tex_data`` changed."""
        self._gl.make_current()
        mujoco.mjr_uploadTexture(self.model, self._context, texture_id)

    def _render_segment_ids(self) -> np.ndarray:
        """Per pixel of the current scene: scene ``segid + 1``, 0 where nothing was hit (row 0 at the top)."""
        self._draw(segment=True)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._context)
        rgb = self._pixels[::-1]  # OpenGL rows are bottom-up
        if self._scene.ngeom < 255:  # segid + 1 fits the red channel
            return rgb[..., 0]
        return rgb[..., 0].astype(np.int32) | (rgb[..., 1].astype(np.int32) << 8) | (rgb[..., 2].astype(np.int32) << 16)

    def _draw(self, segment: bool, fog: bool = False) -> None:
        if self._context is None:
            raise RuntimeError("the rig is closed")
        flags, saved = self._scene.flags, self._scene.flags.copy()
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segment
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segment
        flags[mujoco.mjtRndFlag.mjRND_FOG] = fog and not segment
        try:
            self._gl.make_current()
            mujoco.mjr_render(self._rect, self._scene, self._context)
        finally:
            np.copyto(flags, saved)

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> StereoRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
