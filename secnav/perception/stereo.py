"""Stereo ranges to detected landmarks: disparity (OpenCV SGBM + sub-pixel refinement) -> range and bearing.

This is the distance step of the paper's LanBLoc algorithm (preprocess the pair, "crop the landmark region
patch from the depth map, aggregate depth levels to obtain the distance"), done so that the range refers to
what trilateration needs: the horizontal distance from the left (reference) camera's centre to the landmark's
vertical axis, i.e. to its (x, y) position in the landmark database.

Runtime code: images and numbers in, ranges out. No MuJoCo here, so it runs on any rectified pair.

Pipeline
--------
1. **Preprocess** (:class:`PreprocessConfig`): optional gray-world white balance, min-max or CLAHE
   normalisation and an unsharp mask, as the paper lists them; each computed on both images with shared
   statistics where that keeps them photometrically consistent. All off by default: on rendered pairs none
   improved the ranges (``benchmarks/stereo.py --preprocess``: every switch within ±0.1 percentage points of
   the median error per bin, sharpening worse at 40-60 m); a real rig may want white balance.
2. **Disparity** (:func:`disparity`): SGBM (3-way) on the grey pair, only over the rows and columns the boxes
   need (plus the ``numDisparities`` columns of left context SGBM needs); large (close) boxes at half
   resolution (:attr:`StereoConfig.coarse_box_px`). Textureless pixels (sky) are invalidated, since SGBM
   fills them with the disparity of their border. Then a Lucas-Kanade sub-pixel refinement
   (:func:`refine_disparity`): SGBM's own sub-pixel step (a parabola through three matching costs)
   "pixel-locks", i.e. its fractional parts cluster at 0, a -0.06 to -0.3 px bias on a landmark at 40-60 m
   (2-3 px of disparity), 3-10 % of range. After refinement the median disparity error on landmark surfaces
   is within ±0.02 px in every range bin (``pix d err`` in the benchmark), so no further disparity correction
   is fitted (:attr:`StereoConfig.disparity_correction` stays available for a real rig).
3. **Range** (:func:`landmark_range`): valid disparities inside the shrunk box become per-pixel horizontal
   ranges; the landmark is separated from the ground and sky behind it (a landmark is the nearest large thing
   in its box, once anything nearer than its known height allows is set aside as an occluder) by a depth gate
   anchored at a low percentile of the ranges and as deep as the class's footprint; the gated mask is eroded
   to drop silhouette pixels; the median of the rest is the surface range. A per-class surface-to-axis offset
   (:class:`LandmarkSize`), fitted on renders, turns it into the range to the axis; the bearing is the ray
   through the gated pixels' mean column. A box whose height disagrees with the class's height at that range
   gives :class:`NoRange` (``size_mismatch``), the guard against gross mismatches (periodic texture).

Accuracy (``benchmarks/stereo.py``, 640x480, 0.30 m baseline, 12 classes, views not used for the fit): median
|range error| 1.1 % at 3-10 m, 0.6 % at 10-20 m, 0.6 % at 20-40 m, 0.9 % at 40-60 m; 95th percentiles 6.4,
3.0, 1.6 and 3.7 %. Close up the error is the shape (how far the visible surface is from the axis depends on
the view of an elongated landmark: pass ``view_azimuth_rad`` to use the fitted azimuth term); far away it is
the disparity (~0.03 px). At 320x240 (its own calibration) the far bins are about 2x and 5x worse.

Conventions: images are rectified, left is the reference; disparity ``d = x_left - x_right`` in pixels,
``Z = f B / d``; pixel ``(i, j)`` (column, row) has its centre at ``(i + 0.5, j + 0.5)``, as in
``K``'s principal point ``(W / 2, H / 2)``; boxes are ``(x1, y1, x2, y2)`` in the same continuous pixel
coordinates (x2, y2 exclusive edges). Camera frame: x right, y down, z forward; the rover's y axis is the
camera's -x, so a positive bearing is to the left (counter-clockwise seen from above), as in the world frame.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Protocol

import cv2
import numpy as np

from secnav.description.catalog import LandmarkAsset, load_manifest
from secnav.description.resources import RANGE_SIGMA, STEREO_PARAMS
from secnav.perception.range_sigma import load_range_sigma

Box = tuple[float, float, float, float]  # x1, y1, x2, y2 in pixels (continuous coordinates)
NoRangeCode = Literal["empty_box", "outside_image", "too_few_valid", "size_mismatch"]

"""Committed fitted parameters (disparity correction, per-class axis offsets); see :func:`load_stereo_params`."""

# A box edge this close to the image's border (a share of the image width: 4 px at 640) counts as cut by it. The
# detector's box regression leaves the edge of a silhouette that the border cuts up to ~4 px inside the image
# (rendered battlefield views at 640x480: median 0.3 px, largest 3.9 px over 173 cut boxes, measured by
# benchmarks/border_margin.py), so a 1 px rule missed one cut box in five, whose bearing, pulled towards the image,
# was then trusted.
BORDER_MARGIN_FRACTION = 1.0 / 160.0


def cut_by_side_border(box: Box, width: int) -> bool:
    """Whether ``box`` reaches the left or right border of an image ``width`` px wide (within
    :data:`BORDER_MARGIN_FRACTION`): the box then shows part of its landmark, so its centre is no bearing."""
    m = BORDER_MARGIN_FRACTION * width
    return not (box[0] > m and box[2] < width - m)


def cut_by_top_or_bottom(box: Box, width: int, height: int) -> bool:
    """Whether ``box`` reaches the top or bottom border of a ``width`` x ``height`` image (the same margin in
    pixels as :func:`cut_by_side_border`): its height is then not the landmark's."""
    m = BORDER_MARGIN_FRACTION * width
    return not (box[1] > m and box[3] < height - m)


