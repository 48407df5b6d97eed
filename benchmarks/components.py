"""CPU time of the model-perception loop's components, one call at a time, on inputs from a real episode.

    .venv/bin/python benchmarks/components.py [--path pc1-p1] [--repeats 12]

Runs one model-perception EKF episode, then replays: the sensor model's observation at every capture's true
pose (one generator, seeded), guidance on every tick's estimate, and an EKF loop of 2000 ticks (predict with the
odometry speed update, a fix every other tick). Prints the fastest repeat's thread CPU time per call, which moves
little with other jobs on a shared machine, and a digest of the outputs, so two trees can be compared for speed
and for identical results (the digests must agree).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from collections.abc import Callable

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.description.resources import DEFAULT_SCENARIO, SENSOR_MODEL
from secnav.description.scenario import load_scenario
from secnav.episode import EpisodeConfig, rig_calibration, run_episode
from secnav.estimation.estimators import make_estimator
from secnav.estimation.motion import MotionLimits
from secnav.guidance.controller import Guidance
from secnav.guidance.safe_path import build_safe_path
from secnav.perception.sensor_model import SensorModel, load_sensor_model


def best_of(fn: Callable[[], object], repeats: int) -> tuple[float, str]:
    """Fastest repeat's thread CPU seconds and a digest of ``repr`` of the result (exact for floats)."""
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.thread_time()
        out = fn()
        best = min(best, time.thread_time() - t0)
    return best, hashlib.sha256(repr(out).encode()).hexdigest()[:16]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--path", default="pc1-p1")
    p.add_argument("--repeats", type=int, default=12)
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    scenario = load_scenario(DEFAULT_SCENARIO)
    episode = run_episode(scenario, EpisodeConfig(path_id=args.path, perception="model"))
    poses = [tuple(float(v) for v in row) for row in episode.truth[:: scenario.capture_every]]
    model = SensorModel(scenario, load_sensor_model(SENSOR_MODEL), rig_calibration(scenario))

    def observe() -> list:
        rng = np.random.default_rng(5)
        out = []
        for pose in poses:
            r = model.observe(pose, rng, prior=pose)
            ids = tuple((o.landmark_id, o.used) for o in r.observations)
            out.append((r.fix.position if r.ok else None, r.heading, r.heading_sigma, ids))
        return out

    limits = MotionLimits.from_limits(scenario.rover.limits)
    est = episode.estimate
    speed = np.r_[0.0, np.hypot(*np.diff(est[:, :2], axis=0).T) / scenario.timing.control_dt]
    states = np.c_[est, speed]
    guidance = Guidance(build_safe_path(scenario.path(args.path)), limits, scenario.timing.control_dt)

    def guide() -> list:
        guidance.reset()
        return [(c.v_desired, c.dtheta, c.safe) for c in map(guidance, states)]

    def ekf() -> bytes:
        e = make_estimator("ekf", (0.0, 0.0, 0.1), limits)
        cov = np.array([[0.04, 0.001], [0.001, 0.05]])
        for i in range(2000):
            e.predict(1.0, 0.01, 0.1, 0.9)
            if i % 2 == 0:
                s = e.state
                e.correct((s[0] + 0.05, s[1] - 0.03), cov, s[2] + 0.001, 0.01)
        return e.state.tobytes() + e.covariance.tobytes()

    for name, fn, calls in (
        ("sensor model observation", observe, len(poses)),
        ("guidance call", guide, len(states)),
        ("EKF tick", ekf, 2000),
    ):
        seconds, digest = best_of(fn, args.repeats)
        print(f"{name:<26}{1e6 * seconds / calls:9.1f} us per call   (outputs {digest})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
