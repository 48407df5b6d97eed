"""2-D trilateration: the rover's position from ranges to landmarks at known positions.

This is the last step of the paper's LanBLoc algorithm ("use the least square method to estimate the
position, optimise it with L-BFGS-B"). Ranges are horizontal distances from the rover's reference point
to each landmark's vertical axis; landmark positions come from the landmark database.

The steps of :func:`trilaterate`:

1. **Landmarks.** Each landmark id is used once: when the same id was measured more than once (seen in
   several frames of one scan), the measurement with the smallest ``sigma_m`` is kept (ties: the first).
   The repeated ranges are not fused, because they come from the same rig and the same depth map, so
   their errors are correlated and averaging them would claim a precision that is not there. The same
   id at two different positions is a database error and raises :class:`ValueError`.
2. **Geometry.** With (nearly) collinear landmarks the circles meet at a point and at its mirror image
   across the landmarks' line, so any returned point would be a guess: :class:`NoFix`, code
   ``"collinear"``. The test is the ratio of the smallest to the largest singular value of the centred
   landmark positions (1 for an equilateral triangle or points on a circle, 0 on a line).
3. **Linear least squares.** Subtracting the weighted-mean circle equation from each circle equation
   gives a linear system ``A p = b``, solved with :func:`numpy.linalg.lstsq`. The mean (instead of the
   first equation) makes the result independent of the measurements' order. The equations are in
   squared ranges, whose noise has standard deviation ``σ·sqrt(4r² + 2σ²)`` (≈ 2rσ), so the rows are
   weighted by its inverse: the 1/σ² weighting of the ranges, carried over to the squared equations.
   A numerically singular weighted system (condition number above 1e10, e.g. a landmark whose σ is so
   large that only two count) also gives :class:`NoFix`, code ``"ill_conditioned"``.
4. **Refinement.** ``scipy.optimize.minimize(method="L-BFGS-B")`` with the analytic gradient minimises
   ``χ²(p) = Σ ((‖p − l_i‖ − r_i)/σ_i)²`` inside the map bounds, starting at the linear solution clipped
   into them. The refined point never costs more than that start (kept if the optimiser did worse). Inside
   bounds, SciPy's L-BFGS-B core (``setulb``) is driven here directly, as ``minimize`` drives it, for the same
   bits at a fraction of ``minimize``'s overhead (:func:`_lbfgsb_in_box`); without bounds, or with a SciPy
   older than 1.15, ``minimize`` itself runs.
5. **Covariance.** ``(Jᵀ W J)⁻¹`` at the solution, rows of ``J`` the unit vectors ``(p − l_i)/‖p − l_i‖``
   and ``W = diag(1/σ_i²)``: the Cramér-Rao bound for unbiased range errors with standard deviations σ.
   It is *not* scaled by the reduced χ²: the σ are modelled from stereo geometry, and with 3 landmarks
   the χ² has one degree of freedom, so scaling would make the covariance collapse whenever the three
   circles happen to meet well. The consistency of the ranges is reported separately, as
   ``residual_rms_m`` (metres) and ``chi2`` (compare it with ``scipy.stats.chi2(n - 2)``). When the
   solution lies on a bound the covariance is still the unconstrained one.
6. **Consistency.** With ``max_residual_m``, a fix whose RMS range residual exceeds it is rejected
   (:class:`NoFix`, code ``"inconsistent"``): the guard against a spoofed or misidentified landmark. It
   needs redundancy: with 3 landmarks the residual has one degree of freedom and part of a range error
   is absorbed into the position, so use 4 or more for fault detection.

Speed: 3-8 landmarks cost ~0.5 ms a call through ``minimize``, most of it ``minimize``'s own overhead, and ~2.5x
less with the direct driver of step 4 (``python benchmarks/trilateration.py``), provided OpenBLAS runs
single-threaded. SciPy's L-BFGS-B (>= 1.15) calls LAPACK ``dtrtrs``, which OpenBLAS splits
across threads even for these tiny matrices, and the thread hand-off then costs 2-30 ms a call on a busy
machine (scipy/scipy#22438). Processes that run this in a loop should set ``OPENBLAS_NUM_THREADS=1``
before numpy is imported (or wrap the loop in ``threadpoolctl.threadpool_limits(1, "blas")``); this
module does not change that process-wide setting itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import numpy as np
import scipy
from scipy.optimize import minimize

try:  # the L-BFGS-B core with SciPy >= 1.15's signature (its C translation), driven by _lbfgsb_in_box
    from scipy.optimize._lbfgsb import setulb as _setulb
except ImportError:  # pragma: no cover
    _setulb = None
if tuple(int(p) for p in scipy.__version__.split(".")[:2]) < (1, 15):  # pragma: no cover - the Fortran signature
    _setulb = None

Point = tuple[float, float]
Bounds = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
M = TypeVar("M")
NoFixCode = Literal["too_few", "collinear", "ill_conditioned", "inconsistent", "no_solution"]

DEFAULT_COLLINEARITY_TOL = 0.05
HINTED_COLLINEARITY_TOL = 0.005  # with a hint (see trilaterate): numerically degenerate layouts only
# Only a numerical safeguard: real ambiguity is caught by the geometric test. Legitimate weightings
# (a landmark 10x farther has ~1e-3 of the row weight, since σ grows like Z²) stay far below this.
_MAX_CONDITION = 1e10
# L-BFGS-B runs in units of the smallest σ (see _refine), so these are relative to the range precision:
# they place the optimum to ~1e-5 of the fix's own standard deviation, far below the noise, in about 5
# iterations (tighter ones cost an iteration more for nothing measurable).
_FTOL = 1e-10
_GTOL = 1e-6
_MAXITER = 100


def stereo_range_sigma(range_m: float, focal_px: float, baseline_m: float, disparity_sigma_px: float = 0.25) -> float:
    """Standard deviation of a stereo range, ``Z² σ_d / (f B)``.

    Stereo depth is ``Z = f B / d`` for disparity ``d`` (pixels), so a disparity error ``σ_d`` becomes a
    depth error ``|dZ/dd| σ_d = Z² σ_d / (f B)`` to first order: the error grows with the square of the
    range and shrinks with a longer focal length or baseline.

    Parameters
    ----------
    range_m
        The range Z in metres (≥ 0).
    focal_px
        Focal length f in pixels (> 0).
    baseline_m
        Stereo baseline B in metres (> 0).
    disparity_sigma_px
        Standard deviation of the disparity in pixels (> 0); 0.25 px is typical of sub-pixel SGBM.
    """
    if not (math.isfinite(range_m) and range_m >= 0):
        raise ValueError(f"range_m must be finite and >= 0, got {range_m}")
    for name, value in (("focal_px", focal_px), ("baseline_m", baseline_m), ("disparity_sigma_px", disparity_sigma_px)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be finite and > 0, got {value}")
    return range_m * range_m * disparity_sigma_px / (focal_px * baseline_m)


@dataclass(frozen=True)
class RangeMeasurement:
    """A measured range to one landmark of the database.

    ``position`` is the landmark's (x, y) in the world frame (metres), ``range_m`` the horizontal distance
    from the rover's reference point to the landmark's vertical axis, ``sigma_m`` the range's expected
    standard deviation (see :func:`stereo_range_sigma`). Positions given as arrays are stored as tuples.
    """

    landmark_id: str
    position: Point
    range_m: float
    sigma_m: float

    def __post_init__(self) -> None:
        x, y = (float(v) for v in self.position)
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"landmark {self.landmark_id}: position must be finite, got {self.position}")
        if not (math.isfinite(self.range_m) and self.range_m >= 0):
            raise ValueError(f"landmark {self.landmark_id}: range_m must be finite and >= 0, got {self.range_m}")
        if not (math.isfinite(self.sigma_m) and self.sigma_m > 0):
            raise ValueError(f"landmark {self.landmark_id}: sigma_m must be finite and > 0, got {self.sigma_m}")
        # Normalised so that equality, hashing and repr do not depend on how the caller built them.
        object.__setattr__(self, "position", (x, y))
        object.__setattr__(self, "range_m", float(self.range_m))
        object.__setattr__(self, "sigma_m", float(self.sigma_m))


@dataclass(frozen=True, eq=False)
class Fix:
    """A position fix.

    Attributes
    ----------
    x, y
        The refined position (metres, world frame), inside the bounds given to :func:`trilaterate`.
    covariance
        2x2 covariance of (x, y) in m², ``(Jᵀ W J)⁻¹`` at the solution, unscaled (read-only array).
    residual_rms_m
        RMS of the range residuals ``‖p − l_i‖ − r_i`` over the landmarks used, in metres.
    landmarks
        Ids of the landmarks used, in input order, each once.
    iterations
        L-BFGS-B iterations (0 when the linear solution was already optimal).
    method
        ``"lbfgsb"``.
    initial
        The linear least-squares position, before clipping into the bounds.
    chi2
        ``Σ ((‖p − l_i‖ − r_i)/σ_i)²`` at the solution; about ``χ²(n − 2)``-distributed for consistent
        ranges.
    raim
        The :class:`secnav.perception.raim.RaimOutcome` of the fix's consistency test, None when untested.
    """

    x: float
    y: float
    covariance: np.ndarray
    residual_rms_m: float
    landmarks: tuple[str, ...]
    iterations: int
    method: str
    initial: Point
    chi2: float
    raim: Any = None  # secnav.perception.raim.RaimOutcome when the fix was tested (not part of equality)

    def __post_init__(self) -> None:
        cov = np.array(self.covariance, dtype=float)  # a copy: the caller's array cannot change the fix
        if cov.shape != (2, 2):
            raise ValueError(f"covariance must be 2x2, got shape {cov.shape}")
        cov.setflags(write=False)
        object.__setattr__(self, "covariance", cov)

    @property
    def position(self) -> Point:
        return (self.x, self.y)

    def _scalars(self) -> tuple:
        return (
            self.x,
            self.y,
            self.residual_rms_m,
            self.landmarks,
            self.iterations,
            self.method,
            self.initial,
            self.chi2,
        )

    # The generated __eq__ would compare the covariance arrays with `==`, whose truth value is ambiguous.
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Fix):
            return NotImplemented
        return self._scalars() == other._scalars() and np.array_equal(self.covariance, other.covariance)

    def __hash__(self) -> int:
        return hash((self._scalars(), self.covariance.tobytes()))


@dataclass(frozen=True)
class NoFix:
    """No position from this set of ranges.

    ``reason`` is one line for people; ``landmarks`` the ids considered (each once, input order);
    ``code`` is for programs: ``"too_few"``, ``"collinear"``, ``"ill_conditioned"``, ``"inconsistent"``
    or ``"no_solution"``.
    """

    reason: str
    landmarks: tuple[str, ...]
    code: NoFixCode | Literal[""] = ""
    raim: Any = None  # secnav.perception.raim.RaimOutcome of a fix refused by the RAIM test


def weighted_range_cost(
    point: np.ndarray, positions: np.ndarray, ranges: np.ndarray, sigmas: np.ndarray
) -> tuple[float, np.ndarray]:
    """The trilateration cost ``Σ ((‖p − l_i‖ − r_i)/σ_i)²`` and its gradient, as L-BFGS-B uses them.

    Parameters
    ----------
    point
        (2,) position p.
    positions
        (n, 2) landmark positions l_i.
    ranges, sigmas
        (n,) ranges r_i and their standard deviations σ_i (> 0).

    Returns
    -------
    cost, gradient
        The cost and its (2,) gradient ``Σ 2 (‖p − l_i‖ − r_i)/σ_i² · (p − l_i)/‖p − l_i‖``. At a landmark
        (``p = l_i``) the distance is not differentiable; that landmark's term then contributes 0, a valid
        subgradient of the cone.
    """
    diff = point - positions
    dist = np.hypot(diff[:, 0], diff[:, 1])
    err = (dist - ranges) / sigmas
    if (dist > 0).all():  # the usual case: a plain division gives the masked one's values at half its cost
        coef = 2.0 * err / sigmas / dist
    else:
        coef = np.divide(2.0 * err / sigmas, dist, out=np.zeros_like(dist), where=dist > 0)
    return float(err @ err), coef @ diff


def trilaterate(
    measurements: Iterable[RangeMeasurement],
    bounds: Bounds | None,
    *,
    min_landmarks: int = 3,
    collinearity_tol: float = DEFAULT_COLLINEARITY_TOL,
    max_residual_m: float | None = None,
    hint: Point | None = None,
) -> Fix | NoFix:
    """The rover's 2-D position from ranges to known landmarks: linear least squares refined by L-BFGS-B.

    See the module docstring for the steps and the choices made in each.

    Parameters
    ----------
    measurements
        Ranges to landmarks; an id measured several times is used once (the smallest σ).
    bounds
        Map bounds ``(xmin, ymin, xmax, ymax)`` in metres; the fix lies inside them. ``None``: unbounded.
    min_landmarks
        Fewer distinct landmarks than this (at least 3, the minimum for a unique 2-D fix) give a NoFix.
    collinearity_tol
        Landmarks whose centred positions have a smallest-to-largest singular value ratio below this
        (in [0, 1)) count as collinear.
    max_residual_m
        If given, a fix whose RMS range residual exceeds it becomes a NoFix (``"inconsistent"``).
    hint
        A rough position from other information (LanBLoc's bearings): the refinement starts there instead of
        at the linear solution. Near-collinear landmarks give two minima mirrored across their line, of nearly
        equal cost, and ranges alone cannot tell them apart; the noisy linear solution may fall on either side,
        a hint on the right side resolves it, so with a hint the collinearity test only refuses layouts with a
        spread ratio below ``HINTED_COLLINEARITY_TOL`` (0.005). ``Fix.initial`` stays the linear solution.

    Returns
    -------
    Fix or NoFix
        A NoFix says why in ``reason`` (one line) and ``code``.

    Raises
    ------
    ValueError
        On invalid arguments, or one landmark id given at two different positions.
    """
    _check_arguments(bounds, min_landmarks, collinearity_tol, max_residual_m)
    used = one_per_landmark(measurements)
    ids = tuple(m.landmark_id for m in used)
    n = len(used)
    if n < min_landmarks:
        listed = f" ({', '.join(ids)})" if ids else ""
        return NoFix(f"need at least {min_landmarks} landmarks, got {n}{listed}", ids, "too_few")

    positions = np.array([m.position for m in used])
    ranges = np.array([m.range_m for m in used])
    sigmas = np.array([m.sigma_m for m in used])

    spread = _spread_ratio(positions)
    # Collinear landmarks leave a reflection ambiguity, which a hint on the right side resolves (ranges still
    # fix the distance from the landmarks' line); then only exactly degenerate layouts are refused.
    tol = collinearity_tol if hint is None else min(collinearity_tol, HINTED_COLLINEARITY_TOL)
    if spread < tol:
        return NoFix(
            f"landmarks are collinear (spread ratio {spread:.3g} < {collinearity_tol:g}): "
            "the position is ambiguous by reflection across their line",
            ids,
            "collinear",
        )

    linear = _linear_solution(positions, ranges, sigmas, ids)
    if isinstance(linear, NoFix):
        return linear
    centre, rel, q, initial = linear
    if hint is not None and not (math.isfinite(float(hint[0])) and math.isfinite(float(hint[1]))):
        return NoFix("the hint is not a finite position", ids, "no_solution")  # a diverged estimate's
    start = q if hint is None else np.array([float(hint[0]) - centre[0], float(hint[1]) - centre[1]])
    q, iterations = _refine(start, centre, rel, ranges, sigmas, bounds)
    if not np.all(np.isfinite(q)):
        return NoFix("L-BFGS-B gave no finite position", ids, "no_solution")
    return _fix_at(q, centre, rel, ranges, sigmas, ids, bounds, max_residual_m, iterations, initial)


def _check_arguments(
    bounds: Bounds | None, min_landmarks: int, collinearity_tol: float, max_residual_m: float | None
) -> None:
    """:func:`trilaterate`'s ``ValueError`` on invalid arguments."""
    if min_landmarks < 3:
        raise ValueError(f"min_landmarks must be >= 3 (a 2-D fix from ranges needs 3), got {min_landmarks}")
    if not (0 <= collinearity_tol < 1):
        raise ValueError(f"collinearity_tol must be in [0, 1), got {collinearity_tol}")
    if max_residual_m is not None and not max_residual_m > 0:
        raise ValueError(f"max_residual_m must be > 0 or None, got {max_residual_m}")
    if bounds is not None:
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        if not (xmin < xmax and ymin < ymax):
            raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax) with xmin < xmax and ymin < ymax, got {bounds}")