def set_opencv_threads(n: int) -> None:
    """Set OpenCV's worker-thread count (process-wide). SGBM's 3-way mode uses them; call once at start-up."""
    cv2.setNumThreads(int(n))


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PreprocessConfig:
    """The paper's "normalisation, white balancing, sharpening", each switchable.

    ``white_balance``: gray-world gains (per channel, mean of each channel to the mean grey), computed on both
    images together so that the pair stays photometrically consistent. ``normalize``: ``"minmax"`` stretches
    the grey levels of both images with one shared (1st, 99th) percentile range; ``"clahe"`` applies OpenCV's
    contrast-limited adaptive histogram equalisation to each image. ``sharpen_amount`` > 0 applies an unsharp
    mask ``g + amount (g - blur_sigma(g))``.
    """

    white_balance: bool = False
    normalize: Literal["none", "minmax", "clahe"] = "none"
    clahe_clip_limit: float = 2.0
    clahe_tile: int = 8
    sharpen_amount: float = 0.0
    sharpen_sigma: float = 1.0


@dataclass(frozen=True)
class SGBMConfig:
    """``cv2.StereoSGBM`` parameters. ``P1 = p1_factor * block_size²`` and ``P2 = p2_factor * block_size²``
    (OpenCV's recommended scaling, one grey channel).

    Chosen with ``benchmarks/stereo.py --sweep`` (640x480, 0.30 m baseline, 12 classes, 5-60 m, each variant
    calibrated on its own and evaluated on other views). After the sub-pixel refinement and the robust box
    aggregation the SGBM parameters hardly matter: every variant of the small grid gave the same median range
    errors within ±0.1 percentage points per bin (the evaluation's own noise) and the same time within noise.
    So the choice rests on robustness and cost:

    - ``num_disparities`` 64: surfaces down to f B / 64 = 1.95 m. 48 (2.6 m) would cover the 3 m closest
      approach with no measured gain (band time 7.3 vs 7.6 ms); a surface nearer than the range gives a wrong
      match rather than an invalid one, so the margin is kept. Half-resolution matching uses 32 (same 1.95 m).
    - ``block_size`` 5: 3, 7 and 9 were equal; larger blocks fatten silhouettes more, 3 matches less reliably on
      weak texture.
    - ``P1``/``P2`` 8/32 x block_size² (OpenCV's recommendation): 4/16 was the one worse variant (3-10 m median
      1.21 % vs 1.10 %); 8/64, 16/64, 2/32 were equal.
    - ``uniqueness_ratio`` 10: 5 and 15 were equal.
    """

    num_disparities: int = 64
    block_size: int = 5
    p1_factor: float = 8.0
    p2_factor: float = 32.0
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    mode: int = cv2.STEREO_SGBM_MODE_SGBM_3WAY

    def __post_init__(self) -> None:
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(f"num_disparities must be a positive multiple of 16, got {self.num_disparities}")
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and >= 1, got {self.block_size}")
        if not 0 < self.p1_factor < self.p2_factor:
            raise ValueError(f"need 0 < p1_factor < p2_factor, got {self.p1_factor}, {self.p2_factor}")


