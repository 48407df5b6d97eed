"""RAIM-style fault detection and exclusion on LanBLoc's fix (secnav.perception.raim), alone and in the identifier."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from secnav.perception.detector import Detection
from secnav.perception.identification import LanBLocConfig, LandmarkIdentifier, LandmarkRef
from secnav.perception.raim import chi2_threshold, is_consistent, raim_trilaterate, resection_outcome
from secnav.perception.resection import RangeBearingMeasurement, ResectionFix, resect
from secnav.perception.stereo import RangeBearing
from secnav.perception.trilateration import Fix, NoFix, RangeMeasurement, trilaterate

MAP = (0.0, 0.0, 300.0, 300.0)
TRUE = np.array([150.0, 140.0])
# Irregular bearings: no two landmarks opposite each other. (Two opposite pairs, a square, is the layout where a
# bias on one range is explained as well by leaving out the opposite one: detected, but not identifiable.)
ANGLES = (0.3, 1.4, 2.9, 4.3, 5.3, 0.9, 3.6, 2.2)
RING = [(150 + 45 * math.cos(a), 140 + 45 * math.sin(a)) for a in ANGLES]
SIGMA = 0.3


def ranges(landmarks, rng, corrupt: dict[int, float] | None = None):
    """Noisy ranges from TRUE to ``landmarks`` (computed here from the definition), some biased by ``corrupt``."""
    out = []
    for i, (lx, ly) in enumerate(landmarks):
        r = math.hypot(lx - TRUE[0], ly - TRUE[1]) + rng.normal(0.0, SIGMA) + (corrupt or {}).get(i, 0.0)
        out.append(RangeMeasurement(f"L{i}", (lx, ly), r, SIGMA))
    return out


def test_threshold_is_scipys_ppf_and_accepts_exactly_below():
    for dof in (1, 2, 3, 6):
        for alpha in (1e-3, 0.05):
            thr = chi2_threshold(dof, alpha)
            assert thr == pytest.approx(stats.chi2.ppf(1 - alpha, dof), rel=1e-10)
            assert is_consistent(np.nextafter(thr, 0.0), dof, alpha)
            assert not is_consistent(thr, dof, alpha)
            assert not is_consistent(math.nan, dof, alpha)


@pytest.mark.parametrize("n", [4, 5, 6])
def test_excludes_exactly_the_corrupted_landmark(n):
    rng = np.random.default_rng(n)
    lms = RING[:n]
    for bad in range(n):
        fix = raim_trilaterate(ranges(lms, rng, {bad: 6.0}), MAP, alpha=1e-3)
        assert isinstance(fix, Fix), fix
        assert fix.raim.detected and fix.raim.excluded == f"L{bad}"
        assert f"L{bad}" not in fix.landmarks and len(fix.landmarks) == n - 1
        assert math.dist(fix.position, TRUE) < 5 * SIGMA


def test_three_landmarks_flag_the_fix_and_give_none():
    rng = np.random.default_rng(3)
    fix = raim_trilaterate(ranges(RING[:3], rng, {1: 6.0}), MAP, alpha=1e-3)
    assert isinstance(fix, NoFix) and fix.code == "inconsistent"
    assert fix.raim.detected and fix.raim.flagged and fix.raim.excluded is None


def test_a_square_layout_detects_but_cannot_identify():
    square = [(150 + 45 * math.cos(a), 140 + 45 * math.sin(a)) for a in (0.3, 0.3 + math.pi / 2, 0.3 + math.pi, 4.0)]
    square[3] = (150 + 45 * math.cos(0.3 + 1.5 * math.pi), 140 + 45 * math.sin(0.3 + 1.5 * math.pi))
    fix = raim_trilaterate(ranges(square, np.random.default_rng(1), {2: 6.0}), MAP, alpha=1e-3)
    assert fix.raim.detected  # a fault is seen ...
    assert fix.raim.excluded in ("L0", "L2")  # ... and pinned on the pair along whose axis it lies, not on one


def test_false_alarm_rate_on_consistent_ranges_is_alpha():
    # The test's chi2 follows chi2(n - 2) on consistent ranges, so it fires at the rate alpha (here a loose one,
    # to see it in 3000 fixes): binomial 99.9 % bounds.
    rng = np.random.default_rng(0)
    alpha, trials = 0.05, 3000
    detected = sum(raim_trilaterate(ranges(RING[:5], rng), MAP, alpha=alpha).raim.detected for _ in range(trials))
    lo, hi = stats.binom.ppf([0.0005, 0.9995], trials, alpha)
    assert lo <= detected <= hi


def _identify(config: LanBLocConfig, corrupt: dict[int, float]):
    """The identifier on a pose among 5 landmarks of distinct classes, one range corrupted (a moved landmark
    seen at the perception output)."""
    lms = [LandmarkRef(f"lm{i}", f"class{i}", p) for i, p in enumerate(RING[:5])]
    ident = LandmarkIdentifier(lms, MAP, config)
    pose = (float(TRUE[0]), float(TRUE[1]), 0.2)
    dets, measured = [], []
    rng = np.random.default_rng(7)
    for i, lm in enumerate(lms):
        dx, dy = lm.position[0] - pose[0], lm.position[1] - pose[1]
        r = math.hypot(dx, dy) + rng.normal(0, SIGMA) + corrupt.get(i, 0.0)
        b = math.atan2(dy, dx) - pose[2] + rng.normal(0, 1e-3)
        dets.append(Detection(lm.cls, i, (10.0 * i, 0.0, 10.0 * i + 5, 5.0), 0.9))
        measured.append(RangeBearing(r, b, r, 100, SIGMA))
    candidates = [ident.candidates(d.cls, pose) for d in dets]
    return ident.locate(dets, measured, candidates)


def test_identifier_with_raim_excludes_the_moved_landmark():
    # 3 m on one range: under the identity step's 2 m layout gate (all five are kept), over RAIM's test.
    located = _identify(LanBLocConfig(raim_alpha=1e-3, max_residual_m=3.0), {2: 3.0})
    assert isinstance(located.fix, Fix)
    assert located.fix.raim.excluded == "lm2" and "lm2" not in located.fix.landmarks
    used = {o.landmark_id for o in located.observations if o.used}
    assert used == {"lm0", "lm1", "lm3", "lm4"}
    # The paper's pipeline (RAIM off) keeps it: the 3 m error goes into the fix.
    plain = _identify(LanBLocConfig(max_residual_m=3.0), {2: 3.0})
    assert isinstance(plain.fix, Fix) and "lm2" in plain.fix.landmarks and plain.fix.raim is None
    assert math.dist(located.fix.position, TRUE) < math.dist(plain.fix.position, TRUE)


def test_identifier_refix_without_a_landmark():
    located = _identify(LanBLocConfig(raim_alpha=1e-3), {})
    assert located.fix.raim is not None and not located.fix.raim.detected
    ident = LandmarkIdentifier(
        [LandmarkRef(f"lm{i}", f"class{i}", p) for i, p in enumerate(RING[:5])], MAP, LanBLocConfig(raim_alpha=1e-3)
    )
    pairs = [(ident.landmarks[i], o.measurement) for i, o in enumerate(located.observations) if i != 1]
    fix, heading, _ = ident.fix_from_landmarks(pairs, (TRUE[0], TRUE[1], 0.2))
    assert isinstance(fix, Fix) and "lm1" not in fix.landmarks
    assert heading == pytest.approx(0.2, abs=0.01)
    few, _, _ = ident.fix_from_landmarks(pairs[:2], None)
    assert isinstance(few, NoFix) and few.code == "too_few"


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md): each branch's outcome in full, the arguments that reach trilateration,
# and resection's test read as a RaimOutcome. Noise-free ranges where a value has to be exact.


def exact(landmarks, corrupt: dict[int, float] | None = None, truth=TRUE):
    """Noise-free ranges from ``truth``, some biased by ``corrupt``."""
    return [
        RangeMeasurement(f"L{i}", p, math.dist(p, truth) + (corrupt or {}).get(i, 0.0), SIGMA)
        for i, p in enumerate(landmarks)
    ]


def assert_outcome(o, chi2, dof, alpha, detected, excluded=None, flagged=False):
    """The outcome's fields, its threshold against scipy's chi2.ppf (to rounding: scipy's own two routes differ)."""
    assert (o.chi2, o.dof, o.detected, o.excluded, o.flagged) == (chi2, dof, detected, excluded, flagged)
    assert o.threshold == pytest.approx(stats.chi2.ppf(1 - alpha, dof), rel=1e-12)


def test_threshold_rejects_bad_arguments_naming_them():
    for dof in (0, -1):
        with pytest.raises(ValueError, match=rf"^dof must be >= 1, got {dof}$"):
            chi2_threshold(dof, 0.01)
    for alpha in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match=rf"^alpha must be in \(0, 1\), got {alpha}$"):
            chi2_threshold(2, alpha)


