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
   bearing is a heading sample; their circular mean is reported with its standard deviation.

The result carries per-stage wall times (``detect``, ``disparity``, ``ranges``, ``trilateration``).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from secnav.perception import stereo
from secnav.perception.detector import Detection, Detector
from secnav.perception.stereo import LandmarkSize, NoRange, RangeBearing, StereoConfig
from secnav.perception.trilateration import Bounds, Fix, NoFix, RangeMeasurement, trilaterate

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario

DEFAULT_CAMERA_XY_BODY = (0.12, 0.15)  # the default rig's left camera in the rover's body frame (x fwd, y left)


@dataclass(frozen=True)
class LandmarkRef:
    """One entry of the landmark database: id, class name, world (x, y), yaw (rad)."""

    id: str
    cls: str
    position: tuple[float, float]
    yaw: float = 0.0


@dataclass(frozen=True)
class RigCalibration:
    """What the rover knows about its own stereo rig: intrinsics, baseline, left camera position on the body."""

    K: np.ndarray
    baseline_m: float
    camera_xy_body: tuple[float, float] = DEFAULT_CAMERA_XY_BODY
    image_size: tuple[int, int] = (640, 480)  # width, height

    @classmethod
    def from_camera(
        cls,
        resolution: tuple[int, int],
        fovy_deg: float,
        baseline_m: float,
        camera_xy_body: tuple[float, float] = DEFAULT_CAMERA_XY_BODY,
    ) -> RigCalibration:
        w, h = resolution
        f = (h / 2) / math.tan(math.radians(fovy_deg) / 2)
        K = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
        return cls(K, float(baseline_m), (float(camera_xy_body[0]), float(camera_xy_body[1])), (int(w), int(h)))


@dataclass(frozen=True)
class LanBLocConfig:
    """Choices the paper leaves open (see the module docstring for where each is used).

    ``min_landmarks`` 3 (a 2-D fix from ranges); ``max_residual_m`` rejects fixes whose RMS range residual is
    larger (None: off); ``identity_gate_m`` the largest RMS misfit of the rigid layout fit (stereo ranges to
    60 m are good to ~0.5 m, bearings to ~0.1°: 2 m is several sigmas yet far below the 100+ m between
    same-class landmarks); ``prior_radius_m`` keeps candidates this close to the prior position (the
    detection range plus room for the prior's error); ``max_assignments`` caps the identity search;
    ``min_score`` drops weaker detections; ``min_range_sigma_m`` floors each range's sigma.
    """

    min_landmarks: int = 3
    max_range_m: float = 60.0  # ranges beyond the detection range are dropped (identity is unique only within)
    max_residual_m: float | None = 3.0
    identity_gate_m: float = 2.0
    prior_radius_m: float = 80.0
    max_assignments: int = 4096
    min_score: float = 0.25
    min_range_sigma_m: float = 0.05
    use_view_azimuth: bool = True


@dataclass(frozen=True)
class LandmarkObservation:
    """One detection and what became of it: its landmark (None if unidentified) and range or why none."""

    detection: Detection
    landmark_id: str | None
    measurement: RangeBearing | NoRange  # from the rover's reference point
    used: bool = False


@dataclass(frozen=True)
class LanBLocResult:
    """A LanBLoc output. ``fix`` is a :class:`Fix` or a :class:`NoFix` with its reason."""

    fix: Fix | NoFix
    observations: tuple[LandmarkObservation, ...]
    heading: float | None = None
    heading_sigma: float | None = None
    timings: Mapping[str, float] = field(default_factory=dict)
    mode: str = "rendered"
    disparity: np.ndarray | None = field(default=None, repr=False, compare=False)  # (H, W) px, NaN off-box

    @property
    def ok(self) -> bool:
        return isinstance(self.fix, Fix)

    @property
    def landmarks_used(self) -> tuple[str, ...]:
        return self.fix.landmarks if isinstance(self.fix, Fix) else ()


