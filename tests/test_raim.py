"""RAIM-style fault detection and exclusion on LanBLoc's fix (secnav.perception.raim), alone and in the identifier."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from secnav.perception.detector import Detection
from secnav.perception.identification import LanBLocConfig, LandmarkIdentifier, LandmarkRef
from secnav.perception.raim import chi2_threshold, is_consistent, raim_trilaterate
from secnav.perception.stereo import RangeBearing
from secnav.perception.trilateration import Fix, NoFix, RangeMeasurement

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