def test_a_consistent_fix_is_trilaterations_with_its_outcome():
    meas = exact(RING[:5], {1: 0.5, 3: -0.4})  # small errors: consistent at 1e-3
    fix = raim_trilaterate(meas, MAP, alpha=1e-3)
    plain = trilaterate(meas, MAP)
    assert fix == plain  # RAIM does not move a consistent fix
    assert_outcome(fix.raim, plain.chi2, 3, 1e-3, False)


def test_a_chi2_equal_to_the_threshold_is_a_detection():
    # The alpha whose threshold is exactly this fix's chi2 (found by stepping alpha a float at a time).
    meas = exact(RING[:5], {1: 0.5, 3: -0.4})
    chi2 = trilaterate(meas, MAP).chi2
    alpha = float(stats.chi2.sf(chi2, 3))
    for _ in range(200):
        if chi2_threshold(3, alpha) == chi2:
            break
        alpha = float(np.nextafter(alpha, 1.0 if chi2_threshold(3, alpha) > chi2 else 0.0))
    assert chi2_threshold(3, alpha) == chi2
    assert raim_trilaterate(meas, MAP, alpha=alpha).raim.detected
    assert not raim_trilaterate(meas, MAP, alpha=float(np.nextafter(alpha, 0.0))).raim.detected


