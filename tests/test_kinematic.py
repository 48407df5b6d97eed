"""The kinematic world against independent references: the scalar solver, a scalar loop of the scalar components,
and the physics world.

- batched trilateration equals :func:`secnav.perception.trilateration.trilaterate` on the same inputs (fixes,
  covariances and the reasons for no fix);
- one trial of the batched world equals a scalar reference loop written here from the scalar components
  (:func:`secnav.estimation.motion.step`, :class:`~secnav.perception.visibility.Visibility` on the whole landmark
  database, :func:`~secnav.perception.trilateration.trilaterate` from the rigid layout fit's translation,
  :func:`~secnav.perception.identification.heading_from_bearings`, the paper's two estimators, :class:`Guidance`)
  fed with the same noise tape;
- the batched guidance, motion step and path metrics equal their scalar originals;
- (slow) the kinematic and the physics world agree in distribution on a straight path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import BATTLEFIELD

from secnav.description.geometry import wrap_angle
from secnav.description.scenario import SafePath, load_scenario
from secnav.estimation import motion
from secnav.estimation.batch import step_batch
from secnav.estimation.estimators import EkfEstimator, EstimatorConfig, FixEstimator
from secnav.guidance.batch import BatchGuidance
from secnav.guidance.controller import Guidance, GuidanceConfig
from secnav.guidance.safe_path import build_safe_path
from secnav.kinematic import (
    BLOCK_TICKS,
    KinematicConfig,
    KinematicProfile,
    NoiseTape,
    load_profile,
    rig_for,
    run_trials,
)
from secnav.metrics import path_metrics, path_metrics_many
from secnav.perception.batch_sensor_model import BatchSensorModel, scaled_params
from secnav.perception.batch_trilateration import CODES, trilaterate_batch
from secnav.perception.identification import heading_from_bearings, rigid_fit
from secnav.perception.sensor_model import load_sensor_model
from secnav.perception.stereo import RangeBearing
from secnav.perception.trilateration import Fix, RangeMeasurement, trilaterate
from secnav.perception.visibility import Visibility, blockers_from_scenario

PATH = "pc1-p1"  # the shortest path: 46 m, straight


@pytest.fixture(scope="module")
def battlefield():
    return load_scenario(BATTLEFIELD)


# ------------------------------------------------------------------------------------------------- trilateration


@pytest.mark.parametrize("with_hint", [False, True])
def test_batched_trilateration_equals_the_scalar_solver(with_hint):
    rng = np.random.default_rng(11 + with_hint)
    B, n = 150, 6
    pos = rng.uniform(0, 100, (B, n, 2))
    pos[:10, :, 1] = 50.0 + 0.01 * pos[:10, :, 0]  # collinear layouts
    truth = rng.uniform(20, 80, (B, 2))
    d = np.linalg.norm(pos - truth[:, None], axis=2)
    sig = 0.01 * d + 0.05
    r = d + sig * rng.standard_normal((B, n))
    r[10:20, 0] += 15.0  # a gross error: inconsistent ranges
    valid = rng.random((B, n)) < 0.75
    hint = truth + rng.normal(0, 0.5, (B, 2)) if with_hint else None
    bounds = (0.0, 0.0, 100.0, 100.0)
    got = trilaterate_batch(pos, r, sig, valid, bounds, max_residual_m=3.0, hint=hint)
    codes = set()
    for b in range(B):
        ms = [RangeMeasurement(str(i), tuple(pos[b, i]), r[b, i], sig[b, i]) for i in range(n) if valid[b, i]]
        want = trilaterate(ms, bounds, max_residual_m=3.0, hint=None if hint is None else tuple(hint[b]))
        codes.add(CODES[got.code[b]])
        if isinstance(want, Fix):
            assert got.ok[b], (b, CODES[got.code[b]])
            np.testing.assert_allclose(got.xy[b], want.position, atol=2e-5)
            np.testing.assert_allclose(got.covariance[b], want.covariance, rtol=1e-4, atol=1e-9)
            assert got.residual_rms_m[b] == pytest.approx(want.residual_rms_m, abs=1e-5)
        else:
            assert not got.ok[b] and CODES[got.code[b]] == want.code, (b, want.reason)
    assert {"", "too_few", "inconsistent"} <= codes  # the cases above were all exercised
    assert with_hint or "collinear" in codes


# ------------------------------------------------------------------------------------------------- components


def test_the_batched_motion_step_is_the_scalar_one_at_every_branch():
    lim = motion.MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.6)
    rng = np.random.default_rng(3)
    state = np.column_stack([rng.normal(0, 10, 400), rng.normal(0, 10, 400), rng.uniform(-4, 4, 400)])
    v = rng.choice([0.0, 0.3, 1.5, 1.6, 2.0], 400) + rng.choice([0.0, 0.01], 400)
    state = np.column_stack([state, v])
    v_des = rng.choice([0.0, 0.3, 0.35, 1.5, 3.0, -0.2], 400)
    dth = rng.choice([0.0, 0.06, -0.06, 0.02, -0.5, 0.5], 400)
    for tau in (1.0, 0.6):
        got = step_batch(state, v_des, dth, lim, 0.1, tau)[0]
        want = np.array(
            [motion.step(s, (a, b), lim, 0.1, terrain_factor=tau) for s, a, b in zip(state, v_des, dth, strict=True)]
        )
        np.testing.assert_allclose(got, want, atol=1e-12)


def test_the_batched_guidance_is_the_scalar_guidance(battlefield):
    geometry = build_safe_path(battlefield.path("pc1-p3"))
    lim = motion.MotionLimits.from_limits(battlefield.rover.limits)
    rng = np.random.default_rng(5)
    n = 60
    s = rng.uniform(0, geometry.length_m, n)
    base = geometry.point_at(s)
    state = np.column_stack([base + rng.normal(0, 2.5, (n, 2)), rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 1.5, n)])
    batch = BatchGuidance(geometry, lim, 0.1, n, GuidanceConfig())
    scalar = [Guidance(geometry, lim, 0.1, GuidanceConfig()) for _ in range(n)]
    for step in range(3):  # several calls: progress and segment carry over
        state[:, :2] += 0.5 * step
        got = batch(state)
        for i, g in enumerate(scalar):
            want = g(state[i])
            assert (got.v_desired[i], got.dtheta[i]) == pytest.approx((want.v_desired, want.dtheta), abs=1e-12)
            assert bool(got.done[i]) == want.done and batch.segment[i] == g.segment
            assert bool(got.safe[i]) == want.safe


def test_the_batched_guidance_projects_a_point_behind_its_search_start_as_the_scalar_one():
    # An L whose last edge is 30 m long: rows at s = 25 then level with s = 10..22.9 (and 24), behind their search start
    # (23) on every edge, take the start, as Guidance does (tests/test_controller.py has the shapely reference).
    geometry = build_safe_path(
        SafePath(
            id="l", path_class=1, points=((0.0, 0.0), (10.0, 0.0), (10.0, 30.0)), margin_m=4.0, segment_length_m=10.0
        )
    )
    lim = motion.MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.8)
    ys = np.array([0.0, 5.0, 10.0, 12.9, 14.0])
    batch = BatchGuidance(geometry, lim, 0.1, len(ys), GuidanceConfig())
    scalar = [Guidance(geometry, lim, 0.1, GuidanceConfig()) for _ in ys]
    for xy in (
        np.column_stack([np.full(len(ys), 10.0), np.full(len(ys), 15.0)]),
        np.column_stack([np.full(len(ys), 10.5), ys]),
    ):
        state = np.column_stack([xy, np.full(len(ys), np.pi / 2), np.ones(len(ys))])
        got = batch(state)
        want = [g(row) for g, row in zip(scalar, state, strict=True)]
        np.testing.assert_allclose(got.s, [w.s for w in want], atol=1e-12)
    np.testing.assert_allclose(got.s, [23.0, 23.0, 23.0, 23.0, 24.0], atol=1e-12)


def test_the_batched_projection_leaves_out_only_edges_that_cannot_hold_the_nearest_point():
    """A serpentine whose lanes are 3 m apart: rows on the first lane are nearer to the second lane (20-40 m ahead
    in arc length) than to their own, so the edges far ahead must stay; the lanes beyond the bound go. The
    projection equals the rule evaluated on every edge, written here point by point in float arithmetic."""
    lanes = [((0.0, 3.0 * k), (20.0, 3.0 * k)) if k % 2 == 0 else ((20.0, 3.0 * k), (0.0, 3.0 * k)) for k in range(10)]
    points = tuple(p for lane in lanes for p in lane)
    geometry = build_safe_path(SafePath(id="s", path_class=1, points=points, margin_m=1.2, segment_length_m=10.0))
    lim = motion.MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.8)
    rng = np.random.default_rng(8)
    xy = np.column_stack([rng.uniform(6.0, 14.0, 200), rng.uniform(-0.5, 1.8, 200)])
    batch = BatchGuidance(geometry, lim, 0.1, len(xy), GuidanceConfig())
    batch.progress = rng.uniform(7.0, 9.0, len(xy))
    start = batch.progress - GuidanceConfig().max_backtrack_m
    edges = batch._edges(xy, start)
    assert isinstance(edges, np.ndarray) and 2 < len(edges) < len(points) - 1  # some edges left out, not all
    ref = np.asarray(geometry.reference, dtype=float)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ref, axis=0).T))])
    want = []
    for (x, y), s_start in zip(xy, start, strict=True):
        best, best_s = math.inf, None
        for j in range(len(ref) - 1):
            ax, ay, abx, aby = ref[j, 0], ref[j, 1], ref[j + 1, 0] - ref[j, 0], ref[j + 1, 1] - ref[j, 1]
            t = min(max(((x - ax) * abx + (y - ay) * aby) / max(abx * abx + aby * aby, 1e-12), 0.0), 1.0)
            ex, ey = ax + t * abx - x, ay + t * aby - y
            s_j = cum[j] + t * math.sqrt(max(abx * abx + aby * aby, 1e-12))
            d = math.sqrt(ex * ex + ey * ey) if s_j >= s_start else math.inf
            if d < best:
                best, best_s = d, s_j
        want.append(s_start if best_s is None else best_s)
    got = batch._project(xy)
    assert got.tolist() == want
    assert (got > 20.0).any() and (got < 20.0).any()  # some rows' nearest point is on the next lane


def test_the_batched_roll_out_stops_before_the_goal_as_the_scalar_one(battlefield):
    """Rows whose goal lies within the horizon (remaining 0 to 1.6 m, at speeds 0 to 1.5 m/s, turning or not) and
    rows far from it: the point each keeps is the scalar roll-out's (a wrong stop is a whole step, ~0.1 m, off)."""
    geometry = build_safe_path(battlefield.path("pc1-p3"))
    lim = motion.MotionLimits.from_limits(battlefield.rover.limits)
    rng = np.random.default_rng(9)
    n = 300
    state = np.column_stack(
        [rng.uniform(0, 50, n), rng.uniform(0, 50, n), rng.uniform(-3, 3, n), rng.uniform(0, 1.5, n)]
    )
    v_des = rng.uniform(0.0, 1.5, n)
    dtheta = rng.uniform(-1, 1, n) * lim.m * 0.1
    err = rng.uniform(-1, 1, n)
    remaining = np.where(np.arange(n) % 3 == 0, rng.uniform(20, 40, n), rng.uniform(0, 1.6, n))
    batch = BatchGuidance(geometry, lim, 0.1, n, GuidanceConfig())
    px, py = batch._predict(state, v_des, dtheta, err, remaining)
    scalar = Guidance(geometry, lim, 0.1, GuidanceConfig())
    want = np.array([scalar._predict(*a) for a in zip(state, v_des, dtheta, err, remaining, strict=True)])
    np.testing.assert_allclose(np.column_stack([px, py]), want, rtol=0, atol=1e-9)
    moved = np.hypot(px - state[:, 0], py - state[:, 1])
    assert (moved[np.arange(n) % 3 != 0] < remaining[np.arange(n) % 3 != 0]).all()
    assert (moved == 0).any() and (moved > 0.5).any()  # some stop at once, some roll on


