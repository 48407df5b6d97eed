"""Every safe path of the battlefield, closed loop: the navigation targets per path and per path class.

    .venv/bin/python experiments/paths.py [--approach ekf|lanbloc|ekf-landmarks|both|all] [--perception rendered|model]
        [--seeds 1] [--backend loky|serial|ray] [--workers 2] [--address HOST:PORT] [--resolution 640x480]
        [--paths ID,ID,...] [--fault NAME=VALUE[,key=value...]]... [--defences off|on|LIST]
        [--fix-method trilateration|resection] [--out out/paths] [--quiet]

Runs on the sweep engine (:mod:`secnav.sweep`, docs/experiments.md): ``OUT/results.csv`` gets one row per
episode as it finishes, an interrupted run resumes where it stopped when started again with the same options,
and the finished file is the same whatever the backend or worker count (but ``wall_time_s``). Episode seeds are
0 .. ``--seeds`` - 1, as ``secnav run --seed`` takes them, so any row can be rerun alone (with the same
``--fault``, ``--defences`` and ``--fix-method``: each ``--fault`` is injected into every episode, docs/faults.md).
Writes
``OUT/tables.md``
(per path class and approach: mean ADE, FDE, length error and APE RMSE, the worst inside fraction and margin,
hazard intrusions, goals reached) and prints the table. With rendered perception at 640x480 the 17 paths take
~15 min on 2 cores. Progress (secnav.progress): a bar with ETA and the running mean ADE on a terminal, a line
every 10 s otherwise; none with ``--quiet``.
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav import sweep
from secnav.cli.common import (
    CliError,
    add_defences_argument,
    add_fault_argument,
    add_fix_method_argument,
    check_faults,
    parse_resolution,
    positive_int,
)
from secnav.description.faults import canonical_faults
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import ScenarioError, load_scenario
from secnav.files import atomic_write_text
from secnav.progress import Progress


def specs(args: argparse.Namespace) -> list[sweep.EpisodeSpec]:
    """The episodes: every chosen path x approach x seed 0 .. n-1."""
    scenario = load_scenario(args.scenario)
    ids = args.paths.split(",") if args.paths else [sp.id for sp in scenario.safe_paths]
    groups = {"both": ["ekf", "lanbloc"], "all": ["ekf", "lanbloc", "ekf-landmarks"]}
    approaches = groups.get(args.approach, [args.approach])
    faults = canonical_faults(check_faults(args.faults, scenario)) if args.faults else ""
    defences = sweep.canonical_defences(",".join(args.defences.enabled)) if args.defences.any else ""
    return [
        sweep.EpisodeSpec(
            args.scenario,
            sp.id,
            sp.path_class,
            ap,
            args.perception,
            seed,
            seed,
            "physics",
            args.resolution,
            faults=faults,
            defences=defences,
            fix_method=args.fix_method,
        )
        for sp in (scenario.path(pid) for pid in ids)
        for ap in approaches
        for seed in range(args.seeds)
    ]


def _numbers(row: dict) -> dict:
    """A results.csv row with its numbers as numbers."""
    out = dict(row)
    for k in ("ade_m", "fde_m", "length_error_pct", "ape_rmse_m", "inside_fraction", "min_margin_m", "fix_rate"):
        out[k] = float(row[k])
    out["hazard_intrusions"] = int(row["hazard_intrusions"])
    out["reached_goal"] = str(row["reached_goal"]) == "True"
    out["path_class"] = int(row["path_class"])
    return out


def table(rows: list[dict]) -> str:
    out = io.StringIO()
    out.write(
        "| class | approach | episodes | goal | ADE m | FDE m | length err % | APE rmse m | min inside | "
        "min margin m | intrusions | fix rate |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = [_numbers(r) for r in rows]
    keys = sorted({(r["path_class"], r["approach"]) for r in rows})
    for cls, ap in [*keys, *sorted({("all", r["approach"]) for r in rows})]:
        sel = [r for r in rows if (cls == "all" or r["path_class"] == cls) and r["approach"] == ap]

        def mean(k: str, sel: list[dict] = sel) -> float:
            return float(np.mean([r[k] for r in sel]))

        out.write(
            f"| {cls} | {ap} | {len(sel)} | {sum(bool(r['reached_goal']) for r in sel)} | {mean('ade_m'):.3f} | "
            f"{mean('fde_m'):.3f} | {mean('length_error_pct'):.2f} | {mean('ape_rmse_m'):.3f} | "
            f"{min(r['inside_fraction'] for r in sel):.3f} | {min(r['min_margin_m'] for r in sel):.2f} | "
            f"{sum(r['hazard_intrusions'] for r in sel)} | {mean('fix_rate'):.3f} |\n"
        )
    return out.getvalue()


def run(todo: list[sweep.EpisodeSpec], args: argparse.Namespace) -> list[dict]:
    """The sweep with a progress bar (done, rate, ETA, the running mean ADE); rows in spec order."""
    ade: list[float] = []
    with Progress(len(todo), "episodes", quiet=args.quiet) as bar:

        def report(done: int, total: int, row: dict) -> None:
            ade.append(float(row["ade_m"]))
            # ``done`` counts the rows a resumed sweep found already there: the bar jumps to it.
            bar.update(
                n=done - bar.n,
                info=f"mean ADE {np.mean(ade):.3f} m; last {row['path']} {row['approach']}: {row['status']}",
            )

        return sweep.run_sweep(
            todo, Path(args.out) / "results.csv", args.backend, args.workers, args.address, progress=report
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--approach", choices=["ekf", "lanbloc", "ekf-landmarks", "both", "all"], default="ekf")
    p.add_argument("--perception", choices=["rendered", "model"], default="rendered")
    p.add_argument("--seeds", type=positive_int, default=1, help="episodes per path and approach (seeds 0..N-1)")
    p.add_argument("--backend", choices=sweep.BACKENDS, default="loky")
    p.add_argument("--workers", type=positive_int, default=2)
    p.add_argument("--address", default=None, help="a Ray cluster to join (--backend ray), e.g. auto")
    p.add_argument("--resolution", type=parse_resolution, default=None)
    p.add_argument("--paths", default=None, help="comma-separated path ids (default: all)")
    add_fault_argument(p)
    add_defences_argument(p)
    add_fix_method_argument(p)
    p.add_argument("--out", default="out/paths")
    p.add_argument("--quiet", action="store_true", help="no progress")
    args = p.parse_args(argv)
    try:
        todo = specs(args)
    except (CliError, ScenarioError) as err:  # an unreadable scenario, a fault naming a landmark it lacks, ...
        p.error(str(err))
    t0 = time.perf_counter()
    if not args.quiet:
        print(f"{len(todo)} episodes, backend {args.backend}, {args.workers} workers ...", file=sys.stderr, flush=True)
    rows = run(todo, args)
    out = Path(args.out)
    md = table(rows)
    injected = f", faults {todo[0].faults or 'none'}, defences {todo[0].defences or 'off'}, fix {args.fix_method}"
    atomic_write_text(out / "tables.md", f"perception {args.perception}, seeds {args.seeds}{injected}\n\n{md}")
    print(md)
    print(f"{out / 'results.csv'}, {out / 'tables.md'} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
