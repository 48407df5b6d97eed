"""Trajectory metrics: the paper's ADE, FDE and length error, evo-style APE, and corridor/hazard safety.

Pure functions in the manner of MichaelGrupp/evo: numpy arrays in, floats or small frozen dataclasses out, no
state and no MuJoCo, so that a run's log can be scored again offline and the numbers compared across runs.
Definitions follow docs/design.md ("Output contract"):

* R, the reference: the safe path's reference polyline; T, the true trajectory: the rover's physics position at
  the control ticks; E, the estimate: the navigation estimate at the same ticks.
* Paper metrics, T against R. They have no common time base (R is a polyline, not a timed track), so ADE
  compares the two after resampling both to the same number of points at equal *normalised* arc length: the
  k-th point of each is the same fraction of the way along.
* Estimation metrics, E against T at the same ticks: evo's APE in translation, unaligned (the estimate lives in
  the map frame already, aligning it would hide a bias), xy only.
* Safety, T against the corridor and the hazards.

Every array argument must be an ``(n, 2)`` array of finite numbers; a bad one raises a ValueError that names it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields

import numpy as np
import shapely
from numpy.typing import ArrayLike

from secnav.description.scenario import Hazard
from secnav.guidance.safe_path import SafePathGeometry

__all__ = [
    "ApeStats",
    "IntegrityStats",
    "PathMetrics",
    "ade_m",
    "ape",
    "fde_m",
    "hazard_intrusions",
    "inside_fraction",
    "integrity_stats",
    "length_error_pct",
    "min_margin_m",
    "path_metrics",
    "path_metrics_many",
    "path_metrics_packed",
    "reached_goal",
    "reference_clearance",
    "resample_by_arc_length",
    "stanford_histogram",
    "stanford_normalised",
    "trajectory_length",
]


def _xy(a: ArrayLike, name: str, min_points: int = 1) -> np.ndarray:
    """Validate one trajectory argument: a finite float ``(n, 2)`` array with at least ``min_points`` rows."""
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be an (n, 2) array of numbers: {err}") from err
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {arr.shape}")
    if len(arr) < min_points:
        raise ValueError(f"{name} must have at least {min_points} point(s), got {len(arr)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return arr


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _count(value: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


# --------------------------------------------------------------------------------------------- shape


def _cumulative_length(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def trajectory_length(xy: ArrayLike) -> float:
    """Length of the polyline through the points, in metres (0 for a single point)."""
    pts = _xy(xy, "xy")
    return float(_cumulative_length(pts)[-1])


def resample_by_arc_length(xy: ArrayLike, n: int) -> np.ndarray:
    """``n`` points along the polyline at equal normalised arc length, first and last points kept exactly.

    Repeated points (a rover standing still) carry no arc length and are skipped; a polyline of zero length
    (one point, or one point repeated) gives that point ``n`` times. With ``n = 1`` the start point is returned.

    Returns
    -------
    numpy.ndarray, shape (n, 2)
    """
    return _resample(_xy(xy, "xy"), _count(n, "n"))


def _resample(pts: np.ndarray, n: int, s: np.ndarray | None = None) -> np.ndarray:
    """:func:`resample_by_arc_length` on validated arguments; ``s``: the points' :func:`_cumulative_length`, if
    the caller has it."""
    s = _cumulative_length(pts) if s is None else s
    total = s[-1]
    if total <= 0.0:
        return np.repeat(pts[:1], n, axis=0)
    # np.interp needs strictly increasing abscissae: keep the first point and every point that moved.
    moved = np.concatenate([[True], np.diff(s) > 0.0])
    s, pts_m = s[moved], pts.compress(moved, axis=0)  # compress: pts[moved] without its per-row cost
    target = np.linspace(0.0, total, n)
    out = np.stack([np.interp(target, s, pts_m[:, 0]), np.interp(target, s, pts_m[:, 1])], axis=1)
    out[0] = pts[0]
    if n > 1:
        out[-1] = pts[-1]
    return out


def length_error_pct(traj: ArrayLike, reference: ArrayLike) -> float:
    """The paper's percent error of trajectory length: ``|len(T) - len(R)| / len(R) * 100``."""
    t_len = trajectory_length(_xy(traj, "traj"))
    r_len = trajectory_length(_xy(reference, "reference"))
    if r_len <= 0.0:
        raise ValueError("reference must have a positive length")
    return abs(t_len - r_len) / r_len * 100.0


