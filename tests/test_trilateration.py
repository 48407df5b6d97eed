"""Trilateration (secnav.perception.trilateration): exactness, noise consistency, bounds, degeneracy, faults."""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.optimize import minimize

from secnav.perception import trilateration
from secnav.perception.trilateration import (
    Fix,
    NoFix,
    RangeMeasurement,
    stereo_range_sigma,
    trilaterate,
    weighted_range_cost,
)

MAP = (0.0, 0.0, 200.0, 200.0)
coord = st.floats(0.0, 200.0, allow_nan=False)
seeds = st.integers(0, 2**32 - 1)


def spread_landmarks(rng: np.random.Generator, n: int, rover: np.ndarray, box=MAP) -> np.ndarray:
    """n landmarks inside box, well spread (no near-collinear sets, none close together or to the rover)."""
    xmin, ymin, xmax, ymax = box
    while True:
        pts = rng.uniform((xmin, ymin), (xmax, ymax), size=(n, 2))
        rel = pts - pts.mean(axis=0)
        sv = np.linalg.svd(rel, compute_uv=False)
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1)[np.triu_indices(n, 1)]
        if sv[-1] / sv[0] >= 0.25 and gaps.min() >= 10.0 and np.linalg.norm(pts - rover, axis=1).min() >= 2.0:
            return pts


def measure(rover, landmarks, sigmas, rng=None, ids=None) -> list[RangeMeasurement]:
    """Ranges from rover to landmarks, exact or (with rng) with Gaussian noise of the given sigmas."""
    rover, landmarks = np.asarray(rover, float), np.asarray(landmarks, float)
    sigmas = np.broadcast_to(np.asarray(sigmas, float), (len(landmarks),))
    ranges = np.linalg.norm(landmarks - rover, axis=1)
    if rng is not None:
        ranges = np.abs(ranges + rng.normal(0.0, sigmas))
    ids = ids or [f"L{i + 1}" for i in range(len(landmarks))]
    return [
        RangeMeasurement(i, (float(p[0]), float(p[1])), float(r), float(s))
        for i, p, r, s in zip(ids, landmarks, ranges, sigmas, strict=True)
    ]


def cost_at(point, measurements) -> float:
    """The weighted cost, computed here independently of the module."""
    return sum(((math.dist(point, m.position) - m.range_m) / m.sigma_m) ** 2 for m in measurements)


# --- exactness --------------------------------------------------------------------------------------------


@settings(deadline=None, max_examples=60)
@given(x=coord, y=coord, n=st.integers(3, 8), seed=seeds)
def test_exact_ranges_recover_the_position(x, y, n, seed):
    rng = np.random.default_rng(seed)
    rover = np.array([x, y])
    landmarks = spread_landmarks(rng, n, rover)
    sigmas = rng.uniform(0.05, 2.0, n)
    fix = trilaterate(measure(rover, landmarks, sigmas), MAP)
    assert isinstance(fix, Fix), fix
    assert math.dist(fix.position, rover) < 1e-6
    assert math.dist(fix.initial, rover) < 1e-6  # the linear solution is exact too
    assert fix.residual_rms_m < 1e-6
    assert fix.method == "lbfgsb"
    assert fix.landmarks == tuple(f"L{i + 1}" for i in range(n))


def test_exact_ranges_with_large_map_coordinates():
    """UTM-sized coordinates: the centred linear system keeps full precision."""
    offset = np.array([512_345.0, 4_312_678.0])
    rover = offset + np.array([37.0, 81.0])
    landmarks = offset + np.array([[0.0, 0.0], [150.0, 20.0], [60.0, 170.0], [190.0, 190.0]])
    box = (*(offset - 10), *(offset + 210))
    fix = trilaterate(measure(rover, landmarks, 0.3), box)
    assert isinstance(fix, Fix)
    assert math.dist(fix.position, rover) < 1e-6


# --- noise: the reported covariance is the real one -------------------------------------------------------

GEOMETRIES = {
    "three": ([30.0, 40.0], [[10.0, 10.0], [70.0, 25.0], [35.0, 90.0]]),
    "six": ([100.0, 90.0], [[60.0, 60.0], [150.0, 70.0], [130.0, 140.0], [70.0, 150.0], [40.0, 110.0], [110.0, 40.0]]),
}


@pytest.mark.parametrize("name", sorted(GEOMETRIES))
def test_noisy_fixes_match_their_covariance(name):
    rover, landmarks = (np.array(v) for v in GEOMETRIES[name])
    distances = np.linalg.norm(landmarks - rover, axis=1)
    sigmas = np.array([stereo_range_sigma(d, focal_px=800.0, baseline_m=0.5) for d in distances])
    rng = np.random.default_rng(20240611)
    big_map = (-1000.0, -1000.0, 1000.0, 1000.0)  # bounds inactive: the unconstrained statistics apply
    trials = 2000
    errors = np.empty((trials, 2))
    maha = np.empty(trials)
    covs = np.empty((trials, 2, 2))
    for t in range(trials):
        fix = trilaterate(measure(rover, landmarks, sigmas, rng), big_map)
        assert isinstance(fix, Fix), fix
        errors[t] = np.subtract(fix.position, rover)
        covs[t] = fix.covariance
        maha[t] = errors[t] @ np.linalg.solve(fix.covariance, errors[t])
    # Each error is within the 99.9 % ellipse of its own reported covariance in >= 99 % of the trials.
    assert np.mean(maha < stats.chi2.ppf(0.999, 2)) >= 0.99
    # The empirical covariance matches the reported one within 15 %: whitened by the reported covariance,
    # its eigenvalues are within [0.85, 1.15] (scale-free, so it checks both size and orientation).
    reported = covs.mean(axis=0)
    whiten = np.linalg.inv(np.linalg.cholesky(reported))
    eig = np.linalg.eigvalsh(whiten @ np.cov(errors.T) @ whiten.T)
    assert eig.min() > 0.85 and eig.max() < 1.15, eig
    # No significant bias (mean error well inside its own standard error times 4).
    mean = errors.mean(axis=0)
    assert mean @ np.linalg.solve(reported / trials, mean) < 16.0


