"""The kinematic world's paper-noise profile: the localization noise that gives approach 1 the paper's Table I error.

The paper gives no noise figures. :func:`fit_paper_noise` finds the factor ``k`` on the fitted sensor model's range
and bearing noise (:func:`secnav.perception.batch_sensor_model.scaled_params`: spreads and reported sigma times
``k``) for which approach 1 (``lanbloc``) in the kinematic world gives Table I's mean length error (the mean of the
three class means, 10.49 %), and writes it as a :class:`~secnav.kinematic.KinematicProfile`
(:data:`secnav.description.resources.PAPER_NOISE`, read by ``--profile paper-noise``). Everything else (process
noise, terrain, gyro, odometry) stays the calibrated profile's.

The search: the error grows with ``k``; ``k = 1`` is the calibrated model (far below the target), the upper end of
the bracket doubles from 4 until the error passes the target, then the Illinois variant of regula falsi on
``log k`` until the error is within ``tol_pct`` of the target. Every evaluation runs the same trials (seeds from
``SeedSequence(seed)``, as the sweeps draw them), so the error is a deterministic function of ``k`` and the search
converges; ``trials`` per path sets its Monte Carlo precision.
"""

from __future__ import annotations

import dataclasses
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

__all__ = ["fit_paper_noise", "length_error_at"]


def _path_errors(scenario_file: str, path_id: str, seeds: list[int], scale: float) -> tuple[int, float]:
    scenario = load_scenario(scenario_file)
    profile = KinematicProfile(name="paper-noise", localization_noise_scale=scale)
    run = run_trials(scenario, seeds, KinematicConfig(path_id=path_id, approach="lanbloc", profile=profile))
    return scenario.path(path_id).path_class, float(np.mean([r["length_error_pct"] for r in run.rows]))


def length_error_at(
    scenario_file: str, scale: float, trials: int, seed: int = 0, workers: int | None = None
) -> tuple[float, dict[str, float]]:
    """Approach 1's mean of the class means of the length error (%) at noise scale ``scale``, and the class means."""
    from joblib import Parallel, delayed

    scenario = load_scenario(scenario_file)
    seeds = trial_seeds(seed, trials)
    jobs = (delayed(_path_errors)(scenario_file, p.id, seeds, scale) for p in scenario.safe_paths)
    results = Parallel(n_jobs=workers or -1, backend="loky")(jobs)
    by_class: dict[int, list[float]] = {}
    for cls, err in results:
        by_class.setdefault(cls, []).append(err)
    means = {str(c): float(np.mean(v)) for c, v in sorted(by_class.items())}
    return float(np.mean(list(means.values()))), means


def fit_paper_noise(
    scenario_file: str,
    out: str | Path | None = None,
    *,
    trials: int = 16,
    seed: int = 0,
    target_pct: float = PAPER.length_error_pct["lanbloc"]["mean"],
    tol_pct: float = 0.1,
    max_evaluations: int = 12,
    workers: int | None = None,
    quiet: bool = False,
    report: Callable[[str], None] = print,
) -> tuple[KinematicProfile, Path]:
    """Fit the noise scale (see the module docstring), write the profile to ``out`` and return it with the path."""
    evaluations: list[dict[str, Any]] = []

    def f(scale: float) -> float:
        mean, classes = length_error_at(scenario_file, scale, trials, seed, workers)
        evaluations.append({"scale": scale, "length_error_pct": mean, "classes": classes})
        if not quiet:
            report(f"scale {scale:8.4f}: approach 1 mean length error {mean:7.3f} % (target {target_pct:.2f} %)")
        return mean - target_pct

    lo, g_lo = 1.0, f(1.0)
    if g_lo >= 0:
        raise ValueError(f"the calibrated model already gives {g_lo + target_pct:.2f} % >= the target {target_pct} %")
    hi, g_hi = 4.0, f(4.0)
    while g_hi < 0 and len(evaluations) < max_evaluations:
        lo, g_lo = hi, g_hi
        hi, g_hi = hi * 2.0, f(hi * 2.0)
    best = min(evaluations, key=lambda e: abs(e["length_error_pct"] - target_pct))
    side = 0
    while abs(best["length_error_pct"] - target_pct) > tol_pct and len(evaluations) < max_evaluations and g_hi >= 0:
        u_lo, u_hi = math.log(lo), math.log(hi)
        u = u_hi - g_hi * (u_hi - u_lo) / (g_hi - g_lo)  # regula falsi on log k
        k = math.exp(u)
        g = f(k)
        if g < 0:
            lo, g_lo = k, g
            if side == -1:
                g_hi /= 2.0  # Illinois: halve the stale end's value so the bracket shrinks from both sides
            side = -1
        else:
            hi, g_hi = k, g
            if side == 1:
                g_lo /= 2.0
            side = 1
        best = min(evaluations, key=lambda e: abs(e["length_error_pct"] - target_pct))
    command = f"secnav experiment fit-paper-noise --scenario {scenario_file} --trials {trials} --seed {seed}"
    profile = dataclasses.replace(
        KinematicProfile(name="paper-noise", localization_noise_scale=float(best["scale"])),
        fit_info={
            "command": command,
            "target_pct": target_pct,
            "achieved_pct": best["length_error_pct"],
            "achieved_classes_pct": best["classes"],
            "trials_per_path": trials,
            "seed": seed,
            "evaluations": evaluations,
        },
    )
    path = Path(out) if out is not None else regenerate_target(PAPER_NOISE)
    path.parent.mkdir(parents=True, exist_ok=True)
    return profile, profile.to_json(path)
