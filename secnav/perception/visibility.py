"""Which landmarks the left camera sees from a pose: field of view, detection range, 2-D line of sight.

The sensor model draws its detections among these landmarks, and the perception survey scores LanBLoc on
them, so both count a landmark as visible by the same rule. Line of sight is
:func:`secnav.description.geometry.clear_sight` against the scenario's footprints
(:class:`~secnav.description.geometry.Blockers`): landmark footprint discs, cylinder discs and box
rectangles, whatever their height.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from secnav.description.geometry import Blockers, clear_sight, wrap_angle_mod
from secnav.perception.identification import LandmarkRef
from secnav.perception.stereo import LandmarkSize, load_stereo_params

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario

DEFAULT_FOOTPRINT_IN_VIEW = 0.0  # the landmark's axis inside the field of view, the battlefield's own guarantee:
# the detector and stereo use landmarks cut by the border (the stereo pads the left border, the training data
# keeps boxes >= 25 % inside); the fitted p_detect says how often such a landmark is in fact ranged
DEFAULT_FOV_MARGIN_RAD = 0.01  # ~4 px at 640x480, 60 deg fovy: a box this far inside the border is not cut

Visible = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def scaled_sizes(scenario: Scenario, landmark_sizes: Mapping[str, LandmarkSize] | None = None) -> list[LandmarkSize]:
    """Each landmark's (height, footprint radius), its class's scaled by its ``size`` override if any.

    ``landmark_sizes`` defaults to the fitted ``sim/assets/stereo_params.json`` for the scenario's camera
    resolution, whose heights and footprints are the asset manifest's.
    """
    if landmark_sizes is None:
        landmark_sizes = load_stereo_params(resolution=tuple(scenario.camera.resolution)).landmark_sizes
    out = []
    for lm in scenario.landmarks:
        if lm.cls not in landmark_sizes:
            raise ValueError(f"landmark {lm.id!r}: class {lm.cls!r} has no size; known: {sorted(landmark_sizes)}")
        s = landmark_sizes[lm.cls]
        k = 1.0 if lm.size is None else lm.size / s.height_m
        out.append(LandmarkSize(height_m=s.height_m * k, footprint_radius_m=s.footprint_radius_m * k))
    return out


def blockers_from_scenario(
    scenario: Scenario,
    landmark_sizes: Mapping[str, LandmarkSize] | None = None,
    include_obstacles: bool = True,
) -> Blockers:
    """The scenario's sight-line blockers: landmark footprint discs (owned by their landmark), cylinder discs,
    box rectangles. ``landmark_sizes``: see :func:`scaled_sizes`."""
    sizes = scaled_sizes(scenario, landmark_sizes)
    discs = [(tuple(lm.position), s.footprint_radius_m, lm.id) for lm, s in zip(scenario.landmarks, sizes, strict=True)]
    polygons = []
    if include_obstacles:
        for ob in scenario.obstacles:
            if ob.shape == "cylinder":
                discs.append((tuple(ob.position), float(ob.size[0]), ""))
            else:
                polygons.append(ob.outline())
    return Blockers.build(discs, polygons)


class Visibility:
    """A landmark database seen through ``blockers`` by a camera: its arrays built once, queried per pose.

    A landmark is visible from a pose (x, y, θ) when

    - its axis is within ``max_range_m`` of the rover's reference point (the pose's point);
    - seen from the left camera (at ``camera_xy_body`` in the body frame, looking along +x), its footprint
      lies inside the horizontal field of view with ``margin_rad`` to spare:
      ``|bearing| + k · asin(r / d) <= hfov/2 − margin_rad`` with ``k = footprint_in_view`` (1: the whole
      footprint, so its box is not cut by the image border; 0: only its axis, as the battlefield generator's
      visibility guarantee counts), ``r`` the landmark's own disc in ``blockers`` (0 if it has none); a
      camera inside the disc sees nothing of it;
    - the segment from the camera to its axis is clear (:func:`secnav.description.geometry.clear_sight`).
    """

    def __init__(
        self,
        landmarks: Sequence[LandmarkRef],
        blockers: Blockers,
        hfov_rad: float,
        max_range_m: float,
        camera_xy_body: Sequence[float],
        margin_rad: float = DEFAULT_FOV_MARGIN_RAD,
        footprint_in_view: float = DEFAULT_FOOTPRINT_IN_VIEW,
    ) -> None:
        self.landmarks = tuple(landmarks)
        self.blockers = blockers
        self.hfov_rad = float(hfov_rad)
        self.max_range_m = float(max_range_m)
        self.camera_xy_body = (float(camera_xy_body[0]), float(camera_xy_body[1]))
        self.margin_rad = float(margin_rad)
        self.footprint_in_view = float(footprint_in_view)
        self.landmark_xy = np.array([lm.position for lm in self.landmarks], dtype=float).reshape(-1, 2)
        self.own_radius, self.own_disc = blockers.own_discs([lm.id for lm in self.landmarks])
        # The footprint term drops out exactly when its weight is 0 and every radius is finite.
        self._axis_only = self.footprint_in_view == 0.0 and bool(np.isfinite(self.own_radius).all())

    def indices(self, pose: Sequence[float]) -> Visible:
        """Indices of the visible landmarks, their range and bearing from the reference point, and their
        distance and bearing from the camera."""
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        bx, by = self.camera_xy_body
        cam = np.array([x + c * bx - s * by, y + s * bx + c * by])
        lm_xy, lm_r = self.landmark_xy, self.own_radius
        dx, dy = lm_xy[:, 0] - x, lm_xy[:, 1] - y
        rng = np.hypot(dx, dy)
        v = lm_xy - cam
        d_cam = np.hypot(v[:, 0], v[:, 1])
        b_cam = wrap_angle_mod(np.arctan2(v[:, 1], v[:, 0]) - th)
        if self._axis_only:  # k = 0: 0 * half is +0.0 (half is finite), and |bearing| + 0.0 is |bearing|
            in_view = np.abs(b_cam) <= self.hfov_rad / 2 - self.margin_rad
        else:
            half = np.arcsin(np.minimum(1.0, lm_r / np.maximum(d_cam, 1e-9)))
            in_view = np.abs(b_cam) + self.footprint_in_view * half <= self.hfov_rad / 2 - self.margin_rad
        idx = np.nonzero((rng <= self.max_range_m) & in_view & (d_cam > lm_r))[0]
        idx = idx[clear_sight(cam, lm_xy[idx], self.blockers, self.own_disc[idx])]
        bearing = wrap_angle_mod(np.arctan2(dy[idx], dx[idx]) - th)
        return idx, rng[idx], bearing, d_cam[idx], b_cam[idx]

    def __call__(self, pose: Sequence[float]) -> list[tuple[LandmarkRef, float, float]]:
        """``(landmark, range_m, bearing_rad)`` of each visible landmark, in the database's order: range and
        bearing from the reference point, the bearing counter-clockwise from the body's +x axis (as LanBLoc
        reports them)."""
        idx, rng, bearing, _, _ = self.indices(pose)
        return [(self.landmarks[i], float(r), float(b)) for i, r, b in zip(idx, rng, bearing, strict=True)]
