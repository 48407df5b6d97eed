"""``secnav experiment``: sweeps that reproduce the paper's results (``paper-tables``: its Tables I and II)."""

from __future__ import annotations

import argparse
import time

from secnav.cli.common import (
    SEED,
    CliError,
    add_fault_argument,
    add_scenario_argument,
    check_faults,
    check_path_ids,
    integer,
    output_dir,
)
from secnav.description.messages import shown

MAX_TRIALS = 1_000_000
MAX_WORKERS = 1024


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
    t.add_argument("--backend", choices=["loky", "serial", "ray"], default="loky", help="where the episodes run")
    t.add_argument(
        "--workers", type=integer(1, MAX_WORKERS), default=None, help="processes or Ray CPUs (default: every core)"
    )
    t.add_argument("--address", default=None, help="a Ray cluster to join (--backend ray), e.g. auto")
    t.add_argument("--seed", type=SEED, default=0, help="sweep seed: trial seeds come from SeedSequence(seed)")
    add_fault_argument(t)
    t.add_argument("--quiet", action="store_true", help="no progress (the tables still go to stdout)")
    t.add_argument("--out", type=output_dir, default="out/paper-tables", help="output folder (default %(default)s)")
    t.set_defaults(func=_cmd_paper_tables)
