"""Fault detection and exclusion for LanBLoc's fix, in the style of GNSS RAIM (snapshot, one fix at a time).

GNSS receiver autonomous integrity monitoring checks the least-squares residuals of one epoch's pseudoranges
against a χ² law and, with enough redundancy, finds the satellite whose removal restores consistency. The same
here, on the ranges of one LanBLoc fix (position, 2 unknowns):

1. the weighted least-squares fix of all ``n`` landmarks (:func:`~secnav.perception.trilateration.trilaterate`)
   and its ``χ² = Σ ((‖p − l_i‖ − r_i)/σ_i)²``, which is χ²(n − 2)-distributed for consistent ranges;
2. **detection**: the fix is consistent when ``χ² < chi2.ppf(1 − alpha, n − 2)`` (:func:`chi2_threshold`; strictly
   below: a χ² equal to the threshold is a detection), so ``alpha`` is the false-alarm probability per fix;
3. **exclusion**, with ``n ≥ 4`` (at least 3 left, the minimum for a 2-D fix): each landmark is left out in turn
   and the subset with the smallest χ² is kept if it passes its own test at ``alpha`` (the excluded landmark is
   reported); with ``n = 3`` the test detects a fault but cannot tell which range carries it, so the fix is
   **flagged and not used** (a :class:`~secnav.perception.trilateration.NoFix`, code ``"inconsistent"``).

:class:`RaimOutcome` says what happened; it rides on the fix (``Fix.raim`` / ``NoFix.raim``), so it reaches the
navigator through :class:`~secnav.perception.results.LanBLocResult` in both perception modes. With
``LanBLocConfig.fix_method = "resection"`` the same test already runs inside
:func:`~secnav.perception.resection.resect` (ranges and bearings, χ² and leave-one-out); :func:`resection_outcome`
reads its result as a :class:`RaimOutcome`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass

from scipy.special import chdtri  # χ² inverse survival function: chdtri(k, a) = chi2.ppf(1 - a, k)

from secnav.perception.trilateration import Bounds, Fix, NoFix, Point, RangeMeasurement, one_per_landmark, trilaterate

DEFAULT_RAIM_ALPHA = 1e-3
"""False-alarm probability of the per-fix test. At 5 fixes a second that is one false detection per ~3 min of
driving on consistent ranges; a detection costs one fix (excluded landmark) or one frame (flagged), not the
mission, which is why it can be this loose (docs/integrity.md)."""


@dataclass(frozen=True)
class RaimOutcome:
    """One fix's consistency test.

    ``chi2`` and ``dof`` of the full set, ``threshold`` = ``chi2.ppf(1 - alpha, dof)``; ``detected``: the full set
    failed; ``excluded``: the landmark left out (the fix is from the others); ``flagged``: detected and not
    excluded, so no fix was given.
    """

    chi2: float
    dof: int
    threshold: float
    detected: bool
    excluded: str | None = None
    flagged: bool = False


def chi2_threshold(dof: int, alpha: float) -> float:
    """``chi2.ppf(1 - alpha, dof)``: the χ² a consistent fix stays below with probability ``1 - alpha``."""
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    return float(chdtri(dof, alpha))


def is_consistent(chi2: float, dof: int, alpha: float) -> bool:
    """Whether ``chi2`` passes the test: strictly below :func:`chi2_threshold` (NaN fails)."""
    return bool(chi2 < chi2_threshold(dof, alpha))


def raim_trilaterate(
    measurements: Iterable[RangeMeasurement],
    bounds: Bounds | None,
    *,
    alpha: float = DEFAULT_RAIM_ALPHA,
    min_landmarks: int = 3,
    max_residual_m: float | None = None,
    hint: Point | None = None,
) -> Fix | NoFix:
    """:func:`trilaterate` with the χ² test and leave-one-out exclusion of the module docstring.

    The result carries its :class:`RaimOutcome` in ``raim`` (None when no fix could be computed at all, e.g. too
    few landmarks: nothing was tested). ``max_residual_m`` (trilateration's RMS gate) applies to the final fix.
    """
    used = one_per_landmark(measurements)
    fix = trilaterate(used, bounds, min_landmarks=min_landmarks, hint=hint)
    if not isinstance(fix, Fix) or len(fix.landmarks) < 3:
        return fix
    dof = len(fix.landmarks) - 2
    threshold = chi2_threshold(dof, alpha)
    if fix.chi2 < threshold:
        return _residual_gate(_with(fix, RaimOutcome(fix.chi2, dof, threshold, False)), max_residual_m)
    if len(used) - 1 < max(3, min_landmarks):
        outcome = RaimOutcome(fix.chi2, dof, threshold, True, None, True)
        reason = f"RAIM: ranges inconsistent (chi2 {fix.chi2:.1f} >= {threshold:.1f}, {dof} dof), too few to exclude"
        return NoFix(reason, fix.landmarks, "inconsistent", raim=outcome)
    best: Fix | None = None
    for k in range(len(used)):
        sub = trilaterate(used[:k] + used[k + 1 :], bounds, min_landmarks=3, hint=(fix.x, fix.y))
        if isinstance(sub, Fix) and (best is None or sub.chi2 < best.chi2):
            best = sub
    if best is None or not is_consistent(best.chi2, len(best.landmarks) - 2, alpha):
        outcome = RaimOutcome(fix.chi2, dof, threshold, True, None, True)
        reason = f"RAIM: ranges inconsistent (chi2 {fix.chi2:.1f} >= {threshold:.1f}), no single landmark explains it"
        return NoFix(reason, fix.landmarks, "inconsistent", raim=outcome)
    dropped = next(i for i in fix.landmarks if i not in best.landmarks)
    return _residual_gate(_with(best, RaimOutcome(fix.chi2, dof, threshold, True, dropped)), max_residual_m)


def _with(fix: Fix, outcome: RaimOutcome) -> Fix:
    return dataclasses.replace(fix, raim=outcome)


def _residual_gate(fix: Fix, max_residual_m: float | None) -> Fix | NoFix:
    if max_residual_m is not None and fix.residual_rms_m > max_residual_m:
        reason = f"inconsistent ranges: residual {fix.residual_rms_m:.3g} m rms > {max_residual_m:g} m"
        return NoFix(reason, fix.landmarks, "inconsistent", raim=fix.raim)
    return fix


def resection_outcome(fix: Fix | NoFix, alpha: float | None) -> Fix | NoFix:
    """Resection's own χ² test and leave-one-out (:func:`~secnav.perception.resection.resect`) as a RaimOutcome."""
    if alpha is None:
        return fix
    excluded = getattr(fix, "excluded", None)
    if isinstance(fix, Fix):
        dof = int(getattr(fix, "dof", 0))
        if dof < 1:
            return fix
        return _with(fix, RaimOutcome(fix.chi2, dof, chi2_threshold(dof, alpha), excluded is not None, excluded))
    if fix.code == "inconsistent":
        return dataclasses.replace(fix, raim=RaimOutcome(float("nan"), 0, float("nan"), True, None, True))
    return fix
