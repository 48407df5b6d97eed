"""A statistical model of LanBLoc for ``--perception model``: fixes without rendering.

:class:`SensorModel` replaces rendering + detection + stereo with draws from a fitted error model, then runs
the real pipeline's last steps as :class:`~secnav.perception.lanbloc.LanBLoc` runs them after ranging (one
detection per class, candidates near the prior, :func:`~secnav.perception.lanbloc.robust_assignment`,
:func:`~secnav.perception.trilateration.trilaterate`, the heading), so its fixes fail the way the real ones
do: 2 landmarks or a collinear layout give a ``NoFix``, a misclassified landmark an inconsistent layout.
(It calls :meth:`LanBLoc.identify_and_fix`, the same code the real pipeline runs after ranging.)

What is modelled, per landmark and per view:

- **visibility** (:func:`visible_landmarks`): inside the camera's horizontal field of view (with the
  landmark's whole footprint and a small margin inside it), within ``camera.max_range_m`` of the rover, and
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
``secnav calibrate-sensor`` collects and writes to :data:`DEFAULT_PATH`; :meth:`SensorModelParams.nominal`
gives hand-picked values for tests. All randomness comes from the ``numpy.random.Generator`` passed to
:meth:`SensorModel.observe`, drawn in a fixed order, so a seed gives one result. Like the rest of
:mod:`secnav.perception`, this module imports neither MuJoCo nor :mod:`secnav.world`.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.files import atomic_write_text
from secnav.perception.detector import Detection
from secnav.perception.lanbloc import (
    LanBLoc,
    LanBLocConfig,
    LanBLocResult,
    LandmarkObservation,
    LandmarkRef,
    RigCalibration,
    _heading,
)
from secnav.perception.stereo import LandmarkSize, RangeBearing, StereoConfig, load_stereo_params
from secnav.perception.trilateration import Fix

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "sim" / "assets" / "sensor_model.json"
"""Where ``secnav calibrate-sensor`` writes the fitted parameters and :func:`load_sensor_model` reads them."""

DEFAULT_BINS_M: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0, 60.0)
DEFAULT_FOOTPRINT_IN_VIEW = 0.0  # the landmark's axis inside the field of view, the battlefield's own guarantee:
# the detector and stereo use landmarks cut by the border (the stereo pads the left border, the training data
# keeps boxes >= 25 % inside); the fitted p_detect says how often such a landmark is in fact ranged
DEFAULT_FOV_MARGIN_RAD = 0.01  # ~4 px at 640x480, 60 deg fovy: a box this far inside the border is not cut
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
        :data:`DEFAULT_PATH` (``secnav calibrate-sensor``) for experiments.
        """
        return cls(
            bins_m=DEFAULT_BINS_M,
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


def load_sensor_model(path: str | Path = DEFAULT_PATH) -> SensorModelParams:
    """The fitted sensor model (default: the committed :data:`DEFAULT_PATH`)."""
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
    bins: Sequence[float] = DEFAULT_BINS_M,
    fit_info: Mapping[str, Any] | None = None,
    *,
    min_samples: int = MIN_BIN_SAMPLES,
) -> SensorModelParams:
    """Fit :class:`SensorModelParams` to per-landmark, per-view records of rendered runs.

    Parameters
    ----------
    records
        One :class:`Observation` (or a dict with its fields) per *visible* landmark per view (visible as
        :func:`visible_landmarks` defines it).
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
    edges = _numbers(bins, "bins")
    n_bins = len(edges) - 1
    r_arr, det_arr, conf_arr = np.array(rng_m), np.array(det, dtype=bool), np.array(conf, dtype=bool)
    err_arr, berr_arr, rsig_arr = np.array(err), np.array(berr), np.array(rsig)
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
        rel = err_arr[sel] / r_arr[sel]
        if len(rel):
            med = float(np.median(rel))
            bias.append(med)
            sigma.append(max(_MAD_TO_SIGMA * float(np.median(np.abs(rel - med))), RANGE_SIGMA_REL_FLOOR))
        else:
            bias.append(math.nan)
            sigma.append(math.nan)
        be = berr_arr[sel][np.isfinite(berr_arr[sel])]
        if len(be):
            bsig.append(max(_MAD_TO_SIGMA * float(np.median(np.abs(be - np.median(be)))), BEARING_SIGMA_FLOOR_RAD))
        else:
            bsig.append(math.nan)
        rs = rsig_arr[sel] / r_arr[sel]
        rs = rs[np.isfinite(rs)]
        rep.append(float(np.median(rs)) if len(rs) else math.nan)

    det_from = _donors([n >= min_samples for n in visible_n], "visible", visible_n, min_samples)
    err_from = _donors([n >= min_samples for n in ranged_n], "ranged", ranged_n, min_samples)
    # A bin with enough ranged records but no bearings or reported sigmas in them borrows those too.
    bsig_from = _donors([math.isfinite(v) and ranged_n[b] >= min_samples for b, v in enumerate(bsig)], "", [], 0)
    rep_from = _donors([math.isfinite(v) and ranged_n[b] >= min_samples for b, v in enumerate(rep)], "", [], 0)
    info = dict(fit_info or {})
    info.update(
        {
            "records": len(rng_m),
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


def _donors(ok: Sequence[bool], what: str, counts: Sequence[int], need: int) -> list[int] | None:
    """For each bin, itself if ``ok`` else the nearest ok bin (lower on a tie); None (or raise) if none is."""
    good = [b for b, flag in enumerate(ok) if flag]
    if not good:
        if what:
            raise ValueError(f"too few records to fit: {what} per bin {list(counts)}, need {need} in at least one")
        return None
    return [b if ok[b] else min(good, key=lambda g: (abs(g - b), g)) for b in range(len(ok))]


# ---------------------------------------------------------------------------------------------
# Visibility
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Occluders:
    """2-D footprints that block sight lines: discs (landmarks, cylinders) and convex polygons (boxes).

    ``circle_xy`` (C, 2) and ``circle_r`` (C,); ``circle_owner`` the landmark id of each disc ("" for an
    obstacle): a landmark's own disc does not hide it, and its radius sets the field-of-view margin.
    ``polygons``: (k, 2) vertex arrays; their edges are stacked in ``edge_a``/``edge_b`` (E, 2).
    """

    circle_xy: np.ndarray
    circle_r: np.ndarray
    circle_owner: tuple[str, ...]
    polygons: tuple[np.ndarray, ...] = ()
    edge_a: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    edge_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    _landmark_arrays: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @classmethod
    def build(
        cls,
        circles: Sequence[tuple[tuple[float, float], float, str]] = (),
        polygons: Sequence[Sequence[tuple[float, float]]] = (),
    ) -> Occluders:
        """From ``(centre, radius, owner id or "")`` discs and polygon vertex lists."""
        xy = np.array([c[0] for c in circles], dtype=float).reshape(-1, 2)
        r = np.array([c[1] for c in circles], dtype=float)
        owner = tuple(str(c[2]) for c in circles)
        polys = tuple(np.array(p, dtype=float).reshape(-1, 2) for p in polygons)
        a = [p for p in polys]
        b = [np.roll(p, -1, axis=0) for p in polys]
        edge_a = np.concatenate(a) if a else np.zeros((0, 2))
        edge_b = np.concatenate(b) if b else np.zeros((0, 2))
        return cls(xy, r, owner, polys, edge_a, edge_b)

    def radius_of(self, landmark_id: str) -> float:
        """A landmark's own footprint radius (0 if it has no disc here)."""
        for owner, r in zip(self.circle_owner, self.circle_r, strict=True):
            if owner == landmark_id:
                return float(r)
        return 0.0


