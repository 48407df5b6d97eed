"""``secnav experiment``: sweeps that reproduce the paper's results (``paper-tables``: its Tables I and II;
``fit-paper-noise``: the kinematic world's paper-noise profile; ``fit-process-noise``: its physics-matched
profile, the physics rover's measured process noise) and measure the defences against the faults
(``robustness``)."""

from __future__ import annotations

import argparse
import shlex
import sys
import time

from secnav.cli.common import (
    MAX_SEED,
    SEED,
    CliError,
    add_fault_argument,
    add_fix_method_argument,
    add_scenario_argument,
    check_faults,
    check_path_ids,
    integer,
    number,
    output_dir,
    output_file,
)
from secnav.description.messages import shown

MAX_TRIALS = 1_000_000
MAX_WORKERS = 1024
MAX_TIME_LIMIT_S = 1e5  # as secnav run's --time-limit

WORLDS = ("physics", "kinematic")
PROFILES = ("calibrated", "paper-noise", "physics-matched")  # secnav.kinematic.PROFILES


def _once(items: tuple, text: str) -> tuple:
    """``items`` unless one is listed twice: a sweep with a cell twice is refused by the sweep only after the
    command set it up (`--paths pg-1,pg-1`), and with a message that names no option; here it is refused while
    parsing (tests/test_fuzz_cli.py)."""
    twice = [item for i, item in enumerate(items) if item in items[:i]]
    if twice:
        raise argparse.ArgumentTypeError(f"{shown(twice[0])} is listed twice in {shown(text)}")
    return items


def _ids(text: str) -> tuple[str, ...]:
    ids = tuple(p.strip() for p in text.split(",") if p.strip())
    if not ids:
        raise argparse.ArgumentTypeError(f"expected comma-separated ids such as pc1-p1,pc2-p1, got {shown(text)}")
    return _once(ids, text)