@dataclass(frozen=True)
class StereoConfig:
    """Everything :func:`disparity` and :func:`landmark_range` need besides the images and the camera.

    Attributes
    ----------
    coarse_box_px
        :func:`ranges_for_detections` matches boxes at least this tall or wide (px) at half resolution: such a
        landmark is close (a 200 px tall 11 m silo at 640x480 is 23 m away) and its disparity large. Half
        resolution is about 1/8 of the SGBM work (a box filling the frame: ~15 ms instead of ~60 ms) for twice
        the per-pixel disparity noise (0.1 instead of 0.05 full-resolution px), which the aggregation over
        thousands of pixels makes negligible; the offsets are fitted per scale. None: always full resolution.
    coarse_min_image_height_px
        Only images at least this tall use half resolution: a smaller frame is cheap whole (320x240: ~15 ms),
        and halving it would leave too little disparity resolution.
    min_texture
        Pixels whose mean squared horizontal grey-level gradient over ``texture_window`` is below this
        (grey levels²) are invalid. SGBM's smoothness term fills textureless regions (the sky round a landmark)
        with the disparity of their textured border; inside a landmark's box those pixels pass any depth gate
        and bias the range. Rendered sky measures ~0, landmark surfaces > 2 (1st percentile). 0 = off.
    refine_iterations, refine_window
        Lucas-Kanade sub-pixel refinement of SGBM's disparities: iterations (0 = off) and window (odd, px).
    disparity_correction
        Polynomial coefficients (highest power first, :func:`numpy.polyval`) of a residual disparity bias
        ``b(d)``; the corrected disparity is ``d - b(d)``. Empty (the default and the fitted value for rendered
        pairs) = no correction.
    roi_margin_px
        Rows and columns of context around the boxes' union (SGBM block and refinement window).
    box_shrink
        Fraction of the box's width (each side) and height (top and bottom) dropped before aggregating: the
        silhouette's edge pixels mix landmark and background disparities.
    min_valid_px
        Fewest gated valid pixels for a range.
    front_percentile
        The depth gate is anchored at this percentile of the box's per-pixel ranges (the landmark is the
        nearest large thing in its box: ground and sky in the box lie behind it).
    range_percentile
        The surface range is this percentile of the gated per-pixel ranges.
    edge_erode_px
        Erode the gated pixel mask by this many pixels (if enough pixels remain) before aggregating.
    gate_near_m, gate_far_factor
        The gate keeps ranges within ``[front - near_tol, front + gate_far_factor * footprint_radius]`` where
        ``near_tol`` is ``gate_near_m`` plus three per-pixel stereo sigmas.
    pixel_disparity_sigma_px
        Per-pixel disparity noise after refinement (for the gate's tolerance).
    disparity_sigma_px
        Disparity uncertainty of the aggregated box estimate (for ``RangeBearing.sigma_m``).
    default_offset_fraction
        Surface-to-axis offset as a fraction of the footprint radius, for classes without a calibrated offset.
    size_tolerance
        With the landmark's height known and a box that touches no image border, reject a range whose implied
        box height differs from the observed one by more than this fraction (None = no check).
    occluder_margin
        With the landmark's height known and its box clear of the top and bottom borders, the depth gate is
        anchored on pixels farther than ``f H / box_height / (1 + margin) - 1.5 footprint_radius`` (nearer ones
        are an occluder in front of the landmark). None: anchor on all pixels.
    cut_offset_sigma_fraction
        A box cut by the image's side border shows some part of the shape, not the whole silhouette the
        surface-to-axis offset was fitted on: its range sigma gains this fraction of the footprint radius (in
        quadrature). Chosen by measurement (docs/perception.md, "Boxes cut by the image border"): 0.25 gave the
        most accurate fixes of both methods with consistent trilateration covariances (0: mean NEES 19.5; 0.1:
        2.95; 0.25: 2.14; 1: 2.21, with less accurate fixes).
    """

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    sgbm: SGBMConfig = field(default_factory=SGBMConfig)
    coarse_box_px: float | None = 200.0
    coarse_min_image_height_px: int = 480
    min_texture: float = 1.0
    texture_window: int = 3
    refine_iterations: int = 2
    refine_window: int = 9
    disparity_correction: tuple[float, ...] = ()
    roi_margin_px: int = 8
    box_shrink: float = 0.1
    min_valid_px: int = 20
    front_percentile: float = 10.0
    range_percentile: float = 50.0
    edge_erode_px: int = 2
    gate_near_m: float = 0.5
    gate_far_factor: float = 2.0
    pixel_disparity_sigma_px: float = 0.15
    disparity_sigma_px: float = 0.05
    default_offset_fraction: float = 0.5
    size_tolerance: float | None = 0.5
    occluder_margin: float | None = 0.1
    cut_offset_sigma_fraction: float = 0.25

    def __post_init__(self) -> None:
        if self.refine_iterations < 0:
            raise ValueError(f"refine_iterations must be >= 0, got {self.refine_iterations}")
        if self.refine_window < 1 or self.refine_window % 2 == 0:
            raise ValueError(f"refine_window must be odd and >= 1, got {self.refine_window}")
        if not 0.0 <= self.box_shrink < 0.5:
            raise ValueError(f"box_shrink must be in [0, 0.5), got {self.box_shrink}")
        if self.min_valid_px < 1:
            raise ValueError(f"min_valid_px must be >= 1, got {self.min_valid_px}")
        if not 0.0 <= self.front_percentile <= 50.0:
            raise ValueError(f"front_percentile must be in [0, 50], got {self.front_percentile}")
        if not self.cut_offset_sigma_fraction >= 0.0:
            raise ValueError(f"cut_offset_sigma_fraction must be >= 0, got {self.cut_offset_sigma_fraction}")