@settings(deadline=None, max_examples=40)
@given(x=coord, y=coord, n=st.integers(3, 8), seed=seeds, sigma=st.floats(0.1, 5.0))
def test_refinement_never_increases_the_cost(x, y, n, seed, sigma):
    rng = np.random.default_rng(seed)
    rover = np.array([x, y])
    landmarks = spread_landmarks(rng, n, rover)
    ms = measure(rover, landmarks, sigma * rng.uniform(0.5, 2.0, n), rng)
    fix = trilaterate(ms, MAP)
    assert isinstance(fix, Fix), fix
    start = np.clip(fix.initial, MAP[:2], MAP[2:])
    assert cost_at(fix.position, ms) <= cost_at(start, ms) * (1 + 1e-12) + 1e-12
    assert fix.chi2 == pytest.approx(cost_at(fix.position, ms), rel=1e-9, abs=1e-12)


@settings(deadline=None, max_examples=40)
@given(
    point=st.tuples(st.floats(-50, 250), st.floats(-50, 250)),
    n=st.integers(3, 8),
    seed=seeds,
    sigma=st.floats(0.01, 10),
)
def test_gradient_matches_finite_differences(point, n, seed, sigma):
    rng = np.random.default_rng(seed)
    p = np.array(point)
    landmarks = rng.uniform(0, 200, (n, 2))
    if np.linalg.norm(landmarks - p, axis=1).min() < 1.0:
        landmarks += 5.0  # keep away from the cone tips, where the cost is not differentiable
    ranges = rng.uniform(1, 200, n)
    sigmas = sigma * rng.uniform(0.5, 2.0, n)
    _, grad = weighted_range_cost(p, landmarks, ranges, sigmas)
    h = 1e-5 * max(1.0, float(np.abs(p).max()))
    numeric = np.array(
        [
            (
                weighted_range_cost(p + h * e, landmarks, ranges, sigmas)[0]
                - weighted_range_cost(p - h * e, landmarks, ranges, sigmas)[0]
            )
            / (2 * h)
            for e in np.eye(2)
        ]
    )
    assert np.allclose(grad, numeric, rtol=1e-5, atol=1e-6 * (1 + np.abs(grad).max()))


def test_gradient_at_a_landmark_is_finite():
    landmarks = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    cost, grad = weighted_range_cost(np.array([0.0, 0.0]), landmarks, np.array([1.0, 10.0, 10.0]), np.ones(3))
    assert np.isfinite(cost) and np.all(np.isfinite(grad))


# --- bounds -------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rover", [(0.0, 73.0), (200.0, 120.0), (45.0, 0.0), (200.0, 200.0), (0.0, 0.0)])
def test_fix_on_the_map_edge_stays_inside(rover):
    rng = np.random.default_rng(7)
    landmarks = np.array([[30.0, 40.0], [170.0, 30.0], [160.0, 170.0], [40.0, 160.0], [100.0, 100.0]])
    xmin, ymin, xmax, ymax = MAP
    outside_start = 0
    for _ in range(100):
        fix = trilaterate(measure(rover, landmarks, 1.0, rng), MAP)
        assert isinstance(fix, Fix), fix
        assert xmin <= fix.x <= xmax and ymin <= fix.y <= ymax
        outside_start += not (xmin <= fix.initial[0] <= xmax and ymin <= fix.initial[1] <= ymax)
    assert outside_start > 0  # the clipped-start path was exercised


def test_unbounded():
    landmarks = np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 50.0]])
    fix = trilaterate(measure((-30.0, -20.0), landmarks, 0.5), None)
    assert isinstance(fix, Fix)
    assert math.dist(fix.position, (-30.0, -20.0)) < 1e-6


# --- degenerate input ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "landmarks",
    [
        [[0.0, 0.0], [50.0, 0.0], [100.0, 0.0]],
        [[10.0, 10.0], [40.0, 40.0], [90.0, 90.0], [150.0, 150.0], [200.0, 200.0]],
        [[0.0, 0.0], [50.0, 1.0], [100.0, 0.0]],  # 1 m off a 100 m line: nearly collinear
        [[20.0, 20.0], [20.0, 20.0], [20.0, 20.0]],  # all at one point
    ],
    ids=["exact", "diagonal", "nearly", "coincident"],
)
def test_collinear_landmarks_give_no_fix(landmarks):
    result = trilaterate(measure((60.0, 70.0), landmarks, 0.5), MAP)
    assert isinstance(result, NoFix)
    assert result.code == "collinear"
    assert "collinear" in result.reason
    assert result.landmarks == tuple(f"L{i + 1}" for i in range(len(landmarks)))


