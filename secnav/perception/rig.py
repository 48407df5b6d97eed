"""What the rover knows about its own stereo rig: intrinsics, baseline, the left camera's place on the body."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from secnav.description import camera
from secnav.description.rover_geometry import left_camera_xy


@dataclass(frozen=True)
class RigCalibration:
    """The rig's calibration: left-camera intrinsics ``K``, baseline, left camera (x, y) on the body, image size.

    LanBLoc ranges from the left camera and moves the ranges to the body origin with ``camera_xy_body``; the
    sensor model takes its field of view from ``K`` and ``image_size`` (width, height).
    """

    K: np.ndarray
    baseline_m: float
    camera_xy_body: tuple[float, float] = left_camera_xy()
    image_size: tuple[int, int] = (640, 480)  # width, height

    @classmethod
    def from_camera(
        cls,
        resolution: tuple[int, int],
        fovy_deg: float,
        baseline_m: float,
        camera_xy_body: tuple[float, float] | None = None,
    ) -> RigCalibration:
        """The calibration of a MuJoCo camera (square pixels, centred principal point); ``camera_xy_body``
        defaults to the rover's left camera (:func:`secnav.description.rover_geometry.left_camera_xy`)."""
        w, h = resolution
        xy = left_camera_xy() if camera_xy_body is None else camera_xy_body
        return cls(camera.intrinsics(w, h, fovy_deg), float(baseline_m), (float(xy[0]), float(xy[1])), (int(w), int(h)))

    @property
    def horizontal_fov_rad(self) -> float:
        """The full horizontal field of view, from the focal length and the image width."""
        return camera.horizontal_fov_from_focal(self.image_size[0], float(self.K[0, 0]))