@dataclass(frozen=True)
class LandmarkSize:
    """What :func:`landmark_range` needs to know about a landmark class.

    The surface-to-axis offset (horizontal distance from the visible surface's aggregated range to the
    landmark's axis) is modelled as ``a + b / R [+ c_coarse] [+ Σ_k (c_k cos kα + s_k sin kα)]``, with ``R``
    the surface range and ``α`` the view azimuth (direction from the axis to the camera in the landmark's
    frame), fitted per class and resolution on renders by ``benchmarks/stereo.py --calibrate``, end to end on
    stereo surface ranges (so it also absorbs how SGBM treats the silhouette). The ``1/R`` term is
    perspective: close up the camera sees less of the shape's sides. Without ``axis_offset_m`` the offset is
    ``default_offset_fraction * footprint_radius_m`` with sigma half the radius.

    ``axis_offset_sigma_m``: the model's residual spread with the azimuth unknown (the Fourier terms dropped);
    ``axis_offset_sigma_azimuth_m``: with it known. ``axis_offset_coarse_m`` is added for a disparity map
    matched at half resolution (silhouette fattening and noise are in pixels of the matching scale; it is 0
    where too few calibration views used that scale).
    """

    height_m: float
    footprint_radius_m: float
    axis_offset_m: float | None = None
    axis_offset_inv_range_m2: float = 0.0
    axis_offset_azimuth: tuple[float, ...] = ()  # c1, s1, c2, s2, ...
    axis_offset_sigma_m: float = 0.0
    axis_offset_sigma_azimuth_m: float = 0.0
    axis_offset_coarse_m: float = 0.0
    # The class's factor on the stereo part of the range sigma (secnav.perception.range_sigma; >= 1).
    range_sigma_factor: float = 1.0

    def axis_offset(
        self,
        surface_range_m: float,
        view_azimuth_rad: float | None = None,
        default_fraction: float = 0.5,
        scale: int = 1,
    ) -> tuple[float, float]:
        """Offset (m) to add to the surface range, and its standard deviation."""
        if self.axis_offset_m is None:
            return default_fraction * self.footprint_radius_m, 0.5 * self.footprint_radius_m
        off = self.axis_offset_m + self.axis_offset_inv_range_m2 / max(surface_range_m, 1.0)
        if scale != 1:
            off += self.axis_offset_coarse_m
        if view_azimuth_rad is None or not self.axis_offset_azimuth:
            return off, self.axis_offset_sigma_m
        c = self.axis_offset_azimuth
        for k in range(len(c) // 2):
            off += c[2 * k] * math.cos((k + 1) * view_azimuth_rad) + c[2 * k + 1] * math.sin((k + 1) * view_azimuth_rad)
        return off, self.axis_offset_sigma_azimuth_m


@dataclass(frozen=True)
class RangeBearing:
    """A landmark's horizontal range and bearing from the left camera's centre.

    ``range_m``: horizontal distance to the landmark's vertical axis. ``bearing_rad``: direction of the axis in
    the camera's horizontal plane, counter-clockwise from the optical axis (positive = left). ``z_depth_m``:
    the median z-depth of the landmark's visible surface. ``valid_px``: pixels aggregated. ``sigma_m``:
    standard deviation of ``range_m`` (stereo ``Z² σ_d / (f B)`` and the axis offset's spread).
    ``surface_range_m``: the horizontal range of the visible surface the offset was added to.
    """

    range_m: float
    bearing_rad: float
    z_depth_m: float
    valid_px: int
    sigma_m: float
    surface_range_m: float = math.nan  # the aggregated surface range, before the axis offset

    def position_cam(self) -> tuple[float, float]:
        """The axis point in the camera's horizontal plane, (x right, z forward), metres."""
        return -self.range_m * math.sin(self.bearing_rad), self.range_m * math.cos(self.bearing_rad)

    def from_body_origin(self, camera_xy_body: tuple[float, float]) -> RangeBearing:
        """The same landmark seen from the rover's reference point instead of the left camera.

        ``camera_xy_body`` is the left camera's position in the rover's body frame (x forward, y left), e.g.
        :func:`secnav.description.rover_geometry.left_camera_xy` on the default rig; the optical axis is the
        body's +x. Trilateration wants ranges from the point whose pose is estimated. Sigma and the depth fields
        are unchanged (a rigid shift).
        """
        cx, cy = camera_xy_body
        x = cx + self.range_m * math.cos(self.bearing_rad)
        y = cy + self.range_m * math.sin(self.bearing_rad)
        return replace(self, range_m=math.hypot(x, y), bearing_rad=math.atan2(y, x))


@dataclass(frozen=True)
class NoRange:
    """No range for this box: ``code`` for programs, ``reason`` for people."""

    code: NoRangeCode
    reason: str


class Detection(Protocol):
    """What :func:`ranges_for_detections` reads from a detection: its class name and its box."""

    @property
    def cls(self) -> str: ...

    @property
    def box(self) -> Box: ...


@dataclass(frozen=True)
class StereoParams:
    """Fitted parameters for one camera resolution, read from ``sim/assets/stereo_params.json``."""

    resolution: tuple[int, int]  # (width, height) the parameters were fitted at
    baseline_m: float
    disparity_correction: tuple[float, ...]
    disparity_sigma_px: float
    landmark_sizes: dict[str, LandmarkSize]

    def apply(self, config: StereoConfig) -> StereoConfig:
        """``config`` with the fitted disparity correction and box-level disparity sigma."""
        return replace(
            config, disparity_correction=self.disparity_correction, disparity_sigma_px=self.disparity_sigma_px
        )


def load_stereo_params(
    path: str | Path = STEREO_PARAMS,
    resolution: tuple[int, int] | None = None,
    manifest: Mapping[str, LandmarkAsset] | None = None,
    range_sigma_path: str | Path | None = RANGE_SIGMA,
) -> StereoParams:
    """Read the fitted stereo parameters (written by ``benchmarks/stereo.py --calibrate``).

    The file holds one calibration per image resolution (the offsets include a pixel-scale part). ``resolution``
    (width, height) picks the one fitted at that size, else the one with the closest height (the focal length
    in pixels scales with it); None picks the first (640x480). Each class's height and footprint come from the
    asset ``manifest`` (default: :func:`secnav.description.catalog.load_manifest`), not from the file. Each
    class's range-sigma factor comes from ``range_sigma_path`` (``benchmarks/range_sigma.py``; picked by
    resolution the same way; None or a missing file: 1).
    """
    data = json.loads(Path(path).read_text(encoding="utf-8"))
    manifest = load_manifest() if manifest is None else manifest
    factors = {} if range_sigma_path is None else load_range_sigma(range_sigma_path, resolution, manifest)
    return stereo_params_from_dict(data, resolution, manifest, factors)


def stereo_params_from_dict(
    data: Mapping,
    resolution: tuple[int, int] | None = None,
    manifest: Mapping[str, LandmarkAsset] | None = None,
    range_sigma_factors: Mapping[str, float] | None = None,
) -> StereoParams:
    """:class:`StereoParams` from the parsed JSON of ``stereo_params.json`` (see :func:`load_stereo_params`).

    ``landmark_sizes`` lists the classes in the file's order (the sensor model numbers classes by it).
    ``range_sigma_factors``: each class's :attr:`LandmarkSize.range_sigma_factor` (default 1).
    """
    factors = range_sigma_factors or {}
    manifest = load_manifest() if manifest is None else manifest
    cals = data["calibrations"]
    if not cals:
        raise ValueError("stereo parameters hold no calibration")
    if resolution is None:
        cal = cals[0]
    else:
        exact = [c for c in cals if tuple(c["resolution"]) == tuple(resolution)]
        cal = exact[0] if exact else min(cals, key=lambda c: abs(c["resolution"][1] - resolution[1]))
    sizes = {
        name: LandmarkSize(
            height_m=manifest[name].height_m,
            footprint_radius_m=manifest[name].footprint_radius_m,
            axis_offset_m=None if v.get("axis_offset_m") is None else float(v["axis_offset_m"]),
            axis_offset_inv_range_m2=float(v.get("axis_offset_inv_range_m2", 0.0)),
            axis_offset_azimuth=tuple(float(c) for c in v.get("axis_offset_azimuth", ())),
            axis_offset_sigma_m=float(v.get("axis_offset_sigma_m", 0.0)),
            axis_offset_sigma_azimuth_m=float(v.get("axis_offset_sigma_azimuth_m", 0.0)),
            axis_offset_coarse_m=float(v.get("axis_offset_coarse_m", 0.0)),
            range_sigma_factor=float(factors.get(name, 1.0)),
        )
        for name, v in cal["landmarks"].items()
    }
    return StereoParams(
        resolution=(int(cal["resolution"][0]), int(cal["resolution"][1])),
        baseline_m=float(cal["baseline_m"]),
        disparity_correction=tuple(float(c) for c in cal.get("disparity_correction", ())),
        disparity_sigma_px=float(cal["disparity_sigma_px"]),
        landmark_sizes=sizes,
    )


# ---------------------------------------------------------------------------------------------
# Preprocessing
# ---------------------------------------------------------------------------------------------


def preprocess_pair(left: np.ndarray, right: np.ndarray, config: PreprocessConfig) -> tuple[np.ndarray, np.ndarray]:
    """The pair as uint8 grey images (H, W) after the enabled preprocessing steps.

    Accepts uint8 RGB (H, W, 3) or grey (H, W) images of the same shape.
    """
    if left.shape != right.shape:
        raise ValueError(f"left and right images differ in shape: {left.shape} vs {right.shape}")
    if left.ndim not in (2, 3) or (left.ndim == 3 and left.shape[2] != 3):
        raise ValueError(f"expected (H, W) or (H, W, 3) images, got {left.shape}")
    if left.ndim == 3:
        if config.white_balance:
            left, right = _gray_world(left, right)
        gl, gr = (cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2GRAY) for im in (left, right))
    else:
        gl, gr = np.ascontiguousarray(left), np.ascontiguousarray(right)
    if gl.dtype != np.uint8:
        raise ValueError(f"expected uint8 images, got {gl.dtype}")
    if config.normalize == "minmax":
        # One range for both images: stretching each by its own extremes would change their relative gain.
        lo, hi = np.percentile(np.concatenate([gl.ravel(), gr.ravel()]), [1.0, 99.0])
        scale = 255.0 / max(float(hi - lo), 1.0)
        gl, gr = (_to_u8((g.astype(np.float32) - lo) * scale) for g in (gl, gr))
    elif config.normalize == "clahe":
        clahe = cv2.createCLAHE(clipLimit=config.clahe_clip_limit, tileGridSize=(config.clahe_tile,) * 2)
        gl, gr = clahe.apply(gl), clahe.apply(gr)
    elif config.normalize != "none":
        raise ValueError(f"unknown normalize {config.normalize!r}")
    if config.sharpen_amount > 0:
        gl, gr = (_unsharp(g, config.sharpen_amount, config.sharpen_sigma) for g in (gl, gr))
    return gl, gr


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _gray_world(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    means = (left.reshape(-1, 3).mean(axis=0) + right.reshape(-1, 3).mean(axis=0)) / 2
    gains = (means.mean() / np.maximum(means, 1e-6)).astype(np.float32)
    return _to_u8(left * gains), _to_u8(right * gains)


def _unsharp(gray: np.ndarray, amount: float, sigma: float) -> np.ndarray:
    g = gray.astype(np.float32)
    return _to_u8(g + amount * (g - cv2.GaussianBlur(g, (0, 0), sigma)))


# ---------------------------------------------------------------------------------------------
# Disparity
# ---------------------------------------------------------------------------------------------


def _matcher(cfg: SGBMConfig) -> cv2.StereoSGBM:
    area = cfg.block_size * cfg.block_size
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=cfg.num_disparities,
        blockSize=cfg.block_size,
        P1=round(cfg.p1_factor * area),
        P2=round(cfg.p2_factor * area),
        disp12MaxDiff=cfg.disp12_max_diff,
        uniquenessRatio=cfg.uniqueness_ratio,
        speckleWindowSize=cfg.speckle_window_size,
        speckleRange=cfg.speckle_range,
        preFilterCap=cfg.pre_filter_cap,
        mode=cfg.mode,
    )