def test_collinearity_tolerance_is_respected():
    landmarks = [[0.0, 0.0], [50.0, 1.0], [100.0, 0.0]]  # spread ratio ~0.012
    ms = measure((60.0, 70.0), landmarks, 0.01)
    assert isinstance(trilaterate(ms, MAP), NoFix)
    fix = trilaterate(ms, MAP, collinearity_tol=0.001)
    assert isinstance(fix, Fix)
    assert math.dist(fix.position, (60.0, 70.0)) < 1e-6


def test_a_landmark_without_weight_is_ill_conditioned():
    """Well spread, but one σ so large that only two landmarks count: ambiguous by reflection again."""
    landmarks = [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0]]
    ms = measure((60.0, 30.0), landmarks, [0.1, 0.1, 1e9])
    result = trilaterate(ms, MAP)
    assert isinstance(result, NoFix)
    assert result.code == "ill_conditioned"
    # (docs/mutation.md) The reason says why, with the number that decided it.
    assert re.fullmatch(
        r"ill-conditioned landmark geometry \(weighted condition number [0-9.e+]+\): the ranges do not fix a point",
        result.reason,
    )
    assert result.landmarks == tuple(m.landmark_id for m in ms)


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_landmarks(n):
    landmarks = [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0]][:n]
    result = trilaterate(measure((60.0, 30.0), np.reshape(landmarks, (n, 2)), 0.5), MAP)
    assert isinstance(result, NoFix)
    assert result.code == "too_few"
    listed = f" ({', '.join(f'L{i + 1}' for i in range(n))})" if n else ""
    assert result.reason == f"need at least 3 landmarks, got {n}{listed}"


def test_min_landmarks():
    ms = measure((60.0, 30.0), [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0]], 0.5)
    result = trilaterate(ms, MAP, min_landmarks=4)
    assert isinstance(result, NoFix) and result.reason == "need at least 4 landmarks, got 3 (L1, L2, L3)"
    with pytest.raises(ValueError, match="min_landmarks"):
        trilaterate(ms, MAP, min_landmarks=2)


def test_duplicate_ids_are_used_once_keeping_the_smallest_sigma():
    rover = (60.0, 30.0)
    landmarks = [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0], [10.0, 80.0]]
    ms = measure(rover, landmarks, [0.5, 0.5, 0.5, 0.5], np.random.default_rng(3))
    worse = dataclasses.replace(ms[1], range_m=ms[1].range_m + 7.0, sigma_m=2.0)
    better = dataclasses.replace(ms[2], range_m=ms[2].range_m - 0.2, sigma_m=0.2)
    with_dups = trilaterate([ms[0], worse, ms[1], ms[2], better, ms[3]], MAP)
    assert with_dups == trilaterate([ms[0], ms[1], better, ms[3]], MAP)
    assert with_dups.landmarks == ("L1", "L2", "L3", "L4")
    # Two measurements of the same landmark are still one landmark.
    result = trilaterate([ms[0], ms[1], dataclasses.replace(ms[1], range_m=3.0)], MAP)
    assert isinstance(result, NoFix) and result.reason == "need at least 3 landmarks, got 2 (L1, L2)"


def test_same_id_at_two_positions_is_an_error():
    ms = measure((60.0, 30.0), [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0]], 0.5)
    with pytest.raises(ValueError, match="L2 given at two positions"):
        trilaterate([*ms, dataclasses.replace(ms[1], position=(101.0, 0.0))], MAP)


# --- faults ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("spoofed", range(6))
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_spoofed_range_is_flagged(spoofed, sign):
    rover = np.array([100.0, 90.0])
    landmarks = np.array(GEOMETRIES["six"][1])
    rng = np.random.default_rng(100 + spoofed)
    honest = measure(rover, landmarks, 0.3, rng)
    fix = trilaterate(honest, MAP, max_residual_m=2.0)
    assert isinstance(fix, Fix), fix
    spoof = list(honest)
    spoof[spoofed] = dataclasses.replace(spoof[spoofed], range_m=spoof[spoofed].range_m + sign * 20.0)
    result = trilaterate(spoof, MAP, max_residual_m=2.0)
    assert isinstance(result, NoFix), result
    assert result.code == "inconsistent"
    assert result.reason.startswith("inconsistent ranges: residual ")
    # Without the guard the same ranges give a (wrong) fix with a large residual.
    unguarded = trilaterate(spoof, MAP)
    assert isinstance(unguarded, Fix) and unguarded.residual_rms_m > 2.0


# --- determinism, types, validation -------------------------------------------------------------------------


def test_same_input_same_output():
    rover = np.array([100.0, 90.0])
    ms = measure(rover, GEOMETRIES["six"][1], 0.8, np.random.default_rng(5))
    first, second = trilaterate(ms, MAP), trilaterate(list(ms), MAP)
    assert isinstance(first, Fix)
    assert first == second and hash(first) == hash(second)
    assert np.array_equal(first.covariance, second.covariance)
    # Order-independent (the linear system uses the weighted-mean equation, not the first one).
    shuffled = trilaterate(ms[::-1], MAP)
    assert math.dist(shuffled.position, first.position) < 1e-9
    assert shuffled.landmarks == first.landmarks[::-1]


