"""Figures of the paper's protocol: each path class with sample tracks, and the error along the paths.

    python experiments/path_figures.py [--scenario F] [--world kinematic|physics] [--perception model|rendered]
        [--profile calibrated|paper-noise] [--trials 20] [--sample 3] [--paths ID,...] [--approaches A,...]
        [--workers 2] --out DIR

Runs the first ``--trials`` trials of ``secnav experiment paper-tables`` 's sweep (its seeds, ``SeedSequence(0)``,
so these are trials of that command's table: same world, same episodes) of every approach on every safe path,
and writes:

- ``class1.png``, ``class2.png``, ``class3.png``: the class's corridors and references with ``--sample`` true tracks
  per path and approach;
- ``error_along_path.png``: per class and approach, the mean distance of the true track from the reference against
  the fraction of the path done (arc length of the nearest reference point over the path's length, in 50 bins).

The kinematic world runs each path's trials as one array program; the physics world runs the episodes (MuJoCo)
on ``--workers`` processes, which is why its default ``--trials`` is small.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Iterator
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import Scenario, load_scenario
from secnav.guidance.safe_path import SafePathGeometry, build_safe_path
from secnav.sweep import EpisodeSpec, expand_grid, physics_episode, trial_seeds

APPROACHES = {
    "kinematic": ("lanbloc", "ekf", "dead-reckoning", "oracle"),
    "physics": ("lanbloc", "ekf", "dead-reckoning"),
}
BINS = 50


def _kinematic_tracks(
    scenario: Scenario, path_ids: list[str], approaches: list[str], trials: int, profile_name: str
) -> Iterator[tuple[str, str, SafePathGeometry, list[np.ndarray]]]:
    from secnav.kinematic import KinematicConfig, load_profile, run_trials

    profile = load_profile(profile_name)
    seeds = trial_seeds(0, trials)
    for pid in path_ids:
        for ap in approaches:
            run = run_trials(scenario, seeds, KinematicConfig(path_id=pid, approach=ap, profile=profile), record=True)
            yield pid, ap, run.geometry, [t["truth"][:, :2] for t in run.tracks]


def _physics_tracks(
    scenario_file: str,
    scenario: Scenario,
    path_ids: list[str],
    approaches: list[str],
    trials: int,
    perception: str,
    workers: int,
) -> Iterator[tuple[str, str, SafePathGeometry, list[np.ndarray]]]:
    from joblib import Parallel, delayed

    specs = expand_grid(scenario_file, path_ids, approaches, (perception,), trials=trials, seed=0)
    truths = Parallel(n_jobs=workers, return_as="generator")(delayed(_truth)(s) for s in specs)
    by_key: dict[tuple[str, str], list[np.ndarray]] = {}
    for spec, truth in zip(specs, truths, strict=True):
        by_key.setdefault((spec.path, spec.approach), []).append(truth)
        if len(by_key[(spec.path, spec.approach)]) == trials:
            yield (
                spec.path,
                spec.approach,
                build_safe_path(scenario.path(spec.path)),
                by_key.pop((spec.path, spec.approach)),
            )


def _truth(spec: EpisodeSpec) -> np.ndarray:
    return physics_episode(spec).truth[:, :2]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=None, help="scenario file (default: the battlefield)")
    p.add_argument("--world", default="kinematic", choices=["kinematic", "physics"])
    p.add_argument("--perception", default="model", choices=["model", "rendered"], help="physics world only")
    p.add_argument("--profile", default="calibrated", choices=["calibrated", "paper-noise"], help="kinematic only")
    p.add_argument("--trials", type=int, default=None, help="trials per path and approach (default 20; physics 3)")
    p.add_argument("--sample", type=int, default=3)
    p.add_argument("--paths", default=None, help="comma-separated path ids (default: every safe path)")
    p.add_argument("--approaches", default=None, help="default: the world's approaches")
    p.add_argument("--workers", type=int, default=2, help="processes for physics episodes")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    if args.world == "kinematic" and args.perception != "model":
        p.error("--perception: the kinematic world has model perception only")
    trials = args.trials or (20 if args.world == "kinematic" else 3)
    here = Path.cwd()
    default = (
        str(DEFAULT_SCENARIO.relative_to(here)) if DEFAULT_SCENARIO.is_relative_to(here) else str(DEFAULT_SCENARIO)
    )
    scenario_file = args.scenario or default  # as the paper-tables command was given it: the sweep's seeds
    scenario = load_scenario(scenario_file)
    approaches = args.approaches.split(",") if args.approaches else list(APPROACHES[args.world])
    path_ids = args.paths.split(",") if args.paths else [sp.id for sp in scenario.safe_paths]
    if args.world == "kinematic":
        runs = _kinematic_tracks(scenario, path_ids, approaches, trials, args.profile)
        label = f"kinematic world ({args.profile})"
    else:
        runs = _physics_tracks(scenario_file, scenario, path_ids, approaches, trials, args.perception, args.workers)
        label = f"physics world ({args.perception} perception)"
    out = Path(args.out)
    tracks: dict[tuple[str, str], list[np.ndarray]] = {}
    sums: dict[tuple[int, str], np.ndarray] = {}
    counts: dict[tuple[int, str], np.ndarray] = {}
    for pid, ap, geometry, truths in runs:
        tracks[(pid, ap)] = truths[: args.sample]
        key = (scenario.path(pid).path_class, ap)
        sums.setdefault(key, np.zeros(BINS))
        counts.setdefault(key, np.zeros(BINS))
        for truth in truths:
            s, lateral = geometry.project(truth)
            b = np.minimum((np.asarray(s) / geometry.length_m * BINS).astype(int), BINS - 1)
            np.add.at(sums[key], b, np.abs(lateral))
            np.add.at(counts[key], b, 1)
        print(f"{pid} {ap} done", file=sys.stderr)
    from secnav.plots import plot_class_tracks, plot_error_along_paths

    for cls in sorted({scenario.path(pid).path_class for pid in path_ids}):
        title = f"path class {cls}, {label}: {args.sample} true tracks per path and approach"
        plot_class_tracks(scenario, cls, tracks, out / f"class{cls}.png", title=title)
    x = (np.arange(BINS) + 0.5) / BINS
    curves = {k: (x, np.divide(sums[k], counts[k], out=np.full(BINS, np.nan), where=counts[k] > 0)) for k in sums}
    plot_error_along_paths(curves, out / "error_along_path.png", title=f"{label}, {trials} trials per path")
    print(f"wrote {out}/class*.png, {out}/error_along_path.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
