"""Monte Carlo sweeps: many episodes from a grid, on joblib/loky locally or Ray on a cluster, resumable.

A sweep is a list of :class:`EpisodeSpec` (scenario, path, approach, perception, trial, seed, ...), expanded from a
grid by :func:`expand_grid`. Each spec runs through one pure function, :func:`run_spec` (spec -> summary row), so
the rows do not depend on where or in which order they ran:

- **seeds** come from ``numpy.random.SeedSequence(seed).spawn(trials)``: trial ``i`` has the same episode seed on
  every path and for every approach (common random numbers: approaches are compared on the same draws), and the
  seed does not depend on the backend, the worker count or the order;
- **results** are appended to ``results.csv`` one row per finished episode, each row one ``write`` on a file opened
  for appending and flushed to disk, so a sweep stopped by Ctrl-C, SIGKILL or a crashed worker keeps every row it
  finished. :func:`run_sweep` on the same file resumes: it drops a half-written last line, skips the specs already
  there and runs the rest. When every spec is done the file is rewritten (atomically) in spec order, so a sweep
  gives the same bytes whatever the backend, worker count, order or interruptions (wall-clock columns aside: their
  names contain ``wall``).

Backends: ``serial`` (this process), ``loky`` (joblib's process pool, one process per core, the default) and
``ray`` (the ``ray`` extra; tasks retried when a worker dies; ``address`` joins an existing cluster, otherwise a
local one with ``workers`` CPUs is started). See docs/experiments.md.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.files import atomic_write_text

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario
    from secnav.episode import EpisodeResult

BACKENDS = ("serial", "loky", "ray")
WORLDS = ("physics", "kinematic")
"""``physics``: the MuJoCo rover, one episode per task; ``kinematic`` (:mod:`secnav.kinematic`): the paper's motion
model, one path's trials (same approach, perception and profile) as one batched task."""

SPEC_FIELDS = (
    "scenario",
    "path",
    "path_class",
    "approach",
    "perception",
    "world",
    "trial",
    "seed",
    "faults",
    "defences",
    "fix_method",
)
SUMMARY_FIELDS = (
    "status",
    "reached_goal",
    "inside_fraction",
    "min_margin_m",
    "hazard_intrusions",
    "ade_m",
    "fde_m",
    "length_error_pct",
    "ape_rmse_m",
    "ape_mean_m",
    "ape_max_m",
    "fixes",
    "captures",
    "fix_rate",
    "ticks",
    "sim_time_s",
    "path_length_m",
)
DEFENCE_FIELDS = (
    "raim_detections",
    "raim_exclusions",
    "raim_flagged",
    "monitor_exclusions",
    "gate_rejections",
    "gate_faults",
    "slowdowns",
    "stops",
    "scale_detections",
)
"""The defences' counters of ``summary.json`` (empty in a row without defences)."""
EPISODE_FIELDS = (
    "end_inside",
    "epochs",
    "available",
    "misleading",
    "hazardous",
    "fault_active_s",
    "fault_landmark",
    "fault_2m_s",
    "first_exclusion_s",
    "first_excluded",
    "stanford",
)
"""Per-episode figures from the per-tick arrays: whether the rover ended inside the corridor, the Stanford
diagram's counts (:func:`secnav.metrics.integrity_stats`, every episode, defended or not), the first fault's start,
its landmark and when that landmark's displacement reached 2 m (spoofs), the monitor's first declaration, and the
episode's Stanford histogram (:func:`secnav.metrics.stanford_histogram`, :func:`encode_histogram`)."""
FIELDS = SPEC_FIELDS + SUMMARY_FIELDS + DEFENCE_FIELDS + EPISODE_FIELDS + ("wall_time_s",)
"""Columns of ``results.csv``, in order. Only ``wall_time_s`` depends on the machine."""
LEGACY_FIELDS = tuple(f for f in FIELDS if f not in ("defences", "fix_method", *DEFENCE_FIELDS, *EPISODE_FIELDS))
"""The columns before defences existed: such a file is read (its rows without defences) and rewritten in FIELDS."""
PRE_SCALE_FIELDS = tuple(f for f in FIELDS if f != "scale_detections")
"""The columns before the range-scale defence: such a file's defended rows have no scale detection."""
PRE_FIX_METHOD_FIELDS = tuple(f for f in PRE_SCALE_FIELDS if f != "fix_method")
"""The columns before the fix method was a choice: such a file's rows are trilateration's."""
DISPLACEMENT_FOR_DELAY_M = 2.0