def test_fix_is_immutable_and_covariance_is_sane():
    ms = measure((60.0, 30.0), [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0], [10.0, 80.0]], 0.5, np.random.default_rng(1))
    fix = trilaterate(ms, MAP)
    assert isinstance(fix, Fix)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fix.x = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        fix.covariance[0, 0] = 0.0
    assert np.allclose(fix.covariance, fix.covariance.T)
    assert np.all(np.linalg.eigvalsh(fix.covariance) > 0)
    # Four well-spread landmarks at σ = 0.5 m: the position is known to a few tenths of a metre.
    assert 0.1 < math.sqrt(np.trace(fix.covariance)) < 1.0


def test_stereo_range_sigma():
    assert stereo_range_sigma(20.0, focal_px=800.0, baseline_m=0.5) == pytest.approx(400 * 0.25 / 400)
    assert stereo_range_sigma(40.0, 800.0, 0.5) == pytest.approx(4 * stereo_range_sigma(20.0, 800.0, 0.5))
    assert stereo_range_sigma(20.0, 800.0, 0.5, disparity_sigma_px=1.0) == pytest.approx(1.0)
    for bad in ({"focal_px": 0.0}, {"baseline_m": -1.0}, {"disparity_sigma_px": math.nan}, {"range_m": -1.0}):
        kwargs = {"range_m": 10.0, "focal_px": 800.0, "baseline_m": 0.5} | bad
        with pytest.raises(ValueError):
            stereo_range_sigma(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sigma_m": 0.0},
        {"sigma_m": -1.0},
        {"sigma_m": math.inf},
        {"range_m": -0.1},
        {"range_m": math.nan},
        {"position": (1.0, math.nan)},
    ],
)
def test_invalid_measurements(kwargs):
    with pytest.raises(ValueError):
        RangeMeasurement(**({"landmark_id": "L1", "position": (0.0, 0.0), "range_m": 5.0, "sigma_m": 0.5} | kwargs))


def test_measurement_normalises_array_positions():
    m = RangeMeasurement("L1", np.array([1.0, 2.0]), np.float64(5.0), 0.5)
    assert m.position == (1.0, 2.0) and type(m.position[0]) is float
    assert m == RangeMeasurement("L1", (1.0, 2.0), 5.0, 0.5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bounds": (0.0, 0.0, 0.0, 10.0)},
        {"bounds": (0.0, 10.0, 10.0, 5.0)},
        {"collinearity_tol": 1.0},
        {"max_residual_m": 0.0},
    ],
)
def test_invalid_arguments(kwargs):
    ms = measure((60.0, 30.0), [[0.0, 0.0], [100.0, 0.0], [50.0, 90.0]], 0.5)
    with pytest.raises(ValueError):
        trilaterate(ms, **({"bounds": MAP} | kwargs))


def test_a_hint_resolves_the_mirror_of_a_near_collinear_layout():
    # Landmarks almost on the x axis (spread ratio ~0.02); the rover 20 m to one side.
    landmarks = {"a": (0.0, 0.0), "b": (30.0, 0.6), "c": (60.0, 0.0)}
    truth = np.array([25.0, -20.0])
    ms = [
        RangeMeasurement(k, p, float(np.hypot(*(truth - np.array(p)))) + e, 0.3)
        for (k, p), e in zip(landmarks.items(), (0.2, -0.25, 0.15), strict=True)
    ]
    assert isinstance(trilaterate(ms, (-100, -100, 100, 100)), NoFix)
    for hint, side in (((24.0, -18.0), -1), ((24.0, 18.0), 1)):
        fix = trilaterate(ms, (-100, -100, 100, 100), hint=hint)
        assert isinstance(fix, Fix)
        assert np.sign(fix.y) == side  # the minimum on the hint's side of the landmarks' line
    fix = trilaterate(ms, (-100, -100, 100, 100), hint=(24.0, -18.0))
    assert np.hypot(fix.x - truth[0], fix.y - truth[1]) < 1.5


@settings(max_examples=60, deadline=None)
@given(
    st.integers(3, 8),
    st.integers(0, 2**32 - 1),
    st.floats(0.01, 3.0),
    st.sampled_from(["inside", "near_edge", "outside_start"]),
)
def test_direct_lbfgsb_driver_matches_scipy_minimize_bit_for_bit(n, seed, sigma, where):
    # The refinement drives SciPy's L-BFGS-B core itself (minimize's wrappers cost ~10x the optimiser); it must
    # return exactly what minimize returns, on well-posed, boundary-hugging and clipped-start problems alike.
    if trilateration._setulb is None:
        pytest.skip("this SciPy has no setulb with the >= 1.15 signature; minimize is used")
    rng = np.random.default_rng(seed)
    lm = rng.uniform(-50, 50, (n, 2))
    truth = {"inside": rng.uniform(-20, 20, 2), "near_edge": np.array([39.9, -5.0]), "outside_start": [60.0, 0.0]}
    p = np.asarray(truth[where], dtype=float)
    ranges = np.hypot(*(p - lm).T) + rng.normal(0, sigma, n)
    sigmas = np.full(n, sigma) * rng.uniform(0.5, 2.0, n)
    lo, hi = np.array([-40.0, -40.0]) / sigma, np.array([40.0, 40.0]) / sigma
    z0 = rng.uniform(-60, 60, 2) / sigma
    args = (lm / sigma, ranges / sigma, sigmas / sigma)
    ref = minimize(
        weighted_range_cost,
        np.clip(z0, lo, hi),
        args=args,
        jac=True,
        method="L-BFGS-B",
        bounds=[(lo[0], hi[0]), (lo[1], hi[1])],
        options={"ftol": trilateration._FTOL, "gtol": trilateration._GTOL, "maxiter": trilateration._MAXITER},
    )
    x, fun, nit = trilateration._lbfgsb_in_box(weighted_range_cost, np.clip(z0, lo, hi), args, lo, hi)
    assert x.tobytes() == ref.x.tobytes()
    assert fun == ref.fun
    assert nit == ref.nit


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md, third round)


