"""Which database landmark each ranged detection is, the fix from their ranges, and the heading from bearings.

LanBLoc's last steps (see :mod:`secnav.perception.lanbloc`), run the same way on stereo ranges
(:class:`~secnav.perception.lanbloc.LanBLoc`) and on the sensor model's draws
(:class:`~secnav.perception.sensor_model.SensorModel`), so that both fail alike:

- one detection per class, the highest-scoring: the database has no two landmarks of a class within twice
  the detection range (the battlefield generator guarantees it);
- a class names one or a few landmarks; the candidates are those within
  :attr:`LanBLocConfig.prior_radius_m` of the prior position when there is one;
- the assignment whose landmark layout best matches the measured ranges and bearings (a 2-D rigid fit, RMS
  residual) wins; observations that fit no layout are set aside down to :attr:`LanBLocConfig.min_landmarks`,
  and a layout that fits no assignment within :attr:`LanBLocConfig.identity_gate_m` gives "no fix";
- the fix, by :attr:`LanBLocConfig.fix_method`: ``"trilateration"`` (the paper's, the default:
  :func:`secnav.perception.trilateration.trilaterate` from the ranges, started from the layout fit's position;
  then the heading: each used landmark's world bearing minus its measured bearing is a sample, their weighted
  circular mean is reported with its standard deviation) or ``"resection"``
  (:func:`secnav.perception.resection.resect`: position and heading from ranges and bearings together, started
  from the layout fit's pose, with a χ² test and leave-one-out of one inconsistent landmark).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from secnav.perception.detector import Detection
from secnav.perception.raim import raim_trilaterate, resection_outcome
from secnav.perception.resection import (
    DEFAULT_ALPHA,
    DEFAULT_BEARING_SIGMA_RAD,
    RangeBearingMeasurement,
    ResectionFix,
    resect,
)
from secnav.perception.results import LandmarkObservation
from secnav.perception.stereo import NoRange, RangeBearing, cut_by_side_border
from secnav.perception.trilateration import Bounds, Fix, NoFix, RangeMeasurement, trilaterate

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario

Prior = tuple[float, float, float]  # x, y, heading
FIX_METHODS = ("trilateration", "resection")


@dataclass(frozen=True)
class LandmarkRef:
    """One entry of the landmark database: id, class name, world (x, y), yaw (rad)."""

    id: str
    cls: str
    position: tuple[float, float]
    yaw: float = 0.0


def landmark_refs(scenario: Scenario) -> list[LandmarkRef]:
    """The scenario's landmarks as the database the rover carries."""
    return [LandmarkRef(lm.id, lm.cls, tuple(lm.position), lm.yaw) for lm in scenario.landmarks]