def rigid_fit(body_xy: np.ndarray, world_xy: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The 2-D rotation + translation taking ``body_xy`` onto ``world_xy`` (Kabsch), least squares.

    Returns (RMS residual, rotation angle, translation): ``world ≈ R(angle) body + t``, so ``t`` is the body
    origin's world position and ``angle`` the body's heading. A layout that only a reflection fits has RMS inf.
    """
    mb, mw = body_xy.mean(axis=0), world_xy.mean(axis=0)
    a, b = body_xy - mb, world_xy - mw
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rot = vt.T @ np.diag([1.0, d]) @ u.T
    t = mw - rot @ mb
    angle = math.atan2(rot[1, 0], rot[0, 0])
    if d < 0:  # a reflection fits better than any rotation: the layout is mirrored, a wrong assignment
        return math.inf, angle, t
    res = (a @ rot.T) - b
    return float(np.sqrt((res * res).sum(axis=1).mean())), angle, t


def rigid_fit_rms(body_xy: np.ndarray, world_xy: np.ndarray) -> float:
    """RMS residual of :func:`rigid_fit` (inf for a mirrored layout)."""
    return rigid_fit(body_xy, world_xy)[0]


def assign_identities(
    body_xy: np.ndarray, candidates: Sequence[Sequence[LandmarkRef]], max_assignments: int = 4096
) -> tuple[tuple[LandmarkRef, ...] | None, float]:
    """The assignment of database landmarks to observations whose layout best fits the observed one.

    ``body_xy`` (n, 2): each observation's position in the body frame; ``candidates[i]``: the landmarks
    observation ``i`` may be. Assignments using a landmark twice are skipped. Returns the best assignment
    and its RMS misfit (None, inf when there is no valid one or the search would exceed ``max_assignments``).
    With a single observation there is no layout to check: its only candidate is returned (misfit 0).
    """
    n = len(candidates)
    if n == 0 or any(len(c) == 0 for c in candidates):
        return None, math.inf
    if math.prod(len(c) for c in candidates) > max_assignments:
        return None, math.inf
    if n == 1:
        return (tuple(candidates[0]), 0.0) if len(candidates[0]) == 1 else (None, math.inf)
    best, best_rms = None, math.inf
    for combo in itertools.product(*candidates):
        if len({lm.id for lm in combo}) < n:
            continue
        rms = rigid_fit_rms(body_xy, np.array([lm.position for lm in combo], dtype=float))
        if rms < best_rms:
            best, best_rms = combo, rms
    return best, best_rms


def robust_assignment(
    body_xy: np.ndarray,
    candidates: Sequence[Sequence[LandmarkRef]],
    gate_m: float,
    min_size: int = 3,
    max_assignments: int = 4096,
) -> tuple[list[int], tuple[LandmarkRef, ...] | None, float]:
    """:func:`assign_identities` that sets aside observations that fit no layout (a misdetection, a range gone wrong).

    Tries all observations, then every subset one smaller, and so on down to ``min_size``; the first size with
    an assignment whose misfit is within ``gate_m`` wins (the smallest misfit among that size's subsets).
    Returns the kept observation indices, the assignment (None if none fits) and its misfit.
    """
    n = len(candidates)
    best_rms = math.inf
    for size in range(n, min_size - 1, -1):
        found: tuple[list[int], tuple[LandmarkRef, ...], float] | None = None
        for keep in itertools.combinations(range(n), size):
            combo, rms = assign_identities(body_xy[list(keep)], [candidates[k] for k in keep], max_assignments)
            best_rms = min(best_rms, rms)
            if combo is not None and rms <= gate_m and (found is None or rms < found[2]):
                found = (list(keep), combo, rms)
        if found is not None:
            return found
    return [], None, best_rms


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
        self.landmarks = tuple(landmarks)
        self.bounds = tuple(float(v) for v in bounds)
        self.rig = rig
        self.detector = detector
        self.landmark_sizes = dict(landmark_sizes if landmark_sizes is not None else params.landmark_sizes)
        self.stereo_config = stereo_config if stereo_config is not None else params.apply(StereoConfig())
        self.config = config or LanBLocConfig()
        self._by_class: dict[str, list[LandmarkRef]] = {}
        for lm in self.landmarks:
            self._by_class.setdefault(lm.cls, []).append(lm)

    @classmethod
    def from_scenario(cls, scenario: Scenario, rig: RigCalibration | None = None, **kwargs) -> LanBLoc:
        """LanBLoc on a :class:`secnav.description.scenario.Scenario`'s landmark database, bounds and camera."""
        cam = scenario.camera
        rig = rig or RigCalibration.from_camera(cam.resolution, cam.fovy_deg, cam.baseline_m)
        refs = [LandmarkRef(lm.id, lm.cls, tuple(lm.position), lm.yaw) for lm in scenario.landmarks]
        if "config" not in kwargs:
            # 5 m beyond the detection range: a landmark just inside it may measure a little beyond.
            kwargs["config"] = LanBLocConfig(max_range_m=cam.max_range_m + 5.0, prior_radius_m=cam.max_range_m + 25.0)
        resized = [lm.id for lm in scenario.landmarks if lm.size is not None]
        if resized and "landmark_sizes" not in kwargs:
            # The fitted shape offsets and the size check are per class at the asset's own height.
            raise ValueError(f"landmarks {resized} override their class's height; pass landmark_sizes fitted for them")
        return cls(refs, scenario.bounds, rig, **kwargs)

    def __call__(
        self, left: np.ndarray, right: np.ndarray, prior: tuple[float, float, float] | None = None
    ) -> LanBLocResult:
        """Localise from one rectified stereo pair; ``prior`` (x, y, heading) narrows the identity search."""
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        detections = self.best_per_class(self.detector(left))
        t1 = time.perf_counter()
        timings["detect"] = t1 - t0

        candidates = [self.candidates(d.cls, prior) for d in detections]
        azimuths = [self._view_azimuth(c, prior) for c in candidates]
        cfg = self.stereo_config
        boxes = [tuple(float(v) for v in d.box) for d in detections]
        scales = [stereo.match_scale(b, cfg, left.shape[0]) for b in boxes]
        maps = {}
        for scale in sorted(set(scales)):
            roi = stereo.union_box([b for b, s in zip(boxes, scales, strict=True) if s == scale])
            if roi is not None:
                maps[scale] = stereo.disparity(left, right, cfg, roi, scale)
        t2 = time.perf_counter()
        timings["disparity"] = t2 - t1

        measured: list[RangeBearing | NoRange] = []
        for det, box, scale, az in zip(detections, boxes, scales, azimuths, strict=True):
            if scale not in maps:
                measured.append(NoRange("empty_box", f"box {box} has no area"))
                continue
            rb = stereo.landmark_range(
                maps[scale], box, self.rig.K, self.rig.baseline_m, self.landmark_sizes.get(det.cls), cfg, az, scale
            )
            measured.append(rb.from_body_origin(self.rig.camera_xy_body) if isinstance(rb, RangeBearing) else rb)
        t3 = time.perf_counter()
        timings["ranges"] = t3 - t2

        fix, ids, ranged = self.identify_and_fix(detections, measured, candidates)
        t4 = time.perf_counter()
        timings["trilateration"] = t4 - t3
        timings["total"] = t4 - t0

        used = set(fix.landmarks) if isinstance(fix, Fix) else set()
        if not ids:  # unambiguous classes still get their identity for reporting
            ids = {i: c[0] for i, c in enumerate(candidates) if len(c) == 1}
        observations = tuple(
            LandmarkObservation(
                det,
                ids[i].id if i in ids else None,
                measured[i],
                i in ids and ids[i].id in used,
            )
            for i, det in enumerate(detections)
        )
        heading, heading_sigma = (None, None)
        if isinstance(fix, Fix):
            # A box cut by the image's side border has its bearing biased towards the image (the ray through
            # the visible part): leave such landmarks out of the heading while any other is left.
            w = left.shape[1]
            pairs = [(ids[i], measured[i]) for i in ranged if ids[i].id in used]
            inner = [
                (ids[i], measured[i])
                for i in ranged
                if ids[i].id in used and detections[i].box[0] > 1.0 and detections[i].box[2] < w - 1.0
            ]
            heading, heading_sigma = _heading(fix, inner or pairs)
        merged = None
        for scale in sorted(maps):  # full-resolution values win where both scales computed one
            merged = maps[scale] if merged is None else np.where(np.isfinite(merged), merged, maps[scale])
        return LanBLocResult(fix, observations, heading, heading_sigma, timings, disparity=merged)

    # -- steps ----------------------------------------------------------------------------------------------
    def identify_and_fix(
        self,
        detections: Sequence[Detection],
        measured: Sequence[RangeBearing | NoRange],
        candidates: Sequence[Sequence[LandmarkRef]],
    ) -> tuple[Fix | NoFix, dict[int, LandmarkRef], list[int]]:
        """Steps 4 and 5 on ranged detections: identity, then trilateration (the sensor model reuses this).

        Returns the fix, the identities (observation index -> landmark) and the observations used.
        """
        cfg = self.config
        ranged = [
            i
            for i, m in enumerate(measured)
            if isinstance(m, RangeBearing) and candidates[i] and m.range_m <= cfg.max_range_m
        ]
        ids: dict[int, LandmarkRef] = {}
        if len(ranged) < cfg.min_landmarks:
            reason = (
                f"need at least {cfg.min_landmarks} ranged landmarks, got {len(ranged)} ({len(detections)} detected)"
            )
            return NoFix(reason, (), "too_few"), ids, ranged
        polar = [(measured[i].range_m, measured[i].bearing_rad) for i in ranged]
        body_xy = np.array([[r * math.cos(b), r * math.sin(b)] for r, b in polar]).reshape(-1, 2)
        keep, combo, rms = robust_assignment(
            body_xy, [candidates[i] for i in ranged], cfg.identity_gate_m, cfg.min_landmarks, cfg.max_assignments
        )
        ranged = [ranged[k] for k in keep]
        if combo is None:
            reason = (
                f"no assignment of database landmarks fits the observed layout (best RMS {rms:.2f} m > "
                f"{cfg.identity_gate_m} m)"
            )
            return NoFix(reason, (), "inconsistent"), ids, ranged
        ids = dict(zip(ranged, combo, strict=True))
        # The layout fit's translation is a position from bearings and ranges together: it starts the range-only
        # refinement on the right side of a near-collinear layout (see trilaterate's ``hint``).
        _, _, origin = rigid_fit(body_xy[keep], np.array([lm.position for lm in combo], dtype=float))
        meas = [
            RangeMeasurement(
                ids[i].id, ids[i].position, measured[i].range_m, max(measured[i].sigma_m, cfg.min_range_sigma_m)
            )
            for i in ranged
        ]
        fix = trilaterate(
            meas,
            self.bounds,
            min_landmarks=cfg.min_landmarks,
            max_residual_m=cfg.max_residual_m,
            hint=(float(origin[0]), float(origin[1])),
        )
        return fix, ids, ranged

    def best_per_class(self, detections: Sequence[Detection]) -> list[Detection]:
        """One detection per class, the highest-scoring above ``min_score``, left to right."""
        best: dict[str, Detection] = {}
        for d in detections:
            if d.score >= self.config.min_score and (d.cls not in best or d.score > best[d.cls].score):
                best[d.cls] = d
        return sorted(best.values(), key=lambda d: d.box[0])

    def candidates(self, cls: str, prior: tuple[float, float, float] | None) -> list[LandmarkRef]:
        """The database landmarks a detection of ``cls`` may be (near ``prior`` when given)."""
        cands = self._by_class.get(cls, [])
        if prior is None:
            return list(cands)
        r = self.config.prior_radius_m
        return [lm for lm in cands if math.dist(lm.position, prior[:2]) <= r]

    def _view_azimuth(
        self, candidates: Sequence[LandmarkRef], prior: tuple[float, float, float] | None
    ) -> float | None:
        if not self.config.use_view_azimuth or prior is None or len(candidates) != 1:
            return None
        lm = candidates[0]
        return math.atan2(prior[1] - lm.position[1], prior[0] - lm.position[0]) - lm.yaw


def _heading(fix: Fix, pairs: Sequence[tuple[LandmarkRef, RangeBearing]]) -> tuple[float | None, float | None]:
    if not pairs:
        return None, None
    samples, weights = [], []
    for lm, rb in pairs:
        d = math.dist(lm.position, fix.position)
        samples.append(math.atan2(lm.position[1] - fix.y, lm.position[0] - fix.x) - rb.bearing_rad)
        # The bearing's own error is ~0.1 deg; the fix's position error seen from the landmark dominates.
        pos_sigma = math.sqrt(max(np.trace(fix.covariance), 1e-6) / 2)
        weights.append(1.0 / (math.atan2(pos_sigma, max(d, 1.0)) ** 2 + math.radians(0.2) ** 2))
    s = np.array(samples)
    w = np.array(weights)
    mean = math.atan2(float((w * np.sin(s)).sum()), float((w * np.cos(s)).sum()))
    return mean, float(1.0 / math.sqrt(w.sum()))