def scaled_sizes(scenario: Scenario, landmark_sizes: Mapping[str, LandmarkSize] | None = None) -> list[LandmarkSize]:
    """Each landmark's (height, footprint radius), its class's scaled by its ``size`` override if any.

    ``landmark_sizes`` defaults to the fitted ``sim/assets/stereo_params.json`` for the scenario's camera
    resolution, whose heights and footprints are the asset manifest's (the same numbers as
    :func:`secnav.description.scenario.landmark_footprint_radius`, read without importing :mod:`secnav.world`).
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


def occluders_from_scenario(
    scenario: Scenario,
    landmark_sizes: Mapping[str, LandmarkSize] | None = None,
    include_obstacles: bool = True,
) -> Occluders:
    """The scenario's sight-line blockers: landmark footprint discs, cylinder discs, rotated box rectangles.

    ``landmark_sizes``: see :func:`scaled_sizes`. Obstacles block whatever their height (2-D line of sight).
    """
    sizes = scaled_sizes(scenario, landmark_sizes)
    circles = [
        (tuple(lm.position), s.footprint_radius_m, lm.id) for lm, s in zip(scenario.landmarks, sizes, strict=True)
    ]
    polygons = []
    if include_obstacles:
        for ob in scenario.obstacles:
            if ob.shape == "cylinder":
                circles.append((tuple(ob.position), float(ob.size[0]), ""))
            else:
                x, y = ob.position
                hl, hw = ob.size[0] / 2, ob.size[1] / 2
                c, s = math.cos(ob.yaw), math.sin(ob.yaw)
                corners = ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
                polygons.append([(x + c * u - s * v, y + s * u + c * v) for u, v in corners])
    return Occluders.build(circles, polygons)


def horizontal_fov(rig: RigCalibration) -> float:
    """The rig's full horizontal field of view in radians, from its intrinsics and image width."""
    return 2.0 * math.atan((rig.image_size[0] / 2) / float(rig.K[0, 0]))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _visible_idx(
    pose: Sequence[float],
    lm_xy: np.ndarray,
    lm_r: np.ndarray,
    lm_own: np.ndarray,
    occ: Occluders,
    hfov_rad: float,
    max_range_m: float,
    camera_xy_body: Sequence[float],
    margin_rad: float,
    footprint_in_view: float = DEFAULT_FOOTPRINT_IN_VIEW,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Indices of the visible landmarks; their range and bearing from the reference point and the camera.

    ``lm_r``: each landmark's own footprint radius; ``lm_own``: the index of its own disc in ``occ`` (-1: none).
    """
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    cam = np.array(
        [x + c * camera_xy_body[0] - s * camera_xy_body[1], y + s * camera_xy_body[0] + c * camera_xy_body[1]]
    )
    dx, dy = lm_xy[:, 0] - x, lm_xy[:, 1] - y
    rng = np.hypot(dx, dy)
    v = lm_xy - cam
    d_cam = np.hypot(v[:, 0], v[:, 1])
    b_cam = _wrap(np.arctan2(v[:, 1], v[:, 0]) - th)
    half = np.arcsin(np.minimum(1.0, lm_r / np.maximum(d_cam, 1e-9)))
    in_view = np.abs(b_cam) + footprint_in_view * half <= hfov_rad / 2 - margin_rad
    idx = np.nonzero((rng <= max_range_m) & in_view & (d_cam > lm_r))[0]
    if len(idx) and len(occ.circle_r):
        vk = v[idx]  # (k, 2) sight vectors camera -> axis
        w = occ.circle_xy[None, :, :] - cam  # (1, C, 2)
        t = np.clip((w[..., 0] * vk[:, None, 0] + w[..., 1] * vk[:, None, 1]) / (d_cam[idx, None] ** 2 + 1e-18), 0, 1)
        ex = w[..., 0] - t * vk[:, None, 0]
        ey = w[..., 1] - t * vk[:, None, 1]
        hit = ex * ex + ey * ey < occ.circle_r[None, :] ** 2
        own = np.arange(len(occ.circle_r))[None, :] == lm_own[idx, None]
        idx = idx[~(hit & ~own).any(axis=1)]
    if len(idx) and len(occ.edge_a):
        p1 = cam
        p2 = lm_xy[idx][:, None, :]  # (k, 1, 2)
        a, b = occ.edge_a[None], occ.edge_b[None]  # (1, E, 2)
        eb = b - a
        o1 = eb[..., 0] * (p1[1] - a[..., 1]) - eb[..., 1] * (p1[0] - a[..., 0])
        o2 = eb[..., 0] * (p2[..., 1] - a[..., 1]) - eb[..., 1] * (p2[..., 0] - a[..., 0])
        sv = p2 - p1
        o3 = sv[..., 0] * (a[..., 1] - p1[1]) - sv[..., 1] * (a[..., 0] - p1[0])
        o4 = sv[..., 0] * (b[..., 1] - p1[1]) - sv[..., 1] * (b[..., 0] - p1[0])
        crossed = ((o1 * o2) < 0) & ((o3 * o4) < 0)
        idx = idx[~crossed.any(axis=1)]
    bearing = _wrap(np.arctan2(dy[idx], dx[idx]) - th)
    return idx, rng[idx], bearing, d_cam[idx], b_cam[idx]


def _own_discs(landmarks: Sequence[LandmarkRef], occ: Occluders) -> tuple[np.ndarray, np.ndarray]:
    """Each landmark's own disc in ``occ``: its radius (0 if none) and its index (-1 if none)."""
    col = {o: k for k, o in enumerate(occ.circle_owner) if o}
    own = np.array([col.get(lm.id, -1) for lm in landmarks], dtype=int)
    radius = np.where(own >= 0, occ.circle_r[np.maximum(own, 0)] if len(occ.circle_r) else 0.0, 0.0)
    return radius.astype(float), own


def visible_landmarks(
    pose: Sequence[float],
    landmarks: Sequence[LandmarkRef],
    occluders: Occluders,
    hfov_rad: float,
    max_range_m: float,
    camera_xy_body: Sequence[float],
    margin_rad: float = DEFAULT_FOV_MARGIN_RAD,
    footprint_in_view: float = DEFAULT_FOOTPRINT_IN_VIEW,
) -> list[tuple[LandmarkRef, float, float]]:
    """The landmarks the left camera sees from ``pose`` (x, y, θ), with their true range and bearing.

    A landmark is visible when

    - its axis is within ``max_range_m`` of the rover's reference point (the pose's point);
    - seen from the left camera (at ``camera_xy_body`` in the body frame, looking along +x), its whole
      footprint disc lies inside the horizontal field of view with ``margin_rad`` to spare:
      ``|bearing| + k · asin(r / d) <= hfov/2 − margin_rad`` with ``k = footprint_in_view`` (1: the whole
      footprint, so its box is not cut by the image border; 0: only its axis, as the battlefield generator's
      visibility guarantee counts), ``r`` the landmark's own disc in ``occluders`` (0 if it has none); a
      camera inside the disc sees nothing of it;
    - the segment from the camera to its axis crosses no occluder but its own disc (discs: a distance from
      the centre below the radius; polygons: a proper crossing of an edge).

    Returns ``(landmark, range_m, bearing_rad)`` in the order of ``landmarks``: range and bearing from the
    reference point, the bearing counter-clockwise from the body's +x axis (as LanBLoc reports them).
    """
    if not landmarks:
        return []
    key = tuple((lm.id, *lm.position) for lm in landmarks)
    cached = occluders._landmark_arrays.get(key)
    if cached is None:  # the same database is queried every frame: build its arrays once
        if len(occluders._landmark_arrays) > 8:
            occluders._landmark_arrays.clear()
        lm_xy = np.array([lm.position for lm in landmarks], dtype=float)
        cached = occluders._landmark_arrays[key] = (lm_xy, *_own_discs(landmarks, occluders))
    lm_xy, lm_r, lm_own = cached
    idx, rng, bearing, _, _ = _visible_idx(
        pose, lm_xy, lm_r, lm_own, occluders, hfov_rad, max_range_m, camera_xy_body, margin_rad, footprint_in_view
    )
    return [(landmarks[i], float(r), float(b)) for i, r, b in zip(idx, rng, bearing, strict=True)]


# ---------------------------------------------------------------------------------------------
# The model
# ---------------------------------------------------------------------------------------------


class _NoDetector:
    def __call__(self, image: np.ndarray) -> list[Detection]:  # pragma: no cover - never called
        return []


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
        sigma floor); default: the one :meth:`LanBLoc.from_scenario` picks for the scenario.
    landmark_sizes
        Class -> height and footprint (default: ``stereo_params.json`` for the rig's resolution).
    margin_rad, footprint_in_view
        Field-of-view rule of :func:`visible_landmarks`. The default (whole footprint in view) leaves out
        landmarks cut by the image border, which the real pipeline may still detect with a biased bearing;
        on the battlefield's reference paths it leaves fewer than 3 landmarks at ~15 % of the points where the
        axis-only rule (0) leaves ~1 %. Fit and use the model with the same rule.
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
        # The real pipeline, for its per-class selection, candidate lists and scenario-derived defaults (its
        # detector and stereo are never used).
        self._pipeline = LanBLoc.from_scenario(
            scenario,
            rig,
            detector=_NoDetector(),
            landmark_sizes=dict(landmark_sizes),
            stereo_config=StereoConfig(),
            **({} if config is None else {"config": config}),
        )
        self.params = params
        self.rig = rig
        self.config = self._pipeline.config
        self.landmarks = self._pipeline.landmarks
        self.bounds = self._pipeline.bounds
        sizes = scaled_sizes(scenario, landmark_sizes)
        self.occluders = occluders_from_scenario(scenario, landmark_sizes)
        self.hfov_rad = horizontal_fov(rig)
        self.max_range_m = float(scenario.camera.max_range_m)
        self.mast_height_m = float(scenario.camera.mast_height_m)
        self.margin_rad = float(margin_rad)
        self.footprint_in_view = float(footprint_in_view)
        self._lm_xy = np.array([lm.position for lm in self.landmarks], dtype=float).reshape(-1, 2)
        self._lm_r, self._lm_own = _own_discs(self.landmarks, self.occluders)
        self._lm_h = np.array([s.height_m for s in sizes])
        self._classes = sorted({lm.cls for lm in self.landmarks})
        order = list(landmark_sizes)
        self._class_id = {c: (order.index(c) if c in order else -1) for c in self._classes}

    def visible(self, true_pose: Sequence[float]) -> list[tuple[LandmarkRef, float, float]]:
        """:func:`visible_landmarks` for this scenario and rig."""
        idx, rng, bearing, _, _ = self._visible(true_pose)
        return [(self.landmarks[i], float(r), float(b)) for i, r, b in zip(idx, rng, bearing, strict=True)]

    def _visible(self, pose: Sequence[float]):
        return _visible_idx(
            pose,
            self._lm_xy,
            self._lm_r,
            self._lm_own,
            self.occluders,
            self.hfov_rad,
            self.max_range_m,
            self.rig.camera_xy_body,
            self.margin_rad,
            self.footprint_in_view,
        )

    def observe(
        self,
        true_pose: Sequence[float],
        rng: np.random.Generator,
        prior: tuple[float, float, float] | None = None,
    ) -> LanBLocResult:
        """One simulated LanBLoc output at the rover's true pose (x, y, θ); ``mode`` is ``"model"``.

        Draws, in this order and always all of them (so a seed gives one result whatever the outcomes), one
        value per visible landmark each: detection uniform, range normal, bearing normal, confusion uniform,
        confused-class integer. ``prior`` (x, y, heading) narrows the identity candidates as in LanBLoc.
        """
        t0 = time.perf_counter()
        p = self.params
        idx, r_true, b_true, d_cam, b_cam = self._visible(true_pose)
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
        for j in np.nonzero(u_det < p_det)[0]:
            i = int(idx[j])
            cls = self.landmarks[i].cls
            if confused[j] and len(self._classes) > 1:
                others = [c for c in self._classes if c != cls]
                cls = others[int(k_conf[j])]
            box = self._box(float(d_cam[j]), float(b_cam[j]), i)
            det = Detection(cls, self._class_id[cls], box, 1.0)
            z_depth = float(d_cam[j] * math.cos(b_cam[j]) * (1.0 + rel[j]))
            area = int(max(box[2] - box[0], 0.0) * max(box[3] - box[1], 0.0))
            meas_of[id(det)] = RangeBearing(float(r_meas[j]), float(b_meas[j]), z_depth, area, float(reported[j]))
            detections.append(det)
        detections = self._pipeline.best_per_class(detections)
        measured = [meas_of[id(d)] for d in detections]
        candidates = [self._pipeline.candidates(d.cls, prior) for d in detections]
        fix, ids, ranged = self._pipeline.identify_and_fix(detections, measured, candidates)

        used = set(fix.landmarks) if isinstance(fix, Fix) else set()
        if not ids:  # unambiguous classes still get their identity for reporting (as LanBLoc)
            ids = {i: c[0] for i, c in enumerate(candidates) if len(c) == 1}
        observations = tuple(
            LandmarkObservation(det, ids[i].id if i in ids else None, measured[i], i in ids and ids[i].id in used)
            for i, det in enumerate(detections)
        )
        heading, heading_sigma = (None, None)
        if isinstance(fix, Fix):
            heading, heading_sigma = _heading(fix, [(ids[i], measured[i]) for i in ranged if ids[i].id in used])
        elapsed = time.perf_counter() - t0
        return LanBLocResult(
            fix, observations, heading, heading_sigma, {"model": elapsed, "total": elapsed}, mode="model"
        )

    # -- steps ----------------------------------------------------------------------------------------------
    def _box(self, d_cam: float, b_cam: float, i: int) -> tuple[float, float, float, float]:
        """The landmark's footprint circle and height projected at its axis depth (flat ground), clipped."""
        K = self.rig.K
        f, cx, cy = float(K[0, 0]), float(K[0, 2]), float(K[1, 2])
        w, h = self.rig.image_size
        z = max(d_cam * math.cos(b_cam), 1e-3)
        u = cx - f * (d_cam * math.sin(b_cam)) / z
        half = f * float(self._lm_r[i]) / z
        top = cy - f * (float(self._lm_h[i]) - self.mast_height_m) / z
        bottom = cy + f * self.mast_height_m / z
        return (
            float(np.clip(u - half, 0, w)),
            float(np.clip(top, 0, h)),
            float(np.clip(u + half, 0, w)),
            float(np.clip(bottom, 0, h)),
        )