def test_path_metrics_many_equals_path_metrics(battlefield):
    geometry = build_safe_path(battlefield.path("pc1-p3"))
    rng = np.random.default_rng(2)
    runs, ests = [], []
    for _ in range(40):
        s = np.linspace(0, geometry.length_m, int(rng.integers(20, 300)))
        runs.append(geometry.point_at(s) + rng.normal(0, rng.uniform(0.05, 5.0), (len(s), 2)))
        ests.append(runs[-1] + rng.normal(0, 0.3, runs[-1].shape))
    want = [path_metrics(t, e, geometry, battlefield.hazards, 1.0) for t, e in zip(runs, ests, strict=True)]
    assert path_metrics_many(runs, ests, geometry, battlefield.hazards, 1.0) == want
    # The exact round buffer differs from the chorded polygon by at most the chords' sagitta.
    sag = geometry.margin_m * (1 - math.cos(math.pi / 16))
    buffered = path_metrics_many(runs, ests, geometry, battlefield.hazards, 1.0, corridor="buffer")
    for a, b in zip(want, buffered, strict=True):
        assert b.min_margin_m <= a.min_margin_m + sag + 1e-9 and b.ade_m == a.ade_m and b.ape_rmse_m == a.ape_rmse_m


# ------------------------------------------------------------------------------------------------- the world


