"""The defences in the closed loop (model perception, MuJoCo physics) on a spoof staged without the fault module:
the world and the sensor see a landmark 3 m from where the navigator's map (and the identification) has it."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import BATTLEFIELD

from secnav.defences import DEFENCES, DefenceConfig, lanbloc_config
from secnav.description.resources import SENSOR_MODEL
from secnav.description.scenario import load_scenario
from secnav.env import EnvConfig, make_env, true_pose
from secnav.episode import EpisodeConfig, rig_calibration, run_episode, write_outputs
from secnav.estimation.integrity import IntegrityConfig
from secnav.guidance.safe_path import build_safe_path
from secnav.metrics import integrity_stats
from secnav.navigator import Navigator, NavigatorConfig
from secnav.perception.identification import LandmarkIdentifier
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.sensors import ModelSensor
from secnav.world.build import build_world

PATH, MOVED = "pc3-p1", "c04-water_tower"  # a path with >= 4 landmarks in view most of the way


def _moved(scenario, lm_id, dxy):
    lms = tuple(
        dataclasses.replace(lm, position=(lm.position[0] + dxy[0], lm.position[1] + dxy[1])) if lm.id == lm_id else lm
        for lm in scenario.landmarks
    )
    return dataclasses.replace(scenario, landmarks=lms)


def _spoofed_episode(defences: DefenceConfig, seed: int = 0):
    """One episode: truth (world, sensor visibility and ranges) with MOVED shifted 3 m east; the map, the sensor's
    identification and the navigator with it where it was."""
    mapped = load_scenario(BATTLEFIELD)
    truth = _moved(mapped, MOVED, (3.0, 0.0))
    path = mapped.path(PATH)
    geometry = build_safe_path(path)
    rng = np.random.default_rng(np.random.SeedSequence([mapped.seed, seed]))
    world = build_world(truth)
    config = lanbloc_config(mapped, defences)
    model = SensorModel(truth, load_sensor_model(SENSOR_MODEL), rig_calibration(truth), config)
    model.identifier = LandmarkIdentifier.from_scenario(mapped, config)  # identities and fixes against the map
    sensor = ModelSensor(model, rng)
    env = make_env(truth, EnvConfig(path_id=path.id, time_limit_s=60.0), rng, world, sensor)
    nav = Navigator(mapped, geometry, path.start_pose, None, NavigatorConfig(defences=defences))
    timestep, truth_xy, est_xy = env.reset(), [], []
    try:
        while True:
            truth_xy.append(true_pose(env.physics)[:2])
            action = nav.act(timestep.observation)
            est_xy.append(nav.estimate[:2].copy())
            if nav.done or timestep.last():
                break
            timestep = env.step(action)
    finally:
        env.close()
    err = np.hypot(*(np.array(truth_xy) - np.array(est_xy)).T)
    return nav, geometry, np.array(truth_xy), err


def test_defended_ekf_excludes_the_moved_landmark_and_stays_accurate():
    nav, geometry, truth, err = _spoofed_episode(DefenceConfig.parse("on"))
    summary = nav.defences.summary()
    assert [e["landmark"] for e in summary["excluded_landmarks"]] == [MOVED]
    assert summary["raim_exclusions"] > 0
    assert nav.status == "goal" and bool(np.all(geometry.contains(truth)))
    assert float(err.max()) < 1.0
    # The paper's navigator on the same world fuses the moved landmark: metres off.
    _, _, _, err_off = _spoofed_episode(DefenceConfig())
    assert float(err_off.max()) > 2.0 * float(err.max())


def test_parse_names_the_bad_item():
    assert DefenceConfig.parse("off") == DefenceConfig()
    assert DefenceConfig.parse("on").enabled == DEFENCES
    assert DefenceConfig.parse("raim, monitor").enabled == ("raim", "monitor")
    with pytest.raises(ValueError, match="'radar'"):
        DefenceConfig.parse("raim,radar")


def test_clean_episode_with_defences_counts_and_writes_integrity_csv(tmp_path):
    nav = NavigatorConfig(defences=DefenceConfig.parse("on"))
    on = EpisodeConfig(path_id="pc1-p1", perception="model", time_limit_s=15.0, navigator=nav)
    res = run_episode(load_scenario(BATTLEFIELD), on)
    d = res.summary.to_dict()["defences"]
    assert d["monitor_exclusions"] == 0 and d["stops"] == 0 and d["hmi_epochs"] == 0
    assert d["epochs"] == len(res.t) and res.hpl.shape == res.t.shape
    # The result's arrays are those the summary's figures came from (they were once shifted by one field).
    stats = integrity_stats(res.hpl, res.horizontal_error, res.alert_limit).to_dict()
    assert {k: d[k] for k in stats} == stats
    assert res.fault_events == [] and np.all((res.speed_scale >= 0) & (res.speed_scale <= 1))
    write_outputs(res, tmp_path)
    rows = (tmp_path / "integrity.csv").read_text().splitlines()
    assert rows[0] == "t,hpl_m,alert_limit_m,h_error_m,speed_scale" and len(rows) == len(res.t) + 1
    config = json.loads((tmp_path / "summary.json").read_text())["config"]["navigator"]
    assert config["defences"]["raim"] is True
    # Off: no defences key, no integrity.csv, the config as before.
    off = run_episode(load_scenario(BATTLEFIELD), dataclasses.replace(on, navigator=NavigatorConfig()))
    assert "defences" not in off.summary.to_dict() and "defences" not in off.summary.config["navigator"]


def test_recording_has_the_protection_level_and_the_defence_log(tmp_path):
    import subprocess
    import sys

    from test_recording import _temporal_rows

    from secnav.episode import configure_scenario
    from secnav.recording import Recorder

    scenario = load_scenario(BATTLEFIELD)
    from secnav.estimation.integrity import IntegrityConfig

    # A fail-safe that slows down early (at a tenth of the alert limit), so that the 6 s have events to log.
    defences = dataclasses.replace(DefenceConfig.parse("on"), integrity_config=IntegrityConfig(slow_fraction=0.1))
    nav = NavigatorConfig(defences=defences)
    cfg = EpisodeConfig(path_id="pc1-p1", perception="model", time_limit_s=6.0, navigator=nav)
    configured = configure_scenario(scenario, cfg)
    rrd = tmp_path / "ep.rrd"
    rec = Recorder(configured, build_safe_path(configured.path("pc1-p1")), rig_calibration(configured), record_path=rrd)
    s = run_episode(scenario, cfg, recorder=rec).summary
    out = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    _, rows = _temporal_rows(rrd)
    assert rows["integrity/hpl_m", "Scalars:scalars"] == s.ticks
    assert rows["integrity/alert_limit_m", "Scalars:scalars"] == s.ticks
    d = s.defences
    assert d["slowdowns"] >= 1
    kinds = (
        "slowdowns",
        "stops",
        "resumes",
        "look_arounds",
        "raim_detections",
        "monitor_exclusions",
        "gate_faults",
        "scale_detections",
    )
    assert rows["log/defences", "TextLog:text"] == sum(d[k] for k in kinds)
    assert rows["world/defences/slow_down", "Points3D:positions"] == d["slowdowns"]


def test_a_ramped_spoof_seen_late_is_blamed_on_the_right_landmark():
    # pc3-p1, c04-chimney creeping at 0.5 m/s from 5 s: only 3 landmarks are in view until ~9.6 s, so nothing tests
    # it until it is 2.3 m off; then a good landmark's leave-one-out NIS (its references include the chimney) is as
    # large as the chimney's. Blaming the frame's largest NIS declared c04-hangar in 2 of these 5 trials (the
    # robustness sweep's first 5 seeds); blaming the landmark whose removal leaves the most consistent fit does not.
    from secnav.sweep import trial_seeds

    scenario = load_scenario(BATTLEFIELD)
    nav = NavigatorConfig(defences=DefenceConfig.parse("on"))
    for seed in trial_seeds(0, 5):
        cfg = EpisodeConfig(
            path_id=PATH,
            perception="model",
            seed=seed,
            time_limit_s=12.0,
            navigator=nav,
            faults=("spoof_ramp=0.5,at=5",),
        )
        res = run_episode(scenario, cfg)
        assert [e["landmark"] for e in res.summary.defences["excluded_landmarks"]] == ["c04-chimney"], seed


def _baseline_error_episode(defences: str, seed: int = 0):
    cfg = EpisodeConfig(
        path_id=PATH,
        perception="model",
        seed=seed,
        time_limit_s=20.0,
        navigator=NavigatorConfig(defences=DefenceConfig.parse(defences)),
        faults=("baseline_error=1.05",),
    )
    return run_episode(load_scenario(BATTLEFIELD), cfg)


def test_the_range_scale_defence_recalibrates_a_stereo_baseline_error():
    # The rig's true baseline is 1.05 x its calibration: every range 1/1.05 of the truth. Without the scale
    # defence the monitor blames good landmarks (it looks for one at odds with the others) and the estimate is
    # metres off; with it the scale is found in the first second, the ranges are corrected and nothing is excluded.
    on = _baseline_error_episode("raim,monitor,gate,integrity,scale")
    d = on.summary.defences
    rs = d["range_scale"]
    assert d["scale_detections"] == 1 and rs["declared_t_s"] <= 2.0
    assert rs["applied"] == pytest.approx(1 / 1.05, rel=0.01)
    assert d["excluded_landmarks"] == [] and d["hmi_epochs"] == 0
    after = on.t > rs["declared_t_s"] + 0.5
    assert float(on.horizontal_error[after].max()) < 0.6
    off = _baseline_error_episode("raim,monitor,gate,integrity")
    assert off.summary.defences["excluded_landmarks"] != []  # good landmarks declared moved
    assert float(off.horizontal_error[after].max()) > 2 * float(on.horizontal_error[after].max())


def test_the_range_scale_defence_is_silent_on_a_clean_run_and_a_spoof():
    clean = run_episode(
        load_scenario(BATTLEFIELD),
        EpisodeConfig(
            path_id=PATH,
            perception="model",
            time_limit_s=20.0,
            navigator=NavigatorConfig(defences=DefenceConfig.parse("scale")),
        ),
    )
    d = clean.summary.defences
    assert d["scale_detections"] == 0 and d["range_scale"]["applied"] == 1.0 and d["range_scale"]["frames_used"] > 50
    nav, _, _, _ = _spoofed_episode(DefenceConfig.parse("on"))
    assert nav.defences.summary()["scale_detections"] == 0


def _kidnap_episode(integrity=None, defences: str = "on", seed: int = 0):
    d = DefenceConfig.parse(defences)
    if integrity is not None:
        d = dataclasses.replace(d, integrity_config=integrity)
    cfg = EpisodeConfig(
        path_id=PATH,
        perception="model",
        seed=seed,
        navigator=NavigatorConfig(defences=d),
        faults=("kidnap=5,at=15",),
    )
    return run_episode(load_scenario(BATTLEFIELD), cfg)


def test_a_kidnapped_rover_is_released_by_consistent_fixes_and_reaches_the_goal():
    # Carried 5 m at 15 s: the gate refuses the fixes, the EKF re-initialises onto them, and the separation from the
    # abandoned estimate holds the rover stopped. Fixes from >= 4 landmarks that RAIM finds consistent, with the
    # range scale monitored and the filter consistent with them, exclude the other hypothesis (the fixes are
    # faulty): the separation is released and the rover drives on. Never releasing (the first version) ends
    # stopped, safely, short of the goal.
    for seed in (0, 1):
        res = _kidnap_episode(seed=seed)
        d = res.summary.defences
        assert res.summary.status == "goal" and res.summary.metrics.inside_fraction == 1.0, seed
        assert d["separation_releases"] >= 1 and d["hmi_epochs"] == 0
    kept = _kidnap_episode(IntegrityConfig(release_fixes=0))
    assert kept.summary.status == "safe_stop" and kept.summary.defences["separation_releases"] == 0
    # Without the range-scale monitor a common-mode scale error could not be ruled out: never released.
    unscaled = _kidnap_episode(defences="raim,monitor,gate,integrity")
    assert unscaled.summary.status == "safe_stop" and unscaled.summary.defences["separation_releases"] == 0


def _release_rig(**integrity):
    """A DefenceState after a re-initialisation, and one capture's worth of inputs to feed it."""
    from secnav.defences import DefenceState
    from secnav.perception.identification import LandmarkRef
    from secnav.perception.raim import RaimOutcome
    from secnav.perception.stereo import RangeBearing

    refs = [LandmarkRef(f"L{i}", "tank", p) for i, p in enumerate([(30, 5), (25, -12), (40, 20), (35, -3)])]
    pairs = [
        (lm, RangeBearing(math.hypot(*lm.position), math.atan2(lm.position[1], lm.position[0]), 0, 1, 0.2))
        for lm in refs
    ]
    config = dataclasses.replace(
        DefenceConfig.parse("raim,monitor,gate,integrity,scale"), integrity_config=IntegrityConfig(**integrity)
    )
    d = DefenceState(config, refs, (0.0, 0.0))
    d.gate(0.0, True, 4.0, reinitialised=True, prior=np.array([0.0, 4.0]))
    assert d.fault_bias.abandoned_xy is not None
    state = np.array([0.0, 0.0, 0.0, 0.0])

    count = [0]

    def capture(t, n=4, detected=False, nis=2.0, accepted=True, bias=False):
        """One capture whose fix has the given NIS: whitened innovations of alternating sign (unbiased), or all
        alike (``bias``)."""
        d.raim(t, RaimOutcome(1.0, 2, 13.8, detected))
        d.rescale(t, state, pairs)
        d.fix_landmarks(n)
        count[0] += 1
        sign = 1.0 if bias or count[0] % 2 else -1.0
        w = None if math.isnan(nis) else sign * np.full(2, math.sqrt(nis / 2))
        d.gate(t, accepted, 0.1, False, None, w)
        return d.fault_bias.abandoned_xy is None

    return d, capture


