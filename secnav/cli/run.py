"""``secnav run`` (one closed-loop episode), ``secnav view`` (open a recording), ``secnav snapshot`` (picture it)."""

from __future__ import annotations

import argparse
from pathlib import Path

from secnav.cli.common import (
    BASELINE,
    SEED,
    CliError,
    add_defences_argument,
    add_fault_argument,
    add_fix_method_argument,
    add_scenario_argument,
    check_faults,
    check_path_ids,
    input_file,
    integer,
    number,
    output_dir,
    output_file,
    parse_resolution,
)

MAX_TIME_LIMIT_S = 1e5  # simulated seconds: ~28 h of driving, far beyond any path


def _cmd_run_kinematic(args: argparse.Namespace) -> int:
    """``secnav run --world kinematic``: one trial of the kinematic world, the same files but the images."""
    from secnav.description.scenario import load_scenario
    from secnav.episode import write_outputs
    from secnav.guidance.safe_path import build_safe_path
    from secnav.kinematic import KinematicConfig, kinematic_episode, load_profile
    from secnav.plots import plot_trajectory

    for flag, value in (
        ("--perception rendered", args.perception == "rendered"),
        ("--approach ekf-landmarks", args.approach == "ekf-landmarks"),
        ("--record", args.record),
        ("--connect", args.connect),
        ("--baseline", args.baseline is not None),
        ("--resolution", args.resolution is not None),
        ("--fault", bool(args.faults)),
        ("--defences", args.defences.any),
        (f"--fix-method {args.fix_method}", args.fix_method != "trilateration"),
    ):
        if value:
            raise CliError(
                f"{flag}: not available with --world kinematic (no images, no simulator; docs/experiments.md)"
            )
    scenario = load_scenario(args.scenario)
    if args.path is not None:
        check_path_ids(scenario, [args.path])
    try:
        profile = load_profile(args.profile)
    except (FileNotFoundError, ValueError) as err:
        raise CliError(f"--profile {args.profile}: {err}") from None
    config = KinematicConfig(path_id=args.path, approach=args.approach, profile=profile, time_limit_s=args.time_limit)
    result = kinematic_episode(scenario, config, args.seed, scenario_file=args.scenario)
    out = write_outputs(result, args.out)
    s = result.summary.to_dict()
    path = scenario.path(s["path"])
    title = (
        f"{s['path']} ({s['approach']}, kinematic, seed {s['seed']}): {s['status']}, APE rmse {s['ape_rmse_m']:.3f} m"
    )
    plot_trajectory(
        scenario, build_safe_path(path), result.truth, result.estimate, result.fix, out / "trajectory.png", title=title
    )
    print(
        f"{s['path']} ({s['approach']}, kinematic {profile.name}, seed {s['seed']}): {s['status']}, "
        f"reached_goal {s['reached_goal']}, inside {s['inside_fraction']:.3f}, min margin {s['min_margin_m']:.2f} m"
    )
    print(
        f"  ADE {s['ade_m']:.3f} m, FDE {s['fde_m']:.3f} m, length error {s['length_error_pct']:.2f} %, "
        f"APE rmse {s['ape_rmse_m']:.3f} m, fixes {s['fixes']}/{s['captures']}, {s['sim_time_s']:.1f} s simulated"
    )
    print(f"  {out / 'summary.json'}, {out / 'trajectory.png'}")
    return 0 if s["status"] == "goal" else 1