def _linear_solution(
    positions: np.ndarray, ranges: np.ndarray, sigmas: np.ndarray, ids: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Point] | NoFix:
    """The weighted linear least-squares position: (centre, landmarks relative to it, position relative to it,
    absolute position), or why there is none."""
    # Linear least squares, in coordinates centred on the weighted centroid c (well conditioned even for
    # large map coordinates such as UTM). With weights ω (Σω = 1) and m_i = l_i − c, Σ ω_i m_i = 0, and
    # subtracting the ω-mean of the circle equations ‖q − m_i‖² = r_i² from each leaves 2 m_iᵀ q = k_i − k̄
    # with k_i = ‖m_i‖² − r_i².
    sq_sd = sigmas * np.sqrt(4.0 * ranges * ranges + 2.0 * sigmas * sigmas)  # std of the measured r²
    row_w = sq_sd.min() / sq_sd  # relative weights: scale-free rows, same solution
    omega = row_w * row_w / (row_w @ row_w)
    centre = omega @ positions
    rel = positions - centre
    k = np.einsum("ij,ij->i", rel, rel) - ranges * ranges
    A = 2.0 * rel * row_w[:, None]
    b = (k - omega @ k) * row_w
    q, _, rank, singular = np.linalg.lstsq(A, b, rcond=None)
    if rank < 2 or singular[0] > _MAX_CONDITION * singular[-1]:
        cond = math.inf if singular[-1] == 0 else singular[0] / singular[-1]
        return NoFix(
            f"ill-conditioned landmark geometry (weighted condition number {cond:.3g}): the ranges do not fix a point",
            ids,
            "ill_conditioned",
        )
    initial = (float(centre[0] + q[0]), float(centre[1] + q[1]))
    if not (math.isfinite(initial[0]) and math.isfinite(initial[1])):
        return NoFix("linear least squares gave no finite position", ids, "no_solution")
    return centre, rel, q, initial