def ade_m(traj: ArrayLike, reference: ArrayLike, n: int | None = None) -> float:
    """Average displacement error: mean distance between T and R resampled to ``n`` points each.

    Resampling at equal normalised arc length pairs the k-th point of one with the same fraction of the other,
    so a trajectory that follows the reference at any speed scores its shape error only. ``n`` defaults to the
    larger of the two point counts, so neither polyline loses detail. Symmetric in its two arguments.
    """
    t = _xy(traj, "traj")
    r = _xy(reference, "reference")
    n = max(len(t), len(r)) if n is None else _count(n, "n")
    diff = resample_by_arc_length(t, n) - resample_by_arc_length(r, n)
    return float(np.mean(np.hypot(diff[:, 0], diff[:, 1])))


def fde_m(traj: ArrayLike, reference: ArrayLike) -> float:
    """Final displacement error: distance between the last points of T and R."""
    t = _xy(traj, "traj")
    r = _xy(reference, "reference")
    return float(math.dist(t[-1], r[-1]))


# --------------------------------------------------------------------------------------------- APE


@dataclass(frozen=True)
class ApeStats:
    """Absolute pose error statistics, translation part, as evo's ``evo_ape`` reports them (std with ddof 0)."""

    rmse_m: float
    mean_m: float
    median_m: float
    max_m: float
    std_m: float
    n: int

    def to_dict(self) -> dict[str, float | int]:
        return {k: (int(v) if k == "n" else float(v)) for k, v in asdict(self).items()}


def ape(estimate: ArrayLike, truth: ArrayLike) -> ApeStats:
    """APE of the estimate against the truth at the same ticks: xy translation error, no alignment.

    Row k of ``estimate`` and row k of ``truth`` must be the same instant; the arrays must have equal length
    (resample or associate them first, as evo's ``--t_max_diff`` does).
    """
    e = _xy(estimate, "estimate")
    t = _xy(truth, "truth")
    if len(e) != len(t):
        raise ValueError(f"estimate and truth must have the same number of points, got {len(e)} and {len(t)}")
    diff = e - t
    err = np.hypot(diff[:, 0], diff[:, 1])
    return ApeStats(
        rmse_m=float(np.sqrt(np.mean(err**2))),
        mean_m=float(np.mean(err)),
        median_m=float(np.median(err)),
        max_m=float(np.max(err)),
        std_m=float(np.std(err)),
        n=len(err),
    )


# --------------------------------------------------------------------------------------------- safety


def inside_fraction(traj: ArrayLike, geometry: SafePathGeometry) -> float:
    """Share of the trajectory's points inside the corridor (its edge counts as inside)."""
    t = _xy(traj, "traj")
    return float(np.mean(geometry.contains(t)))


def min_margin_m(traj: ArrayLike, geometry: SafePathGeometry) -> float:
    """Smallest signed distance to the corridor edge over the trajectory: negative means it left the corridor."""
    t = _xy(traj, "traj")
    return float(np.min(geometry.signed_distance(t)))


def hazard_intrusions(traj: ArrayLike, hazards: Sequence[Hazard]) -> int:
    """Number of times the trajectory enters a hazard, summed over the hazards.

    A run of consecutive points inside one hazard (edge included) is one intrusion; a trajectory that starts
    inside a hazard counts one for it. The test is on the sampled points: at the control rate (0.1 s) a rover
    moves well under a metre per tick, less than any hazard is across (4-12 m in the battlefield).
    """
    t = _xy(traj, "traj")
    total = 0
    for hz in hazards:
        poly = shapely.Polygon(hz.outline())
        inside = np.asarray(shapely.intersects_xy(poly, t[:, 0], t[:, 1]), dtype=bool)
        total += int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))
    return total


def reached_goal(traj: ArrayLike, geometry: SafePathGeometry, goal_radius_m: float) -> bool:
    """Whether the trajectory ends within ``goal_radius_m`` of the reference's end point."""
    t = _xy(traj, "traj")
    radius = _positive(goal_radius_m, "goal_radius_m")
    return bool(math.dist(t[-1], geometry.goal) <= radius)


# --------------------------------------------------------------------------------------------- summary