def test_stereo_range_sigma_bounds_and_messages():
    assert stereo_range_sigma(0.0, 700.0, 0.12) == 0.0  # a range of 0 is a range
    assert stereo_range_sigma(0.5, 700.0, 0.12, 0.25) == pytest.approx(0.25 * 0.25 / (700.0 * 0.12))
    with pytest.raises(ValueError, match=r"^range_m must be finite and >= 0, got -1.0$"):
        stereo_range_sigma(-1.0, 700.0, 0.12)
    for name in ("focal_px", "baseline_m", "disparity_sigma_px"):
        args = {"focal_px": 700.0, "baseline_m": 0.12, "disparity_sigma_px": 0.25} | {name: 0.0}
        with pytest.raises(ValueError, match=rf"^{name} must be finite and > 0, got 0.0$"):
            stereo_range_sigma(10.0, **args)


RING = [(150 + 45 * math.cos(a), 140 + 45 * math.sin(a)) for a in (0.3, 1.4, 2.9, 4.3, 5.3)]


def _exact(truth, landmarks=RING, sigma=0.3):
    return [RangeMeasurement(f"L{i}", p, math.dist(p, truth), sigma) for i, p in enumerate(landmarks)]


def test_exact_ranges_need_no_refinement():
    # The linear solution of exact ranges is the answer: L-BFGS-B starts there and takes no step.
    fix = trilaterate(_exact((150.0, 140.0)), None)
    assert fix.iterations == 0 and isinstance(fix.iterations, int)


@pytest.mark.parametrize("bounds", [(0.0, 0.0, 148.0, 300.0), (0.0, 0.0, 300.0, 137.0)])
def test_a_binding_bound_gives_the_constrained_optimum(bounds):
    # The rover at (150, 140), the map ending short of it: the fix is the least-squares point on the map's edge
    # (found here by a 1-D search along that edge), not the free optimum pushed onto it.
    from scipy.optimize import minimize_scalar

    meas = _exact((150.0, 140.0))
    pos = np.array([m.position for m in meas])
    r = np.array([m.range_m for m in meas])

    def cost(x, y):
        return float(np.sum((np.hypot(pos[:, 0] - x, pos[:, 1] - y) - r) ** 2))

    fix = trilaterate(meas, bounds)
    if bounds[2] < 150.0:
        best = minimize_scalar(
            lambda y: cost(bounds[2], y), bounds=(100.0, 180.0), method="bounded", options={"xatol": 1e-9}
        )
        assert fix.x == pytest.approx(bounds[2]) and fix.y == pytest.approx(best.x, abs=1e-4)
    else:
        best = minimize_scalar(
            lambda x: cost(x, bounds[3]), bounds=(100.0, 200.0), method="bounded", options={"xatol": 1e-9}
        )
        assert fix.y == pytest.approx(bounds[3]) and fix.x == pytest.approx(best.x, abs=1e-4)
    assert abs(best.x - (140.0 if bounds[2] < 150.0 else 150.0)) > 0.05  # the free optimum's other coordinate differs


def test_refusals_name_their_landmarks_and_code():
    meas = _exact((150.0, 140.0))
    meas[1] = RangeMeasurement("L1", meas[1].position, meas[1].range_m + 3.0, 0.3)
    rms = trilaterate(meas, MAP).residual_rms_m
    assert isinstance(trilaterate(meas, MAP, max_residual_m=rms), Fix)  # at the limit: kept
    refused = trilaterate(meas, MAP, max_residual_m=rms * 0.99)
    assert refused.landmarks == ("L0", "L1", "L2", "L3", "L4") and refused.code == "inconsistent"


def test_exact_ranges_give_the_exact_linear_solution():
    fix = trilaterate(_exact((150.0, 140.0)), None)
    assert fix.initial == pytest.approx((150.0, 140.0), abs=1e-9)


def _info_inverse(points, at, sigmas):
    """(J^T W J)^-1 with J's rows the unit vectors from the landmarks to ``at``, a landmark at ``at`` left out."""
    rows = [
        (np.subtract(at, p) / math.dist(at, p), s) for p, s in zip(points, sigmas, strict=True) if math.dist(at, p) > 0
    ]
    info = sum(np.outer(u, u) / (s * s) for u, s in rows)
    return np.linalg.inv(info)