def roi_window(shape: tuple[int, int], roi: Box, config: StereoConfig, scale: int = 1) -> tuple[slice, slice]:
    """Rows and columns of the pair SGBM must see to give disparities over ``roi`` (x1, y1, x2, y2).

    Rows: the ROI plus ``roi_margin_px`` (the block and refinement windows; pixels of the matching ``scale``).
    Columns: from ``num_disparities`` + margin left of the ROI (a left pixel at x matches a right pixel as far
    left as x - num_disparities + 1, and SGBM leaves the first ``num_disparities`` columns of its input
    invalid) to margin right of it.
    """
    h, w = shape
    x1, y1, x2, y2 = roi
    m = config.roi_margin_px * scale
    r0, c0 = max(0, math.floor(y1) - m), max(0, math.floor(x1) - m - config.sgbm.num_disparities)
    if scale > 1:  # start on the coarse grid, so that coarse pixel centres stay at full-resolution centres
        r0, c0 = r0 - r0 % scale, c0 - c0 % scale
    return slice(r0, min(h, math.ceil(y2) + m)), slice(c0, min(w, math.ceil(x2) + m))


def disparity(
    left: np.ndarray,
    right: np.ndarray,
    config: StereoConfig | None = None,
    roi: Box | None = None,
    scale: int = 1,
) -> np.ndarray:
    """Disparity of the left image in pixels, float32 (H, W), NaN where invalid or outside ``roi``.

    ``roi`` (x1, y1, x2, y2) limits the work to that region (plus context); None computes the whole image.
    ``scale`` 2 matches the pair at half resolution (2x2 averages, half the disparity range) and returns the
    result upsampled to full resolution in full-resolution pixels: about 8x less SGBM work, for landmarks close
    enough that their disparity is large (see :attr:`StereoConfig.coarse_box_px`).
    """
    config = config or StereoConfig()
    if scale not in (1, 2):
        raise ValueError(f"scale must be 1 or 2, got {scale}")
    gl, gr = preprocess_pair(left, right, config.preprocess)
    h, w = gl.shape
    out = np.full((h, w), np.nan, dtype=np.float32)
    if roi is None:
        rows, cols = slice(0, h), slice(0, w)
    else:
        rows, cols = roi_window((h, w), roi, config, scale)
        if rows.stop <= rows.start or cols.stop <= cols.start:
            return out
    cl, cr = gl[rows, cols], gr[rows, cols]
    sgbm = config.sgbm
    if scale == 2:
        ch, cw = cl.shape
        cl, cr = (
            cv2.resize(im[: ch - ch % 2, : cw - cw % 2], (cw // 2, ch // 2), interpolation=cv2.INTER_AREA)
            for im in (cl, cr)
        )
        sgbm = replace(sgbm, num_disparities=max(16, 16 * math.ceil(sgbm.num_disparities / 32)))
    # SGBM leaves the first num_disparities columns of its input invalid. At the image's left border there is
    # no context to give it, so pad with replicated columns and crop them off after: a landmark at the left
    # edge keeps every disparity it can have (a pixel at x can match up to disparity x).
    pad = max(0, sgbm.num_disparities - cols.start // scale) if cols.start // scale < sgbm.num_disparities else 0
    if pad:
        cl, cr = (cv2.copyMakeBorder(im, 0, 0, pad, 0, cv2.BORDER_REPLICATE) for im in (cl, cr))
    raw = _matcher(sgbm).compute(cl, cr).astype(np.float32) / 16.0
    d = np.where(raw > 0, raw, np.nan).astype(np.float32)
    if config.min_texture > 0:
        d[texture_energy(cl, config.texture_window) < config.min_texture] = np.nan
    if config.refine_iterations:
        d = refine_disparity(cl, cr, d, config.refine_iterations, config.refine_window)
    if pad:
        d = d[:, pad:]
        col_index = np.arange(d.shape[1], dtype=np.float32) + cols.start // scale
        d[d > col_index[None, :] + 0.5] = np.nan  # a match inside the padding is no match
    if scale == 2:
        # Each half-resolution pixel covers a 2x2 block whose centre is its own centre: nearest-neighbour
        # upsampling keeps the geometry (and NaN) exact; disparities double in full-resolution pixels.
        d = 2.0 * np.repeat(np.repeat(d, 2, axis=0), 2, axis=1)
        out_rows = slice(rows.start, rows.start + d.shape[0])
        out_cols = slice(cols.start, cols.start + d.shape[1])
    else:
        out_rows, out_cols = rows, cols
    if config.disparity_correction:
        d = d - np.polyval(np.asarray(config.disparity_correction, dtype=np.float32), d).astype(np.float32)
        d[d <= 0] = np.nan
    out[out_rows, out_cols] = d
    return out


_DERIVATIVE_5 = np.array([[1.0, -8.0, 0.0, 8.0, -1.0]], dtype=np.float32) / 12.0  # correlation kernel: d/dx


def texture_energy(gray: np.ndarray, window: int) -> np.ndarray:
    """Mean squared horizontal gradient (central difference, grey levels²) over a ``window`` x ``window`` box."""
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=1, scale=0.5)
    return cv2.boxFilter(cv2.multiply(gx, gx), -1, (window, window))


def refine_disparity(
    left_gray: np.ndarray, right_gray: np.ndarray, disp: np.ndarray, iterations: int = 2, window: int = 9
) -> np.ndarray:
    """Lucas-Kanade sub-pixel refinement of a disparity map (NaN = invalid, kept invalid).

    Each pixel's disparity is linearised from the right image warped by it, ``R(x - d - δ) ≈ R_w - δ R_x``,
    giving the per-pixel estimate ``d + (R_w - L) / R_x``; the new disparity is the ``R_x²``-weighted mean of
    these estimates over a ``window`` x ``window`` neighbourhood of valid pixels (the least-squares solution
    for a disparity constant over the window). Steps are clipped to ±1 px, so it only corrects SGBM's
    sub-pixel part and cannot jump to another match.
    """
    lf = left_gray.astype(np.float32)
    rf = right_gray.astype(np.float32)
    # Five-point derivative: the three-point central difference underestimates the slope of fine texture, so
    # each step overshoots (the error changes sign from one iteration to the next and decays slowly).
    rx = cv2.filter2D(rf, cv2.CV_32F, _DERIVATIVE_5, borderType=cv2.BORDER_REPLICATE)
    h, w = disp.shape
    valid = np.isfinite(disp)
    vm = valid.astype(np.float32)
    d = np.where(valid, disp, np.float32(0.0)).astype(np.float32)
    xs = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
    ys = np.ascontiguousarray(np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)))
    size = (window, window)
    for _ in range(iterations):
        mx = cv2.subtract(xs, d)
        rw = cv2.remap(rf, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        g = cv2.multiply(cv2.remap(rx, mx, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), vm)
        w2 = cv2.multiply(g, g)
        # Σ R_x² d + R_x (R_w - L): the R_x²-weighted sum of the per-pixel estimates (R_w ≈ L - (d - d*) R_x).
        num = cv2.add(cv2.multiply(w2, d), cv2.multiply(g, cv2.subtract(rw, lf)))
        num = cv2.boxFilter(num, -1, size, normalize=False)
        den = cv2.boxFilter(w2, -1, size, normalize=False)
        new = cv2.divide(num, cv2.max(den, 1e-2))
        flat = den <= 1e-2
        new[flat] = d[flat]
        d = cv2.min(cv2.max(new, cv2.subtract(d, 1.0)), cv2.add(d, 1.0))
    return np.where(valid & (d > 0), d, np.float32(np.nan)).astype(np.float32)


def depth_from_disparity(disp: np.ndarray, focal_px: float, baseline_m: float) -> np.ndarray:
    """Z-depth ``f B / d`` in metres (float32); NaN where ``d`` is NaN or ≤ 0."""
    d = np.asarray(disp, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(focal_px * baseline_m) / d
    return np.where(d > 0, z, np.nan).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Ranges
# ---------------------------------------------------------------------------------------------


def _shrunk_box(box: Box, shrink: float) -> Box:
    x1, y1, x2, y2 = box
    dx, dy = shrink * (x2 - x1), shrink * (y2 - y1)
    return x1 + dx, y1 + dy, x2 - dx, y2 - dy


def _pixel_span(a: float, b: float, n: int) -> tuple[int, int]:
    """Pixel indices whose centres (i + 0.5) lie in [a, b), clipped to [0, n)."""
    return max(0, math.ceil(a - 0.5)), min(n, math.ceil(b - 0.5))


def _gated_pixels(
    ranges: np.ndarray,
    valid: np.ndarray,
    box_height: float,
    full_height: bool,
    size: LandmarkSize | None,
    config: StereoConfig,
    f: float,
    fb: float,
) -> np.ndarray:
    """The box's pixels on the landmark: valid, within the depth gate, eroded off the silhouette if enough remain.

    ``ranges``: per-pixel horizontal ranges; ``f``: focal length and ``fb`` focal length x baseline (px, px m).
    """
    anchor = valid
    if size is not None and config.occluder_margin is not None and full_height:
        # Something nearer than the landmark's size allows is an occluder (another landmark, an obstacle) seen
        # through or beside it in the box; the gate must not anchor on it. The box height gives a range
        # f H / h that is 0.66-1.04 x the true axis range over all classes and views (low, wide shapes lowest),
        # and the visible surface is at most a footprint radius nearer than the axis. Only the anchor ignores
        # nearer pixels: the gate below still admits the landmark's own noisy near tail.
        r_size = f * size.height_m / box_height
        behind = valid & (ranges >= r_size / (1.0 + config.occluder_margin) - 1.5 * size.footprint_radius_m)
        if int(behind.sum()) >= config.min_valid_px:
            anchor = behind
    front = float(np.percentile(ranges[anchor], config.front_percentile))
    pixel_sigma = front * front * config.pixel_disparity_sigma_px / fb
    far = config.gate_far_factor * size.footprint_radius_m if size is not None else 0.25 * front
    keep = valid & (ranges >= front - config.gate_near_m - 3.0 * pixel_sigma)
    keep &= ranges <= front + far + 3.0 * pixel_sigma
    if config.edge_erode_px > 0:
        # Pixels within a few px of the gated region's border mix the landmark's and the background's
        # disparities (SGBM's block and the refinement window straddle the silhouette): drop them when enough
        # interior remains (thin parts, e.g. lattice legs far away, may have no interior).
        k = 2 * config.edge_erode_px + 1
        inner = cv2.erode(keep.astype(np.uint8), np.ones((k, k), np.uint8), borderType=cv2.BORDER_REPLICATE) > 0
        if int(inner.sum()) >= config.min_valid_px:
            keep = inner
    return keep


def landmark_range(
    disp: np.ndarray,
    box: Box,
    K: np.ndarray,
    baseline_m: float,
    size: LandmarkSize | None = None,
    config: StereoConfig | None = None,
    view_azimuth_rad: float | None = None,
    scale: int = 1,
) -> RangeBearing | NoRange:
    """Horizontal range and bearing from the left camera to the axis of the landmark in ``box``.

    Parameters
    ----------
    disp
        Disparity map (px, NaN invalid) registered to the left image, e.g. from :func:`disparity`. To use a
        metric z-depth map ``Z`` instead, pass ``f B / Z``.
    box
        (x1, y1, x2, y2) of the detection in the left image.
    K
        3x3 intrinsics of the (rectified) left camera.
    baseline_m
        Stereo baseline in metres.
    size
        The class's :class:`LandmarkSize`; None: no surface-to-axis offset (the surface range is returned)
        and a generic depth gate.
    config
        :class:`StereoConfig` (box shrink, gate, minimum pixel count, sigmas).
    view_azimuth_rad
        Optional: the direction from the landmark's axis to the camera in the landmark's own frame (world
        bearing landmark -> camera minus the landmark's yaw), e.g. from the navigator's predicted pose. With it,
        the class's azimuth-dependent part of the surface-to-axis offset is applied (elongated shapes: tank,
        bunker, hangar); without it, the offset averaged over azimuths and its larger sigma.

    Returns
    -------
    RangeBearing or NoRange
        :class:`NoRange` codes: ``"empty_box"`` (zero or negative area), ``"outside_image"`` (no pixel of the
        box in the image), ``"too_few_valid"`` (fewer than ``min_valid_px`` gated valid disparities),
        ``"size_mismatch"`` (box height inconsistent with the landmark's height at that range).
    """
    config = config or StereoConfig()
    x1, y1, x2, y2 = (float(v) for v in box)
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)) or x2 <= x1 or y2 <= y1:
        return NoRange("empty_box", f"box {box} has no area")
    h, w = disp.shape
    sx1, sy1, sx2, sy2 = _shrunk_box((x1, y1, x2, y2), config.box_shrink)
    c0, c1 = _pixel_span(sx1, sx2, w)
    r0, r1 = _pixel_span(sy1, sy2, h)
    if c1 <= c0 or r1 <= r0:
        return NoRange("outside_image", f"box {box} has no pixel inside the {w}x{h} image")
    f, cx = float(K[0, 0]), float(K[0, 2])
    fb = f * baseline_m
    patch = disp[r0:r1, c0:c1]
    valid = np.isfinite(patch) & (patch > 0)
    n_valid = int(valid.sum())
    if n_valid < config.min_valid_px:
        return NoRange("too_few_valid", f"{n_valid} valid disparities in box {box}, need {config.min_valid_px}")
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(valid, fb / patch, np.nan)
    xn = (np.arange(c0, c1) + 0.5 - cx) / f  # normalised image x of each column's pixel centres
    ranges = z * np.sqrt(1.0 + xn * xn)[None, :]  # horizontal distance of each surface point (level camera)
    full_height = not cut_by_top_or_bottom((x1, y1, x2, y2), w, h)  # the landmark's whole height is in the image
    keep = _gated_pixels(ranges, valid, y2 - y1, full_height, size, config, f, fb)
    n = int(keep.sum())
    if n < config.min_valid_px:
        return NoRange("too_few_valid", f"{n} gated valid disparities in box {box}, need {config.min_valid_px}")
    surface = float(np.percentile(ranges[keep], config.range_percentile))
    z_depth = float(np.median(z[keep]))
    checkable = full_height and not cut_by_side_border((x1, y1, x2, y2), w)  # the box shows the whole landmark
    if size is not None and config.size_tolerance is not None and checkable:
        expected = f * size.height_m / z_depth
        if abs((y2 - y1) / expected - 1.0) > config.size_tolerance:
            return NoRange(
                "size_mismatch",
                f"box {box} is {y2 - y1:.0f} px tall; a {size.height_m:.1f} m landmark at {z_depth:.1f} m"
                f" would be {expected:.0f} px",
            )
    # Bearing: the ray through the gated pixels' mean column (for a landmark symmetric about its axis, the
    # axis' column; the mean weights the whole silhouette, where a median would follow its densest part).
    u = float(np.mean(np.nonzero(keep)[1])) + c0 + 0.5
    bearing = math.atan2(-(u - cx), f)
    if size is None:
        offset, offset_sigma = 0.0, 0.0
    else:
        offset, offset_sigma = size.axis_offset(surface, view_azimuth_rad, config.default_offset_fraction, scale)
        if cut_by_side_border((x1, y1, x2, y2), w):
            # Some part of the shape, not the silhouette the offset was fitted on (a tank cut by the border ranged
            # 2 m long and dragged fixes 3 m): the axis is known only to a share of the footprint.
            offset_sigma = math.hypot(offset_sigma, config.cut_offset_sigma_fraction * size.footprint_radius_m)
    stereo_sigma = surface * surface * config.disparity_sigma_px / fb
    if size is not None:
        stereo_sigma *= size.range_sigma_factor
    return RangeBearing(surface + offset, bearing, z_depth, n, math.hypot(stereo_sigma, offset_sigma), surface)