@dataclass(frozen=True)
class PathMetrics:
    """All metrics of one run along one safe path (see the module docstring for what each compares)."""

    reached_goal: bool
    inside_fraction: float
    min_margin_m: float
    hazard_intrusions: int
    ade_m: float
    fde_m: float
    length_error_pct: float
    ape_rmse_m: float
    ape_mean_m: float
    ape_max_m: float

    def to_dict(self) -> dict[str, bool | int | float]:
        """Plain Python values (no numpy scalars), ready for ``json.dumps``."""
        out: dict[str, bool | int | float] = {}
        for k, v in ((f.name, getattr(self, f.name)) for f in fields(self)):  # asdict's pairs, without its deep copy
            if k == "reached_goal":
                out[k] = bool(v)
            elif k == "hazard_intrusions":
                out[k] = int(v)
            else:
                out[k] = float(v)
        return out


def path_metrics(
    truth_xy: ArrayLike,
    estimate_xy: ArrayLike,
    geometry: SafePathGeometry,
    hazards: Sequence[Hazard],
    goal_radius_m: float,
) -> PathMetrics:
    """Every metric of one run: T = ``truth_xy``, E = ``estimate_xy`` (same ticks), R = ``geometry.reference``."""
    t = _xy(truth_xy, "truth_xy")
    e = _xy(estimate_xy, "estimate_xy")
    if len(e) != len(t):
        raise ValueError(f"estimate_xy and truth_xy must have the same number of points, got {len(e)} and {len(t)}")
    r = geometry.reference
    stats = ape(e, t)
    return PathMetrics(
        reached_goal=reached_goal(t, geometry, goal_radius_m),
        inside_fraction=inside_fraction(t, geometry),
        min_margin_m=min_margin_m(t, geometry),
        hazard_intrusions=hazard_intrusions(t, hazards),
        ade_m=ade_m(t, r),
        fde_m=fde_m(t, r),
        length_error_pct=length_error_pct(t, r),
        ape_rmse_m=stats.rmse_m,
        ape_mean_m=stats.mean_m,
        ape_max_m=stats.max_m,
    )


@dataclass(frozen=True)
class IntegrityStats:
    """The regions of a Stanford diagram over a set of epochs (:func:`integrity_stats`).

    Per epoch: protection level PL, true horizontal error e, alert limit AL. ``available``: PL < AL (the system
    vouches for the position); ``misleading`` (MI): e > PL while available; ``hazardous`` (HMI): e > AL while
    available (so also e > PL); ``unavailable_mi``: e > PL while not available (an alerted epoch whose bound was
    also wrong). Shares are of all epochs (0 with none).
    """

    epochs: int
    available: int
    misleading: int
    hazardous: int
    unavailable_mi: int
    hpl_max_m: float
    error_max_m: float

    @property
    def availability(self) -> float:
        return self.available / self.epochs if self.epochs else 0.0

    @property
    def mi_share(self) -> float:
        return self.misleading / self.epochs if self.epochs else 0.0

    @property
    def hmi_share(self) -> float:
        return self.hazardous / self.epochs if self.epochs else 0.0

    def to_dict(self) -> dict[str, float | int]:
        return {
            "epochs": self.epochs,
            "availability": round(self.availability, 6),
            "mi_epochs": self.misleading,
            "hmi_epochs": self.hazardous,
            "unavailable_mi_epochs": self.unavailable_mi,
            "hpl_max_m": round(self.hpl_max_m, 6),
            "error_max_m": round(self.error_max_m, 6),
        }


def integrity_stats(hpl: ArrayLike, error: ArrayLike, alert_limit: ArrayLike) -> IntegrityStats:
    """Count the Stanford diagram's regions (:class:`IntegrityStats`) over epochs of ``hpl``, ``error`` and
    ``alert_limit`` (equal-length 1-D arrays, metres; NaN epochs are left out)."""
    pl, e, al = (np.asarray(a, dtype=float).reshape(-1) for a in (hpl, error, alert_limit))
    if not (len(pl) == len(e) == len(al)):
        raise ValueError(f"hpl, error and alert_limit must have the same length, got {len(pl)}, {len(e)}, {len(al)}")
    ok = np.isfinite(pl) & np.isfinite(e) & np.isfinite(al)
    pl, e, al = pl[ok], e[ok], al[ok]
    available = pl < al
    return IntegrityStats(
        epochs=len(pl),
        available=int(available.sum()),
        misleading=int((available & (e > pl)).sum()),
        hazardous=int((available & (e > al)).sum()),
        unavailable_mi=int((~available & (e > pl)).sum()),
        hpl_max_m=float(pl.max()) if len(pl) else 0.0,
        error_max_m=float(e.max()) if len(e) else 0.0,
    )