def _cmd_paper_tables(args: argparse.Namespace) -> int:
    from secnav.description.faults import canonical_faults
    from secnav.description.scenario import load_scenario
    from secnav.paper_tables import PaperTablesConfig, run_paper_tables

    if args.world == "kinematic" and args.perception != "model":
        raise CliError("--perception rendered: the kinematic world has model perception only (no images)")
    if args.world == "physics" and args.profile != "calibrated":
        raise CliError(f"--profile {args.profile}: noise profiles are for --world kinematic")
    if args.world == "kinematic" and args.fix_method != "trilateration":
        raise CliError(f"--fix-method {args.fix_method}: the kinematic world's batched fix is trilateration only")
    if args.world == "kinematic" and args.faults:
        raise CliError(
            "--fault: the kinematic world takes no faults (they act in the MuJoCo world); use --world physics"
        )
    scenario = load_scenario(args.scenario)  # its errors, and unknown --paths, before any episode is set up
    check_path_ids(scenario, args.paths or (), "--paths")
    faults = check_faults(args.faults, scenario) if args.faults else ()
    try:
        config = PaperTablesConfig(
            scenario=args.scenario,
            perception=args.perception,
            trials=args.trials,
            paths=args.paths,
            seed=args.seed,
            world=args.world,
            approaches=args.approaches,
            profile=args.profile,
            faults=canonical_faults(faults),
            fix_method=args.fix_method,
        )
    except ValueError as err:
        raise CliError(f"--approaches: {err}") from None
    if args.profile != "calibrated":
        from secnav.description.resources import PAPER_NOISE, PHYSICS_NOISE

        file, fit = (PAPER_NOISE, "paper") if args.profile == "paper-noise" else (PHYSICS_NOISE, "process")
        if not file.exists():
            raise CliError(
                f"--profile {args.profile}: {file} not found; make it with `secnav experiment fit-{fit}-noise`"
            )
    t0 = time.perf_counter()
    _, files = run_paper_tables(
        config, args.out, backend=args.backend, workers=args.workers, address=args.address, quiet=args.quiet
    )
    print(files["md"].read_text(encoding="utf-8"))
    print(f"wrote {', '.join(str(p) for p in files.values())} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _cmd_fit_paper_noise(args: argparse.Namespace) -> int:
    from secnav.paper_noise import fit_paper_noise

    t0 = time.perf_counter()
    try:
        profile, path = fit_paper_noise(
            args.scenario, args.out, trials=args.trials, seed=args.seed, target_pct=args.target, passes=args.passes,
            workers=args.workers, quiet=args.quiet,
        )  # fmt: skip
    except ValueError as err:
        raise CliError(str(err)) from None
    info = profile.fit_info
    print(
        f"localization noise factor {profile.localization_noise_scale:.4g} (between {info['bracket'][0]:.4g} and "
        f"{info['bracket'][1]:.4g}), target {args.target:.2f} %, {len(info['evaluations'])} factors evaluated"
    )
    print(f"wrote {path} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _cmd_fit_process_noise(args: argparse.Namespace) -> int:
    from secnav.description.scenario import load_scenario

    t0 = time.perf_counter()
    check_path_ids(load_scenario(args.scenario), args.paths, "--paths")
    # After the checks: secnav.process_noise imports MuJoCo, which bad input must not load (docs/design.md).
    from secnav.process_noise import fit_physics_profile

    profile, path = fit_physics_profile(args.scenario, list(args.paths), list(args.seeds), args.out)
    info = profile.fit_info
    print(
        f"process noise over {info['episodes']} physics episodes ({info['ticks']} ticks): xy "
        f"{profile.process_sigma_xy:.4g} m/sqrt(s), theta {profile.process_sigma_theta:.4g} rad/sqrt(s), v "
        f"{profile.process_sigma_v:.4g} (m/s)/sqrt(s)"
    )
    print(f"wrote {path} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _seeds(text: str) -> tuple[int, ...]:
    """Episode seeds, each one `secnav run --seed` takes (so every episode of the fit can be run on its own)."""
    allowed = f"comma-separated integers in [0, {MAX_SEED}]"
    try:
        seeds = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:  # also more than 4300 digits
        raise argparse.ArgumentTypeError(f"expected {allowed}, got {shown(text)}") from None
    if not seeds or not all(0 <= s <= MAX_SEED for s in seeds):
        raise argparse.ArgumentTypeError(f"expected {allowed}, got {shown(text)}")
    return _once(seeds, text)


def _faults(text: str) -> tuple[str, ...]:
    """``NAME`` or ``NAME=VALUE`` items (:func:`secnav.robustness.grid_strengths`), comma-separated."""
    from secnav.robustness import FAULT_GRID, grid_strengths

    names = tuple(p.strip() for p in text.split(",") if p.strip())
    if not names:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated faults of {', '.join(FAULT_GRID)}, got {shown(text)}"
        )
    seen: set[str] = set()
    for n in names:
        try:
            texts = set(grid_strengths(n)[1])
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        if seen & texts:  # `spoof,spoof=15`: the same cell twice, which the sweep would refuse only after set-up
            raise argparse.ArgumentTypeError(f"{shown(n)} repeats a strength already listed in {shown(text)}")
        seen |= texts
    return _once(names, text)


def _approaches(text: str) -> tuple[str, ...]:
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [n for n in names if n not in ("ekf", "lanbloc")]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected ekf, lanbloc or ekf,lanbloc, got {shown(bad[0] if bad else text)}")
    return _once(names, text)


def _note(text: str) -> str:
    """Markdown for robustness.md (several lines allowed). It must encode as UTF-8: a byte of the command line that
    is not UTF-8 arrives as a lone surrogate, and the report, written last, would fail after the whole sweep."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise argparse.ArgumentTypeError(f"{shown(text)} is not UTF-8 text") from None
    return text


def _report_command(text: str) -> str:
    """The command shown in robustness.md's first line, in backticks: one printable line (no line break, no control
    character, no undecodable byte)."""
    if not text or not text.isprintable():
        raise argparse.ArgumentTypeError(f"expected one printable line, got {shown(text)}")
    return text


def _this_command() -> str:
    """This process's command line, for robustness.md: a byte that is not UTF-8 is shown escaped (as a lone
    surrogate it would fail the report's UTF-8 write after the sweep)."""
    text = "secnav " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _check_grid_faults(names: tuple[str, ...], scenario) -> None:  # scenario: secnav.description.scenario.Scenario
    """Each cell's fault with the scenario's own faults, as every episode of that cell will run them: a second
    ``baseline_error`` (the scenario has one) failed only inside the sweep, after results.csv was written."""
    from secnav.description.faults import FaultSpecError, check_fault_set, parse_fault
    from secnav.robustness import grid_strengths

    for name in names:
        for text in grid_strengths(name)[1]:
            try:
                check_fault_set([*scenario.faults, *([parse_fault(text)] if text else [])])
            except FaultSpecError as err:
                raise CliError(f"--faults {name}: cell {text}: {err} (counting {scenario.source}'s faults)") from None


def _cmd_robustness(args: argparse.Namespace) -> int:
    from secnav.description.scenario import load_scenario
    from secnav.robustness import RobustnessConfig, run_robustness

    scenario = load_scenario(args.scenario)  # its errors, and an unknown --path, before any episode is set up
    check_path_ids(scenario, (args.path,), "--path")
    _check_grid_faults(args.faults, scenario)
    config = RobustnessConfig(
        scenario=args.scenario,
        path=args.path,
        trials=args.trials,
        seed=args.seed,
        faults=args.faults,
        approaches=args.approaches,
        time_limit_s=args.time_limit,
        perception=args.perception,
    )
    command = _this_command() if args.report_command is None else args.report_command
    t0 = time.perf_counter()
    _, files = run_robustness(
        config,
        args.out,
        command,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        quiet=args.quiet,
        note=args.note,
    )
    print(f"wrote {', '.join(str(p) for p in files.values())} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _add_backend_arguments(t: argparse.ArgumentParser) -> None:
    t.add_argument("--backend", choices=["loky", "serial", "ray"], default="loky", help="where the episodes run")
    t.add_argument(
        "--workers", type=integer(1, MAX_WORKERS), default=None, help="processes or Ray CPUs (default: every core)"
    )
    t.add_argument("--address", default=None, help="a Ray cluster to join (--backend ray), e.g. auto")
    t.add_argument("--seed", type=SEED, default=0, help="sweep seed: trial seeds come from SeedSequence(seed)")


def _register_robustness(experiments: argparse._SubParsersAction) -> None:
    from secnav.robustness import DEFAULT_PATH, FAULT_GRID

    t = experiments.add_parser(
        "robustness",
        help="every fault at 3 strengths x defended/undefended x both approaches, model perception (one path)",
    )
    add_scenario_argument(t)
    t.add_argument("--path", default=DEFAULT_PATH, help="the path every episode drives (default %(default)s)")
    t.add_argument("--trials", type=integer(1, MAX_TRIALS), default=3, help="episodes per cell (default 3)")
    t.add_argument("--perception", choices=["model", "rendered"], default="model")
    t.add_argument(
        "--faults",
        type=_faults,
        default=tuple(FAULT_GRID),
        help="comma-separated faults, NAME (its 3 strengths) or NAME=VALUE (that strength of the grid, e.g. spoof=15) "
        "(default: all, and none)",
    )
    t.add_argument(
        "--approaches",
        type=_approaches,
        default=("ekf", "lanbloc"),
        help="comma-separated approaches, each undefended and with its defended set (default ekf,lanbloc)",
    )
    t.add_argument(
        "--time-limit",
        type=number(0, MAX_TIME_LIMIT_S, open_lo=True, unit="s"),
        default=None,
        help="simulated seconds per episode (default: 2 x the path at cruise + 60 s)",
    )
    _add_backend_arguments(t)
    t.add_argument("--note", type=_note, default="", help="markdown put under the command in robustness.md")
    t.add_argument(
        "--command",
        dest="report_command",  # not `command`: that is the top-level command, which error messages name
        type=_report_command,
        default=None,
        help="the command shown at the top of robustness.md (default: this)",
    )
    t.add_argument("--quiet", action="store_true", help="no progress")
    t.add_argument(
        "--out",
        type=output_dir,
        default="out/robustness",
        help="output folder: robustness.md, robustness/ (results.csv, PNGs) (default %(default)s)",
    )
    t.set_defaults(func=_cmd_robustness)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="sweeps that reproduce the paper's results (docs/experiments.md)")
    experiments = p.add_subparsers(dest="experiment", required=True)
    t = experiments.add_parser(
        "paper-tables", help="the paper's Tables I and II: both approaches on every path, per path class"
    )
    add_scenario_argument(t)
    t.add_argument("--world", choices=WORLDS, default="physics", help="physics (MuJoCo) or kinematic (the paper's)")
    t.add_argument(
        "--profile", choices=PROFILES, default="calibrated", help="kinematic world's noise (default %(default)s)"
    )
    t.add_argument("--perception", choices=["model", "rendered"], default="model")
    t.add_argument(
        "--trials", type=integer(1, MAX_TRIALS), default=1, help="episodes per path and approach (default 1)"
    )
    t.add_argument("--paths", type=_ids, default=None, help="comma-separated path ids (default: every safe path)")
    t.add_argument(
        "--approaches",
        type=_ids,
        default=None,
        help="comma-separated approaches (default: lanbloc,ekf; kinematic: also dead-reckoning,oracle)",
    )
    _add_backend_arguments(t)
    add_fault_argument(t)
    add_fix_method_argument(t)
    t.add_argument("--quiet", action="store_true", help="no progress (the tables still go to stdout)")
    t.add_argument("--out", type=output_dir, default="out/paper-tables", help="output folder (default %(default)s)")
    t.set_defaults(func=_cmd_paper_tables)

    f = experiments.add_parser(
        "fit-paper-noise", help="fit the kinematic world's localization noise to the paper's approach-1 error"
    )
    add_scenario_argument(f)
    f.add_argument("--trials", type=integer(1, 100_000), default=8, help="trials per path and factor (default 8)")
    f.add_argument("--passes", type=integer(1, 10), default=2, help="grids of factors, each finer (default 2)")
    f.add_argument(
        "--target",
        type=number(0, 100, open_lo=True, open_hi=True, unit="%"),
        default=10.49,
        help="approach 1's mean length error, %% (default 10.49)",
    )
    f.add_argument("--seed", type=SEED, default=0, help="sweep seed of the trials (default 0)")
    f.add_argument("--workers", type=integer(1, MAX_WORKERS), default=None, help="processes (default: every core)")
    f.add_argument("--quiet", action="store_true")
    f.add_argument(
        "--out",
        type=output_file,
        default=None,
        help="profile file (default: sim/assets/paper_noise.json in a checkout)",
    )
    f.set_defaults(func=_cmd_fit_paper_noise)

    n = experiments.add_parser(
        "fit-process-noise", help="measure the physics rover's process noise: the kinematic physics-matched profile"
    )
    add_scenario_argument(n)
    n.add_argument(
        "--paths",
        type=_ids,
        default=("pc1-p1", "pc2-p1", "pc3-p1"),
        help="comma-separated path ids (default: %(default)s)",
    )
    n.add_argument("--seeds", type=_seeds, default=(100, 101, 102), help="episode seeds (default: 100,101,102)")
    n.add_argument(
        "--out",
        type=output_file,
        default=None,
        help="profile file (default: sim/assets/physics_noise.json in a checkout)",
    )
    n.set_defaults(func=_cmd_fit_process_noise)
    _register_robustness(experiments)
