"""Mutation testing of the pure modules with mutmut 3 (`make mutation`; docs/mutation.md).

mutmut is configured in pyproject.toml (``[tool.mutmut]``: which files, which test files, build/mutants). It
records, in one stats run, which tests call each function, and runs each mutant against those tests only, so
a module's mutants meet the fast unit tests that exercise it and nothing slower. This script adds what mutmut
leaves to its user:

``run [MODULE ...] [--retry]``
    runs mutmut module by module (niced), timing each, then writes the report; ``--retry``: only the mutants not
    killed yet (survivors, timeouts, the ones not run, those mutmut cleared because their tests changed);
``report``
    writes docs/mutation.md from the results in build/mutants: per module the mutants killed, survived, timed
    out, without a covering test, and the equivalent ones (tools/mutation_equivalent.toml, one reason each);
``sample [--n 20] [--seed 0]``
    the CI-sized check (`make test` runs it when mutmut is installed): a seeded sample of the modules' mutants,
    the documented equivalent ones left out, mutated and tested in a throwaway copy of the checkout; it fails
    unless the suite kills every one.

The modules fall into groups (GROUPS), each with its own test selection and its own cache: mutmut clears every
cached verdict when its test selection changes, so modules whose tests are elsewhere (the kinematic world's
batched maths and the range-scale defence) are measured in a group of their own, in a copy of the checkout kept
under build/ whose pyproject.toml has that group's selection, and the report merges the groups' rows.

An equivalent mutant is identified by its function and the line it changes, not by mutmut's number, so the list
survives edits elsewhere in the file. A new module is one row of MODULES (and its files in pyproject.toml).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MUTANTS = Path("build/mutants")  # the unit group's cache, and where the wall times of every group are kept
REPORT = ROOT / "docs" / "mutation.md"
EQUIVALENT = ROOT / "tools" / "mutation_equivalent.toml"
TIMINGS = "mutation-timings.json"

_STEREO_PURE = [
    "x_cut_by_side_border",
    "x_cut_by_top_or_bottom",
    "x_depth_from_disparity",
    "x__shrunk_box",
    "x__pixel_span",
    "x__gated_pixels",
    "x_landmark_range",
    "x_union_box",
    "x_match_scale",
    "xǁLandmarkSizeǁaxis_offset",
    "xǁRangeBearingǁposition_cam",
    "xǁRangeBearingǁfrom_body_origin",
]

# Report row -> mutmut name patterns, each module's file in pyproject.toml's [tool.mutmut] only_mutate.
MODULES: dict[str, list[str]] = {
    "metrics.py": ["secnav.metrics.*"],
    "estimation/motion.py": ["secnav.estimation.motion.*"],
    "estimation/ekf.py": ["secnav.estimation.ekf.*"],
    "estimation/estimators.py": ["secnav.estimation.estimators.*"],
    "estimation/landmark_model.py": ["secnav.estimation.landmark_model.*"],
    "guidance/hull.py": ["secnav.guidance.hull.*"],
    "guidance/safe_path.py": ["secnav.guidance.safe_path.*"],
    "guidance/controller.py": ["secnav.guidance.controller.*"],
    "perception/trilateration.py": ["secnav.perception.trilateration.*"],
    "perception/resection.py": ["secnav.perception.resection.*"],
    "estimation/integrity.py": ["secnav.estimation.integrity.*"],
    "estimation/landmark_monitor.py": ["secnav.estimation.landmark_monitor.*"],
    "guidance/corners.py": ["secnav.guidance.corners.*"],
    "perception/raim.py": ["secnav.perception.raim.*"],
    "guidance/look_around.py": ["secnav.guidance.look_around.*"],
    "perception/stereo.py": [  # the range/bearing maths only
        f"secnav.perception.stereo.{f}__mutmut_*" for f in _STEREO_PURE
    ],
    # The kinematic group (GROUPS): tested by files outside pyproject.toml's selection.
    "estimation/range_scale.py": ["secnav.estimation.range_scale.*"],
    "perception/batch_trilateration.py": ["secnav.perception.batch_trilateration.*"],
    "estimation/batch.py": ["secnav.estimation.batch.*"],
    "guidance/batch.py": ["secnav.guidance.batch.*"],
}


@dataclass(frozen=True)
class Group:
    """Modules that mutmut measures with one test selection and one cache.

    ``folder`` None: the checkout itself, with pyproject.toml's ``[tool.mutmut]`` as it stands (its cache
    build/mutants). Otherwise a copy of the checkout kept in ``folder`` (refreshed before each run, its cache
    ``folder/mutants`` left in place) whose pyproject.toml has ``[tool.mutmut]`` with ``only_mutate`` and
    ``pytest_add_cli_args_test_selection`` replaced by this group's: a selection, and so a fingerprint, of its own.
    """

    name: str
    modules: tuple[str, ...]  # rows of MODULES
    folder: Path | None = None
    test_selection: tuple[str, ...] = ()
    also_copy: tuple[str, ...] = ()  # what its tests read beyond sim/ (mutmut runs them in its copy of the sources)

    @property
    def cwd(self) -> Path:
        return ROOT if self.folder is None else ROOT / self.folder

    @property
    def mutants(self) -> Path:
        """The group's cache, relative to its working folder."""
        return MUTANTS if self.folder is None else Path("mutants")


