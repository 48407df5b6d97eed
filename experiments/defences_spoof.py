"""A landmark moved after the map was issued, staged without the fault module: defences off against on.

    .venv/bin/python experiments/defences_spoof.py [--path pc3-p1] [--landmarks ID,ID,...] [--moves 3,15]
        [--approach ekf] [--seed 0] [--out out/defences_spoof]

The world (MuJoCo) and the sensor model's visibility and ranges see the landmark moved east by each distance; the
map the navigator carries, and the identification the sensor model runs against it, have it where it was (a
``Scenario`` copy with one landmark moved). Model perception. ``--landmarks`` default: the three landmarks the clean
run's fixes used most. Prints and writes ``OUT/table.md``: status, inside fraction, APE max and RMSE, and what the
defences did (RAIM detections / exclusions / flags, monitor exclusions with their time, gate refusals, stops).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.defences import DefenceConfig, lanbloc_config
from secnav.description.resources import DEFAULT_SCENARIO, SENSOR_MODEL
from secnav.description.scenario import Scenario, load_scenario
from secnav.env import EnvConfig, make_env, true_pose
from secnav.episode import rig_calibration
from secnav.files import atomic_write_text
from secnav.guidance.safe_path import build_safe_path
from secnav.navigator import Navigator, NavigatorConfig
from secnav.perception.identification import LandmarkIdentifier
from secnav.perception.sensor_model import SensorModel, load_sensor_model
from secnav.sensors import ModelSensor
from secnav.world.build import build_world


def moved(scenario: Scenario, lm_id: str, dx: float) -> Scenario:
    lms = tuple(
        dataclasses.replace(lm, position=(lm.position[0] + dx, lm.position[1])) if lm.id == lm_id else lm
        for lm in scenario.landmarks
    )
    return dataclasses.replace(scenario, landmarks=lms)


def episode(mapped: Scenario, truth: Scenario, path_id: str, approach: str, defences: DefenceConfig, seed: int) -> dict:
    """One closed-loop episode in the ``truth`` world with the ``mapped`` map (see the module docstring)."""
    path = mapped.path(path_id)
    geometry = build_safe_path(path)
    rng = np.random.default_rng(np.random.SeedSequence([mapped.seed, seed]))
    world = build_world(truth)
    config = lanbloc_config(mapped, defences)
    model = SensorModel(truth, load_sensor_model(SENSOR_MODEL), rig_calibration(truth), config)
    model.identifier = LandmarkIdentifier.from_scenario(mapped, config)
    sensor = ModelSensor(model, rng)
    limit = 2 * path.length_m / (0.8 * mapped.rover.limits.v_max) + 60
    env = make_env(truth, EnvConfig(path_id=path.id, time_limit_s=limit), rng, world, sensor)
    nav = Navigator(mapped, geometry, path.start_pose, None, NavigatorConfig(approach=approach, defences=defences))
    timestep, truth_xy, est_xy, used = env.reset(), [], [], collections.Counter()
    try:
        while True:
            truth_xy.append(true_pose(env.physics)[:2])
            action = nav.act(timestep.observation)
            est_xy.append(nav.estimate[:2].copy())
            if sensor.last_result is not None:
                used.update(sensor.last_result.landmarks_used)
            if nav.done or timestep.last():
                break
            timestep = env.step(action)
    finally:
        env.close()
    t, e = np.array(truth_xy), np.array(est_xy)
    err = np.hypot(*(t - e).T)
    status = nav.status if nav.status != "running" else ("tipped" if timestep.discount == 0.0 else "timeout")
    return {
        "status": status,
        "inside": float(np.mean(geometry.contains(t))),
        "ape_max": float(err.max()),
        "ape_rmse": float(np.sqrt(np.mean(err**2))),
        "defences": nav.defences.summary(),
        "used": used,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--path", default="pc3-p1")
    p.add_argument("--landmarks", default=None)
    p.add_argument("--moves", default="3,15", help="metres east, comma-separated")
    p.add_argument("--approach", default="ekf", choices=["ekf", "lanbloc", "ekf-landmarks"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out/defences_spoof")
    args = p.parse_args(argv)
    mapped = load_scenario(args.scenario)
    clean = episode(mapped, mapped, args.path, args.approach, DefenceConfig(), args.seed)
    ids = args.landmarks.split(",") if args.landmarks else [i for i, _ in clean["used"].most_common(3)]
    lines = [
        "| landmark | moved m | defences | status | inside | APE max m | APE rmse m | RAIM det / excl / flag | "
        "monitor exclusions | gate refused | stops |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for lm in ids:
        for d in (float(v) for v in args.moves.split(",")):
            for de in ("off", "on"):
                r = episode(mapped, moved(mapped, lm, d), args.path, args.approach, DefenceConfig.parse(de), args.seed)
                c = r["defences"]
                excl = ", ".join(f"{x['landmark']} at {x['t_s']:.1f} s" for x in c["excluded_landmarks"]) or "-"
                lines.append(
                    f"| {lm} | {d:g} | {de} | {r['status']} | {r['inside']:.3f} | {r['ape_max']:.2f} | "
                    f"{r['ape_rmse']:.2f} | {c['raim_detections']} / {c['raim_exclusions']} / {c['raim_flagged']} | "
                    f"{excl} | {c['gate_rejections']} | {c['stops']} |"
                )
                print(lines[-1], flush=True)
    cmd = "experiments/defences_spoof.py " + " ".join(argv if argv is not None else sys.argv[1:])
    head = f"`{cmd}`: path {args.path}, approach {args.approach}, model perception, seed {args.seed}\n\n"
    atomic_write_text(Path(args.out) / "table.md", head + "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
