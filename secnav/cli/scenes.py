"""``secnav check`` (validate a scenario) and ``secnav render`` (the stereo pair at a path's start)."""

from __future__ import annotations

import argparse
from pathlib import Path

from secnav.cli.common import BASELINE, add_scenario_argument, check_path_ids, output_dir, parse_resolution
from secnav.description.messages import one_line


def _cmd_check(args: argparse.Namespace) -> int:
    from secnav.description.resources import scenes
    from secnav.description.scenario import ScenarioError, load_scenario

    status = 0
    for file in args.file or [str(p) for p in scenes()]:
        try:
            s = load_scenario(file)
        except ScenarioError as err:
            print(f"invalid: {err}")
            status = 1
            continue
        classes = sorted({p.path_class for p in s.safe_paths})
        print(
            f"valid: {one_line(file)}: scenario {s.name!r}, {len(s.landmarks)} landmarks, {len(s.hazards)} hazards, "
            f"{len(s.obstacles)} obstacles, {len(s.safe_paths)} safe paths in classes {classes}"
        )
    return status


def _cmd_render(args: argparse.Namespace) -> int:
    import dataclasses

    from secnav.description.scenario import load_scenario

    scenario = load_scenario(args.scenario)  # its errors, and the path id's, before the simulator is imported
    check_path_ids(scenario, [] if args.path is None else [args.path])
    path = scenario.safe_paths[0] if args.path is None else scenario.path(args.path)

    import mujoco
    import numpy as np

    from secnav.files import write_png
    from secnav.world.build import build_world, start_qpos
    from secnav.world.stereo_rig import StereoRig

    camera = scenario.camera
    if args.resolution:
        camera = dataclasses.replace(camera, resolution=args.resolution)
    if args.baseline is not None:
        camera = dataclasses.replace(camera, baseline_m=args.baseline)
    scenario = dataclasses.replace(scenario, camera=camera)
    world = build_world(scenario)
    data = mujoco.MjData(world.model)
    data.qpos[:] = start_qpos(world.model, scenario, path.start_pose)
    mujoco.mj_forward(world.model, data)
    out = Path(args.out)
    with StereoRig(world.model) as rig:
        left, right = rig.render(data)
        depth = rig.render_depth(data)
    finite = np.clip(depth, 0.0, scenario.camera.max_range_m)
    depth_img = (255 * (1.0 - finite / scenario.camera.max_range_m)).astype(np.uint8)
    for name, img in (("left.png", left), ("right.png", right), ("depth.png", depth_img)):
        write_png(out / name, img)
    print(
        f"rendered {scenario.name!r} from the start of path {path.id!r} "
        f"at {rig.width}x{rig.height}, baseline {camera.baseline_m} m"
    )
    for name in ("left.png", "right.png", "depth.png"):
        print(f"  {out / name}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate scenario files and print a verdict for each")
    p.add_argument("file", nargs="*", help="scenario files (default: every scene shipped with secnav)")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("render", help="render the stereo pair at the start of a safe path")
    add_scenario_argument(p)
    p.add_argument("--path", default=None, help="safe path id (default: the first)")
    p.add_argument("--resolution", type=parse_resolution, default=None, help="WxH, e.g. 640x480")
    p.add_argument("--baseline", type=BASELINE, default=None, help="stereo baseline in metres (0.02..2)")
    p.add_argument("--out", type=output_dir, default="out/render")
    p.set_defaults(func=_cmd_render)