def test_a_fix_on_a_landmark_has_the_covariance_of_the_others():
    # The rover exactly at L0 (range 0) with L1 half a metre away: L0 gives no direction, L1 a full one.
    lms = [(150.0, 140.0), (150.5, 140.0), (150.0, 185.0), (110.0, 120.0), (190.0, 110.0)]
    meas = _exact((150.0, 140.0), lms)
    fix = trilaterate(meas, None, hint=(150.2, 140.1))
    assert fix.position == pytest.approx((150.0, 140.0), abs=1e-6)
    np.testing.assert_allclose(fix.covariance, _info_inverse(lms, fix.position, [0.3] * 5), rtol=1e-5)


def test_the_singularity_test_does_not_depend_on_orientation_or_scale():
    # Two landmarks seen at directions delta apart: nearly parallel rows. Refused or not, the same whether the
    # layout is turned or every sigma scaled.
    from secnav.perception.trilateration import _covariance

    def refused(delta, turn, sigma):
        a = np.array([turn, turn + delta])
        diff = np.stack([np.cos(a), np.sin(a)], axis=1) * 20.0
        return _covariance(diff, np.full(2, 20.0), np.full(2, sigma)) is None

    deltas = np.logspace(-9, -1, 25)
    decisions = [refused(d, 0.0, 0.3) for d in deltas]
    assert decisions[0] and not decisions[-1]
    for turn, sigma in ((0.7, 0.3), (2.0, 0.3), (0.0, 1e-3), (0.0, 1e3), (1.1, 20.0)):
        assert [refused(d, turn, sigma) for d in deltas] == decisions


# ---------------------------------------------------------------------------------------------------------------
# mutation-found gaps (docs/mutation.md, fourth round)


def _noisy_cases(seed, n_cases, box=(0.0, 0.0, 100.0, 100.0)):
    """Noisy ranges from 5 random landmarks of the box to rovers in and a little outside it (bounds that bind)."""
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n_cases):
        lms = rng.uniform(box[:2], box[2:], (5, 2))
        truth = rng.uniform(np.subtract(box[:2], 10.0), np.add(box[2:], 10.0))
        s = rng.uniform(0.1, 2.0)
        cases.append(
            [
                RangeMeasurement(
                    f"L{i}", tuple(p), abs(math.dist(truth, p) + rng.normal(0, s)), s * rng.uniform(0.5, 2)
                )
                for i, p in enumerate(lms)
            ]
        )
    return cases


def test_the_minimize_fallback_gives_the_same_fixes(monkeypatch):
    # Without SciPy >= 1.15's setulb the refinement runs minimize itself, with the same bounds and tolerances: the
    # module docstring promises the same bits, bounds binding or not.
    if trilateration._setulb is None:
        pytest.skip("this SciPy has no setulb with the >= 1.15 signature; minimize is used anyway")
    box = (0.0, 0.0, 100.0, 100.0)
    cases = _noisy_cases(3, 40, box)
    direct = [trilaterate(ms, box) for ms in cases]
    monkeypatch.setattr(trilateration, "_setulb", None)
    fallback = [trilaterate(ms, box) for ms in cases]
    assert all(isinstance(f, Fix) for f in direct)
    assert fallback == direct
    assert any(f.x in (0.0, 100.0) or f.y in (0.0, 100.0) for f in direct)  # some fixes on a bound


def test_fixes_on_a_binding_bound_are_inside_it_exactly():
    # Awkward bounds: L-BFGS-B's point on a bound, scaled back and moved by the centre, can land a rounding error
    # outside; the fix itself never does.
    rng = np.random.default_rng(1)
    on_bound = 0
    for _ in range(300):
        box = (*(rng.uniform(-0.5, 0.5, 2) + 10.123), *(rng.uniform(-0.5, 0.5, 2) + 90.77))
        lms = rng.uniform(0, 100, (4, 2))
        truth = rng.uniform(-20, 120, 2)
        s = rng.uniform(0.05, 0.7)
        ms = [
            RangeMeasurement(f"L{i}", tuple(p), abs(math.dist(truth, p) + rng.normal(0, s)), s)
            for i, p in enumerate(lms)
        ]
        fix = trilaterate(ms, box, collinearity_tol=0.0)
        if isinstance(fix, Fix):
            assert box[0] <= fix.x <= box[2] and box[1] <= fix.y <= box[3], (box, fix.position)
            on_bound += fix.x in (box[0], box[2]) or fix.y in (box[1], box[3])
    assert on_bound > 30


def test_the_lbfgsb_driver_stops_at_the_iteration_limit_as_minimize_does():
    # A curved valley far steeper than Rosenbrock's takes L-BFGS-B more than _MAXITER iterations: the driver must
    # stop where minimize stops, at the same point.
    def valley(z):
        x, y = z
        return (1 - x) ** 2 + 1e4 * (y - x * x) ** 2, np.array(
            [-2 * (1 - x) - 4e4 * x * (y - x * x), 2e4 * (y - x * x)]
        )

    lo, hi = np.array([-5.0, -5.0]), np.array([5.0, 10.0])
    x0 = np.array([-1.9, 2.0])
    opts = {"ftol": trilateration._FTOL, "gtol": trilateration._GTOL, "maxiter": trilateration._MAXITER}
    ref = minimize(valley, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)), options=opts)
    assert ref.nit == trilateration._MAXITER and ref.status == 1  # the limit is what stopped it
    x, fun, nit = trilateration._lbfgsb_in_box(valley, x0, (), lo, hi)
    assert (x.tobytes(), fun, nit) == (ref.x.tobytes(), ref.fun, ref.nit)


