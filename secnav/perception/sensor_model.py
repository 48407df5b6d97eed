"""A statistical model of LanBLoc for ``--perception model``: fixes without rendering.

:class:`SensorModel` replaces rendering + detection + stereo with draws from a fitted error model, then runs
the real pipeline's last steps as :class:`~secnav.perception.lanbloc.LanBLoc` runs them after ranging (one
detection per class, candidates near the prior, :func:`~secnav.perception.identification.robust_assignment`,
:func:`~secnav.perception.trilateration.trilaterate`, the heading), so its fixes fail the way the real ones
do: 2 landmarks or a collinear layout give a ``NoFix``, a misclassified landmark an inconsistent layout.
(Both run :class:`~secnav.perception.identification.LandmarkIdentifier`, the same object.)

What is modelled, per landmark and per view:

- **visibility** (:class:`~secnav.perception.visibility.Visibility`): inside the camera's horizontal field
  of view (the landmark's axis, with a small margin), within ``camera.max_range_m`` of the rover, and
  with a clear 2-D line of sight from the left camera (other landmarks' footprint discs and obstacles'
  footprints block it, whatever their height);
- **detection**: a visible landmark is detected *and* ranged with probability ``p_detect`` of its range bin;
- **range**: ``r_measured = r_true · (1 + b + σ·n)``, ``n ~ N(0, 1)``, with the bin's relative bias ``b``
  (``range_bias_rel``) and relative spread ``σ`` (``range_sigma_rel``);
- **bearing**: the true bearing from the rover's reference point plus ``N(0, bearing_sigma_rad²)``;
- **reported sigma**: the sigma the real pipeline would report for the range, ``reported_sigma_rel ·
  r_measured`` (floored by :attr:`LanBLocConfig.min_range_sigma_m` as LanBLoc does), so the fix covariance
  is as (in)consistent as the real one;
- **confusion**: with probability ``p_confuse`` the detection gets another class of the database (uniformly
  among the others), which the identity step then has to cope with.

What is not: errors correlated between the landmarks of one frame (a shared disparity bias, a rover pitch),
partial occlusion (2-D line of sight is all or nothing; a low obstacle hides a tall landmark), landmarks cut
by the image border (they are simply not visible), detections that are not ranged (merged into
``p_detect``), false positives, lighting, motion blur. Detection boxes are a projection of the landmark's
footprint circle and height at its axis depth (for ordering and display only; no range comes from them).

The parameters (:class:`SensorModelParams`) are fitted by :func:`fit_sensor_model` from rendered runs, which
``secnav calibrate-sensor`` collects and writes to ``sim/assets/sensor_model.json``
(:data:`secnav.description.resources.SENSOR_MODEL`); :meth:`SensorModelParams.nominal` gives hand-picked
values for tests. All randomness comes from the ``numpy.random.Generator`` passed to :meth:`SensorModel.observe`,
drawn in a fixed order, so a seed gives one result. Like the rest of :mod:`secnav.perception`, this module
imports neither MuJoCo nor :mod:`secnav.world`.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.description.camera import RANGE_BINS_M
from secnav.description.resources import SENSOR_MODEL
from secnav.files import atomic_write_text
from secnav.perception.detection_faults import DetectionEdit
from secnav.perception.detector import Detection
from secnav.perception.identification import LanBLocConfig, LandmarkIdentifier, LandmarkRef, Prior, landmark_refs
from secnav.perception.results import LanBLocResult
from secnav.perception.rig import RigCalibration
from secnav.perception.stereo import LandmarkSize, RangeBearing, load_stereo_params
from secnav.perception.visibility import (
    DEFAULT_FOOTPRINT_IN_VIEW,
    DEFAULT_FOV_MARGIN_RAD,
    Visibility,
    blockers_from_scenario,
    scaled_sizes,
)

if TYPE_CHECKING:
    from secnav.description.scenario import Landmark, Scenario

"""Where ``secnav calibrate-sensor`` writes the fitted parameters and :func:`load_sensor_model` reads them."""

MIN_BIN_SAMPLES = 5
RANGE_SIGMA_REL_FLOOR = 1e-4  # a fitted spread is never below this (a bin of identical errors is not exact)
BEARING_SIGMA_FLOOR_RAD = 1e-5
_MAD_TO_SIGMA = 1.4826  # the median absolute deviation of a Gaussian is 0.6745 sigma
_FORMAT = "secnav-sensor-model"
_VERSION = 1
_PER_BIN = ("p_detect", "range_bias_rel", "range_sigma_rel", "bearing_sigma_rad", "reported_sigma_rel", "p_confuse")


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorModelParams:
    """The fitted error model: per range bin, detection probability, range and bearing errors, reported sigma.

    ``bins_m``: increasing bin edges in metres (n + 1 values for n bins; a range below the first edge uses the
    first bin, one above the last the last bin). Ranges are true horizontal ranges from the rover's reference
    point to the landmark's axis. Per bin (a single number is repeated over all bins):

    - ``p_detect``: probability that a visible landmark is detected (and ranged), in [0, 1];
    - ``range_bias_rel``: mean of ``(measured − true) / true``, in (−1, 1);
    - ``range_sigma_rel``: standard deviation of the same, >= 0;
    - ``bearing_sigma_rad``: standard deviation of the bearing error, >= 0;
    - ``reported_sigma_rel``: the range sigma the pipeline reports, relative to the range, >= 0;
    - ``p_confuse``: probability that a detection then has the wrong class, in [0, 1] (default 0).

    ``fit_info``: how the values were obtained (views, command, counts per bin); JSON-compatible, no dates.
    Invalid values raise ``ValueError`` naming the field and the allowed range.
    """

    bins_m: tuple[float, ...]
    p_detect: tuple[float, ...]
    range_bias_rel: tuple[float, ...]
    range_sigma_rel: tuple[float, ...]
    bearing_sigma_rad: tuple[float, ...]
    reported_sigma_rel: tuple[float, ...]
    p_confuse: tuple[float, ...] = (0.0,)
    fit_info: Mapping[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        values = _validated({f.name: getattr(self, f.name) for f in fields(self)}, "SensorModelParams")
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @property
    def n_bins(self) -> int:
        return len(self.bins_m) - 1

    def bin_index(self, range_m: float | np.ndarray) -> np.ndarray:
        """The bin of each range (clipped into the first and last bins)."""
        idx = np.searchsorted(np.asarray(self.bins_m), np.asarray(range_m, dtype=float), side="right") - 1
        return np.clip(idx, 0, self.n_bins - 1)

    @classmethod
    def nominal(cls) -> SensorModelParams:
        """Hand-picked values, **not fitted**: for tests and as a starting point only.

        Bins 0-10-20-40-60 m; detection 0.97, 0.95, 0.90, 0.80; no range bias; relative range spread 1.5 %,
        1 %, 1 %, 1.5 % (about the stereo benchmark's median errors, see :mod:`secnav.perception.stereo`),
        reported as the same; bearing spread 0.002 rad; no confusion. Use the fitted
        :data:`secnav.description.resources.SENSOR_MODEL` (``secnav calibrate-sensor``) for experiments.
        """
        return cls(
            bins_m=RANGE_BINS_M,
            p_detect=(0.97, 0.95, 0.90, 0.80),
            range_bias_rel=(0.0, 0.0, 0.0, 0.0),
            range_sigma_rel=(0.015, 0.01, 0.01, 0.015),
            bearing_sigma_rad=(0.002,),
            reported_sigma_rel=(0.015, 0.01, 0.01, 0.015),
            p_confuse=(0.0,),
            fit_info={"source": "nominal: hand-picked, not fitted"},
        )

    # -- files ------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": _FORMAT, "version": _VERSION, "bins_m": list(self.bins_m)}
        for name in _PER_BIN:
            out[name] = list(getattr(self, name))
        out["fit_info"] = _plain(self.fit_info)
        return out

    @classmethod
    def from_dict(cls, data: Any, source: str = "<memory>") -> SensorModelParams:
        """Parameters from the parsed JSON; errors name ``source`` and the field."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: expected a JSON object, got {type(data).__name__}")
        known = {"format", "version", "bins_m", *_PER_BIN, "fit_info"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown field(s) {', '.join(map(repr, unknown))}; known: {sorted(known)}")
        if data.get("format", _FORMAT) != _FORMAT:
            raise ValueError(f"{source}: format: expected {_FORMAT!r}, got {data['format']!r}")
        if data.get("version", _VERSION) != _VERSION:
            raise ValueError(f"{source}: version: expected {_VERSION}, got {data['version']!r}")
        missing = [name for name in ("bins_m", *_PER_BIN[:-1]) if name not in data]
        if missing:
            raise ValueError(f"{source}: missing field(s) {', '.join(map(repr, missing))}")
        values = {name: data[name] for name in ("bins_m", *_PER_BIN) if name in data}
        values["fit_info"] = data.get("fit_info", {})
        return cls(**_validated(values, source))

    def to_json(self, path: str | Path) -> Path:
        """Write the parameters as JSON, atomically (a crash never leaves half a file)."""
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_json(cls, path: str | Path) -> SensorModelParams:
        """Read :meth:`to_json`'s file; a bad field raises ``ValueError`` naming the file and the field."""
        path = Path(path)
        text = path.read_text(encoding="utf-8")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON: {exc}") from None
        return cls.from_dict(data, str(path))


def load_sensor_model(path: str | Path = SENSOR_MODEL) -> SensorModelParams:
    """The fitted sensor model (default: the committed :data:`secnav.description.resources.SENSOR_MODEL`)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: sensor model not found; fit it with `secnav calibrate-sensor`")
    return SensorModelParams.from_json(path)


_LIMITS: dict[str, tuple[float, float, bool, str]] = {
    # name: (low, high, bounds inclusive, description)
    "p_detect": (0.0, 1.0, True, "in [0, 1]"),
    "p_confuse": (0.0, 1.0, True, "in [0, 1]"),
    "range_bias_rel": (-1.0, 1.0, False, "in (-1, 1)"),
    "range_sigma_rel": (0.0, math.inf, True, ">= 0"),
    "bearing_sigma_rad": (0.0, math.inf, True, ">= 0"),
    "reported_sigma_rel": (0.0, math.inf, True, ">= 0"),
}


def _numbers(value: Any, where: str) -> tuple[float, ...]:
    items = [value] if isinstance(value, int | float) and not isinstance(value, bool) else value
    if isinstance(items, str | bytes | Mapping) or not isinstance(items, Iterable):
        raise ValueError(f"{where}: expected a number or a list of numbers, got {value!r}")
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
            raise ValueError(f"{where}: expected numbers, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"{where}: values must be finite, got {v!r}")
        out.append(float(v))
    return tuple(out)


def _validated(values: Mapping[str, Any], source: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    bins = _numbers(values["bins_m"], f"{source}: bins_m")
    if len(bins) < 2:
        raise ValueError(f"{source}: bins_m: need at least 2 edges (one bin), got {list(bins)}")
    if bins[0] < 0 or any(b <= a for a, b in itertools.pairwise(bins)):
        raise ValueError(f"{source}: bins_m: edges must be >= 0 and strictly increasing, got {list(bins)}")
    out["bins_m"] = bins
    n = len(bins) - 1
    for name in _PER_BIN:
        raw = values.get(name, (0.0,)) if name == "p_confuse" else values[name]
        vals = _numbers(raw, f"{source}: {name}")
        if len(vals) == 1:
            vals = vals * n
        if len(vals) != n:
            raise ValueError(f"{source}: {name}: expected 1 or {n} values (one per bin of bins_m), got {len(vals)}")
        lo, hi, inclusive, desc = _LIMITS[name]
        for i, v in enumerate(vals):
            inside = lo <= v <= hi if inclusive else lo < v < hi
            if not inside:
                raise ValueError(f"{source}: {name}[{i}]: {v!r} is not {desc}")
        out[name] = vals
    info = values.get("fit_info", {})
    if info is None:
        info = {}
    if not isinstance(info, Mapping):
        raise ValueError(f"{source}: fit_info: expected an object, got {type(info).__name__}")
    out["fit_info"] = dict(info)
    return out


def _plain(value: Any) -> Any:
    """JSON-compatible copy (tuples to lists, numpy scalars to Python numbers)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


# ---------------------------------------------------------------------------------------------
# Fitting
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Observation:
    """One visible landmark in one rendered view, as :func:`fit_sensor_model` reads it.

    ``range_m``: true horizontal range from the rover's reference point to the landmark's axis; ``detected``:
    detected with the right class *and* ranged; ``range_error_m`` (measured − true), ``bearing_error_rad``
    and ``reported_sigma_m`` (the pipeline's sigma): NaN when not ranged; ``confused``: detected with the
    wrong class.
    """

    range_m: float
    detected: bool
    range_error_m: float = math.nan
    bearing_error_rad: float = math.nan
    reported_sigma_m: float = math.nan
    confused: bool = False


def _field(rec: Any, name: str, default: Any = None) -> Any:
    if isinstance(rec, Mapping):
        return rec.get(name, default)
    return getattr(rec, name, default)


def fit_sensor_model(
    records: Iterable[Mapping[str, Any] | Observation],
    bins: Sequence[float] = RANGE_BINS_M,
    fit_info: Mapping[str, Any] | None = None,
    *,
    min_samples: int = MIN_BIN_SAMPLES,
) -> SensorModelParams:
    """Fit :class:`SensorModelParams` to per-landmark, per-view records of rendered runs.

    Parameters
    ----------
    records
        One :class:`Observation` (or a dict with its fields) per *visible* landmark per view (visible as
        :class:`secnav.perception.visibility.Visibility` defines it).
    bins
        Range bin edges in metres (ranges outside go to the first or last bin).
    fit_info
        Provenance to keep (views, command, ...); the fit adds ``records`` and, per bin, ``visible``,
        ``ranged``, ``confused`` counts and where sparse bins took their values from.
    min_samples
        Per bin: with fewer visible records, ``p_detect`` and ``p_confuse`` are borrowed; with fewer ranged
        ones, the error statistics are. A sparse bin takes the values of the nearest bin that has enough
        (the nearer-range one on a tie); ``fit_info["detection_from_bin"]`` and ``["errors_from_bin"]`` say
        which bin each value came from.

    Per bin: ``p_detect`` = the share detected (``detected`` or ``confused``: the model first detects, then
    maybe confuses, so with no confusions it is the ``detected`` share); ``range_bias_rel`` = the median
    relative range error; ``range_sigma_rel`` = the robust spread ``1.4826 · MAD`` of the relative errors (floored at
    :data:`RANGE_SIGMA_REL_FLOOR`), which ignores the occasional gross error (those are for the fault
    models); ``bearing_sigma_rad`` = the same robust spread of the bearing errors about their median;
    ``reported_sigma_rel`` = the median of reported sigma / true range; ``p_confuse`` = confused over
    (detected or confused). Error statistics come from the ``detected`` records with a finite range error.

    Raises
    ------
    ValueError
        On a record with a missing or invalid field, or when no bin has ``min_samples`` records.
    """
    r_arr, det_arr, err_arr, berr_arr, rsig_arr, conf_arr = _record_arrays(records)
    edges = _numbers(bins, "bins")
    n_bins = len(edges) - 1
    b_idx = np.clip(np.searchsorted(np.asarray(edges), r_arr, side="right") - 1, 0, max(n_bins - 1, 0))
    ranged = det_arr & np.isfinite(err_arr) & (r_arr > 0)

    visible_n, ranged_n, confused_n = [], [], []
    p_det, p_conf, bias, sigma, bsig, rep = [], [], [], [], [], []
    for b in range(n_bins):
        in_bin = b_idx == b
        visible_n.append(int(in_bin.sum()))
        confused_n.append(int((in_bin & conf_arr).sum()))
        seen = int((in_bin & (det_arr | conf_arr)).sum())
        p_det.append(seen / visible_n[-1] if visible_n[-1] else math.nan)
        p_conf.append(confused_n[-1] / seen if seen else 0.0)
        sel = in_bin & ranged
        ranged_n.append(int(sel.sum()))
        stats = _error_statistics(err_arr[sel] / r_arr[sel], berr_arr[sel], rsig_arr[sel] / r_arr[sel])
        for values, v in zip((bias, sigma, bsig, rep), stats, strict=True):
            values.append(v)

    det_from = _donors([n >= min_samples for n in visible_n], "visible", visible_n, min_samples)
    err_from = _donors([n >= min_samples for n in ranged_n], "ranged", ranged_n, min_samples)
    # A bin with enough ranged records but no bearings or reported sigmas in them borrows those too.
    bsig_from = _donors([math.isfinite(v) and ranged_n[b] >= min_samples for b, v in enumerate(bsig)], "", [], 0)
    rep_from = _donors([math.isfinite(v) and ranged_n[b] >= min_samples for b, v in enumerate(rep)], "", [], 0)
    info = dict(fit_info or {})
    info.update(
        {
            "records": len(r_arr),
            "min_samples": int(min_samples),
            "visible": visible_n,
            "ranged": ranged_n,
            "confused": confused_n,
            "detection_from_bin": det_from,
            "errors_from_bin": err_from,
        }
    )
    if bsig_from is None or rep_from is None:
        missing = "bearing_error_rad" if bsig_from is None else "reported_sigma_m"
        raise ValueError(f"no ranged record has a finite {missing}")
    return SensorModelParams(
        bins_m=edges,
        p_detect=tuple(p_det[det_from[b]] for b in range(n_bins)),
        range_bias_rel=tuple(bias[err_from[b]] for b in range(n_bins)),
        range_sigma_rel=tuple(sigma[err_from[b]] for b in range(n_bins)),
        bearing_sigma_rad=tuple(bsig[bsig_from[b]] for b in range(n_bins)),
        reported_sigma_rel=tuple(rep[rep_from[b]] for b in range(n_bins)),
        p_confuse=tuple(p_conf[det_from[b]] for b in range(n_bins)),
        fit_info=info,
    )


def _record_arrays(records: Iterable[Mapping[str, Any] | Observation]) -> tuple[np.ndarray, ...]:
    """Range, detected, range error, bearing error, reported sigma and confused of each record, as arrays."""
    rng_m, det, err, berr, rsig, conf = [], [], [], [], [], []
    for i, rec in enumerate(records):
        r = _field(rec, "range_m")
        d = _field(rec, "detected")
        if r is None or d is None:
            raise ValueError(f"record {i}: needs range_m and detected, got {rec!r}")
        r = float(r)
        if not (math.isfinite(r) and r >= 0):
            raise ValueError(f"record {i}: range_m must be finite and >= 0, got {r!r}")
        rng_m.append(r)
        det.append(bool(d))
        err.append(float(_field(rec, "range_error_m", math.nan)))
        berr.append(float(_field(rec, "bearing_error_rad", math.nan)))
        rsig.append(float(_field(rec, "reported_sigma_m", math.nan)))
        conf.append(bool(_field(rec, "confused", False)))
    return (
        np.array(rng_m),
        np.array(det, dtype=bool),
        np.array(err),
        np.array(berr),
        np.array(rsig),
        np.array(conf, dtype=bool),
    )


def _error_statistics(rel: np.ndarray, berr: np.ndarray, rep_rel: np.ndarray) -> tuple[float, float, float, float]:
    """One bin's range bias and robust spread, bearing spread and reported sigma (NaN where no value is finite).

    ``rel``: relative range errors of the ranged records; ``berr``: their bearing errors; ``rep_rel``: their
    reported sigma over the true range.
    """
    if len(rel):
        med = float(np.median(rel))
        bias, sigma = med, max(_MAD_TO_SIGMA * float(np.median(np.abs(rel - med))), RANGE_SIGMA_REL_FLOOR)
    else:
        bias, sigma = math.nan, math.nan
    be = berr[np.isfinite(berr)]
    if len(be):
        bsig = max(_MAD_TO_SIGMA * float(np.median(np.abs(be - np.median(be)))), BEARING_SIGMA_FLOOR_RAD)
    else:
        bsig = math.nan
    rs = rep_rel[np.isfinite(rep_rel)]
    return bias, sigma, bsig, float(np.median(rs)) if len(rs) else math.nan


def _donors(ok: Sequence[bool], what: str, counts: Sequence[int], need: int) -> list[int] | None:
    """For each bin, itself if ``ok`` else the nearest ok bin (lower on a tie); None (or raise) if none is."""
    good = [b for b, flag in enumerate(ok) if flag]
    if not good:
        if what:
            raise ValueError(f"too few records to fit: {what} per bin {list(counts)}, need {need} in at least one")
        return None
    return [b if ok[b] else min(good, key=lambda g: (abs(g - b), g)) for b in range(len(ok))]


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------


class SensorModel:
    """LanBLoc without images: visible landmarks -> noisy ranges and bearings -> the real identity and fix.

    Parameters
    ----------
    scenario
        The landmark database, obstacles, bounds and camera (``max_range_m``, ``mast_height_m``).
    params
        The error model (:func:`load_sensor_model`, or :meth:`SensorModelParams.nominal` in tests).
    rig
        The stereo rig: the field of view from ``K`` and ``image_size``, the camera position on the body.
    config
        As for :class:`~secnav.perception.lanbloc.LanBLoc` (identity gate, prior radius, residual gate,
        sigma floor); default: :meth:`LanBLocConfig.for_detection_range` of the scenario's camera.
    landmark_sizes
        Class -> height and footprint (default: ``stereo_params.json`` for the rig's resolution).
    margin_rad, footprint_in_view
        Field-of-view rule of :class:`~secnav.perception.visibility.Visibility`. The whole-footprint rule
        (``footprint_in_view`` 1) leaves out landmarks cut by the image border, which the real pipeline may
        still detect with a biased bearing; on the battlefield's reference paths it leaves fewer than 3
        landmarks at ~15 % of the points where the default axis-only rule (0) leaves ~1 %. Fit and use the
        model with the same rule.
    """

    def __init__(
        self,
        scenario: Scenario,
        params: SensorModelParams,
        rig: RigCalibration,
        config: LanBLocConfig | None = None,
        landmark_sizes: Mapping[str, LandmarkSize] | None = None,
        margin_rad: float = DEFAULT_FOV_MARGIN_RAD,
        footprint_in_view: float = DEFAULT_FOOTPRINT_IN_VIEW,
    ) -> None:
        if landmark_sizes is None:
            landmark_sizes = load_stereo_params(resolution=rig.image_size).landmark_sizes
        # LanBLoc's own identity step (per-class selection, candidates, layout fit, trilateration, heading).
        self.identifier = LandmarkIdentifier.from_scenario(scenario, config)
        self.params = params
        self.rig = rig
        self.config = self.identifier.config
        self.landmarks = self.identifier.landmarks
        self.bounds = self.identifier.bounds
        self.blockers = blockers_from_scenario(scenario, landmark_sizes)
        self.hfov_rad = rig.horizontal_fov_rad
        self.max_range_m = float(scenario.camera.max_range_m)
        self.mast_height_m = float(scenario.camera.mast_height_m)
        self.visibility = Visibility(
            self.landmarks,
            self.blockers,
            self.hfov_rad,
            self.max_range_m,
            rig.camera_xy_body,
            margin_rad,
            footprint_in_view,
        )
        self._lm_h = np.array([s.height_m for s in scaled_sizes(scenario, landmark_sizes)])
        self._classes = sorted({lm.cls for lm in self.landmarks})
        order = list(landmark_sizes)
        self._class_id = {c: (order.index(c) if c in order else -1) for c in self._classes}
        self._scenario = scenario
        self._landmark_sizes = landmark_sizes
        self._range_scale = 1.0

    @property
    def class_ids(self) -> list[tuple[str, int]]:
        """The map's classes with their detector class ids (what a confused or false detection can be)."""
        return [(c, self._class_id[c]) for c in self._classes]

    def set_truth(self, landmarks: Sequence[Landmark], range_scale: float = 1.0) -> None:
        """The world as it really is, which the map no longer describes (faults, docs/faults.md).

        ``landmarks``: every landmark standing now, moved, removed or added after the map was issued (the
        identity step still uses the map); visibility, line of sight and the true ranges come from them.
        ``range_scale``: every range seen from the camera is this factor times the true one (a stereo rig whose
        true baseline is ``1 / range_scale`` times its calibration measures ``Z = f B_cal / d``).
        """
        truth = dataclasses.replace(self._scenario, landmarks=tuple(landmarks))
        blockers = blockers_from_scenario(truth, self._landmark_sizes)
        v = self.visibility
        self.visibility = Visibility(
            landmark_refs(truth),
            blockers,
            v.hfov_rad,
            v.max_range_m,
            v.camera_xy_body,
            v.margin_rad,
            v.footprint_in_view,
        )
        self._lm_h = np.array([s.height_m for s in scaled_sizes(truth, self._landmark_sizes)])
        self._range_scale = float(range_scale)

    def visible(self, true_pose: Sequence[float]) -> list[tuple[LandmarkRef, float, float]]:
        """The landmarks visible from ``true_pose`` (:class:`~secnav.perception.visibility.Visibility`)."""
        return self.visibility(true_pose)

    def observe(
        self,
        true_pose: Sequence[float],
        rng: np.random.Generator,
        prior: Prior | None = None,
        edit: DetectionEdit | None = None,
    ) -> LanBLocResult:
        """One simulated LanBLoc output at the rover's true pose (x, y, θ); ``mode`` is ``"model"``.

        ``edit``: detector faults applied to the simulated detections before the identity step
        (:mod:`secnav.perception.detection_faults`); a detection it adds (a false one) is ranged as a box whose
        foot stands on flat ground (:meth:`_ground_range`), a swapped one keeps its landmark's measurement.

        Draws, in this order and always all of them (so a seed gives one result whatever the outcomes), one
        value per visible landmark each: detection uniform, range normal, bearing normal, confusion uniform,
        confused-class integer. ``prior`` (x, y, heading) narrows the identity candidates as in LanBLoc.
        """
        t0 = time.perf_counter()
        p = self.params
        idx, r_true, b_true, d_cam, b_cam = self.visibility.indices(true_pose)
        if self._range_scale != 1.0:
            r_true, b_true, d_cam = self._scaled_from_camera(true_pose, d_cam, b_cam)
        n = len(idx)
        u_det = rng.random(n)
        z_rng = rng.standard_normal(n)
        z_brg = rng.standard_normal(n)
        u_conf = rng.random(n)
        k_conf = rng.integers(0, max(len(self._classes) - 1, 1), size=n)
        bins = p.bin_index(r_true)
        p_det = np.asarray(p.p_detect)[bins]
        rel = np.asarray(p.range_bias_rel)[bins] + np.asarray(p.range_sigma_rel)[bins] * z_rng
        r_meas = np.maximum(r_true * (1.0 + rel), 0.0)
        b_meas = b_true + np.asarray(p.bearing_sigma_rad)[bins] * z_brg
        confused = u_conf < np.asarray(p.p_confuse)[bins]
        reported = np.asarray(p.reported_sigma_rel)[bins] * r_meas

        detections: list[Detection] = []
        meas_of: dict[int, RangeBearing] = {}  # id(detection) -> its measurement
        truth = self.visibility.landmarks  # the map's, unless set_truth said otherwise
        for j in np.nonzero(u_det < p_det)[0]:
            i = int(idx[j])
            cls = truth[i].cls
            if confused[j] and len(self._classes) > 1:
                others = [c for c in self._classes if c != cls]
                cls = others[int(k_conf[j])]
            box = self._box(float(d_cam[j]), float(b_cam[j]), i)
            det = Detection(cls, self._class_id[cls], box, 1.0)
            z_depth = float(d_cam[j] * math.cos(b_cam[j]) * (1.0 + rel[j]))
            area = int(max(box[2] - box[0], 0.0) * max(box[3] - box[1], 0.0))
            meas_of[id(det)] = RangeBearing(float(r_meas[j]), float(b_meas[j]), z_depth, area, float(reported[j]))
            detections.append(det)
        if edit is not None:
            by_box = {d.box: meas_of[id(d)] for d in detections}
            detections = edit(detections, self.rig.image_size)
            meas_of = {id(d): by_box.get(d.box) or self._ground_range(d) for d in detections}
        detections = self.identifier.best_per_class(detections)
        measured = [meas_of[id(d)] for d in detections]
        candidates = [self.identifier.candidates(d.cls, prior) for d in detections]
        # No box here is cut by the image border (visibility keeps the axis inside), so no border rule.
        located = self.identifier.locate(detections, measured, candidates, image_width=None)
        elapsed = time.perf_counter() - t0
        return LanBLocResult(
            located.fix,
            located.observations,
            located.heading,
            located.heading_sigma,
            {"model": elapsed, "total": elapsed},
            mode="model",
        )

    # -- steps ----------------------------------------------------------------------------------------------
    def _scaled_from_camera(
        self, pose: Sequence[float], d_cam: np.ndarray, b_cam: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Range and bearing from the reference point, and camera distance, of the landmarks as a rig with a
        wrong baseline places them: along the same camera rays at ``range_scale`` times the distance."""
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        bx, by = self.visibility.camera_xy_body
        d = d_cam * self._range_scale
        px = x + c * bx - s * by + d * np.cos(th + b_cam)
        py = y + s * bx + c * by + d * np.sin(th + b_cam)
        r = np.hypot(px - x, py - y)
        b = np.arctan2(py - y, px - x) - th
        return r, np.arctan2(np.sin(b), np.cos(b)), d

    def _ground_range(self, det: Detection) -> RangeBearing:
        """A detection with no landmark behind it, ranged from its box: the foot on flat ground at the box's
        bottom row (``z = f h_mast / (v - c_y)``), the bearing of its centre column."""
        K = self.rig.K
        f, cx, cy = float(K[0, 0]), float(K[0, 2]), float(K[1, 2])
        x0, _, x1, bottom = det.box
        z = min(f * self.mast_height_m / max(bottom - cy, 1e-3), self.max_range_m)
        b_cam = math.atan2(cx - 0.5 * (x0 + x1), f)
        d = z / math.cos(b_cam)
        sigma = float(np.asarray(self.params.reported_sigma_rel)[self.params.bin_index(d)]) * d
        area = int(max(x1 - x0, 0.0) * max(bottom - det.box[1], 0.0))
        return RangeBearing(d, b_cam, z, area, sigma).from_body_origin(self.rig.camera_xy_body)

    def _box(self, d_cam: float, b_cam: float, i: int) -> tuple[float, float, float, float]:
        """The landmark's footprint circle and height projected at its axis depth (flat ground), clipped."""
        K = self.rig.K
        f, cx, cy = float(K[0, 0]), float(K[0, 2]), float(K[1, 2])
        w, h = self.rig.image_size
        z = max(d_cam * math.cos(b_cam), 1e-3)
        u = cx - f * (d_cam * math.sin(b_cam)) / z
        half = f * float(self.visibility.own_radius[i]) / z
        top = cy - f * (float(self._lm_h[i]) - self.mast_height_m) / z
        bottom = cy + f * self.mast_height_m / z
        # min/max: np.clip's values (NaN and -0.0 included) at a fraction of its cost on Python floats.
        return (
            float(min(max(u - half, 0), w)),
            float(min(max(top, 0), h)),
            float(min(max(u + half, 0), w)),
            float(min(max(bottom, 0), h)),
        )