def path_metrics_many(
    truth_xy: Sequence[ArrayLike],
    estimate_xy: Sequence[ArrayLike],
    geometry: SafePathGeometry,
    hazards: Sequence[Hazard],
    goal_radius_m: float,
    *,
    corridor: str = "polygon",
) -> list[PathMetrics]:
    """:func:`path_metrics` of many runs on one safe path, the geometric tests of all their points done at once.

    Each run's values are computed from its own points only, so they do not depend on the other runs.
    ``corridor``: ``"polygon"`` gives exactly :func:`path_metrics`'s numbers (the corridor polygon, shapely's
    buffer whose arcs are chords; the polygon is only consulted for the points near its edge, but the margin needs
    the polygon distance of most points, ~2 µs each). ``"buffer"``, for the kinematic world's millions of points:
    the corridor as the exact round buffer of the reference, so a point is inside when its distance d to the
    reference is at most ``margin_m``, and its margin is ``margin_m − d``: exactly the signed distance to that
    buffer's edge outside it and beside straight parts, and a lower bound at the inner side of a bend; it differs
    from the polygon's by at most the chords' sagitta, ``margin_m (1 − cos(π/64))`` (5 mm at 4 m; shapely cuts a
    quarter circle into 16 chords).
    """
    if corridor not in ("polygon", "buffer"):
        raise ValueError(f"corridor must be 'polygon' or 'buffer', got {corridor!r}")
    runs = [_xy(t, f"truth_xy[{i}]") for i, t in enumerate(truth_xy)]
    ests = [_xy(e, f"estimate_xy[{i}]") for i, e in enumerate(estimate_xy)]
    if len(runs) != len(ests) or any(len(t) != len(e) for t, e in zip(runs, ests, strict=False)):
        raise ValueError("truth_xy and estimate_xy must hold the same runs with the same numbers of points")
    if not runs:
        return []
    counts = np.array([len(t) for t in runs])
    return _packed_metrics(
        np.concatenate(runs), np.concatenate(ests), counts, geometry, hazards, goal_radius_m, corridor
    )


def path_metrics_packed(
    truth_xy: ArrayLike,
    estimate_xy: ArrayLike,
    counts: ArrayLike,
    geometry: SafePathGeometry,
    hazards: Sequence[Hazard],
    goal_radius_m: float,
    *,
    corridor: str = "polygon",
) -> list[PathMetrics]:
    """:func:`path_metrics_many` of runs packed end to end: run i is the next ``counts[i]`` rows of ``truth_xy`` and
    ``estimate_xy`` ((m, 2) each); the same numbers as :func:`path_metrics_many` of the runs one by one. The
    kinematic world records its trials so, which spares gathering a thousand runs into one array again."""
    if corridor not in ("polygon", "buffer"):
        raise ValueError(f"corridor must be 'polygon' or 'buffer', got {corridor!r}")
    pts, est = _xy(truth_xy, "truth_xy", 0), _xy(estimate_xy, "estimate_xy", 0)
    n = np.asarray(counts)
    if n.ndim != 1 or not np.issubdtype(n.dtype, np.integer) or (n < 1).any():
        raise ValueError("counts must be a 1-D array of positive integers")
    if len(est) != len(pts) or int(n.sum()) != len(pts):
        raise ValueError("truth_xy and estimate_xy must both hold sum(counts) points")
    if not len(n):
        return []
    return _packed_metrics(pts, est, n.astype(np.int64), geometry, hazards, goal_radius_m, corridor)