@dataclass(frozen=True)
class LanBLocConfig:
    """Choices the paper leaves open (see the module docstring for where each is used).

    ``min_landmarks`` 3 (a 2-D fix from ranges); ``max_residual_m`` rejects fixes whose RMS range residual is
    larger (None: off); ``identity_gate_m`` the largest RMS misfit of the rigid layout fit (stereo ranges to
    60 m are good to ~0.5 m, bearings to ~0.1°: 2 m is several sigmas yet far below the 100+ m between
    same-class landmarks); ``prior_radius_m`` keeps candidates this close to the prior position (the
    detection range plus room for the prior's error); ``max_assignments`` caps the identity search;
    ``min_score`` drops weaker detections; ``min_range_sigma_m`` floors each range's sigma;
    ``use_view_azimuth`` passes the direction a lone candidate is seen from to the stereo range.
    ``fix_method`` ``"trilateration"`` (the paper's) or ``"resection"`` (ranges and bearings together); for
    resection, ``bearing_sigma_rad`` is each bearing's standard deviation (default: the measured one, see
    :data:`secnav.perception.resection.DEFAULT_BEARING_SIGMA_RAD`) and ``resection_alpha`` the χ² test's
    false-alarm probability (None: no test). ``raim_alpha`` turns on the RAIM-style fault detection and exclusion
    of the trilateration fix (:mod:`secnav.perception.raim`; its false-alarm probability per fix; None: off, the
    paper's pipeline); with resection it reports resection's own test as the fix's ``raim`` outcome.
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
    fix_method: str = "trilateration"
    bearing_sigma_rad: float = DEFAULT_BEARING_SIGMA_RAD
    resection_alpha: float | None = DEFAULT_ALPHA
    raim_alpha: float | None = None

    def __post_init__(self) -> None:
        if self.fix_method not in FIX_METHODS:
            raise ValueError(f"fix_method: {self.fix_method!r} is not one of {', '.join(FIX_METHODS)}")
        if not (math.isfinite(self.bearing_sigma_rad) and self.bearing_sigma_rad > 0):
            raise ValueError(f"bearing_sigma_rad: {self.bearing_sigma_rad} must be finite and > 0")
        if self.resection_alpha is not None and not (0.0 < self.resection_alpha < 1.0):
            raise ValueError(f"resection_alpha: {self.resection_alpha} must be in (0, 1) or None")
        if self.raim_alpha is not None and not (0.0 < self.raim_alpha < 1.0):
            raise ValueError(f"raim_alpha: {self.raim_alpha} must be in (0, 1) or None")

    @classmethod
    def for_detection_range(cls, max_range_m: float) -> LanBLocConfig:
        """The defaults for a camera that detects landmarks up to ``max_range_m``."""
        # 5 m beyond the detection range: a landmark just inside it may measure a little beyond.
        return cls(max_range_m=max_range_m + 5.0, prior_radius_m=max_range_m + 25.0)


# ---------------------------------------------------------------------------------------------
# Layout fit
# ---------------------------------------------------------------------------------------------


def rigid_fit(body_xy: np.ndarray, world_xy: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The 2-D rotation + translation taking ``body_xy`` onto ``world_xy`` (Kabsch), least squares.

    Returns (RMS residual, rotation angle, translation): ``world ≈ R(angle) body + t``, so ``t`` is the body
    origin's world position and ``angle`` the body's heading. A layout that only a reflection fits has RMS inf.
    """
    # The means as ndarray.mean computes them (sum, then divide by the count), without its dispatch overhead.
    mb, mw = np.add.reduce(body_xy, axis=0) / len(body_xy), np.add.reduce(world_xy, axis=0) / len(world_xy)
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
    combo, rms, _ = _best_assignment(body_xy, candidates, max_assignments)
    return combo, rms


_Fit = tuple[float, float, np.ndarray]  # rigid_fit's (RMS, angle, translation)


def _best_assignment(
    body_xy: np.ndarray, candidates: Sequence[Sequence[LandmarkRef]], max_assignments: int
) -> tuple[tuple[LandmarkRef, ...] | None, float, _Fit | None]:
    """:func:`assign_identities` and the best assignment's :func:`rigid_fit` (None where none was fitted), so
    that the fix need not fit the same layout again."""
    n = len(candidates)
    if n == 0 or any(len(c) == 0 for c in candidates):
        return None, math.inf, None
    if math.prod(len(c) for c in candidates) > max_assignments:
        return None, math.inf, None
    if n == 1:
        return ((tuple(candidates[0]), 0.0) if len(candidates[0]) == 1 else (None, math.inf)) + (None,)
    best, best_rms, best_fit = None, math.inf, None
    for combo in itertools.product(*candidates):
        if len({lm.id for lm in combo}) < n:
            continue
        fit = rigid_fit(body_xy, np.array([lm.position for lm in combo], dtype=float))
        if fit[0] < best_rms:
            best, best_rms, best_fit = combo, fit[0], fit
    return best, best_rms, best_fit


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
    keep, combo, rms, _ = _robust_assignment(body_xy, candidates, gate_m, min_size, max_assignments)
    return keep, combo, rms


