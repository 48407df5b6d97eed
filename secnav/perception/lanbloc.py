"""LanBLoc, the paper's "Landmark Based Localization": a stereo pair in, a position fix out.

One call of :class:`LanBLoc` runs, on the pair and nothing else (no MuJoCo here):

1. **detect** landmarks in the left image (:mod:`secnav.perception.detector`, YOLO on onnxruntime); one
   detection per class is kept, the highest-scoring, because the landmark database has no two landmarks of a
   class within twice the detection range (the battlefield generator guarantees it);
2. **disparity**: SGBM over the boxes only (:func:`secnav.perception.stereo.disparity`, per matching scale);
3. **ranges**: range and bearing from the left camera to each landmark's axis
   (:func:`secnav.perception.stereo.landmark_range`), then moved to the rover's reference point with the rig's
   calibration (:attr:`RigCalibration.camera_xy_body`);
4. **identity**: a class names one or a few landmarks of the database. Among the candidates (those within
   :attr:`LanBLocConfig.prior_radius_m` of the prior position when the caller has one), the assignment whose
   landmark layout best matches the measured ranges and bearings (a 2-D rigid fit, RMS residual) is chosen;
   a layout that fits no assignment within :attr:`LanBLocConfig.identity_gate_m` gives "no fix";
5. **trilateration**: weighted linear least squares refined by L-BFGS-B within the map bounds
   (:func:`secnav.perception.trilateration.trilaterate`), with each range's sigma from stereo geometry and the
   class's shape model; 2 landmarks or a collinear layout give :class:`~secnav.perception.trilateration.NoFix`;
6. **heading** (extra, not in the paper): with the fix known, each landmark's world bearing minus its measured
   bearing is a heading sample; their circular mean is reported with its standard deviation. Landmarks whose
   box touches the image's side border are left out while any other is left.

With ``LanBLocConfig(fix_method="resection")`` steps 5-6 are one: the pose from ranges and bearings together
(:func:`secnav.perception.resection.resect`; bearings of boxes cut by the side border left out).

Steps 1 (one detection per class) and 4-6 are :class:`~secnav.perception.identification.LandmarkIdentifier`'s,
which the sensor model shares; steps 2-3 are :func:`secnav.perception.stereo.ranges_for_detections`.

The result carries per-stage wall times (``detect``, ``disparity``, ``ranges``, ``trilateration``: the fix stage,
whichever the fix method). :meth:`LanBLoc.measure` (steps 1-3) and :meth:`LanBLoc.locate` (the rest) can be called
apart, e.g. to locate the same measurements with two fix methods.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from secnav.perception import stereo
from secnav.perception.detector import Detection, Detector
from secnav.perception.identification import LanBLocConfig, LandmarkIdentifier, LandmarkRef, Prior
from secnav.perception.results import LanBLocResult
from secnav.perception.rig import RigCalibration
from secnav.perception.stereo import LandmarkSize, NoRange, RangeBearing, StereoConfig
from secnav.perception.trilateration import Bounds

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario


@dataclass(frozen=True)
class Measured:
    """Steps 1-3 of one call: the detections, their candidates, ranges and bearings, timings, disparity."""

    detections: list[Detection]
    candidates: list[list[LandmarkRef]]
    measured: list[RangeBearing | NoRange]  # from the rover's reference point
    image_width: int
    timings: dict[str, float]
    disparity: np.ndarray | None
    elapsed_s: float  # wall time of steps 1-3 together


class LanBLoc:
    """The localisation pipeline; build once per rig and map, call once per stereo pair.

    Parameters
    ----------
    landmarks
        The landmark database.
    bounds
        Map bounds (xmin, ymin, xmax, ymax) for the L-BFGS-B refinement.
    rig
        The stereo rig's calibration.
    detector
        Any :class:`~secnav.perception.detector.Detector` (default: the committed ONNX weights).
    landmark_sizes
        Class name -> :class:`~secnav.perception.stereo.LandmarkSize` (heights, footprints, fitted offsets);
        default: the fitted ``sim/assets/stereo_params.json`` for the rig's resolution.
    stereo_config, config
        :class:`~secnav.perception.stereo.StereoConfig` and :class:`LanBLocConfig`.
    """

    def __init__(
        self,
        landmarks: Sequence[LandmarkRef],
        bounds: Bounds,
        rig: RigCalibration,
        detector: Detector | None = None,
        landmark_sizes: Mapping[str, LandmarkSize] | None = None,
        stereo_config: StereoConfig | None = None,
        config: LanBLocConfig | None = None,
    ) -> None:
        if detector is None:
            from secnav.perception.detector import OnnxDetector

            detector = OnnxDetector()
        params = None
        if landmark_sizes is None or stereo_config is None:
            params = stereo.load_stereo_params(resolution=rig.image_size)
        self.identifier = LandmarkIdentifier(landmarks, bounds, config)
        self.rig = rig
        self.detector = detector
        self.landmark_sizes = dict(landmark_sizes if landmark_sizes is not None else params.landmark_sizes)
        self.stereo_config = stereo_config if stereo_config is not None else params.apply(StereoConfig())

    @property
    def landmarks(self) -> tuple[LandmarkRef, ...]:
        return self.identifier.landmarks

    @property
    def bounds(self) -> tuple[float, ...]:
        return self.identifier.bounds

    @property
    def config(self) -> LanBLocConfig:
        return self.identifier.config

    @classmethod
    def from_scenario(cls, scenario: Scenario, rig: RigCalibration | None = None, **kwargs) -> LanBLoc:
        """LanBLoc on a :class:`secnav.description.scenario.Scenario`'s landmark database, bounds and camera."""
        cam = scenario.camera
        rig = rig or RigCalibration.from_camera(cam.resolution, cam.fovy_deg, cam.baseline_m)
        identifier = LandmarkIdentifier.from_scenario(scenario, kwargs.pop("config", None))
        resized = [lm.id for lm in scenario.landmarks if lm.size is not None]
        if resized and "landmark_sizes" not in kwargs:
            # The fitted shape offsets and the size check are per class at the asset's own height.
            raise ValueError(f"landmarks {resized} override their class's height; pass landmark_sizes fitted for them")
        return cls(identifier.landmarks, identifier.bounds, rig, config=identifier.config, **kwargs)

    def measure(self, left: np.ndarray, right: np.ndarray, prior: Prior | None = None) -> Measured:
        """Steps 1-3 (detect, disparity, ranges) on one rectified stereo pair."""
        ident = self.identifier
        t0 = time.perf_counter()
        detections = ident.best_per_class(self.detector(left))
        t1 = time.perf_counter()
        candidates = [ident.candidates(d.cls, prior) for d in detections]
        stereo_ranges = stereo.ranges_for_detections(
            left,
            right,
            detections,
            self.rig.K,
            self.rig.baseline_m,
            self.stereo_config,
            self.landmark_sizes,
            [ident.view_azimuth(c, prior) for c in candidates],
        )
        measured = [
            rb.from_body_origin(self.rig.camera_xy_body) if isinstance(rb, RangeBearing) else rb
            for rb in stereo_ranges.ranges
        ]
        timings = {"detect": t1 - t0, "disparity": stereo_ranges.disparity_s, "ranges": stereo_ranges.ranges_s}
        elapsed = time.perf_counter() - t0
        return Measured(
            detections, candidates, measured, left.shape[1], timings, stereo_ranges.merged_disparity(), elapsed
        )

    def locate(self, m: Measured, identifier: LandmarkIdentifier | None = None) -> LanBLocResult:
        """Steps 4-6 on :meth:`measure`'s output, with this pipeline's identifier or another (e.g. another
        :attr:`LanBLocConfig.fix_method` on the same measurements)."""
        ident = identifier or self.identifier
        t2 = time.perf_counter()
        located = ident.locate(m.detections, m.measured, m.candidates, image_width=m.image_width)
        t3 = time.perf_counter()
        timings = {**m.timings, "trilateration": t3 - t2, "total": m.elapsed_s + (t3 - t2)}
        return LanBLocResult(
            located.fix, located.observations, located.heading, located.heading_sigma, timings, disparity=m.disparity
        )

    def __call__(self, left: np.ndarray, right: np.ndarray, prior: Prior | None = None) -> LanBLocResult:
        """Localise from one rectified stereo pair; ``prior`` (x, y, heading) narrows the identity search."""
        return self.locate(self.measure(left, right, prior))