def test_the_collinearity_test_is_scale_free():
    # The spread ratio compares singular values, so a layout 100 times smaller gets the same decision and ratio.
    triangle = [(0.0, 0.0), (50.0, 0.0), (25.0, 43.0)]
    line = [(0.0, 0.0), (50.0, 0.5), (100.0, 0.0)]
    for scale in (1.0, 0.01):
        fix = trilaterate(_exact((30.0 * scale, 200.0 * scale), [(x * scale, y * scale) for x, y in triangle]), None)
        assert isinstance(fix, Fix) and math.dist(fix.position, (30.0 * scale, 200.0 * scale)) < 1e-6 * (1 + scale)
        refused = trilaterate(_exact((60.0 * scale, 70.0 * scale), [(x * scale, y * scale) for x, y in line]), None)
        assert refused.code == "collinear"
        # Centred, the line's points are (-50, -1/6), (0, 1/3), (50, -1/6): singular values sqrt(5000) and sqrt(1/6).
        ratio = math.sqrt((1 / 6) / 5000)
        assert refused.reason.startswith(f"landmarks are collinear (spread ratio {ratio:.3g} < 0.05)")


def test_a_spread_ratio_exactly_at_the_tolerance_is_accepted():
    # Centred at 0, the scatter of these four is diag(800, 200): a spread ratio of exactly sqrt(200/800) = 0.5.
    layout = [(-20.0, 0.0), (20.0, 0.0), (0.0, -10.0), (0.0, 10.0)]
    meas = _exact((3.0, 4.0), layout)
    assert isinstance(trilaterate(meas, None, collinearity_tol=0.5), Fix)
    refused = trilaterate(meas, None, collinearity_tol=0.5000000001)
    assert (refused.reason, refused.code) == (
        "landmarks are collinear (spread ratio 0.5 < 0.5): the position is ambiguous by reflection across their line",
        "collinear",
    )


def test_landmarks_exactly_on_a_line_with_no_tolerance_are_singular():
    # collinearity_tol = 0 lets collinear landmarks through to the linear system, whose matrix then has an exactly
    # zero column (every x is 0): its condition number is infinite.
    result = trilaterate(_exact((30.0, 20.0), [(0.0, 0.0), (0.0, 50.0), (0.0, 100.0)]), None, collinearity_tol=0.0)
    assert (result.reason, result.landmarks, result.code) == (
        "ill-conditioned landmark geometry (weighted condition number inf): the ranges do not fix a point",
        ("L0", "L1", "L2"),
        "ill_conditioned",
    )


@pytest.mark.parametrize(("sigma", "refused"), [(1e5, False), (1e7, True)])
def test_a_nearly_weightless_landmark_is_refused_by_its_condition_number(sigma, refused):
    # A third landmark with a huge sigma leaves two that count: the weighted system still has full rank, and its
    # condition number grows with that sigma; above 1e10 the fix is refused, naming the number.
    meas = _exact((60.0, 30.0), [(0.0, 0.0), (100.0, 0.0), (50.0, 90.0)], sigma=0.1)
    meas[2] = dataclasses.replace(meas[2], sigma_m=sigma)
    result = trilaterate(meas, MAP)
    if not refused:
        assert isinstance(result, Fix) and math.dist(result.position, (60.0, 30.0)) < 1e-6
        return
    found = re.fullmatch(
        r"ill-conditioned landmark geometry \(weighted condition number ([0-9.e+]+)\): the ranges do not fix a point",
        result.reason,
    )
    assert found and 1e10 < float(found.group(1)) < 1e15, result.reason
    assert result.code == "ill_conditioned"


def test_a_linear_solution_that_overflows_is_no_fix():
    # Ranges of 1e152 m to landmarks a micrometre apart in x: the linear solution's x overflows (its y does not).
    meas = [
        RangeMeasurement("L0", (0.0, 0.0), 1e152, 1.0),
        RangeMeasurement("L1", (1e-6, 0.0), 1.5e152, 1.0),
        RangeMeasurement("L2", (0.0, 1.0), 1e152, 1.0),
    ]
    result = trilaterate(meas, None, collinearity_tol=0.0)
    assert result == NoFix("linear least squares gave no finite position", ("L0", "L1", "L2"), "no_solution")


@pytest.mark.parametrize("bounds", [None, MAP])
def test_a_hint_that_is_not_a_number_gives_no_position(bounds):
    for hint in ((math.nan, 5.0), (5.0, math.inf), (-math.inf, 5.0)):
        result = trilaterate(_exact((60.0, 30.0), RING), bounds, hint=hint)
        assert result == NoFix("the hint is not a finite position", ("L0", "L1", "L2", "L3", "L4"), "no_solution")