Progress = Callable[[int, int, dict[str, Any]], None]
"""Called after each finished episode with (done, total, row)."""


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode of a sweep: everything :func:`run_spec` needs, nothing about where it runs."""

    scenario: str  # scenario file, as given (it is recorded in the row)
    path: str
    path_class: int
    approach: str
    perception: str
    trial: int
    seed: int
    world: str = "physics"
    resolution: tuple[int, int] | None = None
    time_limit_s: float | None = None
    profile: str = "calibrated"  # the kinematic world's noise profile (secnav.kinematic.PROFILES); physics: unused
    faults: str = ""  # secnav.description.faults.canonical_faults of the injected faults; "" for none
    defences: str = ""  # canonical_defences of the defences on ("raim,monitor,gate,integrity,scale"); "" for none
    fix_method: str = "trilateration"  # LanBLoc's fix (NavigatorConfig.fix_method); the kinematic world: only this

    @property
    def key(self) -> tuple[str, ...]:
        """What identifies the spec's row in ``results.csv`` (for resuming)."""
        return tuple(str(getattr(self, k)) for k in KEY_FIELDS)


KEY_FIELDS = ("scenario", "path", "approach", "perception", "world", "trial", "faults", "defences", "fix_method")


def canonical_defences(text: str) -> str:
    """The one string form of ``--defences`` text: the enabled defences in their order, ``""`` for off."""
    from secnav.defences import DefenceConfig

    return ",".join(DefenceConfig.parse(text).enabled)


