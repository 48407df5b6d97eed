"""The kinematic world's paper-noise profile: the localization noise that gives approach 1 the paper's Table I error.

The paper gives no noise figures. :func:`fit_paper_noise` finds the factor ``k`` on the fitted sensor model's range
and bearing noise (:func:`secnav.perception.batch_sensor_model.scaled_params`: spreads and reported sigma times
``k``) for which approach 1 (``lanbloc``) in the kinematic world gives Table I's mean length error (the mean of the
three class means, 10.49 %), and writes it as a :class:`~secnav.kinematic.KinematicProfile`
(:data:`secnav.description.resources.PAPER_NOISE`, read by ``--profile paper-noise``). Everything else (process
noise, terrain, gyro, odometry) stays the calibrated profile's.

The search evaluates a grid of factors at once: on each path one batch holds ``trials`` trials at every factor of
the grid (the same trials, seeds from ``SeedSequence(seed)`` as the sweeps draw them, at each factor: common random
numbers, so the error is a smooth function of ``k``), which costs little more than one factor alone. The error
grows with ``k``; the factor is where the grid's curve crosses the target, interpolated linearly in ``log k``
between the two grid points around it; each further pass puts a finer grid between those two. ``trials`` per path
sets the Monte Carlo precision (the committed fit's evaluations are in its ``fit_info``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from secnav.description.resources import PAPER_NOISE, regenerate_target
from secnav.description.scenario import load_scenario
from secnav.kinematic import KinematicConfig, KinematicProfile, run_trials
from secnav.paper_tables import PAPER
from secnav.sweep import trial_seeds

__all__ = ["fit_paper_noise", "length_error_grid"]


def _path_errors(scenario_file: str, path_id: str, seeds: list[int], scales: list[float]) -> tuple[int, list[float]]:
    """One path's mean approach-1 length error at each factor, all factors in one batch."""
    scenario = load_scenario(scenario_file)
    per = [s for _ in scales for s in seeds]
    factors = [k for k in scales for _ in seeds]
    run = run_trials(scenario, per, KinematicConfig(path_id=path_id, approach="lanbloc"), noise_scales=factors)
    errs = np.array([r["length_error_pct"] for r in run.rows]).reshape(len(scales), len(seeds))
    return scenario.path(path_id).path_class, [float(v) for v in errs.mean(axis=1)]


def length_error_grid(
    scenario_file: str, scales: list[float], trials: int, seed: int = 0, workers: int | None = None
) -> list[dict[str, Any]]:
    """Approach 1's mean of the class means of the length error (%) at each factor, with the class means."""
    from joblib import Parallel, delayed

    scenario = load_scenario(scenario_file)
    seeds = trial_seeds(seed, trials)
    jobs = (delayed(_path_errors)(scenario_file, p.id, seeds, scales) for p in scenario.safe_paths)
    results = Parallel(n_jobs=workers or -1, backend="loky")(jobs)
    out = []
    for j, k in enumerate(scales):
        by_class: dict[int, list[float]] = {}
        for cls, errs in results:
            by_class.setdefault(cls, []).append(errs[j])
        means = {str(c): float(np.mean(v)) for c, v in sorted(by_class.items())}
        out.append({"scale": k, "length_error_pct": float(np.mean(list(means.values()))), "classes": means})
    return out


def _crossing(evaluations: list[dict[str, Any]], target: float) -> tuple[float, float, float]:
    """The factor where the evaluated curve crosses ``target`` (linear in log k), and the two factors around it."""
    pts = sorted((e["scale"], e["length_error_pct"]) for e in evaluations)
    for (k0, f0), (k1, f1) in itertools.pairwise(pts):
        if f0 <= target <= f1 and f1 > f0:
            u = math.log(k0) + (target - f0) / (f1 - f0) * (math.log(k1) - math.log(k0))
            return math.exp(u), k0, k1
    raise ValueError(
        f"the approach-1 error does not cross {target} % on the factors tried: "
        + ", ".join(f"{k:g}: {f:.2f} %" for k, f in pts)
    )


def fit_paper_noise(
    scenario_file: str,
    out: str | Path | None = None,
    *,
    trials: int = 8,
    seed: int = 0,
    target_pct: float = PAPER.length_error_pct["lanbloc"]["mean"],
    grid: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 11.0),
    passes: int = 2,
    workers: int | None = None,
    quiet: bool = False,
    report: Callable[[str], None] = print,
) -> tuple[KinematicProfile, Path]:
    """Fit the noise factor (see the module docstring), write the profile to ``out`` and return it with the path."""
    evaluations: list[dict[str, Any]] = []
    scales = list(grid)
    for p in range(passes):
        found = length_error_grid(scenario_file, scales, trials, seed, workers)
        evaluations += found
        if not quiet:
            for e in found:
                report(
                    f"pass {p + 1}: factor {e['scale']:7.4f}: approach 1 length error {e['length_error_pct']:7.3f} %"
                )
        k, k0, k1 = _crossing(evaluations, target_pct)
        scales = [float(v) for v in np.geomspace(k0, k1, 6)[1:-1]]
    command = f"secnav experiment fit-paper-noise --scenario {scenario_file} --trials {trials} --seed {seed}"
    command += f" --passes {passes}"
    profile = dataclasses.replace(
        KinematicProfile(name="paper-noise", localization_noise_scale=round(k, 4)),
        fit_info={
            "command": command,
            "target_pct": target_pct,
            "method": "grid of factors per pass, crossing interpolated linearly in log k",
            "bracket": [k0, k1],
            "trials_per_path": trials,
            "seed": seed,
            "evaluations": sorted(evaluations, key=lambda e: e["scale"]),
        },
    )
    path = Path(out) if out is not None else regenerate_target(PAPER_NOISE)
    path.parent.mkdir(parents=True, exist_ok=True)
    return profile, profile.to_json(path)