# The kinematic world's batched maths and the range-scale defence: only tests/test_kinematic.py,
# tests/test_batch.py and tests/test_range_scale.py call them, which are not in pyproject.toml's selection (adding
# them there would change its fingerprint and clear every cached verdict of the other modules). pyproject.toml's
# do_not_mutate leaves their files to this group.
_KINEMATIC = (
    "estimation/range_scale.py",
    "perception/batch_trilateration.py",
    "estimation/batch.py",
    "guidance/batch.py",
)
GROUPS: tuple[Group, ...] = (
    Group("unit", tuple(m for m in MODULES if m not in _KINEMATIC)),
    Group(
        "kinematic",
        _KINEMATIC,
        Path("build/mutants-kinematic"),
        ("tests/test_range_scale.py", "tests/test_batch.py", "tests/test_kinematic.py"),
        ("experiments/results/paper-tables-kinematic",),  # the committed rows test_kinematic.py reproduces
    ),
)

# The CI sample draws from the modules whose last full run is complete and at >= 95 %; a module joins when its
# run is (docs/mutation.md). hull and safe_path are not there yet (no complete run), nor the batched trilateration
# and guidance.
SAMPLE_MODULES = (
    "metrics.py",
    "estimation/motion.py",
    "estimation/ekf.py",
    "estimation/estimators.py",
    "estimation/landmark_model.py",
    "estimation/integrity.py",
    "estimation/landmark_monitor.py",
    "perception/raim.py",
    "perception/resection.py",
    "perception/trilateration.py",
    "perception/stereo.py",
    "guidance/corners.py",
    "guidance/controller.py",
    "estimation/range_scale.py",
    "estimation/batch.py",
)

KILLED, SURVIVED, TIMEOUT, NO_TESTS, OTHER = "killed", "survived", "timeout", "no tests", "other"
_STATUS = {1: KILLED, 3: KILLED, 0: SURVIVED, 5: NO_TESTS, 33: NO_TESTS, 36: TIMEOUT, 24: TIMEOUT, -24: TIMEOUT}
_STATUS |= {152: TIMEOUT, 255: TIMEOUT}


@dataclass(frozen=True)
class Equivalent:
    """A mutant that no test can kill: the code means the same after the change."""

    function: str  # mutmut's function key, e.g. secnav.metrics.x_resample_by_arc_length
    before: str  # the changed line, stripped, as in the source
    after: str  # the line as the mutant has it
    reason: str


def load_equivalents(path: Path = EQUIVALENT) -> list[Equivalent]:
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    return [Equivalent(**row) for row in data.get("equivalent", [])]


def function_key(mutant: str) -> str:
    return mutant.partition("__mutmut_")[0]


def module_of(mutant: str) -> str | None:
    for module, patterns in MODULES.items():
        if any(fnmatch.fnmatchcase(mutant, p) for p in patterns):
            return module
    return None


# --------------------------------------------------------------------------------------------- mutmut's files


def group_of(module: str) -> Group:
    return next(g for g in GROUPS if module in g.modules)


def read_results(group: Group, cwd: Path | None = None) -> dict[str, tuple[int | None, str]]:
    """Every mutant of the group's modules -> (exit code or None if not run yet, the source file it is in), from
    the group's cache in ``cwd`` (default: the group's working folder)."""
    base = (group.cwd if cwd is None else cwd) / group.mutants
    out: dict[str, tuple[int | None, str]] = {}
    for meta in sorted(base.rglob("*.py.meta")):
        source = str(meta.relative_to(base))[: -len(".meta")]
        codes = json.loads(meta.read_text(encoding="utf-8"))["exit_code_by_key"]
        for name, code in codes.items():
            if module_of(name) in group.modules:  # a file another group measures may have an old cache here
                out[name] = (code, source)
    return out


