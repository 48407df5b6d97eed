"""Episodes per second of the kinematic world: the paper's protocol through the sweep engine.

    .venv/bin/python benchmarks/kinematic.py [--trials 1000] [--paths ID,...] [--approaches lanbloc,ekf] [--workers 2]

Runs ``secnav experiment paper-tables --world kinematic`` 's sweep (default: the full protocol, 17 paths x 1000
trials x the paper's two approaches, 34,000 episodes, each path's trials of an approach one batched call) into a
temporary folder and prints the episodes, the wall time, episodes per second, simulated seconds per wall second,
the CPU seconds (with ``--workers 1``, when the sweep runs in this process) and the load average. Target (issue
10): the full protocol in <= 120 s on 2 cores (goal 60 s). Nothing is asserted: the machine's load is part of the
figure, so report it with it.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from secnav import sweep
from secnav.description.resources import DEFAULT_SCENARIO


def _cpu_s() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    return me.ru_utime + me.ru_stime


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--paths", default=None, help="comma-separated path ids (default: every safe path)")
    p.add_argument("--approaches", default="lanbloc,ekf")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--profile", default="calibrated", choices=["calibrated", "paper-noise"])
    args = p.parse_args(argv)
    paths = args.paths.split(",") if args.paths else None
    specs = sweep.expand_grid(
        DEFAULT_SCENARIO,
        paths,
        tuple(args.approaches.split(",")),
        ("model",),
        trials=args.trials,
        world="kinematic",
        profile=args.profile,
    )
    with tempfile.TemporaryDirectory() as tmp:
        cpu0, t0 = _cpu_s(), time.perf_counter()
        rows = sweep.run_sweep(specs, Path(tmp) / "results.csv", backend="loky", workers=args.workers)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    sim = sum(float(r["sim_time_s"]) for r in rows)
    load = os.getloadavg()[0]
    # With one worker the sweep runs in this process, so its CPU time is all here; loky's workers outlive the call.
    cpu_text = f"; CPU {cpu:.1f} s ({cpu / len(rows) * 1e3:.2f} ms per episode)" if args.workers == 1 else ""
    print(
        f"{len(rows)} episodes ({len(sweep.batches(specs))} batches, {args.workers} workers) in {wall:.1f} s: "
        f"{len(rows) / wall:.1f} episodes/s, {sim / wall:.0f} simulated s per wall s{cpu_text}; "
        f"load average {load:.1f} on {os.cpu_count()} cores"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