def union_box(boxes: Sequence[Box]) -> Box | None:
    """The smallest box containing all ``boxes`` with positive area (None if there are none)."""
    good = [b for b in boxes if b[2] > b[0] and b[3] > b[1]]
    if not good:
        return None
    a = np.asarray(good, dtype=float)
    return float(a[:, 0].min()), float(a[:, 1].min()), float(a[:, 2].max()), float(a[:, 3].max())


def match_scale(box: Box, config: StereoConfig, image_height: int) -> int:
    """The resolution (1 full, 2 half) :func:`ranges_for_detections` matches ``box`` at in an image that tall."""
    if config.coarse_box_px is None or image_height < config.coarse_min_image_height_px:
        return 1
    x1, y1, x2, y2 = box
    return 2 if max(x2 - x1, y2 - y1) >= config.coarse_box_px else 1


@dataclass(frozen=True)
class DetectionRanges:
    """:func:`ranges_for_detections`' output: one range per detection, the disparity maps, the time of each step.

    ``disparity_maps``: matching scale (1 full, 2 half resolution) -> (H, W) disparity over that scale's boxes;
    ``disparity_s`` and ``ranges_s``: wall time of the disparity and the range step.
    """

    ranges: tuple[RangeBearing | NoRange, ...]
    disparity_maps: Mapping[int, np.ndarray] = field(default_factory=dict, repr=False)
    disparity_s: float = 0.0
    ranges_s: float = 0.0

    def merged_disparity(self) -> np.ndarray | None:
        """One disparity map for display: full-resolution values win where both scales computed one."""
        merged = None
        for scale in sorted(self.disparity_maps):
            d = self.disparity_maps[scale]
            merged = d if merged is None else np.where(np.isfinite(merged), merged, d)
        return merged