def trial_seeds(seed: int, trials: int) -> list[int]:
    """Episode seeds of ``trials`` trials: one 32-bit draw from each child of ``SeedSequence(seed)``."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in np.random.SeedSequence(seed).spawn(trials)]


def expand_grid(
    scenario_file: str | Path,
    paths: Sequence[str] | None = None,
    approaches: Sequence[str] = ("lanbloc", "ekf"),
    perceptions: Sequence[str] = ("model",),
    trials: int = 1,
    seed: int = 0,
    resolution: tuple[int, int] | None = None,
    time_limit_s: float | None = None,
    world: str = "physics",
    profile: str = "calibrated",
    faults: str = "",
    defences: str = "",
    fix_method: str = "trilateration",
) -> list[EpisodeSpec]:
    """Every (path, approach, perception, trial) of the grid as specs, in that nesting order.

    ``paths`` None: every safe path of the scenario. Unknown path ids raise the scenario's error. ``faults``: the
    canonical string (:func:`secnav.description.faults.canonical_faults`) injected into every episode;
    ``defences`` the defences on in every episode (any ``--defences`` text; stored by :func:`canonical_defences`);
    ``fix_method`` LanBLoc's fix in every episode.
    """
    from secnav.description.scenario import load_scenario

    if world not in WORLDS:
        raise ValueError(f"world must be one of {', '.join(WORLDS)}, got {world!r}")
    scenario = load_scenario(scenario_file)
    chosen = [scenario.path(p) for p in paths] if paths is not None else list(scenario.safe_paths)
    seeds = trial_seeds(seed, trials)
    d = canonical_defences(defences)
    return [
        EpisodeSpec(
            scenario=str(scenario_file),
            path=sp.id,
            path_class=sp.path_class,
            approach=ap,
            perception=pe,
            trial=i,
            seed=s,
            world=world,
            resolution=resolution,
            time_limit_s=time_limit_s,
            profile=profile,
            faults=faults,
            defences=d,
            fix_method=fix_method,
        )
        for sp in chosen
        for ap in approaches
        for pe in perceptions
        for i, s in enumerate(seeds)
    ]


def run_spec(spec: EpisodeSpec) -> dict[str, Any]:
    """Run one episode and return its ``results.csv`` row (a dict over :data:`FIELDS`)."""
    if spec.world != "physics":
        return run_batch([spec])[0]
    result = physics_episode(spec)
    summary = result.summary.to_dict()
    row = {k: getattr(spec, k) for k in SPEC_FIELDS}
    row.update({k: summary[k] for k in SUMMARY_FIELDS})
    counts = summary.get("defences")
    row.update({k: counts[k] if counts is not None else "" for k in DEFENCE_FIELDS})
    row.update(episode_columns(result))
    row["wall_time_s"] = summary["wall_time_s"]
    return row


def physics_episode(spec: EpisodeSpec) -> EpisodeResult:
    """The physics-world episode of ``spec``, whole (trajectories included): what :func:`run_spec` summarises."""
    from secnav.defences import DefenceConfig
    from secnav.description.faults import faults_from_canonical
    from secnav.description.scenario import load_scenario
    from secnav.episode import EpisodeConfig, run_episode
    from secnav.navigator import NavigatorConfig
    from secnav.perception.stereo import set_opencv_threads

    if spec.world != "physics":
        raise ValueError(f"physics_episode: spec.world is {spec.world!r}; expected 'physics'")
    set_opencv_threads(1)  # one core per worker: the pool provides the parallelism
    config = EpisodeConfig(
        path_id=spec.path,
        approach=spec.approach,
        perception=spec.perception,
        seed=spec.seed,
        resolution=spec.resolution,
        time_limit_s=spec.time_limit_s,
        faults=faults_from_canonical(spec.faults),
        navigator=NavigatorConfig(
            approach=spec.approach, defences=DefenceConfig.parse(spec.defences or "off"), fix_method=spec.fix_method
        ),
    )
    return run_episode(load_scenario(spec.scenario), config, scenario_file=spec.scenario)


def batch_key(spec: EpisodeSpec) -> tuple[Any, ...]:
    """Specs with the same key run as one batch: one per episode in the physics world, one per path, approach,
    perception and profile in the kinematic world (its trials differ only in their seeds)."""
    if spec.world == "physics":
        return dataclasses.astuple(spec)
    return (
        spec.scenario,
        spec.path,
        spec.approach,
        spec.perception,
        spec.world,
        spec.profile,
        spec.time_limit_s,
        spec.faults,
        spec.fix_method,
    )


def batches(specs: Sequence[EpisodeSpec]) -> list[list[EpisodeSpec]]:
    """The specs grouped by :func:`batch_key`, in the order each group first appears."""
    groups: dict[tuple[Any, ...], list[EpisodeSpec]] = {}
    for s in specs:
        groups.setdefault(batch_key(s), []).append(s)
    return list(groups.values())


def run_batch(specs: Sequence[EpisodeSpec]) -> list[dict[str, Any]]:
    """The rows of one batch (:func:`batches`), in the order of ``specs``.

    Kinematic: one call of :func:`secnav.kinematic.run_trials` for all the trials. Each trial draws from its own
    generator, so its row is the same whichever other trials share the batch (a resumed sweep reruns only the
    missing ones and gets the rows an uninterrupted one would have written).
    """
    if not specs:
        return []
    if len({batch_key(s) for s in specs}) != 1:
        raise ValueError("run_batch: the specs of a batch must share their batch_key")
    head = specs[0]
    if head.world == "physics":
        return [run_spec(s) for s in specs]
    from secnav.kinematic import KinematicConfig, load_profile, run_trials

    if head.perception != "model":
        raise ValueError(f"the kinematic world has model perception only, got {head.perception!r}")
    if any(s.faults or s.defences for s in specs):
        raise ValueError("the kinematic world takes no faults or defences (they act in MuJoCo): use --world physics")
    if any(s.fix_method != "trilateration" for s in specs):
        raise ValueError("the kinematic world's batched fix is trilateration only: use --world physics for resection")
    config = KinematicConfig(
        path_id=head.path, approach=head.approach, profile=load_profile(head.profile), time_limit_s=head.time_limit_s
    )
    run = run_trials(_scenario(head.scenario), [s.seed for s in specs], config)
    out = []
    for spec, summary in zip(specs, run.rows, strict=True):
        row = {k: getattr(spec, k) for k in SPEC_FIELDS}
        row.update({k: summary[k] for k in SUMMARY_FIELDS})
        row.update({k: "" for k in DEFENCE_FIELDS + EPISODE_FIELDS})  # no defences, no per-tick integrity here
        row["wall_time_s"] = summary["wall_time_s"]
        out.append(row)
    return out


_SCENARIOS: dict[tuple[str, str], Scenario] = {}


def _scenario(path: str) -> Scenario:
    """The scenario file, parsed once per content in this process: a kinematic sweep runs one batch per path and
    approach, and parsing the YAML (~0.3 s) would otherwise be repeated for each (scenarios are frozen)."""
    from secnav.description.scenario import load_scenario

    try:
        key = (str(path), hashlib.sha256(Path(path).read_bytes()).hexdigest())
    except OSError:
        return load_scenario(path)  # its error names the file
    if key not in _SCENARIOS:
        if len(_SCENARIOS) >= 8:  # a sweep has one or a few scenario files; do not grow without bound
            _SCENARIOS.clear()
        _SCENARIOS[key] = load_scenario(path)
    return _SCENARIOS[key]


def episode_columns(result: EpisodeResult) -> dict[str, Any]:
    """The :data:`EPISODE_FIELDS` of one episode's result (see there)."""
    from secnav.metrics import integrity_stats, stanford_histogram

    err = result.horizontal_error
    hpl = result.hpl if result.hpl is not None else np.full(len(err), np.nan)
    al = result.alert_limit if result.alert_limit is not None else np.full(len(err), np.nan)
    stats = integrity_stats(hpl, err, al)
    faults = result.summary.faults
    first = faults[0] if faults else {}
    exclusions = (result.summary.defences or {}).get("excluded_landmarks") or []
    return {
        "end_inside": int(bool(result.inside[-1])) if len(result.inside) else 0,
        "epochs": stats.epochs,
        "available": stats.available,
        "misleading": stats.misleading,
        "hazardous": stats.hazardous,
        "fault_active_s": _blank(first.get("active_from_s")),
        "fault_landmark": first.get("landmark") or "",
        "fault_2m_s": _blank(_displacement_reached_s(first, DISPLACEMENT_FOR_DELAY_M)),
        "first_exclusion_s": _blank(exclusions[0]["t_s"] if exclusions else None),
        "first_excluded": exclusions[0]["landmark"] if exclusions else "",
        "stanford": encode_histogram(stanford_histogram(hpl, err, al)),
    }


