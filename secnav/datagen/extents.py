"""Where each landmark falls in an image before any occlusion: its projected extent.

A landmark's extent is the pixel box of its mesh's convex hull projected with the rig's ``K`` and camera
pose, clipped at the near plane; the labeller uses it to skip landmarks that miss the image (frustum
culling), to bound isolation passes, and to measure how much of a landmark the image border cuts off.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from secnav.world.stereo_rig import CameraPose


class Extent(NamedTuple):
    box: np.ndarray  # [x0, y0, x1, y1] in pixel edges, not clipped to the image
    in_frame: float  # the smaller of the fractions of the box's width and of its height inside the image


def in_frame_fraction(boxes: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Per box [x0, y0, x1, y1]: the smaller of the fractions of its width and of its height in the image."""
    clipped = np.clip(boxes, 0.0, size)
    w = np.maximum(clipped[:, 2] - clipped[:, 0], 0.0) / np.maximum(boxes[:, 2] - boxes[:, 0], 1e-9)
    h = np.maximum(clipped[:, 3] - clipped[:, 1], 0.0) / np.maximum(boxes[:, 3] - boxes[:, 1], 1e-9)
    return np.minimum(w, h)


def world_hull(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> np.ndarray:
    """Vertices of mesh geom ``geom``'s convex hull in world coordinates (``data`` after ``mj_forward``)."""
    from scipy.spatial import ConvexHull

    mesh = int(model.geom_dataid[geom])
    start, n = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    local = model.mesh_vert[start : start + n].astype(float)
    world = data.geom_xpos[geom] + local @ data.geom_xmat[geom].reshape(3, 3).T
    return world[ConvexHull(world).vertices]


class LandmarkHulls:
    """The world-frame hulls of static landmark geoms, projected per view."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> None:
        self.hulls = [world_hull(model, data, int(g)) for g in geoms]
        self._points = np.vstack(self.hulls)
        self._starts = np.cumsum([0] + [len(h) for h in self.hulls[:-1]])

    def __len__(self) -> int:
        return len(self.hulls)

    def project(self, pose: CameraPose, K: np.ndarray, near_m: float, width: int, height: int) -> list[Extent | None]:
        """:meth:`project_one` of every landmark (vectorised; the near-plane case per landmark)."""
        cam = (self._points - pose.position) @ pose.rotation_cv
        z = cam[:, 2]
        front = np.logical_or.reduceat(z >= near_m, self._starts)
        back = np.logical_or.reduceat(z < near_m, self._starts)
        uv = cam[:, :2] / np.maximum(z, near_m)[:, None] * K[0, 0] + K[:2, 2]
        lo = np.minimum.reduceat(uv, self._starts, axis=0)
        hi = np.maximum.reduceat(uv, self._starts, axis=0)
        boxes = np.hstack([lo, hi])
        in_frame = in_frame_fraction(boxes, np.array([width, height, width, height], dtype=float))
        out: list[Extent | None] = []
        for k in range(len(self.hulls)):
            if not front[k]:
                out.append(None)
            elif back[k]:
                out.append(self.project_one(k, pose, K, near_m, width, height))
            else:
                out.append(Extent(boxes[k], float(in_frame[k])))
        return out

    def project_one(
        self, k: int, pose: CameraPose, K: np.ndarray, near_m: float, width: int, height: int
    ) -> Extent | None:
        """Landmark ``k``'s extent, or None when it lies entirely behind the near plane."""
        cam = (self.hulls[k] - pose.position) @ pose.rotation_cv
        front, back = cam[cam[:, 2] >= near_m], cam[cam[:, 2] < near_m]
        if len(front) == 0:
            return None
        if len(back):  # clip the hull at the near plane: crossings of front-back segments
            a, b = front[:, None, :], back[None, :, :]
            t = (near_m - a[..., 2]) / (b[..., 2] - a[..., 2])
            front = np.vstack([front, (a + t[..., None] * (b - a)).reshape(-1, 3)])
        uv = front[:, :2] / front[:, 2:3] * K[0, 0] + K[:2, 2]
        box = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
        size = np.array([width, height, width, height], dtype=float)
        return Extent(box, float(in_frame_fraction(box[None, :], size)[0]))