def _read_from(cwd: Path) -> None:
    """Point mutmut's helpers (a mutant's diff) at the configuration and cache of ``cwd``, where they look."""
    from mutmut.configuration import reset_config  # mutmut: the dev extra only

    os.chdir(cwd)
    reset_config()


def changed_lines(mutant: str, source: str) -> tuple[str, str]:
    """The line the mutant removes and the one it adds (stripped; several joined by ' / '), from mutmut's diff."""
    from mutmut.mutation.diff_apply import get_diff_for_mutant  # mutmut: the dev extra only

    diff = get_diff_for_mutant(mutant, path=source).splitlines()[2:]
    removed = " / ".join(ln[1:].strip() for ln in diff if ln.startswith("-"))
    added = " / ".join(ln[1:].strip() for ln in diff if ln.startswith("+"))
    return removed, added


def is_equivalent(mutant: str, lines: tuple[str, str], equivalents: Iterable[Equivalent]) -> Equivalent | None:
    key = function_key(mutant)
    for eq in equivalents:
        if eq.function == key and (eq.before, eq.after) == lines:
            return eq
    return None


def mutmut(args: Sequence[str], cwd: Path, log: Path | None = None) -> int:
    """``python -m mutmut ARGS`` niced in ``cwd`` (its output to ``log``, or dropped)."""
    cmd = ["nice", "-n", "10", sys.executable, "-m", "mutmut", *args]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "SECNAV_MUTATION": "1"}  # tests/conftest.py: no shrinking
    with open(log or os.devnull, "w", encoding="utf-8") as out:
        return subprocess.run(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, check=False).returncode


def _copy_checkout(dest: Path) -> None:
    """The tracked and untracked-but-not-ignored files of the checkout (what a clean clone would hold)."""
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for rel in filter(None, (f.decode() for f in files)):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _toml_value(value: object) -> str:
    # [tool.mutmut] holds strings, booleans and lists of strings: JSON's spelling of those is TOML's.
    return json.dumps(value, ensure_ascii=False)


def _group_pyproject(text: str, group: Group) -> str:
    """pyproject.toml's text with its ``[tool.mutmut]`` table replaced by the group's: the same settings, but
    only the group's files mutated, its tests selected and its cache in ``mutants``."""
    settings = dict(tomllib.loads(text)["tool"]["mutmut"])
    settings.pop("do_not_mutate", None)  # the checkout leaves the group's files to it
    settings["only_mutate"] = [f"secnav/{m}" for m in group.modules]
    settings["pytest_add_cli_args_test_selection"] = list(group.test_selection)
    settings["mutants_dir"] = str(group.mutants)
    settings["also_copy"] = [*settings.get("also_copy", []), *group.also_copy]
    table = ["[tool.mutmut]", *(f"{k} = {_toml_value(v)}" for k, v in settings.items())]
    lines = text.splitlines()
    begin = lines.index("[tool.mutmut]")
    end = next((i for i in range(begin + 1, len(lines)) if lines[i].startswith("[")), len(lines))
    return "\n".join([*lines[:begin], *table, "", *lines[end:]]) + "\n"


def prepare(group: Group, folder: Path | None = None) -> Path:
    """The group's working folder, up to date with the checkout: for a group with a folder of its own (or
    ``folder``), the checkout's files copied there (what was there before removed, its cache kept) and its
    pyproject.toml rewritten for the group."""
    if group.folder is None and folder is None:
        return ROOT
    dest = folder or group.cwd
    dest.mkdir(parents=True, exist_ok=True)
    for child in dest.iterdir():
        if child.name == str(group.mutants):
            continue
        shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
    _copy_checkout(dest)
    if group.folder is not None:
        (dest / "pyproject.toml").write_text(_group_pyproject((ROOT / "pyproject.toml").read_text("utf-8"), group))
    return dest


# --------------------------------------------------------------------------------------------- run, report


