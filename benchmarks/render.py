"""Physics steps per second and stereo pairs per second on the default battlefield.

    .venv/bin/python benchmarks/render.py [--scenario FILE] [--pairs N] [--seconds S]

Targets on a 2-core CPU machine (Mesa llvmpipe): >= 50 pairs/s at 640x480, physics >= 200x real time.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.env import EnvConfig, make_env
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

RESOLUTIONS = ((320, 240), (640, 480), (1280, 720))


def bench_physics(scenario, seconds: float) -> dict:
    import mujoco  # after secnav: secnav/__init__.py sets MUJOCO_GL

    world = build_world(scenario)
    model, data = world.model, mujoco.MjData(world.model)
    path = scenario.safe_paths[0]
    data.qpos[:] = start_qpos(model, scenario, path.start_pose)
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(0)
    n = scenario.timing.substeps
    ticks = round(seconds / scenario.timing.control_dt)
    t0 = time.perf_counter()
    for _ in range(ticks):
        data.ctrl[:] = world.rover.max_wheel_speed * rng.uniform(0.2, 1.0, 2)
        mujoco.mj_step(model, data, nstep=n)
    wall = time.perf_counter() - t0
    steps = ticks * n
    return {"steps_per_s": steps / wall, "realtime_x": data.time / wall, "us_per_step": 1e6 * wall / steps}


def bench_env(scenario, seconds: float) -> dict:
    env = make_env(scenario, EnvConfig(path_id=scenario.safe_paths[0].id))
    env.reset()
    ticks = round(seconds / scenario.timing.control_dt)
    t0 = time.perf_counter()
    for _ in range(ticks):
        env.step(np.array([6.0, 6.5]))
    wall = time.perf_counter() - t0
    env.close()
    return {"realtime_x": ticks * scenario.timing.control_dt / wall}


def bench_render(scenario, resolution: tuple[int, int], pairs: int) -> dict:
    import mujoco  # after secnav: secnav/__init__.py sets MUJOCO_GL

    sc = dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, resolution=resolution))
    world = build_world(sc)
    model, data = world.model, mujoco.MjData(world.model)
    path = sc.safe_paths[0]
    pts = np.asarray(path.points)
    with StereoRig(model) as rig:

        def pose(i):
            # Walk along the path so the views change as they would in an episode.
            k = i % (len(pts) - 1)
            a, b = pts[k], pts[k + 1]
            p = a + (b - a) * ((i % 7) / 7)
            return float(p[0]), float(p[1]), float(np.arctan2(*(b - a)[::-1]))

        for i in range(3):  # warm-up: first renders upload textures
            data.qpos[:] = start_qpos(model, sc, pose(i))
            mujoco.mj_forward(model, data)
            rig.render(data)
        t_rgb = 0.0
        for i in range(pairs):
            data.qpos[:] = start_qpos(model, sc, pose(i))
            mujoco.mj_forward(model, data)
            t0 = time.perf_counter()
            rig.render(data)
            t_rgb += time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(max(pairs // 4, 5)):
            rig.render_depth(data)
        t_depth = (time.perf_counter() - t0) / max(pairs // 4, 5)
    return {"pairs_per_s": pairs / t_rgb, "ms_per_pair": 1e3 * t_rgb / pairs, "ms_per_depth": 1e3 * t_depth}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    ap.add_argument("--pairs", type=int, default=60)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds for the physics benchmark")
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    print(f"scenario {scenario.name}: {len(scenario.landmarks)} landmarks, MUJOCO_GL={os.environ['MUJOCO_GL']}")
    ph = bench_physics(scenario, args.seconds)
    print(
        f"physics  : {ph['steps_per_s']:9.0f} mj_step/s  {ph['us_per_step']:6.1f} us/step  "
        f"{ph['realtime_x']:6.0f}x real time (dt {scenario.timing.physics_dt} s)"
    )
    env = bench_env(scenario, args.seconds / 2)
    print(f"env.step : {env['realtime_x']:6.0f}x real time (dm_control Environment, no images)")
    print(f"{'resolution':>12} {'pairs/s':>9} {'ms/pair':>9} {'ms/depth':>9}")
    for res in RESOLUTIONS:
        r = bench_render(scenario, res, args.pairs)
        print(f"{res[0]:>7}x{res[1]:<4} {r['pairs_per_s']:9.1f} {r['ms_per_pair']:9.1f} {r['ms_per_depth']:9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