def _fix_at(
    q: np.ndarray,
    centre: np.ndarray,
    rel: np.ndarray,
    ranges: np.ndarray,
    sigmas: np.ndarray,
    ids: tuple[str, ...],
    bounds: Bounds | None,
    max_residual_m: float | None,
    iterations: int,
    initial: Point,
) -> Fix | NoFix:
    """The refined position ``centre + q`` as a :class:`Fix` with its covariance, unless its ranges disagree."""
    diff = q - rel
    dist = np.hypot(diff[:, 0], diff[:, 1])
    residual = dist - ranges
    rms = float(np.sqrt(np.add.reduce(residual * residual) / len(residual)))  # np.mean's sum and division
    chi2 = float(np.sum((residual / sigmas) ** 2))
    if max_residual_m is not None and rms > max_residual_m:
        return NoFix(f"inconsistent ranges: residual {rms:.3g} m rms > {max_residual_m:g} m", ids, "inconsistent")

    covariance = _covariance(diff, dist, sigmas)
    if covariance is None:
        return NoFix("singular range geometry at the solution", ids, "ill_conditioned")

    x, y = centre + q
    if bounds is not None:
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        # The change of variables can put a point on a bound a rounding error outside it.
        x, y = min(max(x, xmin), xmax), min(max(y, ymin), ymax)
    return Fix(
        x=float(x),
        y=float(y),
        covariance=covariance,
        residual_rms_m=rms,
        landmarks=ids,
        iterations=iterations,
        method="lbfgsb",
        initial=initial,
        chi2=chi2,
    )