def run(modules: Sequence[str], children: int, retry: bool) -> None:
    """mutmut over each module in turn, wall times kept next to the results; then the report.

    ``retry``: only the mutants without a kill (survived, timed out, not run yet, or cleared by mutmut because
    their tests changed); its wall time is kept apart from the full run's.
    """
    timings_path = ROOT / MUTANTS / TIMINGS
    (ROOT / MUTANTS).mkdir(parents=True, exist_ok=True)
    timings = json.loads(timings_path.read_text()) if timings_path.exists() else {}
    prepared: set[str] = set()
    for module in modules:
        start = time.monotonic()
        group = group_of(module)
        if group.name not in prepared:  # the copy refreshed once a run (its time counts for its first module)
            prepare(group)
            prepared.add(group.name)
        cwd = group.cwd
        log = cwd / group.mutants / f"{module.replace('/', '_')}{'-retry' if retry else ''}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        names = _unkilled(module) if retry else MODULES[module]
        if retry and not names:
            continue
        rc = mutmut(["run", "--max-children", str(children), *names], cwd, log)
        # mutmut clears the verdicts of functions whose test files changed since its last run (an edited test may
        # be weaker); a retry runs those too, once the clearing is done.
        cleared = [m for m, (code, _) in sorted(read_results(group).items()) if module_of(m) == module and code is None]
        if retry and cleared:
            rc = mutmut(["run", "--max-children", str(children), *cleared], cwd, log.with_suffix(".cleared.log"))
        timings[f"{module} retry" if retry else module] = round(time.monotonic() - start)
        timings_path.write_text(json.dumps(timings, indent=1))
        print(f"{module}: mutmut exit {rc}, {timings[f'{module} retry' if retry else module]} s", flush=True)
    report()


def _unkilled(module: str) -> list[str]:
    return [
        m
        for m, (code, _) in sorted(read_results(group_of(module)).items())
        if module_of(m) == module and _STATUS.get(code) != KILLED
    ]


@dataclass
class ModuleRow:
    counts: dict[str, int]
    equivalent: list[tuple[str, Equivalent]]
    survivors: list[tuple[str, tuple[str, str]]]

    def score(self) -> float | None:
        live = sum(self.counts.values()) - len(self.equivalent)
        return None if live <= 0 else self.counts.get(KILLED, 0) / live


def tally() -> dict[str, ModuleRow]:
    """Every group's results, row by row in MODULES' order (a group never run has empty rows)."""
    equivalents = load_equivalents()
    rows = {m: ModuleRow({}, [], []) for m in MODULES}
    for group in GROUPS:
        if not (group.cwd / group.mutants).is_dir():
            continue
        _read_from(group.cwd)
        for name, (code, source) in sorted(read_results(group).items()):
            row = rows[module_of(name)]  # type: ignore[index]
            status = "not run" if code is None else _STATUS.get(code, OTHER)
            row.counts[status] = row.counts.get(status, 0) + 1
            if status in (SURVIVED, NO_TESTS, OTHER):
                lines = changed_lines(name, source)
                eq = is_equivalent(name, lines, equivalents)
                if eq is not None and status == SURVIVED:
                    row.equivalent.append((name, eq))
                else:
                    row.survivors.append((name, lines))
    _read_from(ROOT)
    return rows