def _blank(value: float | None) -> float | str:
    return "" if value is None else round(float(value), 3)


def _displacement_reached_s(fault: dict[str, Any], metres: float) -> float | None:
    """When a spoofed landmark had moved ``metres`` (a step: at its start; a ramp: ``metres / rate`` later), or None
    (another fault, never active, or a spoof that stays shorter)."""
    t0, name, value = fault.get("active_from_s"), fault.get("name"), fault.get("value")
    if t0 is None or value is None:
        return None
    if name == "spoof":
        return float(t0) if float(value) >= metres else None
    if name == "spoof_ramp":
        cap = fault.get("max_m")
        return float(t0) + metres / float(value) if cap is None or float(cap) >= metres else None
    return None


def encode_histogram(counts: np.ndarray) -> str:
    """A sparse text form of a 2-D count array: ``i.j:n`` for each non-zero bin, space-separated (row-major)."""
    ii, jj = np.nonzero(counts)
    return " ".join(f"{i}.{j}:{int(counts[i, j])}" for i, j in zip(ii, jj, strict=True))


def decode_histogram(text: str, shape: tuple[int, int]) -> np.ndarray:
    """The array :func:`encode_histogram` wrote (``shape``: its bins); ValueError on a bin outside it."""
    out = np.zeros(shape, dtype=np.int64)
    for item in text.split():
        ij, n = item.split(":")
        i, j = (int(v) for v in ij.split("."))
        if not (0 <= i < shape[0] and 0 <= j < shape[1]):
            raise ValueError(f"histogram bin {i}.{j} is outside {shape}")
        out[i, j] += int(n)
    return out