def _cmd_run(args: argparse.Namespace) -> int:
    if args.world == "kinematic":
        return _cmd_run_kinematic(args)
    if args.approach == "oracle":
        raise CliError("--approach oracle: only in the kinematic world (the navigator never sees the truth)")
    if args.profile != "calibrated":
        raise CliError(f"--profile {args.profile}: noise profiles are for --world kinematic")
    from secnav.description.scenario import load_scenario

    args.perception = args.perception or "rendered"
    # The options are checked (argparse types); the scenario and the path id next, before the simulator is imported.
    scenario = load_scenario(args.scenario)
    if args.path is not None:
        check_path_ids(scenario, [args.path])
    faults = check_faults(args.faults, scenario)
    from secnav.episode import EpisodeConfig, print_progress, run_episode, write_outputs
    from secnav.navigator import NavigatorConfig

    config = EpisodeConfig(
        path_id=args.path,
        approach=args.approach,
        perception=args.perception,
        seed=args.seed,
        resolution=args.resolution,
        baseline_m=args.baseline,
        time_limit_s=args.time_limit,
        faults=faults,
        navigator=NavigatorConfig(approach=args.approach, defences=args.defences, fix_method=args.fix_method),
    )
    from secnav.episode import configure_scenario
    from secnav.guidance.safe_path import build_safe_path

    configured = configure_scenario(scenario, config)
    path = configured.path(args.path) if args.path else configured.safe_paths[0]
    geometry = build_safe_path(path)
    recorder = None
    if args.record or args.connect:
        from secnav.episode import rig_calibration
        from secnav.recording import Recorder

        recorder = Recorder(
            configured,
            geometry,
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
    s, m = result.summary, result.summary.metrics
    from secnav.plots import plot_trajectory

    title = f"{s.path} ({s.approach}, {s.perception}, seed {s.seed}): {s.status}, APE rmse {m.ape_rmse_m:.3f} m"
    plot_trajectory(
        configured, geometry, result.truth, result.estimate, result.fix, out / "trajectory.png", title=title
    )
    rtf = f"{s.real_time_factor:.1f}x" if s.real_time_factor is not None else "-"
    print(
        f"{s.path} ({s.approach}, {s.perception}, seed {s.seed}): {s.status}, "
        f"reached_goal {m.reached_goal}, inside {m.inside_fraction:.3f}, min margin {m.min_margin_m:.2f} m, "
        f"hazard intrusions {m.hazard_intrusions}"
    )
    print(
        f"  ADE {m.ade_m:.3f} m, FDE {m.fde_m:.3f} m, length error {m.length_error_pct:.2f} %, "
        f"APE rmse {m.ape_rmse_m:.3f} m, fixes {s.fixes}/{s.captures}, "
        f"{s.sim_time_s:.1f} s simulated in {s.wall_time_s:.1f} s ({rtf})"
    )
    for f in s.faults:
        since = "never active" if f["active_from_s"] is None else f"active from {f['active_from_s']:.1f} s"
        effect = ", ".join(f"{k} {v}" for k, v in f["effect"].items())
        print(f"  fault {f['spec']}: {since}" + (f"; {effect}" if effect else ""))
    if s.defences is not None:
        d = s.defences
        print(
            f"  defences {','.join(d['enabled'])}: RAIM {d['raim_detections']} detections, {d['raim_exclusions']} "
            f"exclusions, {d['raim_flagged']} flagged; monitor {d['monitor_exclusions']} exclusions; gate "
            f"{d['gate_rejections']} refused; {d['slowdowns']} slow-downs, {d['stops']} stops; availability "
            f"{d['availability']:.3f}, MI {d['mi_epochs']}, HMI {d['hmi_epochs']} of {d['epochs']} epochs"
        )
    print(f"  {out / 'summary.json'}, {out / 'trajectory.png'}")
    if args.record:
        print(f"  {args.record}")
    return 0 if s.status == "goal" else 1


def _cmd_view(args: argparse.Namespace) -> int:
    from secnav.recording import view

    return view(args.file, web=args.web, web_port=args.web_port, grpc_port=args.grpc_port)


positive_port = integer(1, 65535)  # a TCP port


def grpc_url(text: str) -> str:
    """A Rerun viewer's gRPC URL, ``rerun+http://HOST:PORT/proxy``."""
    if not text.startswith(("rerun+http://", "rerun+https://")) or not text.isprintable() or len(text) > 2048:
        raise argparse.ArgumentTypeError(
            f"expected a Rerun URL such as rerun+http://127.0.0.1:9876/proxy, got {text[:80]!r}"
        )
    return text


def _parse_size(text: str) -> tuple[int, int]:
    """``WxH`` of the viewer window in logical points, each side in 320..4096."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected WxH such as 1600x900, got {text[:80]!r}") from err
    if not (320 <= w <= 4096 and 320 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size {w}x{h} outside 320..4096 points per side")
    return w, h


def _cmd_snapshot(args: argparse.Namespace) -> int:
    from secnav.snapshot import SnapshotError, snapshot

    out = args.out or str(Path(args.file).with_suffix(".png"))
    try:
        output_file(out)
    except argparse.ArgumentTypeError as err:
        raise CliError(f"the default --out: {err}") from err
    try:
        info = snapshot(args.file, out, time_s=args.time, size=args.size, colors=args.colors)
    except (SnapshotError, FileNotFoundError) as err:
        raise CliError(str(err)) from err
    print(f"{info.path}  (sim_time {info.time_s:.1f} s of [{info.start_s:.1f}, {info.end_s:.1f}] s)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="drive one closed-loop episode along a safe path")
    add_scenario_argument(p)
    p.add_argument("--path", default=None, help="safe path id (default: the first)")
    p.add_argument("--world", choices=["physics", "kinematic"], default="physics", help="physics (MuJoCo) or kinematic")
    p.add_argument("--approach", choices=["ekf", "lanbloc", "ekf-landmarks", "dead-reckoning", "oracle"], default="ekf")
    p.add_argument(
        "--perception", choices=["rendered", "model"], default=None, help="default: rendered (kinematic: model)"
    )
    p.add_argument(
        "--profile",
        choices=["calibrated", "paper-noise", "physics-matched"],
        default="calibrated",
        help="kinematic noise",
    )
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--baseline", type=BASELINE, default=None, help="stereo baseline in metres (0.02..2)")
    p.add_argument("--resolution", type=parse_resolution, default=None, help="WxH, e.g. 640x480")
    p.add_argument(
        "--time-limit",
        type=number(0, MAX_TIME_LIMIT_S, open_lo=True, unit="s"),
        default=None,
        help="simulated seconds (default: from the path)",
    )
    add_fault_argument(p)
    add_defences_argument(p)
    add_fix_method_argument(p)
    p.add_argument("--record", type=output_file, default=None, help="write a Rerun recording (.rrd)")
    p.add_argument(
        "--connect", nargs="?", type=grpc_url, const=True, default=None, help="stream to a running Rerun viewer [URL]"
    )
    p.add_argument("--out", type=output_dir, default="out/run")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("view", help="open a Rerun recording in the viewer (or say how, when headless)")
    p.add_argument("file", type=input_file)
    p.add_argument("--web", action="store_true", help="serve it to a browser (rerun --serve-web) and print the URL")
    p.add_argument("--web-port", type=positive_port, default=9090, help="HTTP port of the web viewer (9090)")
    p.add_argument("--grpc-port", type=positive_port, default=9876, help="gRPC port of the data (9876)")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser("snapshot", help="a screenshot of the Rerun viewer showing a recording at a given time")
    p.add_argument("file", type=input_file, help="the recording (.rrd)")
    p.add_argument(
        "--time",
        type=number(0, MAX_TIME_LIMIT_S, unit="s"),
        default=None,
        help="sim_time in seconds (default: the end)",
    )
    p.add_argument("--out", type=output_file, default=None, help="PNG to write (default: FILE with .png)")
    p.add_argument("--size", type=_parse_size, default=(1600, 900), help="viewer window WxH in points (1600x900)")
    p.add_argument(
        "--colors", type=integer(2, 256), default=None, help="palette PNG of N colours (2..256): smaller, for docs"
    )
    p.set_defaults(func=_cmd_snapshot)