def test_an_excluded_fix_reports_the_full_sets_test():
    meas = exact(RING[:5], {2: 6.0})
    fix = raim_trilaterate(meas, MAP, alpha=1e-3)
    full = trilaterate(meas, MAP)
    assert_outcome(fix.raim, full.chi2, 3, 1e-3, True, "L2")
    assert fix == trilaterate(meas[:2] + meas[3:], MAP, hint=(full.x, full.y))  # the fix of the other four


def test_too_few_to_exclude_flags_with_the_full_sets_test():
    # Four landmarks but min_landmarks 4: leaving one out would leave too few, so the fault is flagged.
    meas = exact(RING[:4], {1: 6.0})
    fix = raim_trilaterate(meas, MAP, alpha=1e-3, min_landmarks=4)
    full = trilaterate(meas, MAP)
    assert isinstance(fix, NoFix) and fix.code == "inconsistent" and fix.landmarks == ("L0", "L1", "L2", "L3")
    assert_outcome(fix.raim, full.chi2, 2, 1e-3, True, None, True)
    assert "too few to exclude" in fix.reason and f"{full.chi2:.1f}" in fix.reason
    three = raim_trilaterate(exact(RING[:3], {1: 6.0}), MAP, alpha=1e-3)
    assert "too few to exclude" in three.reason and three.landmarks == ("L0", "L1", "L2")
    assert three.raim.dof == 1 and three.raim.threshold == pytest.approx(stats.chi2.ppf(1 - 1e-3, 1))


def test_min_landmarks_reaches_trilateration():
    fix = raim_trilaterate(exact(RING[:4]), MAP, min_landmarks=5)
    assert isinstance(fix, NoFix) and fix.code == "too_few" and fix.raim is None


def test_two_faults_that_no_single_exclusion_explains_are_flagged():
    meas = exact(RING[:5], {1: 6.0, 3: -5.0})
    fix = raim_trilaterate(meas, MAP, alpha=1e-3)
    full = trilaterate(meas, MAP)
    assert isinstance(fix, NoFix) and fix.code == "inconsistent" and fix.landmarks == ("L0", "L1", "L2", "L3", "L4")
    assert_outcome(fix.raim, full.chi2, 3, 1e-3, True, None, True)
    assert "no single landmark explains it" in fix.reason


def test_the_best_subset_is_tested_with_its_own_degrees_of_freedom():
    # A 6 m fault and a smaller one: without the large one the other four have a chi2 above chi2.ppf(0.999, 2)
    # (their own 2 dof) but below chi2.ppf(0.999, 6); the subset must fail its test.
    lo, hi = stats.chi2.ppf(1 - 1e-3, 2), stats.chi2.ppf(1 - 1e-3, 6)
    meas = exact(RING[:5], {1: 6.0, 3: 2.0})
    sub = trilaterate(meas[:1] + meas[2:], MAP)
    assert lo < sub.chi2 < hi
    fix = raim_trilaterate(meas, MAP, alpha=1e-3)
    assert isinstance(fix, NoFix) and fix.raim.flagged