def _packed_metrics(
    pts: np.ndarray,
    est_pts: np.ndarray,
    counts: np.ndarray,
    geometry: SafePathGeometry,
    hazards: Sequence[Hazard],
    goal_radius_m: float,
    corridor: str,
) -> list[PathMetrics]:
    """:func:`path_metrics_packed` on validated arguments (``counts`` >= 1 each, summing to the points)."""
    radius = _positive(goal_radius_m, "goal_radius_m")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    approx = geometry.margin_m - _polyline_distance(pts, geometry.reference)
    # The corridor is the reference buffered by margin_m with its arcs cut into chords (shapely's 16 per quarter
    # circle): it lies inside the exact buffer and holds every point within margin_m (1 - cos(pi/64)) less than
    # margin_m of the reference. sag is a generous bound on that (24 times it), so a point with approx > sag is
    # inside, one with approx < 0 outside, and only the band in between needs the polygon test.
    if corridor == "buffer":
        inside = approx >= 0.0
        margin = np.minimum.reduceat(approx, starts)
    else:
        sag = geometry.margin_m * (1.0 - math.cos(math.pi / 16.0)) * 1.5 + 1e-9 * float(np.abs(pts).max())
        inside = approx > sag
        band = np.nonzero((approx >= 0.0) & ~inside)[0]
        if len(band):
            inside[band] = np.asarray(geometry.contains(pts[band]), dtype=bool)
        margin = _min_margins(pts, approx, sag, starts, counts, geometry)
    inside_count = np.add.reduceat(inside.astype(np.int64), starts)
    first = np.zeros(len(pts), dtype=bool)
    first[starts] = True
    intrusions = np.zeros(len(counts), dtype=np.int64)
    px, py = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
    box_lo, box_hi = np.array([px.min(), py.min()]), np.array([px.max(), py.max()])
    for hz in hazards:
        outline = np.asarray(hz.outline(), dtype=float)
        lo, hi = outline.min(axis=0), outline.max(axis=0)
        if np.any(lo > box_hi) or np.any(hi < box_lo):
            continue  # no point in its bounding box: no run enters it
        h = np.zeros(len(pts), dtype=bool)
        # Only the points in its bounding box are tested against the outline.
        near = np.nonzero((px >= lo[0]) & (px <= hi[0]) & (py >= lo[1]) & (py <= hi[1]))[0]
        if len(near):
            h[near] = shapely.intersects_xy(shapely.Polygon(outline), pts[near, 0], pts[near, 1])
        entered = h & (first | ~np.roll(h, 1))  # a run's first point inside counts, as hazard_intrusions does
        intrusions += np.add.reduceat(entered.astype(np.int64), starts)
    r = geometry.reference
    r_len = trajectory_length(r)
    out = []
    r_points = {}  # the reference resampled, by point count
    # The per-point numbers of all runs at once (each elementwise, so a run's values are those of its own points):
    # the estimate's error and the length of each step (across a run boundary meaningless, and never used).
    err_all = np.hypot(est_pts[:, 0] - pts[:, 0], est_pts[:, 1] - pts[:, 1])
    sq_all = err_all**2
    step_all = np.hypot(np.diff(pts[:, 0]), np.diff(pts[:, 1]))
    for i in range(len(counts)):
        a, b = int(starts[i]), int(starts[i] + counts[i])
        t = pts[a:b]
        err, s = err_all[a:b], np.concatenate([[0.0], np.cumsum(step_all[a : b - 1])])  # s: _cumulative_length(t)
        k = max(len(t), len(r))
        if k not in r_points:
            r_points[k] = _resample(r, k)
        diff = _resample(t, k, s) - r_points[k]
        out.append(
            PathMetrics(
                reached_goal=bool(math.dist(t[-1], geometry.goal) <= radius),
                inside_fraction=float(inside_count[i] / counts[i]),
                min_margin_m=float(margin[i]),
                hazard_intrusions=int(intrusions[i]),
                ade_m=float(np.mean(np.hypot(diff[:, 0], diff[:, 1]))),
                fde_m=float(math.dist(t[-1], r[-1])),
                length_error_pct=abs(float(s[-1]) - r_len) / r_len * 100.0,
                ape_rmse_m=float(np.sqrt(np.mean(sq_all[a:b]))),
                ape_mean_m=float(np.mean(err)),
                ape_max_m=float(np.max(err)),
            )
        )
    return out