def test_the_separation_is_released_after_exactly_release_fixes_consistent_fixes():
    d, capture = _release_rig(release_fixes=10)
    assert [capture(0.2 * i) for i in range(1, 11)] == [False] * 9 + [True]
    assert d.counts["separation_releases"] == 1 and [e.kind for e in d.events][-1] == "release"


@pytest.mark.parametrize("bad", [{"n": 3}, {"detected": True}, {"accepted": False}, {"nis": float("nan")}])
def test_a_fix_that_cannot_confirm_restarts_the_count(bad):
    _, capture = _release_rig(release_fixes=10)
    for i in range(1, 10):
        assert not capture(0.2 * i)
    assert not capture(2.0, **bad)  # the tenth: from 3 landmarks, inconsistent, refused or without a NIS
    assert [capture(2.0 + 0.2 * i) for i in range(1, 11)] == [False] * 9 + [True]


def test_fixes_the_filter_is_not_consistent_with_do_not_release():
    # Their summed NIS must stay below chi2.ppf(0.999, 2 n) (45.3 for 10 fixes): just above it, never; just
    # below it, at the tenth.
    from scipy.stats import chi2

    threshold = chi2.isf(1e-3, 20)
    _, capture = _release_rig(release_fixes=10)
    assert not any(capture(0.2 * i, nis=threshold / 10 + 0.01) for i in range(1, 31))
    _, capture = _release_rig(release_fixes=10)
    assert [capture(0.2 * i, nis=threshold / 10 - 0.01) for i in range(1, 11)][-1]