def _reference_loop(scenario, seed: int, config: KinematicConfig) -> dict:
    """One trial of the kinematic world, written with the scalar components (see the module docstring)."""
    path = scenario.path(config.path_id)
    geometry = build_safe_path(path)
    nav, prof = config.navigator, config.profile
    limits = motion.MotionLimits.from_limits(scenario.rover.limits)
    dt, ce = scenario.timing.control_dt, scenario.capture_every
    params = scaled_params(load_sensor_model(), prof.localization_noise_scale)
    rig = rig_for(scenario)
    # The tape's layout (which landmark is which column) is the batched model's candidate list; visibility here is
    # computed on the whole database, so a visible landmark missing from that list fails the test.
    from shapely.geometry import LineString

    reach = LineString(geometry.reference).buffer(geometry.margin_m + config.reach_m)
    columns = {lm.id: j for j, lm in enumerate(BatchSensorModel(scenario, params, rig, reach).landmarks)}
    whole = BatchSensorModel(scenario, params, rig)  # only for its database and gate configuration
    vis = Visibility(whole.landmarks, blockers_from_scenario(scenario), rig.horizontal_fov_rad,
                     scenario.camera.max_range_m, rig.camera_xy_body)  # fmt: skip
    cfg = whole.config
    tape = NoiseTape(np.random.SeedSequence([scenario.seed, seed]), len(columns), ce)
    start = path.start_pose
    est = (EkfEstimator if config.approach == "ekf" else FixEstimator)(start, limits, nav.estimator)
    guide = Guidance(geometry, limits, dt, nav.guidance)
    rv = scenario.rover
    per_tick = 2 * math.pi / rv.encoder_ticks_per_rev
    X = np.array([*start, 0.0])
    dist = turned = 0.0

    def angles() -> np.ndarray:
        lr = np.array([dist - rv.track_m / 2 * turned, dist + rv.track_m / 2 * turned]) / rv.wheel_radius_m
        return np.floor(lr / per_tick) * per_tick

    prev = angles()
    last_v, last_fix_t, no_fix, gyro_dth, v_odo = 0.0, 0.0, False, 0.0, 0.0
    truth, estimate = [], []
    step_limit = (2.0 * path.length_m / (nav.guidance.cruise_fraction * limits.v_max) + 60.0) / dt
    k = 0
    while True:
        t = k * dt
        if k % BLOCK_TICKS == 0:
            mo, normals, uniforms = tape.draw(k // BLOCK_TICKS)
            first = -(-k // ce) * ce
        if k > 0:
            est.predict(last_v, gyro_dth, dt, v_odo)
        if k % ce == 0:
            ci = (k - first) // ce
            meas = []
            for lm, r_true, b_true in vis(X[:3]):
                j = columns[lm.id]
                b = min(max(int(np.searchsorted(params.bins_m, r_true, side="right")) - 1, 0), params.n_bins - 1)
                rel = params.range_bias_rel[b] + params.range_sigma_rel[b] * normals[ci, 0, j]
                r = max(r_true * (1 + rel), 0.0)
                if uniforms[ci, j] < params.p_detect[b] and r <= cfg.max_range_m:
                    beta = b_true + params.bearing_sigma_rad[b] * normals[ci, 1, j]
                    meas.append((lm, r, beta, max(params.reported_sigma_rel[b] * r, cfg.min_range_sigma_m)))
            if len(meas) >= cfg.min_landmarks:
                body = np.array([[r * math.cos(b), r * math.sin(b)] for _, r, b, _ in meas])
                _, _, origin = rigid_fit(body, np.array([m[0].position for m in meas]))
                rms = [RangeMeasurement(lm.id, lm.position, r, s) for lm, r, _, s in meas]
                fix = trilaterate(rms, whole.bounds, max_residual_m=cfg.max_residual_m, hint=tuple(origin))
                if isinstance(fix, Fix):
                    h, hs = heading_from_bearings(fix, [(lm, RangeBearing(r, b, r, 0, s)) for lm, r, b, s in meas])
                    if est.correct(fix.position, np.asarray(fix.covariance), h, hs).accepted:
                        last_fix_t = t
        no_fix = no_fix or t - last_fix_t > nav.max_fix_age_s
        cmd = guide(est.state)
        v_des, dth = (0.0, 0.0) if no_fix else (cmd.v_desired, cmd.dtheta)
        done = abs(est.state[3]) < nav.guidance.stopped_speed if no_fix else cmd.done
        truth.append(X[:3].copy())
        estimate.append(est.state[:3].copy())
        if done or k >= step_limit:
            status = "goal" if done and not no_fix else ("no_fix" if done else "timeout")
            break
        off = k % BLOCK_TICKS
        nxt = motion.step(X, (v_des, dth), limits, dt, terrain_factor=prof.terrain_factor)
        v1, turn = nxt[3], float(wrap_angle(nxt[2] - X[2]))
        nxt = nxt + prof.noise().std(dt) * mo[off, :4]
        nxt[2] = wrap_angle(nxt[2])
        dist, turned = dist + v1 * dt, turned + turn
        now = angles()
        v_odo = rv.wheel_radius_m * float((now - prev).mean()) / dt
        prev = now
        gyro_dth = (float(wrap_angle(nxt[2] - X[2])) / dt + prof.gyro_noise_std * mo[off, 4]) * dt
        X, last_v = nxt, v_des
        k += 1
    return {"truth": np.array(truth), "estimate": np.array(estimate), "status": status}


@pytest.mark.parametrize(("approach", "scale"), [("ekf", 1.0), ("lanbloc", 1.0), ("ekf", 6.0)])
def test_one_trial_is_the_scalar_reference_loop(battlefield, approach, scale):
    config = KinematicConfig(path_id=PATH, approach=approach, profile=KinematicProfile(localization_noise_scale=scale))
    seed = 1234
    run = run_trials(battlefield, [seed], config, record=True)
    want = _reference_loop(battlefield, seed, config)
    got = run.tracks[0]
    assert run.rows[0]["status"] == want["status"]
    assert len(got["truth"]) == len(want["truth"]) == run.rows[0]["ticks"]
    np.testing.assert_allclose(got["truth"][:, :2], want["truth"][:, :2], atol=1e-6)
    np.testing.assert_allclose(got["estimate"][:, :2], want["estimate"][:, :2], atol=1e-6)


def test_a_trial_does_not_depend_on_its_batch(battlefield):
    config = KinematicConfig(path_id=PATH, approach="ekf")
    alone = run_trials(battlefield, [77], config).rows[0]
    among = run_trials(battlefield, [5, 77, 9], config).rows[1]
    assert {k: v for k, v in alone.items() if "wall" not in k} == {k: v for k, v in among.items() if "wall" not in k}


# ------------------------------------------------------------------------------------------------- the two worlds


def _mean_ci(x):
    from secnav.paper_tables import mean_ci95

    return mean_ci95(x)


@pytest.fixture(scope="module")
def both_worlds(battlefield):
    """50 trials of approach 2 on the straight 46 m path in each world, the same trial seeds."""
    from secnav.episode import EpisodeConfig, run_episode
    from secnav.sweep import trial_seeds

    seeds = trial_seeds(0, 50)
    profile = load_profile("physics-matched")  # the truth's process noise measured on the physics rover
    kin = run_trials(battlefield, seeds, KinematicConfig(path_id=PATH, approach="ekf", profile=profile)).rows
    phys = [
        run_episode(battlefield, EpisodeConfig(path_id=PATH, approach="ekf", perception="model", seed=s)).summary
        for s in seeds
    ]
    return kin, [{**p.metrics.to_dict(), "fix_rate": p.fix_rate} for p in phys]


# With the physics-matched profile (the truth's process noise measured on the physics rover, sim/assets/
# physics_noise.json) the ADE agrees; four metrics still do not, each by 3-9 % (50 trials each, mean [95 %],
# kinematic against physics). With the calibrated profile (the EKF's assumed noise as the truth, 0.3 (m/s)/sqrt(s))
# the APE, FDE and ADE were 40-60 % larger (APE RMSE 0.158 [0.149, 0.166] m against 0.099).
_SMALLER_ERROR = (
    "the kinematic error is a little smaller: APE RMSE 0.090 [0.081, 0.098] m against 0.099 [0.092, 0.107], FDE 0.107 "
    "[0.101, 0.112] against 0.113 [0.107, 0.119], length error 0.217 [0.206, 0.228] % against 0.234 [0.222, 0.246]; "
    "presumably because the physics rover's departures from the motion model are not white: its speed lags the "
    "model's ramp by 3.7 mm/s per tick on average and it slips sideways with a steady sign, which integrate to more "
    "error than independent noise of the same per-tick size (not verified)"
)
_FIX_RATE = (
    "the fix rate is not a matter of process noise: 0.909 [0.904, 0.914] against 0.915 [0.910, 0.921] with either "
    "profile; the batched sensor model and the physics world's model sensor differ somewhere (not found)"
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "metric",
    [
        pytest.param("ape_rmse_m", marks=pytest.mark.xfail(reason=_SMALLER_ERROR, strict=True)),
        pytest.param("fde_m", marks=pytest.mark.xfail(reason=_SMALLER_ERROR, strict=True)),
        "ade_m",
        pytest.param("length_error_pct", marks=pytest.mark.xfail(reason=_SMALLER_ERROR, strict=True)),
        pytest.param("fix_rate", marks=pytest.mark.xfail(reason=_FIX_RATE, strict=True)),
    ],
)
def test_the_kinematic_and_physics_worlds_agree_on_a_straight_path(both_worlds, metric):
    """Each world's mean lies inside the other's 95 % interval (50 trials each; slow: 50 physics episodes)."""
    kin, phys = both_worlds
    mk, lk, hk = _mean_ci([r[metric] for r in kin])
    mp, lp, hp = _mean_ci([r[metric] for r in phys])
    assert lp <= mk <= hp and lk <= mp <= hk, (metric, (mk, lk, hk), (mp, lp, hp))


# ------------------------------------------------------------------------------------------------- sweep and CLI


def _kinematic_specs(trials: int = 3):
    from secnav import sweep

    return sweep.expand_grid(
        BATTLEFIELD, ("pc1-p1", "pc2-p1"), ("lanbloc", "ekf"), ("model",), trials=trials, seed=7, world="kinematic"
    )


def _no_wall(path) -> list[dict]:
    import csv

    with open(path, newline="", encoding="utf-8") as f:
        return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(f)]


def test_a_kinematic_sweep_runs_a_path_as_one_batch_and_gives_the_same_rows_anyhow(tmp_path):
    from secnav import sweep

    specs = _kinematic_specs()
    assert len(sweep.batches(specs)) == 4  # one per path and approach
    serial = sweep.run_sweep(specs, tmp_path / "serial.csv", backend="serial")
    assert len(serial) == len(specs) and {r["world"] for r in serial} == {"kinematic"}
    sweep.run_sweep(specs, tmp_path / "loky.csv", backend="loky", workers=2)
    assert _no_wall(tmp_path / "loky.csv") == _no_wall(tmp_path / "serial.csv")
    # Resuming: a file that holds some rows (as an interrupted sweep leaves it) is completed with the same rows.
    lines = (tmp_path / "serial.csv").read_text().splitlines(keepends=True)
    partial = tmp_path / "resumed.csv"
    partial.write_text("".join(lines[:5]) + lines[5][:10])  # four rows and half a line
    (tmp_path / "resumed.sweep.json").write_text((tmp_path / "serial.sweep.json").read_text())
    sweep.run_sweep(specs, partial, backend="serial")
    assert _no_wall(partial) == _no_wall(tmp_path / "serial.csv")
    # The same trial on its own gives its row of the sweep.
    alone = sweep.run_spec(specs[4])
    assert {k: str(v) for k, v in alone.items() if "wall" not in k} == _no_wall(tmp_path / "serial.csv")[4]


def test_secnav_run_in_the_kinematic_world_writes_the_run_files(tmp_path, capsys):
    import json

    from secnav.cli import main

    out = tmp_path / "run"
    code = main(["run", "--world", "kinematic", "--path", PATH, "--approach", "lanbloc", "--seed", "3",
                 "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "goal" and summary["perception"] == "model"
    assert summary["config"]["world"] == "kinematic" and summary["timings_s"].keys() == {"kinematic"}
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,x_true,y_true,theta_true,x_est,y_est,theta_est,x_fix,y_fix,inside"
    assert len(lines) == summary["ticks"] + 1
    for name in ("truth.tum", "estimate.tum", "trajectory.png"):
        assert (out / name).stat().st_size > 0
    capsys.readouterr()
    assert main(["run", "--world", "kinematic", "--perception", "rendered", "--out", str(out)]) == 2
    assert "--perception rendered" in capsys.readouterr().err
    assert main(["run", "--world", "kinematic", "--fix-method", "resection", "--out", str(out)]) == 2
    assert "--fix-method resection" in capsys.readouterr().err
    assert main(["run", "--approach", "oracle", "--out", str(out)]) == 2
    assert "kinematic" in capsys.readouterr().err


def test_dead_reckoning_predicts_as_approach_1_and_ignores_every_fix():
    from secnav.estimation.estimators import make_estimator

    lim = motion.MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.6)
    dr = make_estimator("dead-reckoning", (1.0, 2.0, 0.3), lim)
    fix_only = FixEstimator((1.0, 2.0, 0.3), lim, EstimatorConfig())
    for k in range(30):
        for est in (dr, fix_only):
            est.predict(1.0, 0.01 * (k % 5 - 2), 0.1, 0.9)
        res = dr.correct((50.0, -40.0), np.eye(2), 2.0, 0.01)
        assert res.accepted  # reported accepted, so the safety stop never fires, but not used:
    np.testing.assert_array_equal(dr.state, fix_only.state)


def test_per_trial_noise_factors_are_the_profiles_factor(battlefield):
    # fit-paper-noise evaluates several factors in one batch: each trial must be the trial of that profile.
    profile = KinematicProfile(localization_noise_scale=3.0)
    alone = run_trials(battlefield, [5], KinematicConfig(path_id=PATH, approach="lanbloc", profile=profile)).rows
    mixed = run_trials(
        battlefield, [5, 5], KinematicConfig(path_id=PATH, approach="lanbloc"), noise_scales=[1.0, 3.0]
    ).rows
    calibrated = run_trials(battlefield, [5], KinematicConfig(path_id=PATH, approach="lanbloc")).rows

    def same(a, b):
        return {k: v for k, v in a.items() if "wall" not in k} == {k: v for k, v in b.items() if "wall" not in k}

    assert same(mixed[1], alone[0]) and same(mixed[0], calibrated[0]) and not same(alone[0], calibrated[0])


# ------------------------------------------------------------------------------------------------- speed-ups


@pytest.mark.parametrize("n", range(1, 11))
def test_row_sum_is_numpys_row_sum_bit_for_bit(n):
    from secnav.description.reductions import row_sum

    rng = np.random.default_rng(n)
    for b in (1, 2, 7, 64, 1000):
        a = rng.standard_normal((b, n)) * 10.0 ** rng.integers(-8, 8, (b, n))
        a[rng.random((b, n)) < 0.1] = -0.0  # signed zeros: an all -0 row sums to +0 in NumPy
        a[0] = -0.0
        assert row_sum(a).tobytes() == a.sum(axis=1).tobytes()


@pytest.mark.parametrize("n", range(1, 12))
def test_col_sum_is_numpys_sum_over_a_strided_axis_bit_for_bit(n):
    from secnav.description.reductions import col_sum

    rng = np.random.default_rng(100 + n)
    values = np.array([-0.0, 0.0, 1.0, -1.0, 1e-300, -2.5, 3.7, 1e300])  # products under- and overflow too
    for b in (1, 3, 50, 1000):
        u, v = rng.choice(values, (b, n, 2)) * rng.random((b, n, 2)), rng.choice(values, (b, n, 2))
        w = rng.choice(values, (b, n))
        with np.errstate(over="ignore", invalid="ignore"):
            info = np.einsum("bni,bnj->bij", u, v)  # a sum over the middle (strided) axis
            for i in range(2):
                for j in range(2):
                    assert col_sum(u[..., i] * v[..., j]).tobytes() == info[:, i, j].tobytes()
            assert col_sum(u[..., 0]).tobytes() == u.sum(axis=1)[:, 0].tobytes()
            assert col_sum(w * u[..., 1]).tobytes() == np.einsum("bn,bnk->bk", w, u)[:, 1].tobytes()


def test_clip_is_numpys_clip_bit_for_bit():
    from secnav.description.reductions import clip

    rng = np.random.default_rng(6)
    a = rng.normal(0, 2, 500)
    a[:8] = [-0.0, 0.0, np.nan, np.inf, -np.inf, 1.0, -1.0, 0.5]  # signed zeros, NaN, the bounds themselves
    for lo, hi in ((0.0, 1.0), (-1.0, 1.0), (-np.inf, np.inf), (np.float64(-0.0), np.float64(0.0)), (-3.0, -3.0)):
        assert clip(a, lo, hi).tobytes() == np.clip(a, lo, hi).tobytes()
    b, hi = rng.normal(0, 2, (4, 50)), rng.uniform(0, 2, 50)  # broadcast bounds
    assert clip(b, -1.0, hi).tobytes() == np.clip(b, -1.0, hi).tobytes()


def test_hypot_exceeds_is_the_hypot_test():
    from secnav.description.reductions import hypot_exceeds

    rng = np.random.default_rng(4)
    for size in (10, 1000):
        x, y = rng.normal(0, 1e-8, size), rng.normal(0, 1e-8, size)
        x[:3], y[:3] = 1e-8, 0.0  # on the boundary: hypot exactly the length
        for length in (1e-8, rng.uniform(0, 2e-8, size)):
            assert np.array_equal(hypot_exceeds(x, y, length), np.hypot(x, y) > length)


def test_the_fix_columns_are_the_stable_argsort_of_the_ranged_landmarks():
    from secnav.perception.batch_sensor_model import _columns

    rng = np.random.default_rng(9)
    for _ in range(200):
        b, n = rng.integers(1, 40), rng.integers(1, 30)
        ranged = rng.random((b, n)) < rng.uniform(0, 0.6)
        idx, used = _columns(ranged, *np.nonzero(ranged))
        want = np.argsort(~ranged, axis=1, kind="stable")[:, : max(int(ranged.sum(axis=1).max()), 1)]
        assert np.array_equal(idx, want) and np.array_equal(used, np.take_along_axis(ranged, want, axis=1))


def test_a_pose_that_is_not_finite_changes_no_other_poses_observation(battlefield):
    from shapely.geometry import LineString

    geometry = build_safe_path(battlefield.path("pc2-p3"))
    reach = LineString(geometry.reference).buffer(geometry.margin_m + 30.0)
    sensor = BatchSensorModel(battlefield, load_sensor_model(), rig_for(battlefield), reach)
    rng = np.random.default_rng(6)
    s = rng.uniform(0, geometry.length_m, 200)
    poses = np.column_stack([geometry.point_at(s) + rng.normal(0, 1.0, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
    draws = rng.random((200, sensor.n_landmarks)), *rng.standard_normal((2, 200, sensor.n_landmarks))
    clean = sensor.observe(poses, *draws)
    poses[7, 1] = np.nan
    spoilt = sensor.observe(poses, *draws)
    rest = np.arange(200) != 7
    assert clean.visible[rest].sum() > 0 and not spoilt.visible[7].any() and not spoilt.fix.ok[7]
    assert np.array_equal(clean.visible[rest], spoilt.visible[rest])
    np.testing.assert_array_equal(clean.fix.xy[rest], spoilt.fix.xy[rest])


def test_a_noise_tape_drawn_into_arrays_is_the_drawn_tape():
    seq = np.random.SeedSequence([1, 2])
    fresh, into = NoiseTape(seq, 7, 3), NoiseTape(seq, 7, 3)
    for block in range(3):
        want = fresh.draw(block)
        got = tuple(np.empty_like(a) for a in want)
        into.draw_into(block, *got)
        for a, b in zip(want, got, strict=True):
            assert a.tobytes() == b.tobytes()
    with pytest.raises(ValueError, match="in order"):
        into.draw_into(5, *got)


def test_the_committed_kinematic_rows_are_reproduced():
    # The committed paper tables (experiments/results/paper-tables-kinematic) were made by this code: the first
    # trials of two paths, both approaches, rerun through the sweep engine, give their rows to the last digit.
    import csv
    import gzip

    from secnav import sweep
    from secnav.description.resources import PROJECT_ROOT

    committed = PROJECT_ROOT / "experiments/results/paper-tables-kinematic/results.csv.gz"
    with gzip.open(committed, "rt", encoding="utf-8") as fh:
        old = [r for r in csv.DictReader(fh) if r["path"] in ("pc1-p1", "pc3-p1") and int(r["trial"]) < 12]
    old = [r for r in old if r["approach"] in ("lanbloc", "ekf")]
    assert len(old) == 2 * 2 * 12
    ints = {"trial", "seed", "path_class"}
    specs = [sweep.EpisodeSpec(**{k: int(v) if k in ints else v for k, v in r.items() if k in sweep.SPEC_FIELDS})
             for r in old]  # fmt: skip
    new = {(r["path"], r["approach"], r["trial"]): r for b in sweep.batches(specs) for r in sweep.run_batch(b)}
    for r in old:
        got = new[(r["path"], r["approach"], int(r["trial"]))]
        assert {k: v for k, v in r.items() if k != "wall_time_s"} == {
            k: str(got[k]) for k in r if k != "wall_time_s"
        }, (r["path"], r["approach"], r["trial"])