def one_per_landmark(measurements: Iterable[M]) -> list[M]:
    """Each landmark id once, the measurement with the smallest ``sigma_m`` (ties: the first), in input order.

    Works on anything with ``landmark_id``, ``position`` and ``sigma_m`` (also resection's measurements).
    """
    best: dict[str, M] = {}
    for m in measurements:
        seen = best.get(m.landmark_id)
        if seen is None:
            best[m.landmark_id] = m
            continue
        if seen.position != m.position:
            raise ValueError(
                f"landmark {m.landmark_id} given at two positions, {seen.position} and {m.position}: "
                "the landmark database is inconsistent"
            )
        if m.sigma_m < seen.sigma_m:
            best[m.landmark_id] = m  # dicts keep the first insertion's order, so input order is kept
    return list(best.values())


def _spread_ratio(positions: np.ndarray) -> float:
    """Smallest over largest singular value of the centred positions: 0 on a line, 1 isotropic."""
    rel = positions - np.add.reduce(positions, axis=0) / len(positions)  # the mean, as ndarray.mean computes it
    scatter = rel.T @ rel
    low, high = np.linalg.eigvalsh(scatter)
    if high <= 0:
        return 0.0  # all at one point
    return math.sqrt(max(low, 0.0) / high)


def _refine(
    q0: np.ndarray,
    centre: np.ndarray,
    rel: np.ndarray,
    ranges: np.ndarray,
    sigmas: np.ndarray,
    bounds: Bounds | None,
) -> tuple[np.ndarray, int]:
    """L-BFGS-B from the clipped linear solution; returns the centred position and the iterations."""
    # Optimise in units of the smallest σ: the cost is dimensionless, so it is unchanged, and the
    # gradient and step tolerances then mean the same (a fraction of the range precision) on any map.
    scale = float(sigmas.min())
    lm, rz, sz = rel / scale, ranges / scale, sigmas / scale
    if bounds is None:
        box = None
        z0 = q0 / scale
    else:
        xmin, ymin, xmax, ymax = bounds
        lo = np.array([(xmin - centre[0]) / scale, (ymin - centre[1]) / scale])
        hi = np.array([(xmax - centre[0]) / scale, (ymax - centre[1]) / scale])
        box = [(lo[0], hi[0]), (lo[1], hi[1])]
        z0 = np.clip(q0 / scale, lo, hi)
    start_cost, _ = weighted_range_cost(z0, lm, rz, sz)
    args = (lm, rz, sz)
    if box is not None and _setulb is not None:
        x, fun, nit = _lbfgsb_in_box(weighted_range_cost, z0, args, lo, hi)
    else:
        result = minimize(
            weighted_range_cost,
            z0,
            args=args,
            jac=True,
            method="L-BFGS-B",
            bounds=box,
            options={"ftol": _FTOL, "gtol": _GTOL, "maxiter": _MAXITER},
        )
        x, fun, nit = result.x, result.fun, int(result.nit)
    # L-BFGS-B is monotone, but an abnormal line search may return a worse point; the start is a valid
    # answer, so never return anything costlier. Its status is not a verdict: the point is what counts.
    if not (np.all(np.isfinite(x)) and fun <= start_cost):
        return z0 * scale, nit
    return x * scale, nit


