"""The robustness experiment: every fault at a few strengths, defended and undefended, both approaches.

A sweep (:mod:`secnav.sweep`, resumable ``results.csv``) of one path: each *cell* is (fault, strength, approach,
defences) with ``trials`` episodes on the same seeds (common random numbers: cells differ only by what they
change). Per cell, :func:`cell_stats` gives the shares of trials that stay fully inside the corridor, reach the
goal, stop safely inside, end outside; the monitor's detection delay and exclusions; the Stanford diagram's counts.
:func:`write_report` writes ``robustness.md``, one PNG per fault and the Stanford diagram (docs/experiments.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from secnav import sweep

FAULT_GRID: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "none": ("",),
        "spoof": ("spoof=5,at=10s", "spoof=15,at=10s", "spoof=30,at=10s"),
        "spoof_ramp": ("spoof_ramp=0.2,at=5s", "spoof_ramp=0.5,at=5s", "spoof_ramp=1,at=5s"),
        "decoy": ("decoy=5,at=10s", "decoy=10,at=10s", "decoy=20,at=10s"),
        "remove": ("remove,at=5s", "remove,at=15s", "remove,at=25s"),
        "blind": ("blind=2,at=10s", "blind=5,at=10s", "blind=10,at=10s"),
        "drop": ("drop=0.2", "drop=0.5", "drop=0.8"),
        "miss": ("miss=0.1", "miss=0.3", "miss=0.5"),
        "false": ("false=0.1", "false=0.3", "false=0.5"),
        "confuse": ("confuse=0.05", "confuse=0.1", "confuse=0.2"),
        "baseline_error": ("baseline_error=1.02", "baseline_error=1.05", "baseline_error=1.1"),
        "slip": ("slip=0.3,at=0m,len=8", "slip=0.1,at=0m,len=8", "slip=0.02,at=0m,len=8"),
        "kidnap": ("kidnap=1,at=15s", "kidnap=3,at=15s", "kidnap=5,at=15s"),
    }
)
"""Per fault, its strengths as ``--fault`` strings (``none``: the clean cell, where every alarm is a false one).
``remove`` has no value: its strengths are three start times. Slip acts at the start (a patch where the wheels
need traction; mid-path on a straight they need almost none, docs/faults.md)."""

DEFENDED: Mapping[str, str] = MappingProxyType(
    {"ekf": "raim,monitor,gate,integrity,scale", "lanbloc": "raim,monitor,gate,scale"}
)
"""The defended set per approach: approach 1 (``lanbloc``) without the ``integrity`` fail-safe, which stops it at
the start (its protection level is a single fix's, docs/integrity.md)."""

APPROACHES = ("ekf", "lanbloc")


def grid_strengths(item: str) -> tuple[str, tuple[str, ...]]:
    """A ``--faults`` item: ``NAME`` (every strength of :data:`FAULT_GRID` ``NAME``) or ``NAME=VALUE`` (its
    strengths whose value is ``VALUE``, compared as numbers: ``spoof=15`` is ``spoof=15,at=10s``); returns the
    fault's name and the strengths. So the issue's protocol cells (``spoof=15``, ``drop=0.5``, ``blind=10``) run
    without the whole grid."""
    name, _, value = item.strip().partition("=")
    if name not in FAULT_GRID:
        raise ValueError(f"unknown fault {name!r}: known {', '.join(FAULT_GRID)}")
    texts = FAULT_GRID[name]
    if not value:
        return name, texts
    try:
        wanted = float(value)
    except ValueError:
        raise ValueError(f"fault {item!r}: {value!r} is not a number") from None

    def _value(text: str) -> float | None:
        head = text.split(",")[0].partition("=")[2]
        return float(head) if head else None

    values = [_value(t) for t in texts]
    if all(v is None for v in values):
        raise ValueError(f"fault {item!r}: {name} takes no value in the grid; give {name} alone")
    picked = tuple(t for t, v in zip(texts, values, strict=True) if v == wanted)
    if not picked:
        known = ", ".join(f"{v:g}" for v in values if v is not None)
        raise ValueError(f"fault {item!r}: no strength {value} in the grid (known {name}: {known})")
    return name, picked


def fault_names(items: Sequence[str]) -> tuple[str, ...]:
    """The fault names of ``--faults`` items, each once, in order (the report's sections)."""
    return tuple(dict.fromkeys(grid_strengths(i)[0] for i in items))


DEFAULT_PATH = "pc3-p1"  # the short path with the most landmarks per fix: RAIM can exclude, the monitor blame


@dataclass(frozen=True)
class RobustnessConfig:
    """The sweep: which path, trials per cell, seed, perception, faults (names of :data:`FAULT_GRID`)."""

    scenario: str
    path: str = DEFAULT_PATH
    trials: int = 3
    seed: int = 0
    perception: str = "model"
    faults: tuple[str, ...] = tuple(FAULT_GRID)  # items of grid_strengths: NAME or NAME=VALUE
    approaches: tuple[str, ...] = APPROACHES
    time_limit_s: float | None = None  # None: the episode's default (2 x the path at cruise + 60 s)

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for item in self.faults:
            texts = grid_strengths(item)[1]  # raises on an unknown fault or strength
            if seen & set(texts):
                raise ValueError(f"fault {item!r}: a strength of it is already in the list")
            seen |= set(texts)
        bad = [a for a in self.approaches if a not in DEFENDED]
        if bad:
            raise ValueError(f"unknown approach {bad[0]!r}: known {', '.join(DEFENDED)}")


def cell_specs(config: RobustnessConfig) -> list[sweep.EpisodeSpec]:
    """Every episode of the sweep: fault, strength, approach, undefended then defended, trial (that nesting)."""
    from secnav.description.faults import canonical_faults, parse_fault

    specs: list[sweep.EpisodeSpec] = []
    for item in config.faults:
        for text in grid_strengths(item)[1]:
            fault = canonical_faults([parse_fault(text)]) if text else ""
            for approach in config.approaches:
                for defences in ("", DEFENDED[approach]):
                    specs += sweep.expand_grid(
                        config.scenario,
                        [config.path],
                        (approach,),
                        (config.perception,),
                        trials=config.trials,
                        seed=config.seed,
                        time_limit_s=config.time_limit_s,
                        faults=fault,
                        defences=defences,
                    )
    return specs


# ---------------------------------------------------------------------------------------------------------------
# Per trial and per cell

OUTCOMES = ("goal", "safe_stop", "outside", "other")
"""Each trial's one outcome: ``outside`` (ended outside the corridor), else ``goal`` (reached it), else
``safe_stop`` (stopped by the fail-safe or for lack of fixes, inside), else ``other`` (timeout or tipped, inside)."""


def _true(value: Any) -> bool:
    return str(value).strip().lower() in ("true", "1", "1.0")


def _num(value: Any) -> float | None:
    return None if value in ("", None) else float(value)


def classify(row: Mapping[str, Any]) -> dict[str, Any]:
    """One results row's ``inside`` (fully inside the corridor all the way) and ``outcome`` (:data:`OUTCOMES`)."""
    end_inside = _true(row["end_inside"])
    if not end_inside:
        outcome = "outside"
    elif _true(row["reached_goal"]):
        outcome = "goal"
    elif row["status"] in ("safe_stop", "no_fix"):
        outcome = "safe_stop"
    else:
        outcome = "other"
    # inside_fraction counts ticks: a last tick outside is in it, but both are asked so a row cannot contradict.
    return {"inside": end_inside and float(row["inside_fraction"]) >= 1.0, "outcome": outcome}


@dataclass(frozen=True)
class CellStats:
    """What the trials of one cell did (shares of ``n``; delays in seconds, None without a detection)."""

    faults: str
    approach: str
    defences: str
    n: int
    inside: float
    outcomes: Mapping[str, float]
    detections: int  # trials whose monitor declared a landmark moved after the fault started
    correct: int  # of those, the fault's landmark
    delay_s: tuple[float, ...]  # declaration minus the fault's start, per detection
    delay_2m_s: tuple[float, ...]  # declaration minus when the landmark had moved 2 m (spoofs)
    alarms: int  # monitor declarations + fail-safe stops + gate faults + scale declarations (all false when clean)
    raim_detections: int
    hours: float  # simulated driving time
    epochs: int
    available: int
    misleading: int
    hazardous: int

    @property
    def alarms_per_hour(self) -> float:
        return self.alarms / self.hours if self.hours > 0 else 0.0


def _int(value: Any) -> int:
    return int(float(value)) if value not in ("", None) else 0


def cell_stats(rows: Sequence[Mapping[str, Any]]) -> list[CellStats]:
    """Rows grouped by (faults, approach, defences), in first-seen order, summarised."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["faults"], r["approach"], r["defences"]), []).append(r)
    return [_cell(key, group) for key, group in groups.items()]


def _cell(key: tuple[str, str, str], rows: Sequence[Mapping[str, Any]]) -> CellStats:
    kinds = [classify(r) for r in rows]
    n = len(rows)
    delays, delays_2m, correct = [], [], 0
    for r in rows:
        start, t = _num(r["fault_active_s"]), _num(r["first_exclusion_s"])
        if start is None or t is None or t < start:
            continue
        delays.append(t - start)
        correct += int(r["first_excluded"] == r["fault_landmark"] and r["fault_landmark"] != "")
        if (t2 := _num(r["fault_2m_s"])) is not None:
            delays_2m.append(t - t2)
    return CellStats(
        faults=key[0],
        approach=key[1],
        defences=key[2],
        n=n,
        inside=sum(k["inside"] for k in kinds) / n,
        outcomes=MappingProxyType({o: sum(k["outcome"] == o for k in kinds) / n for o in OUTCOMES}),
        detections=len(delays),
        correct=correct,
        delay_s=tuple(delays),
        delay_2m_s=tuple(delays_2m),
        alarms=sum(
            _int(r["monitor_exclusions"]) + _int(r["stops"]) + _int(r["gate_faults"]) + _int(r["scale_detections"])
            for r in rows
        ),
        raim_detections=sum(_int(r["raim_detections"]) for r in rows),
        hours=sum(float(r["sim_time_s"]) for r in rows) / 3600.0,
        epochs=sum(_int(r["epochs"]) for r in rows),
        available=sum(_int(r["available"]) for r in rows),
        misleading=sum(_int(r["misleading"]) for r in rows),
        hazardous=sum(_int(r["hazardous"]) for r in rows),
    )


def stanford_total(rows: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, dict[str, int]]:
    """The Stanford histogram summed over ``rows`` and the exact region counts (epochs, available, MI, HMI)."""
    from secnav.metrics import STANFORD_BINS

    shape = (STANFORD_BINS, STANFORD_BINS)
    counts = np.zeros(shape, dtype=np.int64)
    for r in rows:
        counts += sweep.decode_histogram(r["stanford"], shape)
    regions = {k: sum(_int(r[k]) for r in rows) for k in ("epochs", "available", "misleading", "hazardous")}
    return counts, regions


# ---------------------------------------------------------------------------------------------------------------
# The report


def _fmt_delays(values: Sequence[float]) -> str:
    if not values:
        return "-"
    return f"{float(np.median(values)):.1f} / {max(values):.1f}"


def _strength(faults: str) -> str:
    return faults or "none"


def fault_table(cells: Sequence[CellStats]) -> str:
    """A markdown table of one fault's cells (shares of trials; delays median / max)."""
    head = (
        "| fault | approach | defences | n | fully inside | goal | safe stop | outside | other | "
        "monitor detections (right landmark) | delay from start s | delay from 2 m s | alarms | RAIM det. | "
        "availability | MI | HMI |\n|" + "---|" * 17 + "\n"
    )
    lines = []
    for c in cells:
        o = c.outcomes
        avail = c.available / c.epochs if c.epochs else 0.0
        lines.append(
            f"| `{_strength(c.faults)}` | {c.approach} | {c.defences or 'off'} | {c.n} | {c.inside:.2f} | "
            f"{o['goal']:.2f} | {o['safe_stop']:.2f} | {o['outside']:.2f} | {o['other']:.2f} | "
            f"{c.detections} ({c.correct}) | {_fmt_delays(c.delay_s)} | {_fmt_delays(c.delay_2m_s)} | "
            f"{c.alarms if c.defences else '-'} | {c.raim_detections if c.defences else '-'} | {avail:.3f} | "
            f"{c.misleading} | {c.hazardous} |"
        )
    return head + "\n".join(lines) + "\n"


def _fault_name(faults: str) -> str:
    return faults.split("=")[0].split(",")[0] if faults else "none"


def _integrity_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The Stanford diagram's regions per approach and defences, over every fault (clean cell included)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["approach"], r["defences"]), []).append(r)
    lines = ["| approach | defences | episodes | epochs | availability | MI | HMI |", "|---|---|---|---|---|---|---|"]
    for (approach, defences), group in groups.items():
        _, g = stanford_total([{**r, "stanford": ""} for r in group])
        avail = g["available"] / g["epochs"] if g["epochs"] else 0.0
        lines.append(
            f"| {approach} | {defences or 'off'} | {len(group)} | {g['epochs']} | {avail:.4f} | {g['misleading']} | "
            f"{g['hazardous']} |"
        )
    return "\n".join(lines) + "\n"


def write_report(
    config: RobustnessConfig, rows: Sequence[Mapping[str, Any]], out: str | Path, command: str, note: str = ""
) -> dict[str, Path]:
    """``OUT/robustness.md`` (``command`` at its top), ``OUT/robustness/<fault>.png``, ``OUT/robustness/
    stanford.png``; returns the files by name."""
    from secnav.files import atomic_write_text
    from secnav.plots import plot_robustness_fault, stanford_diagram_counts

    out = Path(out)
    images = out / "robustness"
    cells = cell_stats(rows)
    files: dict[str, Path] = {}
    parts = [f"# Robustness: faults against the defences\n\nRegenerate: `{command}`\n\n{note}{_scope(config, rows)}"]
    counts, regions = stanford_total(rows)
    title = f"every epoch of the robustness runs ({len(rows)} episodes, {config.path})"
    files["stanford"] = stanford_diagram_counts(counts, regions, images / "stanford.png", title=title)
    n = max(regions["epochs"], 1)
    parts.append(
        f"## Stanford diagram\n\nEvery epoch of every run above, defended and undefended: {regions['epochs']} "
        f"epochs, availability {regions['available'] / n:.4f}, MI {regions['misleading']} "
        f"({regions['misleading'] / n:.2e}), HMI {regions['hazardous']} ({regions['hazardous'] / n:.2e}).\n\n"
        f"{_integrity_table(rows)}\n![Stanford diagram](robustness/stanford.png)\n"
    )
    for name in fault_names(config.faults):
        mine = [c for c in cells if _fault_name(c.faults) == name]
        if not mine:
            continue
        png = plot_robustness_fault(
            [_strength(c.faults) for c in mine],
            [f"{c.approach} {'defended' if c.defences else 'undefended'}" for c in mine],
            {
                "fully inside the corridor": [c.inside for c in mine],
                "reached the goal": [c.outcomes["goal"] for c in mine],
                "stopped safely inside": [c.outcomes["safe_stop"] for c in mine],
                "ended outside": [c.outcomes["outside"] for c in mine],
            },
            images / f"{name}.png",
            title=f"{name}: {config.path}, {config.perception} perception, {mine[0].n} trials per cell",
        )
        files[name] = png
        parts.append(f"## `{name}`\n\n{fault_table(mine)}\n![{name}](robustness/{name}.png)\n")
    files["md"] = out / "robustness.md"
    atomic_write_text(files["md"], "\n".join(parts))
    return files


def run_robustness(
    config: RobustnessConfig,
    out: str | Path,
    command: str,
    *,
    backend: str = "loky",
    workers: int | None = None,
    address: str | None = None,
    quiet: bool = False,
    note: str = "",
) -> tuple[list[dict[str, str]], dict[str, Path]]:
    """Run (or resume) the sweep into ``OUT/robustness/results.csv`` and write the report (:func:`write_report`)."""
    from secnav.progress import Progress

    specs = cell_specs(config)
    out = Path(out)
    bar = Progress(len(specs), "episodes", quiet=quiet)

    def report(done: int, _total: int, row: dict[str, Any]) -> None:
        bar.update(n=done - bar.n, info=f"last {row['faults'] or 'none'} {row['approach']} {row['defences'] or 'off'}")

    with bar:
        rows = sweep.run_sweep(specs, out / "robustness" / "results.csv", backend, workers, address, progress=report)
    files = {"results": out / "robustness" / "results.csv", **write_report(config, rows, out, command, note)}
    return rows, files


FULL_TRIALS = 100
RENDERED_FAULTS = ("spoof", "decoy", "blind", "slip")
RENDERED_TRIALS = 5
RENDERED_SLOWDOWN = 25.0
"""Rendered over model perception, core seconds per episode (docs/experiments.md: 15-90 s against 0.6-6 s)."""


def _scope(config: RobustnessConfig, rows: Sequence[Mapping[str, Any]]) -> str:
    """What the run is: path, cells, trials; if reduced, the full runs' commands and their cost at this run's
    measured core seconds per episode."""
    cells = len({(r["faults"], r["approach"], r["defences"]) for r in rows})
    walls = [float(r["wall_time_s"]) for r in rows if r["wall_time_s"] not in ("", None)]
    per = float(np.mean(walls)) if walls else 0.0
    text = (
        f"Path `{config.path}`, {config.perception} perception, seed {config.seed}: {cells} cells (fault and "
        f"strength × approach × undefended / defended) × {config.trials} trials = {len(rows)} episodes, "
        f"{per:.1f} core seconds per episode measured here. Defended sets: "
        + ", ".join(f"{a} `{DEFENDED[a]}`" for a in config.approaches)
        + " (docs/experiments.md, Robustness).\n\n"
    )
    if config.path == DEFAULT_PATH:
        text += (
            f"Why `{DEFAULT_PATH}` (the default; figures for the battlefield): a short path (47 m, ~40 s driven, ~1 "
            "core second an episode) with the most "
            "landmarks per fix of the short paths (3.77, and ≥ 4 in 77 % of the fixes of a clean run; pc1-p1 has 3.00 "
            "and never 4), so RAIM can exclude a landmark and the monitor can test one against the others "
            "(docs/integrity.md).\n\n"
        )
    if config.trials >= FULL_TRIALS:
        return text
    full = cells * FULL_TRIALS
    rendered = sum(1 for r in rows if _fault_name(r["faults"]) in RENDERED_FAULTS) // max(config.trials, 1)
    rendered *= RENDERED_TRIALS
    return text + (
        f"**REDUCED RUN** ({config.trials} trials per cell): shares are of {config.trials} trials and decide "
        f"nothing at the 1 % level. The full run — `secnav experiment robustness --trials {FULL_TRIALS} --out "
        f"out/robustness-full` ({full} episodes, ≈ {full * per / 3600:.1f} core hours at the rate above) and "
        f"`secnav experiment robustness --perception rendered --faults {','.join(RENDERED_FAULTS)} --trials "
        f"{RENDERED_TRIALS} --out out/robustness-rendered` ({rendered} episodes, ≈ "
        f"{rendered * per * RENDERED_SLOWDOWN / 3600:.1f} core hours at ~{RENDERED_SLOWDOWN:g}× the model's "
        "cost) — is not done here.\n\n"
    )
