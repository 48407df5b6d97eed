"""Whether the kinematic world still gives the committed rows: rerun some batches and compare them column by column.

    .venv/bin/python benchmarks/kinematic_identity.py [--paths pc1-p1,pc2-p3,pc3-p1] [--approaches lanbloc,ekf]
        [--trials 1000] [--results experiments/results/paper-tables-kinematic/results.csv.gz]

Each (path, approach) batch of the committed sweep is rerun with the same seeds through the sweep engine
(:func:`secnav.sweep.run_batch`, one batched call, as the sweep ran it) and every column but ``wall_time_s`` is
compared with the committed row as the results file writes it (the csv text). Prints, per batch, how many rows
differ and, per numeric column, the largest absolute difference; exits 1 when any row differs, 0 when every row
is identical, 2 on bad input. Speed-ups of the batch modules must keep this at 0 (bit-identical rows).
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from secnav import sweep

DEFAULT_RESULTS = Path("experiments/results/paper-tables-kinematic/results.csv.gz")


def _committed(path: Path) -> list[dict[str, str]]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _as_text(row: dict[str, object]) -> dict[str, str]:
    """A fresh row as the results file writes it (csv's text of each value)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(row), lineterminator="\n")
    writer.writerow(row)
    return next(csv.DictReader(io.StringIO(buf.getvalue()), fieldnames=list(row)))


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--paths", default="pc1-p1,pc2-p3,pc3-p1")
    p.add_argument("--approaches", default="lanbloc,ekf")
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--results", type=Path, default=DEFAULT_RESULTS)
    args = p.parse_args(argv)
    if not args.results.exists():
        print(f"--results: {args.results} not found", file=sys.stderr)
        return 2
    if args.trials < 1:
        print(f"--trials: must be >= 1, got {args.trials}", file=sys.stderr)
        return 2
    committed = _committed(args.results)
    by_key = {(r["path"], r["approach"], int(r["trial"])): r for r in committed}
    total_diff = 0
    for path_id in args.paths.split(","):
        for approach in args.approaches.split(","):
            old = [by_key.get((path_id, approach, t)) for t in range(args.trials)]
            if any(r is None for r in old):
                print(f"--paths/--approaches: {path_id}/{approach} has fewer than {args.trials} committed trials")
                return 2
            ints = ("trial", "seed", "path_class")
            fields = {k for k in sweep.SPEC_FIELDS if k in old[0]}
            specs = [sweep.EpisodeSpec(**{k: int(r[k]) if k in ints else r[k] for k in fields}) for r in old]
            t0 = time.perf_counter()
            new = [_as_text(r) for r in sweep.run_batch(specs)]
            wall = time.perf_counter() - t0
            columns = [c for c in old[0] if c != "wall_time_s"]
            differing, worst = 0, {}
            for o, n in zip(old, new, strict=True):
                bad = [c for c in columns if o[c] != n.get(c, "")]
                differing += bool(bad)
                for c in bad:
                    a, b = _number(o[c]), _number(n.get(c, ""))
                    d = abs(a - b) if a is not None and b is not None else math.inf
                    worst[c] = max(worst.get(c, 0.0), d if d == d else math.inf)
            total_diff += differing
            detail = "; ".join(f"{c} max |diff| {d:.3g}" for c, d in sorted(worst.items())) or "identical"
            print(f"{path_id} {approach}: {differing}/{len(old)} rows differ ({wall:.1f} s): {detail}", flush=True)
    print(f"total: {total_diff} differing rows")
    return 1 if total_diff else 0


if __name__ == "__main__":
    sys.exit(main())