def _table(rows: dict[str, ModuleRow], timings: dict[str, int]) -> list[str]:
    out = [
        "| module | mutants | killed | survived | timed out | no test | equivalent | score | wall s (retry) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for module, row in rows.items():
        c, score = row.counts, row.score()
        total = sum(c.values())
        pct = "—" if score is None or c.get("not run") else f"{100 * score:.1f} %"
        not_run = f" ({c['not run']} not run)" if c.get("not run") else ""
        out.append(
            f"| {module} | {total}{not_run} | {c.get(KILLED, 0)} | {c.get(SURVIVED, 0) - len(row.equivalent)} | "
            f"{c.get(TIMEOUT, 0)} | {c.get(NO_TESTS, 0)} | {len(row.equivalent)} | {pct} | {_wall(timings, module)} |"
        )
    return out


def _wall(timings: dict[str, int], module: str) -> str:
    full, retry = timings.get(module), timings.get(f"{module} retry")
    return ("—" if full is None else str(full)) + ("" if retry is None else f" (+{retry} retry)")


def _details(rows: dict[str, ModuleRow]) -> list[str]:
    out: list[str] = []
    for module, row in rows.items():
        if not row.equivalent and not row.survivors:
            continue
        out += ["", f"### {module}", ""]
        for name, eq in row.equivalent:
            out.append(f"- equivalent `{name.rpartition('.')[2]}`: `{eq.before}` → `{eq.after}` — {eq.reason}")
        for name, (before, after) in row.survivors:
            out.append(f"- **not killed** `{name.rpartition('.')[2]}`: `{before}` → `{after}`")
    return out


def report() -> None:
    """docs/mutation.md from every group's cache: the table, then each module's equivalent and surviving mutants."""
    sys.path.insert(0, str(ROOT))
    rows = tally()
    timings_path = ROOT / MUTANTS / TIMINGS
    timings = json.loads(timings_path.read_text()) if timings_path.exists() else {}
    head = REPORT.read_text(encoding="utf-8").split("<!-- generated -->")[0] if REPORT.exists() else "# Mutation\n\n"
    body = ["<!-- generated -->", "", *_table(rows, timings), *_details(rows), ""]
    tmp = REPORT.with_suffix(".tmp")
    tmp.write_text(head + "\n".join(body), encoding="utf-8")
    tmp.replace(REPORT)
    print(f"wrote {REPORT.relative_to(ROOT)}")


# --------------------------------------------------------------------------------------------- sample


def _generate(copy: Path) -> None:
    """Have mutmut write every mutant of the copy (its `run` does this first; mutmut has no command for it)."""
    code = (
        "import mutmut.__main__ as m\n"
        "from mutmut.utils import file_utils as f\n"
        "f.copy_src_dir(); f.copy_also_copy_files(); f.setup_source_paths(); m.store_lines_covered_by_tests()\n"
        "m.create_mutants(2)\n"
    )
    subprocess.run([sys.executable, "-c", code], cwd=copy, check=True, stdout=subprocess.DEVNULL)


def sample(n: int, seed: int) -> int:
    """Mutate and test a seeded sample of ``n`` non-equivalent mutants in copies (one a group); 1 unless all are
    killed."""
    equivalents = load_equivalents()
    suspects = {eq.function for eq in equivalents}  # only these need their diff read
    with tempfile.TemporaryDirectory(prefix="secnav-mutation-") as tmp:
        pool: list[tuple[str, Group]] = []
        copies: dict[str, Path] = {}
        for group in GROUPS:
            if not set(group.modules) & set(SAMPLE_MODULES):
                continue
            copy = prepare(group, Path(tmp) / group.name)
            copies[group.name] = copy
            _generate(copy)
            _read_from(copy)
            pool += [
                (m, group)
                for m, (_, source) in sorted(read_results(group, copy).items())
                if module_of(m) in SAMPLE_MODULES
                and (function_key(m) not in suspects or is_equivalent(m, changed_lines(m, source), equivalents) is None)
            ]
        pool.sort(key=lambda mg: mg[0])
        chosen = sorted(random.Random(seed).sample(pool, min(n, len(pool))), key=lambda mg: mg[0])
        print(f"mutation sample: {len(chosen)} of {len(pool)} non-equivalent mutants (seed {seed})", flush=True)
        missed: list[str] = []
        for group in GROUPS:
            names = [m for m, g in chosen if g is group]
            if not names:
                continue
            copy = copies[group.name]
            mutmut(["run", "--max-children", "2", *names], copy, copy / "sample.log")
            _read_from(copy)
            results = read_results(group, copy)
            for m in names:
                status = _STATUS.get(results[m][0], OTHER)  # type: ignore[arg-type]
                if status != KILLED:
                    missed.append(m)
                    before, after = changed_lines(m, results[m][1])
                    print(f"  not killed ({status}): {m}: `{before}` -> `{after}`")
        _read_from(ROOT)
    print(f"mutation sample: {len(chosen) - len(missed)}/{len(chosen)} killed")
    return 1 if missed else 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p_run = sub.add_parser("run", help="mutmut over the modules, then the report")
    p_run.add_argument(
        "modules", nargs="*", metavar="MODULE", help=f"rows of the report (default all): {list(MODULES)}"
    )
    p_run.add_argument("--children", type=int, default=2, help="parallel mutants (default 2)")
    p_run.add_argument("--retry", action="store_true", help="only the mutants the last run did not kill")
    sub.add_parser("report", help="write docs/mutation.md from build/mutants")
    p_sample = sub.add_parser("sample", help="the CI-sized check")
    p_sample.add_argument("--n", type=int, default=20)
    p_sample.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.command == "run":
        unknown = [m for m in args.modules if m not in MODULES]
        if unknown:
            parser.error(f"unknown module {unknown[0]!r}; choose from {list(MODULES)}")
        run(args.modules or list(MODULES), args.children, args.retry)
        return 0
    if args.command == "report":
        report()
        return 0
    if args.n < 1:
        parser.error(f"--n must be at least 1, got {args.n}")
    return sample(args.n, args.seed)


if __name__ == "__main__":
    sys.exit(main())
