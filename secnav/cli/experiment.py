"""``secnav experiment``: sweeps that reproduce the paper's results (``paper-tables``: its Tables I and II) and
measure the defences against the faults (``robustness``)."""

from __future__ import annotations

import argparse
import shlex
import sys
import time

from secnav.cli.common import (
    SEED,
    CliError,
    add_fault_argument,
    add_scenario_argument,
    check_faults,
    check_path_ids,
    integer,
    number,
    output_dir,
)
from secnav.description.messages import shown

MAX_TRIALS = 1_000_000
MAX_WORKERS = 1024
MAX_TIME_LIMIT_S = 1e5  # as secnav run's --time-limit


def _paths(text: str) -> tuple[str, ...]:
    ids = tuple(p.strip() for p in text.split(",") if p.strip())
    if not ids:
        raise argparse.ArgumentTypeError(f"expected comma-separated path ids such as pc1-p1,pc2-p1, got {shown(text)}")
    return ids


def _cmd_paper_tables(args: argparse.Namespace) -> int:
    from secnav.description.faults import canonical_faults
    from secnav.description.scenario import load_scenario
    from secnav.paper_tables import WORLDS, PaperTablesConfig, run_paper_tables

    if args.world not in WORLDS:
        raise CliError(f"--world {args.world}: not available yet (the kinematic world is future work); known: physics")

    scenario = load_scenario(args.scenario)  # its errors, and unknown --paths, before any episode is set up
    check_path_ids(scenario, args.paths or (), "--paths")
    faults = check_faults(args.faults, scenario) if args.faults else ()
    config = PaperTablesConfig(
        scenario=args.scenario,
        perception=args.perception,
        trials=args.trials,
        paths=args.paths,
        seed=args.seed,
        world=args.world,
        faults=canonical_faults(faults),
    )
    t0 = time.perf_counter()
    _, files = run_paper_tables(
        config, args.out, backend=args.backend, workers=args.workers, address=args.address, quiet=args.quiet
    )
    print(files["md"].read_text(encoding="utf-8"))
    print(f"wrote {', '.join(str(p) for p in files.values())} ({time.perf_counter() - t0:.0f} s)")
    return 0


def _faults(text: str) -> tuple[str, ...]:
    from secnav.robustness import FAULT_GRID

    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [n for n in names if n not in FAULT_GRID]
    if not names or bad:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated faults of {', '.join(FAULT_GRID)}, got {shown(bad[0] if bad else text)}"
        )
    return names


def _approaches(text: str) -> tuple[str, ...]:
    names = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [n for n in names if n not in ("ekf", "lanbloc")]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected ekf, lanbloc or ekf,lanbloc, got {shown(bad[0] if bad else text)}")
    return names


def _cmd_robustness(args: argparse.Namespace) -> int:
    from secnav.description.scenario import load_scenario
    from secnav.robustness import RobustnessConfig, run_robustness

    scenario = load_scenario(args.scenario)  # its errors, and an unknown --path, before any episode is set up
    check_path_ids(scenario, (args.path,), "--path")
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
    command = "secnav " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if args.command is None else args.command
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
        "--faults", type=_faults, default=tuple(FAULT_GRID), help="comma-separated faults (default: all, and none)"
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
    t.add_argument("--note", default="", help="markdown put under the command in robustness.md")
    t.add_argument("--command", default=None, help="the command shown at the top of robustness.md (default: this)")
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
    t.add_argument("--world", default="physics", help="the world the episodes run in (only physics today)")
    t.add_argument("--perception", choices=["model", "rendered"], default="model")
    t.add_argument(
        "--trials", type=integer(1, MAX_TRIALS), default=1, help="episodes per path and approach (default 1)"
    )
    t.add_argument("--paths", type=_paths, default=None, help="comma-separated path ids (default: every safe path)")
    _add_backend_arguments(t)
    add_fault_argument(t)
    t.add_argument("--quiet", action="store_true", help="no progress (the tables still go to stdout)")
    t.add_argument("--out", type=output_dir, default="out/paper-tables", help="output folder (default %(default)s)")
    t.set_defaults(func=_cmd_paper_tables)
    _register_robustness(experiments)