def ranges_for_detections(
    left: np.ndarray,
    right: np.ndarray,
    detections: Sequence[Detection],
    K: np.ndarray,
    baseline_m: float,
    config: StereoConfig | None = None,
    landmark_sizes: Mapping[str, LandmarkSize] | None = None,
    view_azimuths: Sequence[float | None] | None = None,
) -> DetectionRanges:
    """Range and bearing from the left camera for each detection (same order), as LanBLoc ranges its boxes.

    Disparity is computed once per matching scale (:func:`match_scale`: large, close boxes at half
    resolution), over the union of that scale's boxes. ``landmark_sizes`` maps a detection's ``cls`` to its
    :class:`LandmarkSize` (a class not in it gets the surface range, without an axis offset);
    ``view_azimuths`` optionally gives each detection's view azimuth (see :func:`landmark_range`).
    """
    t0 = time.perf_counter()
    config = config or StereoConfig()
    sizes = landmark_sizes or {}
    boxes = [tuple(float(v) for v in det.box) for det in detections]
    azimuths = list(view_azimuths) if view_azimuths is not None else [None] * len(boxes)
    if len(azimuths) != len(boxes):
        raise ValueError(f"{len(azimuths)} view azimuths for {len(boxes)} detections")
    scales = [match_scale(b, config, left.shape[0]) for b in boxes]
    maps = {}
    for scale in sorted(set(scales)):
        roi = union_box([b for b, s in zip(boxes, scales, strict=True) if s == scale])
        if roi is not None:
            maps[scale] = disparity(left, right, config, roi, scale)
    t1 = time.perf_counter()
    out: list[RangeBearing | NoRange] = []
    for det, box, scale, az in zip(detections, boxes, scales, azimuths, strict=True):
        if scale not in maps:
            out.append(NoRange("empty_box", f"box {box} has no area"))
            continue
        out.append(landmark_range(maps[scale], box, K, baseline_m, sizes.get(det.cls), config, az, scale))
    return DetectionRanges(tuple(out), maps, t1 - t0, time.perf_counter() - t1)
