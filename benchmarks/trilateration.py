"""Latency of one trilateration fix: the direct L-BFGS-B driver against ``scipy.optimize.minimize``.

    .venv/bin/python benchmarks/trilateration.py [--fixes 300] [--repeats 8]

Random fixes of 3-8 landmarks on a 200 m map (range sigma 0.3 m), each solved both ways; prints the fastest
repeat's milliseconds per call and whether the two gave the same fixes, bit for bit.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.perception import trilateration
from secnav.perception.trilateration import Fix, RangeMeasurement, trilaterate

BOUNDS = (0.0, 0.0, 200.0, 200.0)


def cases(n: int, seed: int = 1) -> list[list[RangeMeasurement]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k = int(rng.integers(3, 9))
        lm = rng.uniform(0, 200, (k, 2))
        p = rng.uniform(50, 150, 2)
        r = np.hypot(*(p - lm).T) + rng.normal(0, 0.3, k)
        out.append([RangeMeasurement(f"l{i}", tuple(lm[i]), float(r[i]), 0.3) for i in range(k)])
    return out


def timed(fixes: list[list[RangeMeasurement]], repeats: int, direct: bool) -> tuple[float, str]:
    """Fastest repeat's seconds per call (thread CPU time) and a digest of the results."""
    saved = trilateration._setulb
    if not direct:
        trilateration._setulb = None  # the fallback: scipy.optimize.minimize
    try:
        best = np.inf
        for _ in range(repeats):
            t0 = time.thread_time()
            out = [trilaterate(m, BOUNDS) for m in fixes]
            best = min(best, time.thread_time() - t0)
    finally:
        trilateration._setulb = saved
    digest = repr([(o.x, o.y, o.covariance.tobytes(), o.iterations) if isinstance(o, Fix) else o for o in out])
    return best / len(fixes), hashlib.sha256(digest.encode()).hexdigest()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fixes", type=int, default=300)
    p.add_argument("--repeats", type=int, default=8)
    args = p.parse_args(argv)
    if args.fixes < 1 or args.repeats < 1:
        p.error("--fixes and --repeats must be >= 1")
    fixes = cases(args.fixes)
    if trilateration._setulb is None:
        print("this SciPy has no setulb with the >= 1.15 signature: trilaterate uses minimize")
    ms_min, d_min = timed(fixes, args.repeats, direct=False)
    ms_dir, d_dir = timed(fixes, args.repeats, direct=True)
    print(f"minimize {1e3 * ms_min:.3f} ms per fix, direct driver {1e3 * ms_dir:.3f} ms ({ms_min / ms_dir:.1f}x)")
    print("same fixes, bit for bit:", d_min == d_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