# ---------------------------------------------------------------------------------------------------------------
# The results file


def _csv_line(row: dict[str, Any]) -> str:
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=FIELDS, lineterminator="\n", extrasaction="raise").writerow(row)
    return buf.getvalue()


def _header() -> str:
    return ",".join(FIELDS) + "\n"


def read_rows(path: Path) -> list[dict[str, str]]:
    """The complete rows of a results file (a half-written last line is left out)."""
    text = path.read_text(encoding="utf-8")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text))
    columns = tuple(reader.fieldnames or ())
    if columns in (LEGACY_FIELDS, PRE_FIX_METHOD_FIELDS, PRE_SCALE_FIELDS):  # from before defences (no defences,
        # no per-episode figures), before the fix method was a choice (every fix trilateration's) or before the
        # range-scale defence (no scale detection where defences were on)
        return [{k: r.get(k, _missing(k, r)) for k in FIELDS} for r in reader]
    if columns != FIELDS:
        raise ValueError(f"{path}: columns {reader.fieldnames} are not a sweep's results ({', '.join(FIELDS)})")
    return list(reader)


def _missing(column: str, row: dict[str, str]) -> str:
    """The value of a column an older results file lacks."""
    if column == "fix_method":
        return "trilateration"
    if column == "scale_detections" and row.get("defences"):
        return "0"
    return ""


def _row_key(row: dict[str, Any]) -> tuple[str, ...]:
    return tuple(str(row[k]) for k in KEY_FIELDS)


def fingerprint(specs: Sequence[EpisodeSpec]) -> str:
    """A digest of every field of every spec: a results file is resumed only by the sweep that made it."""
    text = json.dumps([_fingerprinted(s) for s in specs], sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _fingerprinted(spec: EpisodeSpec) -> dict[str, Any]:
    d = dataclasses.asdict(spec)
    for k in ("faults", "defences"):
        if not d[k]:
            d.pop(k)  # a fault-free, undefended sweep keeps the fingerprint it had before faults and defences
    if d["fix_method"] == "trilateration":
        d.pop("fix_method")  # likewise a trilateration sweep, from before the fix method was a choice
    return d


class ResultsFile:
    """``results.csv`` of one sweep: resume from it, append to it row by row, sort it at the end.

    Beside it, ``results.sweep.json`` holds the sweep's :func:`fingerprint`; a file of another sweep (other paths,
    trials, resolution, time limit, ...) is refused rather than silently mixed in.
    """

    def __init__(self, path: str | Path, specs: Sequence[EpisodeSpec]) -> None:
        self.path = Path(path)
        self.meta = self.path.with_suffix(".sweep.json")
        digest = fingerprint(specs)
        if self.path.exists():
            recorded = (
                json.loads(self.meta.read_text(encoding="utf-8")).get("fingerprint") if self.meta.exists() else None
            )
            if recorded != digest:
                raise ValueError(
                    f"{self.path}: holds the results of another sweep (fingerprint in {self.meta.name}: {recorded}); "
                    "choose another output or delete it"
                )
        else:
            atomic_write_text(self.meta, json.dumps({"fingerprint": digest, "episodes": len(specs)}, indent=2) + "\n")
        if self.path.exists():
            rows = read_rows(self.path)  # validates the columns
            text = self.path.read_text(encoding="utf-8")
            if not text.endswith("\n") or not text.startswith(_header()):
                # A kill in the middle of an append left a partial line, or the file has the legacy columns:
                # rewrite it (complete rows, FIELDS) before appending again.
                atomic_write_text(self.path, _header() + "".join(_csv_line(r) for r in rows))
        else:
            atomic_write_text(self.path, _header())

    def done(self) -> dict[tuple[str, ...], dict[str, str]]:
        """Rows already in the file, by spec key."""
        return {_row_key(r): r for r in read_rows(self.path)}

    def append(self, rows: Sequence[dict[str, Any]]) -> None:
        """Append a batch's rows: one write and one fsync for all of them (a kinematic batch's thousand rows
        arrive together; a kill in the middle of the write leaves a partial last line, which resuming repairs)."""
        if not rows:
            return
        data = "".join(_csv_line(r) for r in rows).encode("utf-8")
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            while data:  # one write of whole lines, never interleaved with another batch's
                data = data[os.write(fd, data) :]
            os.fsync(fd)
        finally:
            os.close(fd)

    def finish(self, specs: Sequence[EpisodeSpec]) -> list[dict[str, str]]:
        """Rewrite the file with one row per spec, in spec order; return the rows."""
        done = self.done()
        missing = [s.key for s in specs if s.key not in done]
        if missing:
            raise RuntimeError(f"{self.path}: {len(missing)} specs have no row yet, e.g. {missing[0]}")
        rows = [done[s.key] for s in specs]
        atomic_write_text(self.path, _header() + "".join(_csv_line(r) for r in rows))
        return rows


# ---------------------------------------------------------------------------------------------------------------
# Backends


Batch = list[EpisodeSpec]


def _serial(work: Sequence[Batch], workers: int, address: str | None) -> Iterator[list[dict[str, Any]]]:
    for batch in work:
        yield run_batch(batch)


def _loky(work: Sequence[Batch], workers: int, address: str | None) -> Iterator[list[dict[str, Any]]]:
    from joblib import Parallel, delayed

    parallel = Parallel(n_jobs=workers, backend="loky", return_as="generator_unordered")
    yield from parallel(delayed(run_batch)(b) for b in work)


def _ray(work: Sequence[Batch], workers: int, address: str | None) -> Iterator[list[dict[str, Any]]]:
    try:
        import ray
    except ImportError as err:
        raise RuntimeError("the ray backend needs the `ray` extra: pip install 'secnav[ray]'") from err
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False, log_to_driver=False)
    try:
        # max_retries: a task whose worker process died (OOM, a lost node) is run again elsewhere.
        task = ray.remote(max_retries=3, num_cpus=1)(run_batch)
        pending = [task.remote(b) for b in work]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()


