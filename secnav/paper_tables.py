"""The paper's Tables I and II reproduced: a sweep of both approaches on every safe path, tabulated per path class.

Sapkota & Madria compare approach 1 (BMM+LanBLoc, our ``lanbloc``: the fix replaces the position) with approach 2
(BMM+EKF+LanBLoc, our ``ekf``) on three path classes. Table I gives the percent error of the trajectory length per
class and its mean, Table II the ADE and FDE averaged over the classes. :func:`run_paper_tables` runs the episodes
through the sweep engine (:mod:`secnav.sweep`: resumable ``results.csv``) and writes, beside it,
``tables.json`` (ours per class and approach, with Student-t 95 % intervals, and the paper's values),
``tables.md`` (ours beside the paper's) and two small PNGs (docs/experiments.md, "paper-tables").
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from secnav import sweep
from secnav.files import atomic_write_text
from secnav.perception.identification import FIX_METHODS

APPROACHES = ("lanbloc", "ekf")
"""Approach 1 and approach 2 of the paper, in its order."""

BASELINES = ("dead-reckoning", "oracle")
"""Beyond the paper: odometry only (every fix ignored), and the true state into the same guidance."""
APPROACH_NAMES = MappingProxyType(
    {
        "lanbloc": "approach 1 (BMM+LanBLoc)",
        "ekf": "approach 2 (BMM+EKF+LanBLoc)",
        "dead-reckoning": "dead reckoning (odometry only)",
        "oracle": "oracle (true state into the guidance)",
        "ekf-landmarks": "tightly coupled EKF (ekf-landmarks)",
    }
)
METRICS = ("length_error_pct", "ade_m", "fde_m", "ape_rmse_m", "min_margin_m")
"""The per-episode numbers summarised by a mean and its 95 % interval."""

WORLDS = sweep.WORLDS
"""``physics`` (the MuJoCo rover) or ``kinematic`` (the paper's motion model, :mod:`secnav.kinematic`)."""
PHYSICS_APPROACHES = ("lanbloc", "ekf", "dead-reckoning", "ekf-landmarks")
KINEMATIC_APPROACHES = ("lanbloc", "ekf", "dead-reckoning", "oracle")


@dataclass(frozen=True)
class PaperValues:
    """The numbers the paper reports, as printed there (rounded to two decimals)."""

    source: str
    length_error_pct: Mapping[str, Mapping[str, float]]  # approach -> "1" | "2" | "3" | "mean"
    ade_m: Mapping[str, float]  # approach -> mean over the path classes
    fde_m: Mapping[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "length_error_pct": {a: dict(v) for a, v in self.length_error_pct.items()},
            "ade_m": dict(self.ade_m),
            "fde_m": dict(self.fde_m),
        }


PAPER = PaperValues(
    source=(
        "Sapkota & Madria, Secure Navigation using Landmark-based Localization in a GPS-denied Environment: "
        "Table I (percent error of the trajectory length per path class, and the mean of the classes) and "
        "Table II (ADE and FDE, mean over all path classes); approach 1 = BMM+LanBLoc, approach 2 = BMM+EKF+LanBLoc"
    ),
    length_error_pct=MappingProxyType(
        {
            "lanbloc": MappingProxyType({"1": 9.93, "2": 11.23, "3": 10.31, "mean": 10.49}),
            "ekf": MappingProxyType({"1": 5.76, "2": 7.42, "3": 6.35, "mean": 6.51}),
        }
    ),
    ade_m=MappingProxyType({"lanbloc": 5.56, "ekf": 2.97}),
    fde_m=MappingProxyType({"lanbloc": 5.99, "ekf": 3.27}),
)


@dataclass(frozen=True)
class PaperTablesConfig:
    """What the tables are made of. ``paths`` None: every safe path of the scenario."""

    scenario: str
    perception: str = "model"
    trials: int = 1
    paths: tuple[str, ...] | None = None
    seed: int = 0
    world: str = "physics"
    approaches: tuple[str, ...] | None = None  # None: the paper's two, and in the kinematic world the baselines
    profile: str = "calibrated"  # the kinematic world's noise profile
    faults: str = ""  # secnav.description.faults.canonical_faults, injected into every episode; "" for none
    fix_method: str = "trilateration"  # LanBLoc's fix (secnav.navigator.NavigatorConfig.fix_method)

    def __post_init__(self) -> None:
        if self.world not in WORLDS:
            raise ValueError(f"world {self.world!r} is not one of {', '.join(WORLDS)}")
        if self.perception not in ("model", "rendered"):
            raise ValueError(f"perception must be model or rendered, got {self.perception!r}")
        if self.world == "kinematic" and self.perception != "model":
            raise ValueError("the kinematic world has model perception only (the fitted sensor model)")
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        allowed = KINEMATIC_APPROACHES if self.world == "kinematic" else PHYSICS_APPROACHES
        bad = [a for a in self.approaches or () if a not in allowed]
        if bad:
            raise ValueError(
                f"approach(es) {', '.join(bad)} not in the {self.world} world; known: {', '.join(allowed)}"
            )
        if self.fix_method not in FIX_METHODS:
            raise ValueError(f"fix method {self.fix_method!r} is not one of {', '.join(FIX_METHODS)}")
        if self.world == "kinematic" and self.fix_method != "trilateration":
            raise ValueError("the kinematic world's batched fix is trilateration only; resection needs --world physics")
        if self.world == "physics" and self.profile != "calibrated":
            raise ValueError("noise profiles are for the kinematic world; the physics world has its own noise")

    @property
    def chosen_approaches(self) -> tuple[str, ...]:
        if self.approaches is not None:
            return self.approaches
        return APPROACHES + BASELINES if self.world == "kinematic" else APPROACHES

    def command(self, out: str | Path) -> str:
        """The ``secnav`` command that makes these tables (the backend options do not change a row)."""
        parts = ["secnav experiment paper-tables", f"--scenario {self.scenario}", f"--world {self.world}"]
        if self.world == "kinematic":
            parts.append(f"--profile {self.profile}")
        parts += [f"--perception {self.perception}", f"--trials {self.trials}", f"--seed {self.seed}"]
        if self.paths is not None:
            parts.append(f"--paths {','.join(self.paths)}")
        if self.approaches is not None:
            parts.append(f"--approaches {','.join(self.approaches)}")
        parts += [f"--fault {f}" for f in self.faults.split(";") if f]
        if self.fix_method != "trilateration":
            parts.append(f"--fix-method {self.fix_method}")
        return " ".join([*parts, f"--out {out}"])


def mean_ci95(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and Student-t 95 % interval of the mean: ``t.ppf(0.975, n-1) * s / sqrt(n)`` either side.

    One value gives the interval ``[mean, mean]`` (no spread to estimate). Returns ``(mean, low, high)``.
    """
    from scipy import stats

    x = np.asarray(values, dtype=float)
    if x.size == 0:
        raise ValueError("mean_ci95 needs at least one value")
    mean = float(x.mean())
    if x.size == 1:
        return mean, mean, mean
    half = float(stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half


def _summary(rows: Sequence[Mapping[str, str]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for m in METRICS:
        mean, lo, hi = mean_ci95([float(r[m]) for r in rows])
        out[m] = {"mean": mean, "ci95": [lo, hi]}
    out["min_margin_min_m"] = float(np.min([float(r["min_margin_m"]) for r in rows]))
    out["inside_share"] = float(np.mean([float(r["inside_fraction"]) == 1.0 for r in rows]))
    out["goal_share"] = float(np.mean([str(r["reached_goal"]) == "True" for r in rows]))
    out["episodes"] = len(rows)
    return out


def summarise(rows: Sequence[Mapping[str, str]]) -> dict[str, dict[str, dict[str, Any]]]:
    """``results.csv`` rows -> ``{class: {approach: summary}}`` for each path class present and ``"all"``."""
    classes = sorted({int(r["path_class"]) for r in rows})
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for cls in [*map(str, classes), "all"]:
        sel = [r for r in rows if cls == "all" or str(r["path_class"]) == cls]
        present = list(dict.fromkeys(r["approach"] for r in rows))
        known = (*APPROACHES, *BASELINES)
        order = [a for a in known if a in present] + [a for a in present if a not in known]
        out[cls] = {ap: _summary(chosen) for ap in order if (chosen := [r for r in sel if r["approach"] == ap])}
    return out


def mean_of_classes(classes: Mapping[str, Mapping[str, Any]], approach: str, metric: str) -> float:
    """The mean of the per-class means (the paper's "mean" column), over the numbered classes present."""
    values = [v[approach][metric]["mean"] for k, v in classes.items() if k != "all" and approach in v]
    return float(np.mean(values))


def _finite(obj: Any) -> Any:
    """NaN and infinities as JSON null (strict JSON has no NaN)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def tables_dict(rows: Sequence[Mapping[str, str]], config: PaperTablesConfig, command: str) -> dict[str, Any]:
    """The content of ``tables.json``."""
    return {
        "classes": summarise(rows),
        "paper": PAPER.to_dict(),
        "world": config.world,
        "profile": config.profile if config.world == "kinematic" else None,
        "perception": config.perception,
        "trials": config.trials,
        **({"faults": config.faults} if config.faults else {}),
        **({"fix_method": config.fix_method} if config.fix_method != "trilateration" else {}),
        "command": command,
    }


def _pm(stat: Mapping[str, Any], digits: int) -> str:
    lo, hi = stat["ci95"]
    return f"{stat['mean']:.{digits}f} ± {(hi - lo) / 2:.{digits}f}"


def _table_i(classes: Mapping[str, Any]) -> list[str]:
    lines = [
        "| path class | approach 1 ours | approach 1 paper | approach 2 ours | approach 2 paper |",
        "|---|---|---|---|---|",
    ]
    # Every class of ours or the paper's: a class the sweep left out still shows the paper's number.
    numbered = sorted(
        {*(k for k in classes if k != "all"), *(k for k in PAPER.length_error_pct["ekf"] if k != "mean")}, key=int
    )
    for cls in numbered:
        cells = []
        for ap in APPROACHES:
            mine = classes.get(cls, {})
            ours = _pm(mine[ap]["length_error_pct"], 2) if ap in mine else "–"
            paper = PAPER.length_error_pct[ap].get(cls)
            cells += [ours, "–" if paper is None else f"{paper:.2f}"]
        lines.append(f"| {cls} | " + " | ".join(cells) + " |")
    means = [f"{mean_of_classes(classes, ap, 'length_error_pct'):.2f}" for ap in APPROACHES]
    lines.append(
        f"| mean of the classes | {means[0]} | {PAPER.length_error_pct['lanbloc']['mean']:.2f} | {means[1]} | "
        f"{PAPER.length_error_pct['ekf']['mean']:.2f} |"
    )
    pooled = [_pm(classes["all"][ap]["length_error_pct"], 2) if ap in classes["all"] else "–" for ap in APPROACHES]
    lines.append(f"| all episodes | {pooled[0]} | | {pooled[1]} | |")
    return lines


def _table_ii(classes: Mapping[str, Any]) -> list[str]:
    lines = [
        "| approach | metric | ours, mean of the classes | ours, all episodes | paper |",
        "|---|---|---|---|---|",
    ]
    for ap in APPROACHES:
        if ap not in classes["all"]:
            continue
        for metric, paper in (("ade_m", PAPER.ade_m), ("fde_m", PAPER.fde_m)):
            name = "ADE m" if metric == "ade_m" else "FDE m"
            lines.append(
                f"| {APPROACH_NAMES[ap]} | {name} | {mean_of_classes(classes, ap, metric):.2f} | "
                f"{_pm(classes['all'][ap][metric], 2)} | {paper[ap]:.2f} |"
            )
    return lines


def _extra_table(classes: Mapping[str, Any]) -> list[str]:
    lines = [
        "| path class | approach | episodes | length error % | ADE m | FDE m | APE RMSE m | inside share | "
        "min margin m, mean | min margin m, least | goal share |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cls, by_ap in classes.items():
        for ap, s in by_ap.items():
            lines.append(
                f"| {cls} | {ap} | {s['episodes']} | {_pm(s['length_error_pct'], 2)} | {_pm(s['ade_m'], 3)} | "
                f"{_pm(s['fde_m'], 3)} | {_pm(s['ape_rmse_m'], 3)} | {s['inside_share']:.3f} | "
                f"{_pm(s['min_margin_m'], 3)} | {s['min_margin_min_m']:.3f} | {s['goal_share']:.3f} |"
            )
    return lines


def ekf_beats_lanbloc(classes: Mapping[str, Any], metric: str = "length_error_pct") -> dict[str, bool | None]:
    """Per path class: whether approach 2's 95 % interval of ``metric`` lies wholly below approach 1's (None when a
    class lacks one of them)."""
    out: dict[str, bool | None] = {}
    for cls, by_ap in classes.items():
        if "ekf" in by_ap and "lanbloc" in by_ap:
            out[cls] = bool(by_ap["ekf"][metric]["ci95"][1] < by_ap["lanbloc"][metric]["ci95"][0])
        else:
            out[cls] = None
    return out


def _verdicts(classes: Mapping[str, Any]) -> list[str]:
    lines = []
    for metric in ("length_error_pct", "ade_m", "fde_m"):
        verdict = ekf_beats_lanbloc(classes, metric)
        cells = ", ".join(f"class {c}: {'yes' if v else 'no'}" for c, v in verdict.items() if v is not None)
        lines.append(f"- {metric}: {cells}")
    return lines


def tables_markdown(tables: Mapping[str, Any]) -> str:
    """``tables.md``: Table I and Table II, ours beside the paper's, and what the paper does not report."""
    classes = tables["classes"]
    profile = f", noise profile `{tables['profile']}`" if tables.get("profile") else ""
    profile += f", fix method `{tables['fix_method']}`" if tables.get("fix_method") else ""
    caption = (
        f"World `{tables['world']}`{profile}, perception `{tables['perception']}`, {tables['trials']} trial(s) per "
        f"path and approach. Ours: mean ± half-width of the Student-t 95 % interval of the mean over the episodes. "
        f"Command: `{tables['command']}`. Paper: {PAPER.source}."
    )
    parts = [
        "# The paper's Tables I and II",
        "",
        caption,
        "",
        "## Table I: percent error of the trajectory length",
        "",
        *_table_i(classes),
        "",
        "## Table II: ADE and FDE",
        "",
        *_table_ii(classes),
        "",
        "## Also measured (not in the paper)",
        "",
        "Every approach run, the baselines included (dead reckoning: odometry only, every fix ignored; oracle: the "
        "true state into the same guidance), so the share of the error that is perception and the share that is "
        "guidance can be read off. APE RMSE: the estimate against the true track; inside share: episodes that never "
        "left the corridor; min margin: the least signed distance to the corridor's edge of an episode (negative: "
        "outside), its mean over the episodes and the least of all; goal share: episodes that ended within the goal "
        "radius.",
        "",
        *_extra_table(classes),
        "",
        "Approach 2 better than approach 1 with non-overlapping 95 % intervals:",
        "",
        *_verdicts(classes),
        "",
    ]
    return "\n".join(parts)


def write_tables(rows: Sequence[Mapping[str, str]], config: PaperTablesConfig, out: str | Path) -> dict[str, Path]:
    """``tables.json``, ``tables.md``, ``errors.png`` and ``paper_vs_ours.png`` in ``out``; returns the files."""
    from secnav.plots import plot_error_distributions, plot_ours_vs_paper

    out = Path(out)
    tables = tables_dict(rows, config, config.command(out))
    files = {
        "json": atomic_write_text(out / "tables.json", json.dumps(_finite(tables), indent=2) + "\n"),
        "md": atomic_write_text(out / "tables.md", tables_markdown(tables)),
    }
    present = list(dict.fromkeys(r["approach"] for r in rows))
    files["errors_png"] = plot_error_distributions(rows, out / "errors.png", approaches=present)
    files["paper_png"] = plot_ours_vs_paper(_comparison_panels(tables["classes"]), out / "paper_vs_ours.png")
    return files


def _comparison_panels(classes: Mapping[str, Any]) -> list[tuple[str, dict, dict]]:
    """Table I per class (ours with its interval) and the mean of the classes; Table II's ADE and FDE."""
    length_ours: dict[str, dict[str, tuple[float, float, float]]] = {}
    length_paper: dict[str, dict[str, float]] = {}
    table_ii_ours: dict[str, dict[str, tuple[float, float, float]]] = {}
    table_ii_paper: dict[str, dict[str, float]] = {}
    for ap in APPROACHES:
        length_ours[ap] = {}
        for cls, by_ap in classes.items():
            if cls != "all" and ap in by_ap:
                stat = by_ap[ap]["length_error_pct"]
                length_ours[ap][f"class {cls}"] = (stat["mean"], *stat["ci95"])
        moc = mean_of_classes(classes, ap, "length_error_pct")
        length_ours[ap]["mean"] = (moc, moc, moc)
        length_paper[ap] = {("mean" if k == "mean" else f"class {k}"): v for k, v in PAPER.length_error_pct[ap].items()}
        table_ii_ours[ap] = {}
        for metric, name in (("ade_m", "ADE"), ("fde_m", "FDE")):
            moc = mean_of_classes(classes, ap, metric)
            table_ii_ours[ap][name] = (moc, moc, moc)
        table_ii_paper[ap] = {"ADE": PAPER.ade_m[ap], "FDE": PAPER.fde_m[ap]}
    return [
        ("Table I: length error (%)", length_ours, length_paper),
        ("Table II: mean of the classes (m)", table_ii_ours, table_ii_paper),
    ]


RowCallback = Callable[[int, int, dict[str, Any]], None]


def _progress_reporter(total: int, quiet: bool) -> tuple[Any, RowCallback]:
    """A :class:`~secnav.progress.Progress` bar and the sweep callback that moves it, showing running means."""
    from secnav.progress import Progress

    bar = Progress(total, "episodes", quiet=quiet)
    seen: dict[str, list[float]] = {}

    def report(done: int, _total: int, row: dict[str, Any]) -> None:
        seen.setdefault(row["approach"], []).append(float(row["length_error_pct"]))
        means = ", ".join(f"{ap} {np.mean(v):.2f}" for ap, v in seen.items() if v)
        # ``done`` counts the rows a resumed sweep found already there: the bar jumps to it.
        bar.update(n=done - bar.n, info=f"mean length error % {means}; last {row['path']} {row['approach']}")

    return bar, report


def run_paper_tables(
    config: PaperTablesConfig,
    out: str | Path,
    *,
    backend: str = "loky",
    workers: int | None = None,
    address: str | None = None,
    quiet: bool = False,
) -> tuple[list[dict[str, str]], dict[str, Path]]:
    """Run (or resume) the sweep into ``out/results.csv`` and write the tables; returns the rows and the files."""
    specs = sweep.expand_grid(
        config.scenario,
        config.paths,
        approaches=config.chosen_approaches,
        perceptions=(config.perception,),
        trials=config.trials,
        seed=config.seed,
        world=config.world,
        profile=config.profile,
        faults=config.faults,
        fix_method=config.fix_method,
    )
    out = Path(out)
    bar, report = _progress_reporter(len(specs), quiet)
    with bar:
        rows = sweep.run_sweep(specs, out / "results.csv", backend, workers, address, progress=report)
    files = {"results": out / "results.csv", **write_tables(rows, config, out)}
    return rows, files