def test_fixes_whose_innovations_stay_on_one_side_do_not_release():
    # A slip patch: each fix is fine alone (NIS 1.62, the 10 sum to 16 < 45.3) but all are off the same way: the
    # mean whitened innovation, n |w|^2 = 16.2 against chi2.ppf(0.999, 2) = 13.8, says the filter is biased.
    _, capture = _release_rig(release_fixes=10)
    assert not any(capture(0.2 * i, nis=1.62, bias=True) for i in range(1, 31))
    _, capture = _release_rig(release_fixes=10)
    assert [capture(0.2 * i, nis=1.62) for i in range(1, 11)][-1]  # the same sizes, alternating: released


def test_the_whitened_innovation_has_the_nis_as_its_squared_length():
    from secnav.defences import whitened_innovation

    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=(2, 2)), rng.normal(size=(2, 2))
        P = np.zeros((4, 4))
        P[:2, :2] = a @ a.T + 0.01 * np.eye(2)
        R = b @ b.T + 0.01 * np.eye(2)
        xy, prior = rng.normal(size=2), rng.normal(size=4)
        w = whitened_innovation(xy, prior, P, R)
        y = xy - prior[:2]
        assert float(w @ w) == pytest.approx(float(y @ np.linalg.solve(P[:2, :2] + R, y)), rel=1e-9)
    assert whitened_innovation((1.0, 0.0), (0.0, 0.0), np.zeros((4, 4)), -np.eye(2)) is None