def _polyline_distance(points: np.ndarray, polyline: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance from each point (m, 2) to the polyline (k, 2), exact; in chunks of points that keep the (chunk,
    edges) temporaries in cache."""
    # Edges along the first axis: the minimum over them is then an elementwise one between rows, much faster
    # than a reduction over short rows (and exact either way).
    ax, ay = polyline[:-1, 0][:, None], polyline[:-1, 1][:, None]
    ex, ey = np.diff(polyline[:, 0])[:, None], np.diff(polyline[:, 1])[:, None]
    inv = 1.0 / np.maximum(ex * ex + ey * ey, 1e-300)
    px, py = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        rx, ry = px[None, i : i + chunk] - ax, py[None, i : i + chunk] - ay
        t = np.clip((rx * ex + ry * ey) * inv, 0.0, 1.0)
        rx -= t * ex
        ry -= t * ey
        out[i : i + chunk] = np.sqrt((rx * rx + ry * ry).min(axis=0))
    return out


def _min_margins(
    pts: np.ndarray, approx: np.ndarray, sag: float, starts: np.ndarray, counts: np.ndarray, geometry: SafePathGeometry
) -> np.ndarray:
    """Each run's smallest :meth:`SafePathGeometry.signed_distance`, evaluated exactly on its candidate points only.

    ``approx`` (margin minus the distance to the reference) is exact for the buffer without chords outside it and a
    lower bound inside it, and the chords move the edge by at most ``sag``; so ``signed >= approx - sag`` everywhere,
    and a point whose ``approx - sag`` exceeds the least exact value found among the candidates cannot be a run's
    minimum. Candidates: the points within ``2 sag + 0.05`` m of the run's least approx; a run whose candidates do
    not settle it is evaluated whole.
    """
    out = np.empty(len(starts))
    lowest = np.minimum.reduceat(approx, starts)
    cand = np.nonzero(approx <= np.repeat(lowest, counts) + 2.0 * sag + 0.05)[0]
    run_of = np.repeat(np.arange(len(starts)), counts)
    exact = np.asarray(geometry.signed_distance(pts[cand]), dtype=float).reshape(-1)
    best = np.full(len(starts), np.inf)
    np.minimum.at(best, run_of[cand], exact)
    # Unsettled: some point left out could still be lower (its bound approx - sag is below the best found).
    bound = np.full(len(starts), np.inf)
    left_out = np.ones(len(pts), dtype=bool)
    left_out[cand] = False
    np.minimum.at(bound, run_of[left_out], approx[left_out] - sag)
    for i in np.nonzero(bound < best)[0]:
        seg = slice(starts[i], starts[i] + counts[i])
        best[i] = float(np.min(geometry.signed_distance(pts[seg])))
    out[:] = best
    return out


def reference_clearance(points: ArrayLike, geometry: SafePathGeometry) -> np.ndarray:
    """``margin_m`` minus each point's distance to the reference: the signed margin of ``path_metrics_many``'s
    ``corridor="buffer"`` (>= 0: inside the exact round corridor)."""
    pts = _xy(points, "points")
    return geometry.margin_m - _polyline_distance(pts, np.asarray(geometry.reference, dtype=float))


STANFORD_TOP = 2.0
"""The Stanford diagram's axes end at twice the alert limit (normalised error and protection level)."""
STANFORD_BINS = 40


def stanford_normalised(hpl: ArrayLike, error: ArrayLike, alert_limit: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Per finite epoch ``(error / AL, PL / AL)`` clipped to [0, :data:`STANFORD_TOP`]; an epoch with AL ≤ 0 (the
    estimate outside the corridor) is put at the top edge, where it is drawn."""
    pl, e, al = (np.asarray(a, dtype=float).reshape(-1) for a in (hpl, error, alert_limit))
    ok = np.isfinite(pl) & np.isfinite(e) & np.isfinite(al)
    pl, e, al = pl[ok], e[ok], al[ok]
    safe_al = np.where(al > 0, al, np.nan)
    x = np.clip(np.nan_to_num(e / safe_al, nan=STANFORD_TOP), 0, STANFORD_TOP)
    y = np.clip(np.nan_to_num(pl / safe_al, nan=STANFORD_TOP), 0, STANFORD_TOP)
    return x, y


def stanford_histogram(
    hpl: ArrayLike, error: ArrayLike, alert_limit: ArrayLike, bins: int = STANFORD_BINS
) -> np.ndarray:
    """(bins, bins) epoch counts of the Stanford diagram (x: error / AL, y: PL / AL, over [0, 2] each; bin
    ``[i, j]``): what a sweep keeps per episode so that any number of episodes adds up to one diagram."""
    x, y = stanford_normalised(hpl, error, alert_limit)
    top = STANFORD_TOP
    counts, _, _ = np.histogram2d(x, y, bins=bins, range=[[0, top], [0, top]])
    return counts.astype(np.int64)