def _lbfgsb_in_box(
    fun: Callable[..., tuple[float, np.ndarray]], x0: np.ndarray, args: tuple, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, float, int]:
    """``minimize(fun, x0, args, jac=True, method="L-BFGS-B", bounds=[(lo, hi), ...], options=...)``'s x, fun
    and nit with this module's tolerances, without ``minimize``'s wrappers (bounds standardisation, the scalar
    function and memoisation objects, the result object), which cost ~10x the optimiser itself on 2 variables.

    It is SciPy's own driver loop (``scipy.optimize._lbfgsb_py._minimize_lbfgsb``, SciPy >= 1.15) calling the
    same ``setulb`` with the same arguments, so it evaluates ``fun`` at the same points and returns the same
    bits (``tests/test_trilateration.py`` compares the two). The ``maxfun`` stop (15000 evaluations) cannot
    trigger within ``_MAXITER`` iterations of at most 20 line-search steps each, so it is left out.
    """
    n = len(x0)
    m = 10  # maxcor's default
    x = np.array(np.clip(x0, lo, hi), dtype=np.float64)
    low = np.array(lo, dtype=np.float64)
    high = np.array(hi, dtype=np.float64)
    nbd = np.full(n, 2, dtype=np.int32)  # both bounds finite
    f: float | np.ndarray = np.array(0.0, dtype=np.float64)
    g = np.zeros(n, dtype=np.float64)
    wa = np.zeros(2 * m * n + 5 * n + 11 * m * m + 8 * m, np.float64)
    iwa = np.zeros(3 * n, dtype=np.int32)
    task = np.zeros(2, dtype=np.int32)
    ln_task = np.zeros(2, dtype=np.int32)
    lsave = np.zeros(4, dtype=np.int32)
    isave = np.zeros(44, dtype=np.int32)
    dsave = np.zeros(29, dtype=np.float64)
    factr = _FTOL / np.finfo(float).eps
    nit = 0
    while True:
        g = g.astype(np.float64)
        _setulb(m, x, low, high, nbd, f, g, factr, _GTOL, wa, iwa, task, lsave, isave, dsave, 20, ln_task)
        if task[0] == 3:  # FG: wants the cost and gradient at x
            f, g = fun(np.copy(x), *args)
            g = np.atleast_1d(g)
        elif task[0] == 1:  # NEW_X: an iteration done
            nit += 1
            if nit >= _MAXITER:
                task[0], task[1] = 5, 504  # STOP: iteration limit, as SciPy sets it
        else:
            break
    return x, float(f), nit


def _covariance(diff: np.ndarray, dist: np.ndarray, sigmas: np.ndarray) -> np.ndarray | None:
    """``(Jᵀ W J)⁻¹`` with J's rows the unit vectors from the landmarks to the point; None if singular."""
    # A landmark at the solution point itself gives no direction; its row is left at 0.
    if (dist > 0).all():  # the usual case: the plain division gives the masked one's values for less
        unit = diff / dist[:, None]
    else:
        unit = np.divide(diff, dist[:, None], out=np.zeros_like(diff), where=dist[:, None] > 0)
    weighted = unit / (sigmas * sigmas)[:, None]
    info = unit.T @ weighted
    det = info[0, 0] * info[1, 1] - info[0, 1] * info[1, 0]
    if not det > 1e-12 * (info[0, 0] + info[1, 1]) ** 2:
        return None
    cov = np.array([[info[1, 1], -info[0, 1]], [-info[1, 0], info[0, 0]]]) / det
    return cov
