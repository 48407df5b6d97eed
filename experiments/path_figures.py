"""Figures of the kinematic world's protocol: each path class with sample tracks, and the error along the paths.

    python experiments/kinematic_figures.py [--profile calibrated|paper-noise] [--trials 20] [--sample 3]
        [--paths ID,...] [--approaches A,...] --out DIR

Runs ``--trials`` kinematic trials (the first trials of the sweep's seeds, ``SeedSequence(0)``, so they are trials of
``secnav experiment paper-tables --world kinematic``) of every approach on every safe path, and writes:

- ``class1.png``, ``class2.png``, ``class3.png``: the class's corridors and references with ``--sample`` true tracks
  per path and approach;
- ``error_along_path.png``: per class and approach, the mean distance of the true track from the reference against
  the fraction of the path done (arc length of the nearest reference point over the path's length, in 50 bins).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.kinematic import KinematicConfig, load_profile, run_trials
from secnav.plots import plot_class_tracks, plot_error_along_paths
from secnav.sweep import trial_seeds

APPROACHES = ("lanbloc", "ekf", "dead-reckoning", "oracle")
BINS = 50


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--profile", default="calibrated", choices=["calibrated", "paper-noise"])
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--sample", type=int, default=3)
    p.add_argument("--paths", default=None, help="comma-separated path ids (default: every safe path)")
    p.add_argument("--approaches", default=",".join(APPROACHES))
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    scenario = load_scenario(DEFAULT_SCENARIO)
    profile = load_profile(args.profile)
    seeds = trial_seeds(0, args.trials)
    out = Path(args.out)
    tracks: dict[tuple[str, str], list[np.ndarray]] = {}
    sums: dict[tuple[int, str], np.ndarray] = {}
    counts: dict[tuple[int, str], np.ndarray] = {}
    chosen = [scenario.path(i) for i in args.paths.split(",")] if args.paths else list(scenario.safe_paths)
    for sp in chosen:
        for ap in args.approaches.split(","):
            run = run_trials(scenario, seeds, KinematicConfig(path_id=sp.id, approach=ap, profile=profile), record=True)
            tracks[(sp.id, ap)] = [t["truth"][:, :2] for t in run.tracks[: args.sample]]
            key = (sp.path_class, ap)
            sums.setdefault(key, np.zeros(BINS))
            counts.setdefault(key, np.zeros(BINS))
            for t in run.tracks:
                s, lateral = run.geometry.project(t["truth"][:, :2])
                b = np.minimum((np.asarray(s) / run.geometry.length_m * BINS).astype(int), BINS - 1)
                np.add.at(sums[key], b, np.abs(lateral))
                np.add.at(counts[key], b, 1)
        print(f"{sp.id} done", file=sys.stderr)
    for cls in sorted({sp.path_class for sp in chosen}):
        title = f"path class {cls}, kinematic world ({args.profile}): {args.sample} true tracks per path and approach"
        plot_class_tracks(scenario, cls, tracks, out / f"class{cls}.png", title=title)
    x = (np.arange(BINS) + 0.5) / BINS
    curves = {k: (x, np.divide(sums[k], counts[k], out=np.full(BINS, np.nan), where=counts[k] > 0)) for k in sums}
    plot_error_along_paths(
        curves, out / "error_along_path.png", title=f"kinematic world ({args.profile}), {args.trials} trials per path"
    )
    print(f"wrote {out}/class*.png, {out}/error_along_path.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