def _robust_assignment(
    body_xy: np.ndarray,
    candidates: Sequence[Sequence[LandmarkRef]],
    gate_m: float,
    min_size: int,
    max_assignments: int,
) -> tuple[list[int], tuple[LandmarkRef, ...] | None, float, _Fit | None]:
    """:func:`robust_assignment` and the winning assignment's :func:`rigid_fit` (None where none was fitted)."""
    n = len(candidates)
    best_rms = math.inf
    for size in range(n, min_size - 1, -1):
        found: tuple[list[int], tuple[LandmarkRef, ...], float, _Fit | None] | None = None
        for keep in itertools.combinations(range(n), size):
            combo, rms, fit = _best_assignment(body_xy[list(keep)], [candidates[k] for k in keep], max_assignments)
            best_rms = min(best_rms, rms)
            if combo is not None and rms <= gate_m and (found is None or rms < found[2]):
                found = (list(keep), combo, rms, fit)
        if found is not None:
            return found
    return [], None, best_rms, None


def heading_from_bearings(
    fix: Fix, pairs: Sequence[tuple[LandmarkRef, RangeBearing]]
) -> tuple[float | None, float | None]:
    """The heading (rad) that turns each measured bearing onto the landmark's world bearing from ``fix``, and
    its standard deviation: a circular mean weighted by how far the fix's position error swings each sample."""
    if not pairs:
        return None, None
    samples, weights = [], []
    # The bearing's own error is ~0.1 deg; the fix's position error seen from the landmark dominates.
    pos_sigma = math.sqrt(max(np.trace(fix.covariance), 1e-6) / 2)
    for lm, rb in pairs:
        d = math.dist(lm.position, fix.position)
        samples.append(math.atan2(lm.position[1] - fix.y, lm.position[0] - fix.x) - rb.bearing_rad)
        weights.append(1.0 / (math.atan2(pos_sigma, max(d, 1.0)) ** 2 + math.radians(0.2) ** 2))
    s = np.array(samples)
    w = np.array(weights)
    mean = math.atan2(float((w * np.sin(s)).sum()), float((w * np.cos(s)).sum()))
    return mean, float(1.0 / math.sqrt(w.sum()))


# ---------------------------------------------------------------------------------------------
# The identifier
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentifiedFix:
    """:meth:`LandmarkIdentifier.locate`'s outcome: the fix, each detection's fate, the heading."""

    fix: Fix | NoFix
    observations: tuple[LandmarkObservation, ...]
    heading: float | None
    heading_sigma: float | None


