"""Fit the per-class factors on the stereo part of the reported range sigma (secnav/perception/range_sigma.py),
or check the committed ones on another map.

    # fit on a map the closed loop is not judged on (a generator seed; ~4 min to generate, ~3 min to survey):
    .venv/bin/python -m secnav.battlefield --seed 31 --out out/maps/m31.yaml
    .venv/bin/python benchmarks/range_sigma.py --scenario out/maps/m31.yaml --views 300 \
        --out sim/assets/range_sigma.json
    # check: the RMS of error / sigma per class and range bin with the committed factors, on the battlefield
    .venv/bin/python benchmarks/range_sigma.py --views 300

Views are eval-perception's (poses along the safe paths, the committed detector, the real pipeline;
secnav/perception_eval.py). Each identified landmark that the image border does not cut gives its range error
against MuJoCo's truth and the sigma the pipeline reported; the sigma's stereo part ``k · Z² σ_d / (f B)`` is
recomputed from the surface range, so the fit undoes whatever factors were in place when the views were ranged.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.cli.common import positive_int
from secnav.description.resources import DEFAULT_SCENARIO, PROJECT_ROOT
from secnav.description.scenario import Scenario, load_scenario
from secnav.files import atomic_write_text
from secnav.perception.range_sigma import fit_factor
from secnav.perception.trilateration import stereo_range_sigma

BINS_M = ((0.0, 20.0), (20.0, 40.0), (40.0, math.inf))


def survey(scenario: Scenario, views: int, seed: int) -> tuple[list[dict], dict[str, float], tuple[int, int]]:
    """The records of uncut, ranged landmarks; the factors in place; the image size."""
    from secnav.episode import rig_calibration
    from secnav.perception import stereo
    from secnav.perception_eval import survey as eval_survey

    rig = rig_calibration(scenario)
    focal, baseline = float(rig.K[0, 0]), float(rig.baseline_m)
    size = tuple(scenario.camera.resolution)
    params = stereo.load_stereo_params(resolution=size)
    factors = {c: s.range_sigma_factor for c, s in params.landmark_sizes.items()}
    records, _ = eval_survey(scenario, views, seed=seed, progress=sys.stderr.isatty())
    keep = [
        r
        for r in records
        if r["detected"] and not r["cut_by_border"] and r["reported_sigma_m"] > 0 and math.isfinite(r["surface_m"])
    ]
    for r in keep:
        base = stereo_range_sigma(r["surface_m"], focal, baseline, params.disparity_sigma_px)  # the part at k = 1
        k = factors.get(r["cls"], 1.0)
        r["stereo_sigma_m"] = base
        r["offset_sigma_m"] = math.sqrt(max(r["reported_sigma_m"] ** 2 - (k * base) ** 2, 0.0))
    return keep, factors, size


def _rms(rs: list[dict], k: float) -> float:
    if not rs:
        return math.nan
    z = [r["range_error_m"] / math.hypot(k * r["stereo_sigma_m"], r["offset_sigma_m"]) for r in rs]
    return float(np.sqrt(np.mean(np.square(z))))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario file (default: the battlefield)")
    parser.add_argument("--views", type=positive_int, default=300)
    parser.add_argument("--seed", type=int, default=0, help="pose seed (eval-perception's)")
    parser.add_argument("--out", type=Path, help="write the fitted factors here (e.g. sim/assets/range_sigma.json)")
    args = parser.parse_args(argv)

    scenario = load_scenario(args.scenario)
    records, factors, size = survey(scenario, args.views, args.seed)
    classes = sorted({r["cls"] for r in records})
    print(f"{len(records)} ranged landmarks not cut by the border, {args.views} views of {args.scenario}")
    head = "  ".join(f"{lo:.0f}-{hi:.0f} m" if math.isfinite(hi) else f">= {lo:.0f} m" for lo, hi in BINS_M)
    print(f"RMS of error / sigma: with k = 1 -> with the factors in place (views)      [{head}]")
    fitted = {}
    for c in classes:
        rs = [r for r in records if r["cls"] == c]
        k_now = factors.get(c, 1.0)
        e = np.array([r["range_error_m"] for r in rs])
        k = fit_factor(e, np.array([r["stereo_sigma_m"] for r in rs]), np.array([r["offset_sigma_m"] for r in rs]))
        fitted[c] = {"factor": round(k, 3), "views": len(rs), "rms_z_at_1": round(_rms(rs, 1.0), 3)}
        bins = [[r for r in rs if lo <= r["range_m"] < hi] for lo, hi in BINS_M]
        per_bin = "  ".join(f"{_rms(b, 1.0):.2f}->{_rms(b, k_now):.2f} ({len(b)})" for b in bins)
        print(
            f"  {c:<12} k in place {k_now:.2f}: {_rms(rs, 1.0):.2f} -> {_rms(rs, k_now):.2f} ({len(rs)})"
            f"   fitted here {k:.2f}   [{per_bin}]"
        )
    if args.out is not None:
        where = Path(args.scenario).resolve()
        shown = where.relative_to(PROJECT_ROOT) if where.is_relative_to(PROJECT_ROOT) else where.name
        command = (
            f"benchmarks/range_sigma.py --scenario {shown} --views {args.views} --seed {args.seed} --out {args.out}"
        )
        fit = {
            "resolution": list(size),
            "scenario": f"{shown} ({scenario.name!r}, scenario seed {scenario.seed})",
            "views": args.views,
            "seed": args.seed,
            "classes": fitted,
        }
        data = json.loads(args.out.read_text(encoding="utf-8")) if args.out.exists() else {}
        fits = [f for f in data.get("fits", []) if f.get("resolution") != list(size)] + [fit]
        out = {
            "generator": command,
            "note": "Per-class factors on the stereo part of the range sigma (secnav/perception/range_sigma.py), "
            "fitted on rendered views of a map the closed loop is not judged on; never below 1.",
            "fits": fits,
        }
        atomic_write_text(args.out, json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