def test_a_rover_far_from_a_compact_layout_has_a_singular_covariance():
    # Landmarks within a metre, the rover 1000 km away: every direction to it is the same to 1e-6, so the
    # information matrix is singular to its own precision.
    result = trilaterate(_exact((1e6, 3e5), [(0.0, 0.0), (1.0, 0.0), (0.5, 0.9)]), None)
    assert result == NoFix("singular range geometry at the solution", ("L0", "L1", "L2"), "ill_conditioned")


def test_the_covariance_leaves_out_a_landmark_at_the_point():
    from secnav.perception.trilateration import _covariance

    lms = [(0.0, 0.0), (0.5, 0.0), (0.0, 30.0), (-25.0, -10.0)]  # the first at the point, the second 0.5 m away
    sigmas = np.array([0.3, 0.2, 0.5, 0.4])
    diff = -np.array(lms)
    cov = _covariance(diff, np.hypot(diff[:, 0], diff[:, 1]), sigmas)
    np.testing.assert_allclose(cov, _info_inverse(lms, (0.0, 0.0), sigmas), rtol=1e-12)


def test_the_gradient_at_a_landmark_is_that_of_the_other_terms():
    # At p = l_0 the first term's cone has no gradient; the documented subgradient leaves it out, so the gradient
    # is the finite-difference gradient of the other terms (smooth there), one of them 0.5 m away.
    p = np.array([10.0, 20.0])
    lms = np.array([[10.0, 20.0], [10.5, 20.0], [40.0, 25.0], [-5.0, 60.0]])
    ranges, sigmas = np.array([1.0, 2.0, 25.0, 38.0]), np.array([0.3, 0.2, 1.5, 0.7])
    _, grad = weighted_range_cost(p, lms, ranges, sigmas)
    h = 1e-6
    rest = (lms[1:], ranges[1:], sigmas[1:])
    numeric = [
        (weighted_range_cost(p + h * e, *rest)[0] - weighted_range_cost(p - h * e, *rest)[0]) / (2 * h)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(grad, numeric, rtol=1e-6)


def test_a_repeated_landmark_keeps_the_first_of_equal_sigmas():
    first = RangeMeasurement("A", (0.0, 0.0), 10.0, 0.5)
    again = RangeMeasurement("A", (0.0, 0.0), 12.0, 0.5)
    assert trilateration.one_per_landmark([first, again]) == [first]
    with pytest.raises(ValueError) as err:
        trilateration.one_per_landmark([first, RangeMeasurement("A", (1.0, 0.0), 10.0, 0.5)])
    assert str(err.value) == (
        "landmark A given at two positions, (0.0, 0.0) and (1.0, 0.0): the landmark database is inconsistent"
    )


def test_argument_errors_name_the_argument():
    ms = _exact((60.0, 30.0))
    cases = {
        "collinearity_tol must be in [0, 1), got -0.1": {"collinearity_tol": -0.1},
        "max_residual_m must be > 0 or None, got 0.0": {"max_residual_m": 0.0},
        "bounds must be (xmin, ymin, xmax, ymax) with xmin < xmax and ymin < ymax, got (0.0, 5.0, 10.0, 5.0)": {
            "bounds": (0.0, 5.0, 10.0, 5.0)
        },
    }
    for message, kwargs in cases.items():
        with pytest.raises(ValueError) as err:
            trilaterate(ms, **({"bounds": MAP} | kwargs))
        assert str(err.value) == message
    assert isinstance(trilaterate(ms, MAP, max_residual_m=0.5, collinearity_tol=0.0), Fix)  # both in range
    assert trilaterate(ms[:2], MAP).landmarks == ("L0", "L1")  # too few: still the landmarks considered


def test_measurement_errors_and_normalised_fields():
    for field, value, message in (
        ("position", (0.0, math.inf), "landmark L1: position must be finite, got (0.0, inf)"),
        ("range_m", -1.0, "landmark L1: range_m must be finite and >= 0, got -1.0"),
        ("sigma_m", 0.0, "landmark L1: sigma_m must be finite and > 0, got 0.0"),
    ):
        kwargs = {"landmark_id": "L1", "position": (0.0, 0.0), "range_m": 5.0, "sigma_m": 0.5} | {field: value}
        with pytest.raises(ValueError) as err:
            RangeMeasurement(**kwargs)
        assert str(err.value) == message
    m = RangeMeasurement("L1", (1, 2), np.float32(5.0), 1)  # numpy and integer values stored as floats
    assert type(m.range_m) is float and type(m.sigma_m) is float
    assert repr(m) == repr(RangeMeasurement("L1", (1.0, 2.0), 5.0, 1.0))


def test_fix_equality_hashing_and_shape():
    def fix(cov, x=1.0):
        return Fix(x, 2.0, cov, 0.1, ("L1", "L2", "L3"), 3, "lbfgsb", (1.0, 2.0), 0.5)

    integer, real = fix([[1, 0], [0, 1]]), fix(np.eye(2))
    assert integer == real and hash(integer) == hash(real)  # equal fixes hash alike, however the array was given
    assert hash(fix(np.eye(2), x=1.5)) != hash(real)
    assert hash(fix(2 * np.eye(2))) != hash(real)
    with pytest.raises(ValueError) as err:
        fix(np.eye(3))
    assert str(err.value) == "covariance must be 2x2, got shape (3, 3)"