class LandmarkIdentifier:
    """Ranged detections -> identities -> fix and heading, on one landmark database within map bounds.

    ``bounds`` (xmin, ymin, xmax, ymax) bound the trilateration's refinement; ``config`` sets the gates.
    """

    def __init__(self, landmarks: Sequence[LandmarkRef], bounds: Bounds, config: LanBLocConfig | None = None) -> None:
        self.landmarks = tuple(landmarks)
        self.bounds = tuple(float(v) for v in bounds)
        self.config = config or LanBLocConfig()
        self._by_class: dict[str, list[LandmarkRef]] = {}
        for lm in self.landmarks:
            self._by_class.setdefault(lm.cls, []).append(lm)

    @classmethod
    def from_scenario(cls, scenario: Scenario, config: LanBLocConfig | None = None) -> LandmarkIdentifier:
        """The scenario's database and bounds; ``config`` defaults to its camera's detection range's."""
        config = config or LanBLocConfig.for_detection_range(scenario.camera.max_range_m)
        return cls(landmark_refs(scenario), scenario.bounds, config)

    def best_per_class(self, detections: Sequence[Detection]) -> list[Detection]:
        """One detection per class, the highest-scoring above ``min_score``, left to right."""
        best: dict[str, Detection] = {}
        for d in detections:
            if d.score >= self.config.min_score and (d.cls not in best or d.score > best[d.cls].score):
                best[d.cls] = d
        return sorted(best.values(), key=lambda d: d.box[0])

    def candidates(self, cls: str, prior: Prior | None) -> list[LandmarkRef]:
        """The database landmarks a detection of ``cls`` may be (near ``prior`` when given)."""
        cands = self._by_class.get(cls, [])
        if prior is None:
            return list(cands)
        r = self.config.prior_radius_m
        return [lm for lm in cands if math.dist(lm.position, prior[:2]) <= r]

    def view_azimuth(self, candidates: Sequence[LandmarkRef], prior: Prior | None) -> float | None:
        """The direction a lone candidate is seen from, in its own frame (prior position, its yaw); else None."""
        if not self.config.use_view_azimuth or prior is None or len(candidates) != 1:
            return None
        lm = candidates[0]
        return math.atan2(prior[1] - lm.position[1], prior[0] - lm.position[0]) - lm.yaw

    def identify_and_fix(
        self,
        detections: Sequence[Detection],
        measured: Sequence[RangeBearing | NoRange],
        candidates: Sequence[Sequence[LandmarkRef]],
        image_width: float | None = None,
    ) -> tuple[Fix | NoFix, dict[int, LandmarkRef], list[int]]:
        """Identity, then the fix (:attr:`LanBLocConfig.fix_method`), on the ranged detections (``measured`` from
        the body origin). ``image_width``: resection leaves out the bearings of boxes cut by the image's side
        border (biased towards the image); None: every bearing is used.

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
        keep, combo, rms, fit = _robust_assignment(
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
        # (The identity search fitted this very layout already: the same inputs, the same bits.)
        _, angle, origin = fit or rigid_fit(body_xy[keep], np.array([lm.position for lm in combo], dtype=float))
        if cfg.fix_method == "resection":
            start = (float(origin[0]), float(origin[1]), angle)
            return self._resect(detections, measured, ids, ranged, start, image_width), ids, ranged
        meas = [
            RangeMeasurement(
                ids[i].id, ids[i].position, measured[i].range_m, max(measured[i].sigma_m, cfg.min_range_sigma_m)
            )
            for i in ranged
        ]
        return self._trilaterate(meas, (float(origin[0]), float(origin[1]))), ids, ranged

    def _trilaterate(self, meas: Sequence[RangeMeasurement], hint: tuple[float, float] | None) -> Fix | NoFix:
        """The range fix: the paper's trilateration, or with :attr:`LanBLocConfig.raim_alpha` its RAIM version."""
        cfg = self.config
        if cfg.raim_alpha is not None:
            return raim_trilaterate(
                meas,
                self.bounds,
                alpha=cfg.raim_alpha,
                min_landmarks=cfg.min_landmarks,
                max_residual_m=cfg.max_residual_m,
                hint=hint,
            )
        return trilaterate(
            meas, self.bounds, min_landmarks=cfg.min_landmarks, max_residual_m=cfg.max_residual_m, hint=hint
        )

    def fix_from_landmarks(
        self, pairs: Sequence[tuple[LandmarkRef, RangeBearing]], prior: Prior | None
    ) -> tuple[Fix | NoFix, float | None, float | None]:
        """The fix (and heading, its sigma) from already identified landmarks: the fix step again on a subset,
        e.g. without the landmarks a monitor excluded. ``prior`` (x, y, heading) starts the solver."""
        cfg = self.config
        if len(pairs) < cfg.min_landmarks:
            ids = tuple(lm.id for lm, _ in pairs)
            return NoFix(f"need at least {cfg.min_landmarks} landmarks, got {len(pairs)}", ids, "too_few"), None, None
        if cfg.fix_method == "resection":
            meas = [
                RangeBearingMeasurement(
                    RangeMeasurement(lm.id, lm.position, rb.range_m, max(rb.sigma_m, cfg.min_range_sigma_m)),
                    rb.bearing_rad,
                    cfg.bearing_sigma_rad,
                )
                for lm, rb in pairs
            ]
            start = prior if prior is not None else (*np.mean([lm.position for lm, _ in pairs], axis=0), 0.0)
            fix = resect(meas, start, self.bounds, min_landmarks=cfg.min_landmarks, alpha=cfg.resection_alpha)
            if cfg.raim_alpha is not None:
                fix = resection_outcome(fix, cfg.resection_alpha)
            if isinstance(fix, ResectionFix):
                return fix, fix.heading, fix.heading_sigma
            return fix, None, None
        meas = [
            RangeMeasurement(lm.id, lm.position, rb.range_m, max(rb.sigma_m, cfg.min_range_sigma_m)) for lm, rb in pairs
        ]
        fix = self._trilaterate(meas, None if prior is None else (float(prior[0]), float(prior[1])))
        if not isinstance(fix, Fix):
            return fix, None, None
        used = set(fix.landmarks)
        return fix, *heading_from_bearings(fix, [(lm, rb) for lm, rb in pairs if lm.id in used])

    def _resect(
        self,
        detections: Sequence[Detection],
        measured: Sequence[RangeBearing | NoRange],
        ids: dict[int, LandmarkRef],
        ranged: list[int],
        start: Prior,
        image_width: float | None,
    ) -> Fix | NoFix:
        cfg = self.config
        meas = []
        for i in ranged:
            box = detections[i].box
            cut = image_width is not None and cut_by_side_border(box, image_width)
            sigma = max(measured[i].sigma_m, cfg.min_range_sigma_m)
            rng = RangeMeasurement(ids[i].id, ids[i].position, measured[i].range_m, sigma)
            meas.append(RangeBearingMeasurement(rng, measured[i].bearing_rad, None if cut else cfg.bearing_sigma_rad))
        fix = resect(meas, start, self.bounds, min_landmarks=cfg.min_landmarks, alpha=cfg.resection_alpha)
        return resection_outcome(fix, cfg.resection_alpha) if cfg.raim_alpha is not None else fix

    def locate(
        self,
        detections: Sequence[Detection],
        measured: Sequence[RangeBearing | NoRange],
        candidates: Sequence[Sequence[LandmarkRef]],
        image_width: float | None = None,
    ) -> IdentifiedFix:
        """:meth:`identify_and_fix`, then each detection's identity and the heading.

        ``image_width``: leave landmarks whose box touches the image's side border out of the heading while any
        other is left (their bearing is biased towards the image: the ray through the visible part); None:
        use every landmark of the fix (the sensor model's boxes are never cut).
        """
        fix, ids, ranged = self.identify_and_fix(detections, measured, candidates, image_width)
        used = set(fix.landmarks) if isinstance(fix, Fix) else set()
        if not ids:  # unambiguous classes still get their identity for reporting
            ids = {i: c[0] for i, c in enumerate(candidates) if len(c) == 1}
        observations = tuple(
            LandmarkObservation(det, ids[i].id if i in ids else None, measured[i], i in ids and ids[i].id in used)
            for i, det in enumerate(detections)
        )
        if not isinstance(fix, Fix):
            return IdentifiedFix(fix, observations, None, None)
        if isinstance(fix, ResectionFix):  # the heading is part of the solution
            return IdentifiedFix(fix, observations, fix.heading, fix.heading_sigma)
        pairs = [(ids[i], measured[i]) for i in ranged if ids[i].id in used]
        if image_width is not None:
            inner = [
                (ids[i], measured[i])
                for i in ranged
                if ids[i].id in used and not cut_by_side_border(detections[i].box, image_width)
            ]
            pairs = inner or pairs
        return IdentifiedFix(fix, observations, *heading_from_bearings(fix, pairs))
