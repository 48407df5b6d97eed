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
    from secnav.description.scenario import ScenarioError, load_scenario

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

    from secnav.description.scenario import load_scenario
    from secnav.files import write_png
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


def _cmd_run(args: argparse.Namespace) -> int:
    from secnav.description.scenario import load_scenario
    from secnav.episode import EpisodeConfig, print_progress, run_episode, write_outputs

    scenario = load_scenario(args.scenario)
    if args.path is not None:
        scenario.path(args.path)  # a clear error for an unknown id, before anything is built
    config = EpisodeConfig(
        path_id=args.path,
        approach=args.approach,
        perception=args.perception,
        seed=args.seed,
        resolution=args.resolution,
        baseline_m=args.baseline,
        time_limit_s=args.time_limit,
    )
    recorder = None
    if args.record or args.connect:
        from secnav.episode import configure_scenario, rig_calibration
        from secnav.guidance.safe_path import build_safe_path
        from secnav.recording import Recorder

        configured = configure_scenario(scenario, config)
        path = configured.path(args.path) if args.path else configured.safe_paths[0]
        recorder = Recorder(
            configured,
            build_safe_path(path),
            rig_calibration(configured),
            record_path=args.record,
            connect=args.connect,
            recording_id=f"{configured.name}/{path.id}/{args.approach}/{args.perception}/seed{args.seed}",
        )
    result = run_episode(
        scenario,
        config,
        scenario_file=args.scenario,
        recorder=recorder,
        progress=None if args.quiet else print_progress,
    )
    out = write_outputs(result, args.out)
    s = result.summary
    print(
        f"{s['path']} ({s['approach']}, {s['perception']}, seed {s['seed']}): {s['status']}, "
        f"reached_goal {s['reached_goal']}, inside {s['inside_fraction']:.3f}, min margin {s['min_margin_m']:.2f} m, "
        f"hazard intrusions {s['hazard_intrusions']}"
    )
    print(
        f"  ADE {s['ade_m']:.3f} m, FDE {s['fde_m']:.3f} m, length error {s['length_error_pct']:.2f} %, "
        f"APE rmse {s['ape_rmse_m']:.3f} m, fixes {s['fixes']}/{s['captures']}, "
        f"{s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s ({s['real_time_factor']:.1f}x)"
    )
    print(f"  {out / 'summary.json'}")
    if args.record:
        print(f"  {args.record}")
    return 0 if s["status"] in ("goal",) else 1


def _cmd_view(args: argparse.Namespace) -> int:
    from secnav.recording import view

    return view(args.file)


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

    p = sub.add_parser("run", help="drive one closed-loop episode along a safe path")
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--path", default=None, help="safe path id (default: the first)")
    p.add_argument("--approach", choices=["ekf", "lanbloc"], default="ekf")
    p.add_argument("--perception", choices=["rendered", "model"], default="rendered")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baseline", type=float, default=None, help="stereo baseline in metres")
    p.add_argument("--resolution", type=parse_resolution, default=None, help="WxH, e.g. 640x480")
    p.add_argument("--time-limit", type=float, default=None, help="simulated seconds (default: from the path)")
    p.add_argument("--record", default=None, help="write a Rerun recording (.rrd)")
    p.add_argument("--connect", nargs="?", const=True, default=None, help="stream to a running Rerun viewer [URL]")
    p.add_argument("--out", default="out/run")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("view", help="open a Rerun recording in the viewer (or say how, when headless)")
    p.add_argument("file")
    p.set_defaults(func=_cmd_view)

    from secnav import datagen

    p = sub.add_parser("dataset", help="render an auto-labelled YOLO dataset (boxes from segmentation)")
    datagen.add_arguments(p)
    p.set_defaults(func=datagen.run)

    from secnav import perception_eval

    p = sub.add_parser("eval-perception", help="measure LanBLoc on rendered views (perception.json + plot)")
    perception_eval.add_eval_arguments(p)
    p.set_defaults(func=perception_eval.run_eval)

    p = sub.add_parser("calibrate-sensor", help="fit the model-perception sensor model from rendered views")
    perception_eval.add_calibrate_arguments(p)
    p.set_defaults(func=perception_eval.run_calibrate)

    from secnav import detector_training

    p = sub.add_parser("train-detector", help="train the YOLO landmark detector offline and export it to ONNX")
    detector_training.add_arguments(p)
    p.set_defaults(func=detector_training.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Headless defaults, set before anything imports mujoco or numpy (see secnav/world/__init__.py
    # and the Makefile); values the user set are kept.
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from secnav.description.scenario import ScenarioError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, CliError, ValueError) as err:
        print(f"secnav {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
