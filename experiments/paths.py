"""Every safe path of the battlefield, closed loop: the navigation targets per path and per path class.

    .venv/bin/python experiments/paths.py [--approach ekf|lanbloc|both] [--perception rendered|model]
        [--seeds 1] [--workers 2] [--resolution 640x480] [--paths ID,ID,...] [--out out/paths] [--quiet]

Writes ``OUT/results.csv`` (one row per episode: the episode summary's fields) and ``OUT/tables.md``
(per path class and approach: mean ADE, FDE, length error and APE RMSE, the worst inside fraction and
margin, hazard intrusions, goals reached), and prints the table. Episodes run in parallel processes
(joblib/loky); each worker seeds its episode from (scenario seed, episode seed) as every episode does, so
the results do not depend on the number of workers. With rendered perception at 640x480 the 17 paths take
~15 min on 2 cores. Progress (secnav.progress): a bar with ETA on a terminal, a line every 10 s otherwise, as
the episodes finish (in any order; the rows are put back in job order); none with ``--quiet``.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from joblib import Parallel, delayed

from secnav.cli.common import parse_resolution
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.files import atomic_write_text
from secnav.progress import Progress

FIELDS = (
    "path",
    "path_class",
    "approach",
    "perception",
    "seed",
    "status",
    "reached_goal",
    "inside_fraction",
    "min_margin_m",
    "hazard_intrusions",
    "ade_m",
    "fde_m",
    "length_error_pct",
    "ape_rmse_m",
    "ape_mean_m",
    "ape_max_m",
    "fixes",
    "captures",
    "fix_rate",
    "ticks",
    "sim_time_s",
    "wall_time_s",
)


def one(scenario_file: str, path_id: str, approach: str, perception: str, seed: int, resolution) -> dict:
    """One episode's row of ``results.csv``."""
    from secnav.episode import EpisodeConfig, run_episode
    from secnav.perception.stereo import set_opencv_threads

    set_opencv_threads(1)  # one core per worker
    scenario = load_scenario(scenario_file)
    cfg = EpisodeConfig(path_id=path_id, approach=approach, perception=perception, seed=seed, resolution=resolution)
    s = run_episode(scenario, cfg, scenario_file=scenario_file).summary.to_dict()
    return {k: s[k] for k in FIELDS}


def table(rows: list[dict]) -> str:
    out = io.StringIO()
    out.write(
        "| class | approach | episodes | goal | ADE m | FDE m | length err % | APE rmse m | min inside | "
        "min margin m | intrusions | fix rate |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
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


def _indexed(k: int, *job) -> tuple[int, dict]:
    return k, one(*job)


def run_jobs(jobs: list[tuple[str, str, int]], args: argparse.Namespace) -> list[dict]:
    """The episodes in parallel, rows in job order, with progress as they finish."""
    results = Parallel(n_jobs=args.workers, return_as="generator_unordered")(
        delayed(_indexed)(k, args.scenario, pid, ap, args.perception, seed, args.resolution)
        for k, (pid, ap, seed) in enumerate(jobs)
    )
    rows: dict[int, dict] = {}
    with Progress(len(jobs), "episodes", quiet=args.quiet) as bar:
        for k, row in results:
            rows[k] = row
            bar.update(info=f"last {row['path']} {row['approach']}: {row['status']}")
    return [rows[k] for k in range(len(jobs))]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--approach", choices=["ekf", "lanbloc", "both"], default="ekf")
    p.add_argument("--perception", choices=["rendered", "model"], default="rendered")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--resolution", type=parse_resolution, default=None)
    p.add_argument("--paths", default=None, help="comma-separated path ids (default: all)")
    p.add_argument("--out", default="out/paths")
    p.add_argument("--quiet", action="store_true", help="no progress")
    args = p.parse_args(argv)
    scenario = load_scenario(args.scenario)
    ids = args.paths.split(",") if args.paths else [sp.id for sp in scenario.safe_paths]
    for pid in ids:
        scenario.path(pid)
    approaches = ["ekf", "lanbloc"] if args.approach == "both" else [args.approach]
    jobs = [(pid, ap, seed) for pid in ids for ap in approaches for seed in range(args.seeds)]
    t0 = time.perf_counter()
    if not args.quiet:
        print(f"{len(jobs)} episodes on {args.workers} workers ...", file=sys.stderr, flush=True)
    rows = run_jobs(jobs, args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(out / "results.csv", buf.getvalue())
    md = table(rows)
    atomic_write_text(out / "tables.md", f"perception {args.perception}, seeds {args.seeds}\n\n{md}")
    print(md)
    print(f"{out / 'results.csv'}, {out / 'tables.md'} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