_BACKENDS = {"serial": _serial, "loky": _loky, "ray": _ray}


def run_sweep(
    specs: Sequence[EpisodeSpec],
    results: str | Path,
    backend: str = "loky",
    workers: int | None = None,
    address: str | None = None,
    progress: Progress | None = None,
) -> list[dict[str, str]]:
    """Run every spec not yet in ``results`` and return all rows in spec order (see the module docstring).

    ``workers``: processes (loky) or CPUs of a local Ray cluster; default: every core. ``address``: a Ray
    cluster to join (``ray.init(address=...)``).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    keys = [s.key for s in specs]
    if len(set(keys)) != len(keys):
        raise ValueError(
            "the sweep lists a spec twice "
            "(same scenario, path, approach, perception, world, trial, faults, defences, fix method)"
        )
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    file = ResultsFile(results, specs)
    done = file.done()
    todo = [s for s in specs if s.key not in done]
    count = len(specs) - len(todo)
    for rows in _run(batches(todo), backend, workers, address):
        file.append(rows)
        for row in rows:
            count += 1
            if progress is not None:
                progress(count, len(specs), row)
    return file.finish(specs)


def _run(work: Sequence[Batch], backend: str, workers: int, address: str | None) -> Iterable[list[dict[str, Any]]]:
    if not work:
        return ()
    if backend == "loky" and (workers == 1 or len(work) == 1):
        backend = "serial"  # a pool of one process (or for one batch) only adds start-up time
    if backend != "serial":
        work = _longest_first(work)
    return _BACKENDS[backend](work, workers, address)


def _longest_first(work: Sequence[Batch]) -> list[Batch]:
    """The batches, the longest first (path length times episodes, a batch's cost to within its approach): on a
    pool the last batches to start are then short ones, so the workers finish close together instead of one
    running a long batch alone at the end (list scheduling, longest processing time first). The rows do not
    depend on the order, and the file is rewritten in spec order at the end."""

    def cost(batch: Batch) -> float:
        try:
            return _scenario(batch[0].scenario).path(batch[0].path).length_m * len(batch)
        except (OSError, ValueError):  # the batch itself will report it; its place in the queue does not matter
            return 0.0

    return sorted(work, key=cost, reverse=True)  # stable: equal costs keep their order