def test_bounds_and_hint_reach_every_trilateration():
    # The map ends 0.1 m short of the true x: every fix, the full set's and the subset's, stays inside it.
    bounds = (0.0, 0.0, TRUE[0] - 0.1, 300.0)
    ok = raim_trilaterate(exact(RING[:5]), bounds, alpha=1e-3)
    assert isinstance(ok, Fix) and ok.x <= bounds[2]
    excl = raim_trilaterate(exact(RING[:5], {2: 6.0}), bounds, alpha=1e-3)
    assert isinstance(excl, Fix) and excl.raim.excluded == "L2" and excl.x <= bounds[2]
    # Three nearly collinear landmarks (spread ratio 0.017): ambiguous by reflection without a hint, fixed with
    # one; a fourth, off the line, carries the fault, so the fix after exclusion is the three's (hint needed).
    line = [(100.0, 100.0), (150.0, 101.5), (200.0, 100.0)]
    assert raim_trilaterate(exact(line), MAP).code == "collinear"
    hinted = raim_trilaterate(exact(line), MAP, hint=(150.0, 135.0))
    assert isinstance(hinted, Fix) and math.dist(hinted.position, TRUE) < 1e-6
    four = raim_trilaterate(exact([*line, (150.0, 190.0)], {3: 6.0}), MAP, alpha=1e-3, hint=(150.0, 135.0))
    assert isinstance(four, Fix) and four.raim.excluded == "L3" and math.dist(four.position, TRUE) < 1e-6


def test_the_residual_gate_applies_to_the_final_fix_at_its_limit():
    meas = exact(RING[:5], {1: 0.5, 3: -0.4})
    rms = trilaterate(meas, MAP).residual_rms_m
    assert isinstance(raim_trilaterate(meas, MAP, alpha=1e-3, max_residual_m=rms), Fix)  # at the limit: kept
    refused = raim_trilaterate(meas, MAP, alpha=1e-3, max_residual_m=rms * 0.99)
    assert isinstance(refused, NoFix) and refused.code == "inconsistent"
    assert refused.landmarks == ("L0", "L1", "L2", "L3", "L4") and refused.raim is not None
    assert not refused.raim.detected and f"{rms:.3g} m rms" in refused.reason
    # After an exclusion the gate sees the fix of the other four.
    bad = exact(RING[:5], {2: 6.0, 0: 0.6})
    kept = raim_trilaterate(bad, MAP, alpha=1e-3)
    assert kept.raim.excluded == "L2"
    gated = raim_trilaterate(bad, MAP, alpha=1e-3, max_residual_m=kept.residual_rms_m * 0.99)
    assert isinstance(gated, NoFix) and gated.raim.excluded == "L2" and gated.landmarks == kept.landmarks


def _resection_measurements(n: int, corrupt: dict[int, float] | None = None) -> list[RangeBearingMeasurement]:
    pose = (float(TRUE[0]), float(TRUE[1]), 0.2)
    out = []
    for i, (lx, ly) in enumerate(RING[:n]):
        r = math.hypot(lx - pose[0], ly - pose[1]) + (corrupt or {}).get(i, 0.0)
        b = math.atan2(ly - pose[1], lx - pose[0]) - pose[2]
        out.append(RangeBearingMeasurement(RangeMeasurement(f"L{i}", (lx, ly), r, SIGMA), b))
    return out


def test_resection_outcome_reads_resections_own_test():
    start = (float(TRUE[0]) + 1.0, float(TRUE[1]) - 1.0, 0.25)
    assert resection_outcome(trilaterate(exact(RING[:4]), MAP), 1e-3).raim is None  # a plain fix has no dof
    fix = resect(_resection_measurements(4), start, MAP, alpha=1e-3)
    assert resection_outcome(fix, None) is fix  # no test asked for
    out = resection_outcome(fix, 1e-3)
    assert isinstance(out, ResectionFix) and out == fix  # the same fix, the outcome added
    assert_outcome(out.raim, fix.chi2, 5, 1e-3, False)
    # Two landmarks: 4 measurements for 3 unknowns, one degree of freedom, still a test.
    two = resect(_resection_measurements(2), start, MAP, min_landmarks=2, alpha=1e-3)
    assert two.dof == 1
    assert_outcome(resection_outcome(two, 0.01).raim, two.chi2, 1, 0.01, False)
    excl = resect(_resection_measurements(5, {3: 8.0}), start, MAP, alpha=1e-3)
    assert excl.excluded == "L3"
    assert_outcome(resection_outcome(excl, 1e-3).raim, excl.chi2, excl.dof, 1e-3, True, "L3")


def test_resection_outcome_of_a_refused_pose():
    start = (float(TRUE[0]), float(TRUE[1]), 0.2)
    bad = resect(_resection_measurements(3, {1: 8.0}), start, MAP, alpha=1e-3)
    assert isinstance(bad, NoFix) and bad.code == "inconsistent"
    out = resection_outcome(bad, 1e-3)
    assert (out.reason, out.landmarks, out.code) == (bad.reason, bad.landmarks, bad.code)
    r = out.raim
    assert math.isnan(r.chi2) and r.dof == 0 and math.isnan(r.threshold)
    assert (r.detected, r.excluded, r.flagged) == (True, None, True)
    few = resect(_resection_measurements(1), start, MAP, alpha=1e-3)
    assert few.code == "too_few" and resection_outcome(few, 1e-3) is few
