"""The ``secnav`` command."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "sim" / "scenes" / "battlefield.yaml"


class CliError(Exception):
    """A bad command-line input: printed as one line, exit status 2."""


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected WxH such as 640x480, got {text!r}") from err
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"resolution {w}x{h} outside 16..4096 pixels per side")
    return w, h


def _cmd_check(args: argparse.Namespace) -> int:
    from secnav.scenario import ScenarioError, load_scenario

    try:
        s = load_scenario(args.file)
    except ScenarioError as err:
        print(f"invalid: {err}")
        return 1
    classes = sorted({p.path_class for p in s.safe_paths})
    print(
        f"valid: {args.file}: scenario {s.name!r}, {len(s.landmarks)} landmarks, {len(s.hazards)} hazards, "
        f"{len(s.obstacles)} obstacles, {len(s.safe_paths)} safe paths in classes {classes}"
    )
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    import dataclasses

    import mujoco
    import numpy as np

    from secnav.files import write_png
    from secnav.scenario import load_scenario
    from secnav.world.build import build_world, start_qpos
    from secnav.world.stereo_rig import StereoRig

    scenario = load_scenario(args.scenario)
    camera = scenario.camera
    if args.resolution:
        camera = dataclasses.replace(camera, resolution=args.resolution)
    if args.baseline is not None:
        camera = dataclasses.replace(camera, baseline_m=args.baseline)
    scenario = dataclasses.replace(scenario, camera=camera)
    path = scenario.path(args.path) if args.path else scenario.safe_paths[0]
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="secnav", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("check", help="validate a scenario file and print a verdict")
    p.add_argument("file")
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser("render", help="render the stereo pair at the start of a safe path")
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--path", default=None, help="safe path id (default: the first)")
    p.add_argument("--resolution", type=parse_resolution, default=None, help="WxH, e.g. 640x480")
    p.add_argument("--baseline", type=float, default=None, help="stereo baseline in metres")
    p.add_argument("--out", default="out/render")
    p.set_defaults(func=_cmd_render)

    from secnav import datagen

    p = sub.add_parser("dataset", help="render an auto-labelled YOLO dataset (boxes from segmentation)")
    datagen.add_arguments(p)
    p.set_defaults(func=datagen.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Headless defaults, set before anything imports mujoco or numpy (see secnav/world/__init__.py
    # and the Makefile); values the user set are kept.
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from secnav.scenario import ScenarioError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, CliError, ValueError) as err:
        print(f"secnav {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
