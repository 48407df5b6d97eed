"""Hostile command lines: every option of every command, fuzzed in-process against the documented ranges.

Each example is one command line: the command's valid base arguments plus one to three options with drawn values
(each subcommand of ``experiment`` is an entry of its own, ``"experiment robustness"``, with its own tripwire).
The oracle is this file's own reading of docs/design.md's ranges (``COMMANDS``). A command line with a value outside
them must end in exactly one stderr line naming the option, exit status 2, nothing on stdout and nothing written;
one with every value inside must get through validation to the command's real work. That point is marked by a
tripwire on the command's first expensive call (building the world, generating the dataset, starting the sweep,
...): it raises :class:`Reached` instead of working, so an example costs milliseconds and the tripwire proves that
an invalid line never got that far. (The subprocess tests at the end prove the same with no tripwire at all: the
real exit code, no traceback, and MuJoCo never imported.)

Budget: ``tests/fuzz_budget.py`` (``SECNAV_FUZZ_EXAMPLES``, ``SECNAV_FUZZ_SEED``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import math
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import PROVING_GROUND, REPO
from fuzz_budget import fuzz
from hypothesis import given
from hypothesis import strategies as st

from secnav.cli import main
from secnav.description.resources import DETECTOR_WEIGHTS

PG = str(PROVING_GROUND)
PG_PATHS = ("pg-1",)


class Reached(Exception):  # noqa: N818 (not an error: the line was valid)
    """The command got through validation to its real work."""


TRIPWIRES = {
    "run": [("secnav.episode", "run_episode"), ("secnav.recording", "Recorder")],
    "render": [("secnav.world.build", "build_world")],
    "dataset": [("secnav.datagen", "generate_dataset")],
    "eval-perception": [("secnav.perception_eval", "evaluate")],
    "calibrate-sensor": [("secnav.perception_eval", "calibrate")],
    "train-detector": [("secnav.detector_training", "train_detector")],
    "battlefield": [("secnav.battlefield", "generate_with_stats")],
    "assets": [("secnav.world.assets", "generate_assets")],
    "experiment paper-tables": [("secnav.paper_tables", "run_paper_tables")],
    "experiment robustness": [("secnav.robustness", "run_robustness")],
    "experiment fit-paper-noise": [("secnav.paper_noise", "fit_paper_noise")],
    "experiment fit-process-noise": [("secnav.process_noise", "fit_physics_profile")],
    "snapshot": [("secnav.snapshot", "snapshot")],
    "view": [("secnav.recording", "view")],
}


def _trip(*args, **kwargs):
    raise Reached


@pytest.fixture(scope="module")
def tripwires():
    with pytest.MonkeyPatch.context() as mp:
        for wires in TRIPWIRES.values():
            for module, name in wires:
                mp.setattr(importlib.import_module(module), name, _trip)
        yield


@pytest.fixture(scope="module")
def place(tmp_path_factory) -> Path:
    """A folder with the odd things the output and input options are pointed at."""
    root = tmp_path_factory.mktemp("fuzz-cli")
    (root / "afile").write_text("x")
    (root / "empty").mkdir()
    (root / "dangling").symlink_to(root / "nowhere")
    (root / "dataset").mkdir()
    (root / "dataset" / "data.yaml").write_text("nc: 1\n")
    (root / "rec.rrd").write_bytes(b"not really a recording")
    (root / "model.pt").write_bytes(b"not really a checkpoint")
    (root / "readonly").mkdir()
    (root / "readonly").chmod(0o555)
    yield root
    (root / "readonly").chmod(0o755)


ROOT = os.geteuid() == 0  # root writes into a read-only folder: there, the folder *is* writable


# ------------------------------------------------------------------------------------------------------------------
# The oracle: docs/design.md's allowed values, written out independently of secnav/cli


def _float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def real(lo: float, hi: float, open_lo: bool = False, open_hi: bool = False) -> Callable[[str], bool]:
    def ok(text: str) -> bool:
        v = _float(text)
        return (
            v is not None and math.isfinite(v) and (v > lo if open_lo else v >= lo) and (v < hi if open_hi else v <= hi)
        )

    return ok


def whole(lo: int, hi: int) -> Callable[[str], bool]:
    def ok(text: str) -> bool:
        try:
            return lo <= int(text) <= hi
        except ValueError:
            return False

    return ok


def size(lo: int, hi: int) -> Callable[[str], bool]:
    def ok(text: str) -> bool:
        parts = text.lower().split("x")
        return len(parts) == 2 and all(whole(lo, hi)(p) for p in parts)

    return ok


def split_ok(text: str) -> bool:
    parts = [_float(p) for p in text.split(",")]
    return len(parts) == 3 and all(p is not None and 0 <= p <= 1e6 for p in parts) and sum(parts) > 0


def listed(allowed: Callable[[str], bool]) -> Callable[[str], bool]:
    """A comma list (spaces around an item and empty items ignored): at least one item, each allowed, none twice."""

    def ok(text: str) -> bool:
        items = [i.strip() for i in text.split(",") if i.strip()]
        return bool(items) and all(allowed(i) for i in items) and len(set(items)) == len(items)

    return ok


paths_ok = listed(lambda i: i in PG_PATHS)


def seeds_ok(text: str) -> bool:
    """Comma-separated seeds, each one ``--seed`` takes, none twice (as integers: ``7`` and ``07`` are one)."""
    try:
        seeds = [int(i) for i in text.split(",") if i.strip()]
    except ValueError:
        return False
    return bool(seeds) and all(0 <= s <= 2**32 - 1 for s in seeds) and len(set(seeds)) == len(seeds)


def utf8_ok(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def image_size_ok(text: str) -> bool:
    return whole(32, 1280)(text) and int(text) % 32 == 0


def model_ok(text: str) -> bool:
    if text.endswith(".pt"):
        return Path(text).is_file()
    return text.endswith((".yaml", ".yml")) and text.isprintable()


def name_ok(text: str) -> bool:
    return bool(text) and text.isprintable() and "/" not in text and "\\" not in text and text not in (".", "..")


def url_ok(text: str) -> bool:
    return text.startswith(("rerun+http://", "rerun+https://")) and text.isprintable() and len(text) <= 2048


# docs/faults.md's values: (low, high, a zero is no fault at all); remove takes no value
FAULT_VALUES: dict[str, tuple[float, float, bool] | None] = {
    "spoof": (0, 500, True),
    "spoof_ramp": (0, 10, True),
    "decoy": (0, 500, True),
    "remove": None,
    "blind": (0, 3600, True),
    "drop": (0, 1, False),
    "miss": (0, 1, False),
    "false": (0, 1, False),
    "confuse": (0, 1, False),
    "baseline_error": (0.5, 2, False),
    "slip": (0, 2, False),
    "kidnap": (0, 100, True),
}


def defences_ok(text: str) -> bool:
    """off/none/empty, on/all, or a comma list of raim, monitor, gate, integrity, scale (any case)."""
    t = text.strip().lower()
    items = [i.strip() for i in t.split(",") if i.strip()]
    return t in ("off", "none", "", "on", "all") or all(
        i in ("raim", "monitor", "gate", "integrity", "scale") for i in items
    )


def fault_ok(text: str) -> bool:
    """``NAME=VALUE[,at=T[s|m]]``: one known fault, its value in range, ``at`` in [0, 1e5] (metres for slip)."""
    items: dict[str, str | None] = {}
    for part in text.split(","):
        key, eq, value = part.strip().partition("=")
        key = key.strip()
        if not key or key in items:
            return False
        items[key] = value.strip() if eq else None
    names = [k for k in items if k in FAULT_VALUES]
    if len(names) != 1 or any(k not in (names[0], "at") for k in items):
        return False
    name, limits = names[0], FAULT_VALUES[names[0]]
    raw = items[name]
    if limits is None:
        if raw not in (None, ""):
            return False
    else:
        lo, hi, positive = limits
        v = _float(raw or "")
        if v is None or not math.isfinite(v) or not lo <= v <= hi or (positive and v <= 0):
            return False
    if "at" not in items:
        return True
    at, unit = (items["at"] or ""), "s"
    if at.endswith(("s", "m")):
        at, unit = at[:-1].strip(), at[-1]
    v = _float(at)
    return v is not None and math.isfinite(v) and 0 <= v <= 1e5 and (name != "slip" or unit == "m")


# ------------------------------------------------------------------------------------------------------------------
# Values

NOISE = [
    *("nan", "-nan", "inf", "-inf", "Infinity", "1e400", "-1e400", "1e-400", "1e-320", "-0", "0", "-3", "-1", "1"),
    *("0x10", "1_000", "+5", " 7 ", "\u0663", "", " ", "abc", "1,5", "1e5", "100000.000001", "4294967295"),
    *("4294967296", "65535", "65536", "32", "1280", "1281", "48", "48.0001", "0.01", "0.00999", "2", "2.0000001"),
    *("0.02", "0.0199", "45", "9" * 5000, "-" + "9" * 30, "1\n2", "\x00", "--", "-x"),
]


def numbers(lo: float, hi: float) -> st.SearchStrategy[str]:
    return st.one_of(
        st.sampled_from(NOISE),
        st.integers(-(2**40), 2**40).map(str),
        st.integers(int(lo) - 2, int(min(hi, 2**40)) + 2).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.floats(lo - 1, hi + 1).map(repr),
        st.text(max_size=6),
    )


def sizes(lo: int, hi: int) -> st.SearchStrategy[str]:
    side = st.one_of(st.integers(lo - 2, lo + 2), st.integers(hi - 2, hi + 2), st.integers(-5, 10**5), st.just("nan"))
    return st.one_of(
        st.tuples(side, side).map(lambda wh: f"{wh[0]}x{wh[1]}"),
        st.sampled_from(["640X480", "640x480x1", "x", "640", "640x", " 64x64", "64 x 64", "1e3x64"]),
        st.text(max_size=8),
    )


def choices(*allowed: str) -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(allowed), st.sampled_from([a.upper() for a in allowed]), st.text(max_size=8))


def faults() -> st.SearchStrategy[str]:
    names = st.sampled_from([*FAULT_VALUES, "bogus", "SPOOF"])
    value = st.one_of(st.none(), numbers(0, 600))
    at = st.one_of(st.none(), numbers(0, 1e5), numbers(0, 1e5).map(lambda t: t + "m"), st.sampled_from(["5s", "x"]))
    structured = st.builds(
        lambda n, v, a: n + ("" if v is None else "=" + v) + ("" if a is None else ",at=" + a), names, value, at
    )
    return st.one_of(structured, st.text(st.characters(blacklist_characters="=,"), max_size=8))


NAMES = st.text(st.characters(blacklist_characters="/\x00", blacklist_categories=("Cs",)), min_size=1, max_size=20)

# docs/design.md's `experiment robustness --faults` names (the robustness grid's faults, and the clean cell)
GRID_FAULTS = ("none", "spoof", "spoof_ramp", "decoy", "remove", "blind", "drop", "miss", "false", "confuse")
GRID_FAULTS += ("baseline_error", "slip", "kidnap")
# and NAME=VALUE items: the grid's values (docs/experiments.md, Robustness), compared as numbers; none and remove none
GRID_VALUES = {"spoof": (5, 15, 30), "spoof_ramp": (0.2, 0.5, 1), "decoy": (5, 10, 20), "blind": (2, 5, 10)}
GRID_VALUES |= {"drop": (0.2, 0.5, 0.8), "miss": (0.1, 0.3, 0.5), "false": (0.1, 0.3, 0.5)}
GRID_VALUES |= {"confuse": (0.05, 0.1, 0.2), "baseline_error": (1.02, 1.05, 1.1), "slip": (0.3, 0.1, 0.02)}
GRID_VALUES |= {"kidnap": (1, 3, 5)}


def grid_faults_ok(text: str) -> bool:
    """``--faults``: a comma list of grid faults, each alone or ``NAME=VALUE`` with a value of its grid, no cell
    twice (``spoof,spoof=15`` names spoof=15 twice)."""
    items = [i.strip() for i in text.split(",") if i.strip()]
    cells: list[tuple[str, float | None]] = []
    for item in items:
        name, eq, value = item.partition("=")
        if name not in GRID_FAULTS:
            return False
        if not eq:
            cells += [(name, v) for v in GRID_VALUES.get(name, (None,))]
            continue
        try:
            number = float(value)
        except ValueError:
            return False
        if number not in GRID_VALUES.get(name, ()):
            return False
        cells.append((name, number))
    return bool(items) and len(set(cells)) == len(cells)


def comma_lists(items: list[str], text_size: int = 6) -> st.SearchStrategy[str]:
    return st.one_of(st.lists(st.sampled_from(items), max_size=4).map(",".join), st.text(max_size=text_size))


# free text: lone surrogates (an undecodable byte of a real command line), line breaks, controls, markdown
TEXTS = st.one_of(
    st.sampled_from(["", "x", "\udcff", "a\udc80b", "a\nb", "\x00", "\t", "# note\n\n*x*\n", "`x`", "\u2028"]),
    st.text(st.characters(blacklist_categories=()), max_size=12),
)


@dataclass(frozen=True)
class Option:
    flag: str
    valid: Callable[[str, Path], bool]  # (value, the module's folder of odd things) -> inside the allowed range
    values: Callable[[Path], st.SearchStrategy[str]]


def opt(flag: str, ok: Callable[[str], bool], values: st.SearchStrategy[str]) -> Option:
    return Option(flag, lambda text, _: ok(text), lambda _: values)


def numeric(flag: str, ok: Callable[[str], bool], lo: float, hi: float) -> Option:
    return opt(flag, ok, numbers(lo, hi))


def fixed(flag: str, cases: Callable[[Path], list[tuple[str, bool]]]) -> Option:
    """An option whose values are a table of cases with their validity (files and folders)."""
    return Option(
        flag,
        lambda text, place: dict(cases(place))[text],
        lambda place: st.sampled_from([text for text, _ in cases(place)]),
    )


def out_dirs(place: Path) -> list[tuple[str, bool]]:
    return [
        (f"{place}/new/deeper", True),
        (f"{place}/empty", True),
        (f"{place}/afile", False),  # a file where a folder is expected
        (f"{place}/afile/sub", False),
        (f"{place}/dangling", False),
        (f"{place}/readonly/sub", ROOT),
        (f"{place}/{'n' * 300}", False),  # a name longer than the file system takes
        (f"{place}/a\x00b", False),
        ("/proc/x", False),
        ("/proc/x/y", False),
        ("/sys/x", False),
        ("", False),
    ]


def out_files(place: Path) -> list[tuple[str, bool]]:
    return [
        (f"{place}/new/x.out", True),
        (f"{place}/afile", True),  # replaced atomically
        (f"{place}/empty", False),  # a folder where a file is expected
        (f"{place}/new/", False),
        (f"{place}/afile/x.out", False),
        (f"{place}/dangling", False),
        (f"{place}/readonly/x.out", ROOT),
        ("/dev/null", False),  # the atomic rename would replace the device
        ("/proc/x.out", False),
        ("/sys/x.out", False),
        ("", False),
    ]


def in_files(place: Path) -> list[tuple[str, bool]]:
    return [
        (f"{place}/rec.rrd", True),
        (f"{place}/missing.rrd", False),
        (f"{place}/empty", False),
        ("/dev/null", False),
        ("", False),
    ]


def datasets(place: Path) -> list[tuple[str, bool]]:
    return [(f"{place}/dataset", True), (f"{place}/empty", False), (f"{place}/afile", False), ("/proc/x", False)]


def weights(place: Path) -> list[tuple[str, bool]]:
    return [(str(DETECTOR_WEIGHTS), True), (f"{place}/rec.rrd", False), (f"{place}/missing.onnx", False)]


def models(place: Path) -> list[tuple[str, bool]]:
    return [(f"{place}/model.pt", True), (f"{place}/missing.pt", False), ("yolov8n.yaml", True), ("x.onnx", False)]


SEED = numeric("--seed", whole(0, 2**32 - 1), 0, 2**32 - 1)
RESOLUTION = opt("--resolution", size(16, 4096), sizes(16, 4096))
BASELINE = numeric("--baseline", real(0.02, 2.0), 0.02, 2.0)
PATH = opt("--path", lambda t: t in PG_PATHS, st.one_of(st.sampled_from(PG_PATHS), st.text(max_size=6)))
VIEWS = numeric("--views", whole(1, 10**6), 1, 10**6)
WORKERS = numeric("--workers", whole(1, 1024), 1, 1024)
BACKEND = opt("--backend", lambda t: t in ("loky", "serial", "ray"), choices("loky", "serial"))
PATH_LISTS = st.one_of(
    st.sampled_from(["pg-1", "pg-1,pg-1", " pg-1 ,", ",", "", "pg-1,nope", "pg-1, pg-1 "]), st.text(max_size=8)
)

COMMANDS: dict[str, tuple[Callable[[Path], list[str]], list[Option]]] = {
    "run": (
        lambda p: ["run", "--scenario", PG, "--perception", "model", "--out", f"{p}/out", "--quiet"],
        [
            SEED,
            BASELINE,
            RESOLUTION,
            PATH,
            numeric("--time-limit", real(0, 1e5, open_lo=True), 0, 1e5),
            opt("--fault", fault_ok, faults()),
            opt(
                "--defences",
                defences_ok,
                st.one_of(
                    st.lists(
                        st.sampled_from(["raim", "monitor", "gate", "integrity", "scale", "RAIM", "bogus", " "])
                    ).map(",".join),
                    choices("off", "on", "all", "none"),
                ),
            ),
            opt(
                "--approach",
                lambda t: t in ("ekf", "lanbloc", "ekf-landmarks", "dead-reckoning"),
                choices("ekf", "lanbloc", "dead-reckoning"),
            ),
            opt("--world", lambda t: t == "physics", choices("physics")),
            opt("--profile", lambda t: t == "calibrated", choices("calibrated")),
            opt("--perception", lambda t: t in ("rendered", "model"), choices("rendered", "model")),
            opt("--fix-method", lambda t: t in ("trilateration", "resection"), choices("trilateration", "resection")),
            fixed("--record", out_files),
            fixed("--out", out_dirs),
            opt(
                "--connect",
                url_ok,
                st.one_of(
                    st.sampled_from(["rerun+http://127.0.0.1:9876/proxy", "http://x", "rerun+http://a\nb"]),
                    st.text(max_size=20).map(lambda t: "rerun+http://" + t),
                    st.text(max_size=8),
                ),
            ),
        ],
    ),
    "render": (
        lambda p: ["render", "--scenario", PG, "--out", f"{p}/out"],
        [RESOLUTION, BASELINE, PATH, fixed("--out", out_dirs)],
    ),
    "dataset": (
        lambda p: ["dataset", "--scenario", PG, "--out", f"{p}/out", "--quiet"],
        [
            numeric("--images", whole(1, 10**7), 1, 10**7),
            SEED,
            RESOLUTION,
            numeric("--label-range", real(0, 1e4), 0, 1e4),
            opt(
                "--split",
                split_ok,
                st.one_of(
                    st.lists(numbers(0, 1), min_size=2, max_size=4).map(",".join),
                    st.sampled_from(["0.8,0.1,0.1", "nan,0,1", "inf,0,0", "0,0,0", "1,1,1", "-0,0,1e6", "0,0,1e7"]),
                ),
            ),
            fixed("--out", out_dirs),
        ],
    ),
    "eval-perception": (
        lambda p: ["eval-perception", "--scenario", PG, "--out", f"{p}/out", "--quiet"],
        [
            VIEWS,
            SEED,
            RESOLUTION,
            numeric("--bearing-sigma-deg", real(0, 45, open_lo=True), 0, 45),
            opt(
                "--fix-method",
                lambda t: t in ("trilateration", "resection", "both"),
                choices("trilateration", "both"),
            ),
            fixed("--weights", weights),
            fixed("--data", datasets),
            fixed("--out", out_dirs),
        ],
    ),
    "calibrate-sensor": (
        lambda p: ["calibrate-sensor", "--scenario", PG, "--out", f"{p}/out.json", "--quiet"],
        [VIEWS, SEED, RESOLUTION, fixed("--weights", weights), fixed("--out", out_files)],
    ),
    "train-detector": (
        lambda p: ["train-detector", "--data", f"{p}/dataset", "--out", f"{p}/out.onnx", "--quiet"],
        [
            numeric("--epochs", whole(1, 100_000), 1, 100_000),
            numeric("--hours", real(0.01, 48), 0.01, 48),
            opt("--imgsz", image_size_ok, numbers(32, 1280)),
            numeric("--batch", whole(1, 4096), 1, 4096),
            SEED,
            opt("--name", name_ok, st.one_of(st.sampled_from(["a", ".", "..", "a/b", ""]), NAMES)),
            fixed("--model", models),
            fixed("--data", datasets),
            fixed("--out", out_files),
        ],
    ),
    "battlefield": (lambda p: ["battlefield", "--out", f"{p}/out.yaml"], [SEED, fixed("--out", out_files)]),
    "assets": (lambda p: ["assets", "--out", f"{p}/out"], [SEED, fixed("--out", out_dirs)]),
    "experiment paper-tables": (
        lambda p: ["experiment", "paper-tables", "--scenario", PG, "--out", f"{p}/out", "--quiet"],
        [
            numeric("--trials", whole(1, 10**6), 1, 10**6),
            opt("--fault", fault_ok, faults()),
            opt("--profile", lambda t: t == "calibrated", choices("calibrated")),
            opt(
                "--approaches",
                listed(lambda i: i in ("lanbloc", "ekf", "ekf-landmarks", "dead-reckoning")),
                comma_lists(["lanbloc", "ekf", "dead-reckoning", "oracle", "x", " "]),
            ),
            WORKERS,
            SEED,
            opt("--perception", lambda t: t in ("rendered", "model"), choices("rendered", "model")),
            opt("--fix-method", lambda t: t in ("trilateration", "resection"), choices("trilateration", "resection")),
            BACKEND,
            opt("--paths", paths_ok, PATH_LISTS),
            fixed("--out", out_dirs),
        ],
    ),
    "experiment robustness": (
        lambda p: ["experiment", "robustness", "--scenario", PG, "--path", "pg-1", "--out", f"{p}/out", "--quiet"],
        [
            PATH,
            numeric("--trials", whole(1, 10**6), 1, 10**6),
            opt("--perception", lambda t: t in ("rendered", "model"), choices("rendered", "model")),
            opt(
                "--faults",
                grid_faults_ok,
                comma_lists(
                    [*GRID_FAULTS, "spoof=15", "drop=.5", "slip=0.02", "spoof=16", "remove=5", "SPOOF", "x", " "], 8
                ),
            ),
            opt(
                "--approaches",
                listed(lambda i: i in ("ekf", "lanbloc")),
                comma_lists(["ekf", "lanbloc", "oracle", " "]),
            ),
            numeric("--time-limit", real(0, 1e5, open_lo=True), 0, 1e5),
            BACKEND,
            WORKERS,
            SEED,
            opt("--note", utf8_ok, TEXTS),
            opt("--command", lambda t: bool(t) and t.isprintable(), TEXTS),
            fixed("--out", out_dirs),
        ],
    ),
    "experiment fit-paper-noise": (
        lambda p: ["experiment", "fit-paper-noise", "--scenario", PG, "--out", f"{p}/out.json", "--quiet"],
        [
            numeric("--trials", whole(1, 10**5), 1, 10**5),
            numeric("--passes", whole(1, 10), 1, 10),
            numeric("--target", real(0, 100, open_lo=True, open_hi=True), 0, 100),
            SEED,
            WORKERS,
            fixed("--out", out_files),
        ],
    ),
    "experiment fit-process-noise": (
        lambda p: ["experiment", "fit-process-noise", "--scenario", PG, "--paths", "pg-1", "--out", f"{p}/out.json"],
        [
            opt("--paths", paths_ok, PATH_LISTS),
            opt(
                "--seeds",
                seeds_ok,
                st.one_of(
                    st.lists(numbers(0, 2**32 - 1), min_size=1, max_size=3).map(",".join),
                    st.sampled_from(["100,101,102", "1,1", "1,01", "4294967295", "4294967296", ",", "0,-1", " 3 ,"]),
                ),
            ),
            fixed("--out", out_files),
        ],
    ),
    "snapshot": (
        lambda p: ["snapshot", f"{p}/rec.rrd", "--out", f"{p}/out.png"],
        [
            numeric("--time", real(0, 1e5), 0, 1e5),
            opt("--size", size(320, 4096), sizes(320, 4096)),
            numeric("--colors", whole(2, 256), 2, 256),
            fixed("--out", out_files),
        ],
    ),
    "view": (
        lambda p: ["view", f"{p}/rec.rrd"],
        [numeric("--web-port", whole(1, 65535), 1, 65535), numeric("--grpc-port", whole(1, 65535), 1, 65535)],
    ),
}
CHEAP = [c for c in COMMANDS if c not in ("eval-perception", "calibrate-sensor")]


def _call(argv: list[str]) -> tuple[object, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status: object = main(argv)
        except SystemExit as stop:
            status = stop.code
        except Reached:
            status = "reached"
    return status, out.getvalue(), err.getvalue()


def _listing(place: Path) -> set[str]:
    return {str(p.relative_to(place)) for p in place.rglob("*")}


def _check_command(command: str, data, place: Path) -> None:
    base, options = COMMANDS[command]
    chosen = data.draw(st.lists(st.sampled_from(options), min_size=1, max_size=3, unique_by=lambda o: o.flag))
    argv, bad = base(place), []
    for option in chosen:
        text = data.draw(option.values(place), label=option.flag)
        argv.append(f"{option.flag}={text}")
        if not option.valid(text, place):
            bad.append(option.flag)
    before = _listing(place)
    status, out, err = _call(argv)
    assert _listing(place) == before, "the command left files behind"
    if not bad:
        assert status == "reached", f"valid options refused: {err!r}"
        return
    assert status == 2, f"invalid {bad} gave status {status!r}"
    assert out == "", "no output on bad input"
    assert err.endswith("\n") and err.count("\n") == 1 and err.splitlines() == [err[:-1]], f"not one line: {err!r}"
    assert any(flag in err for flag in bad), f"the error does not name any of {bad}: {err!r}"
    assert "Traceback" not in err


@pytest.mark.parametrize("command", CHEAP)
@fuzz(25)
@given(data=st.data())
def test_every_option_of_the_command_is_checked(tripwires, place, command, data):
    _check_command(command, data, place)


@pytest.mark.parametrize("command", ["eval-perception", "calibrate-sensor"])
@fuzz(8)
@given(data=st.data())
def test_the_perception_commands_options_are_checked(tripwires, place, command, data):
    """Fewer examples: a valid line loads the ONNX detector for real (0.2 s), as the command does."""
    _check_command(command, data, place)


@pytest.mark.parametrize("command", list(COMMANDS))
def test_the_base_command_lines_are_valid(tripwires, place, command):
    """Without this, a broken tripwire or base line would make every 'invalid' verdict above pass vacuously."""
    status, _, err = _call(COMMANDS[command][0](place))
    assert status == "reached", err


def _subcommands(parser) -> dict:
    """A parser's subcommands by name ({} for a command without any)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(subs[0].choices) if subs else {}


def test_every_command_is_fuzzed():
    """Every command, and every subcommand of one with subcommands (`experiment ...`), is an entry of COMMANDS and
    has a tripwire, and every option flag of each is fuzzed but for the exemptions below."""
    from secnav.cli import build_parser

    entries = {}
    for name, parser in _subcommands(build_parser()).items():
        entries.update({f"{name} {s}": p for s, p in _subcommands(parser).items()} or {name: parser})
    assert set(entries) - {"check"} == set(COMMANDS), "a new command or subcommand needs its options in COMMANDS"
    assert set(TRIPWIRES) == set(COMMANDS), "each entry needs the tripwire on its first expensive call"
    for command, (_, options) in COMMANDS.items():
        parser = entries[command]
        flags = {f for a in parser._actions for f in a.option_strings if f.startswith("--")}
        untested = flags - {o.flag for o in options} - {"--help", "--quiet", "--scenario", "--overwrite", "--web"}
        # --scenario: the loader's own fuzzer; --world: another change owns it; --address: free text for Ray.
        assert untested <= {"--world", "--address"}, f"{command}: options without a fuzzer: {sorted(untested)}"


@fuzz(20)
@given(names=st.lists(st.one_of(NAMES, st.sampled_from(["/proc/x", "/dev/null", "", "/sys"])), max_size=3))
def test_check_gives_one_line_per_bad_file(place, names):
    files = [n if n.startswith("/") or not n else f"{place}/{n}" for n in names] or ["/proc/x"]
    status, out, err = _call(["check", *files])
    assert status == 1 and err == ""
    assert out.splitlines() == [line for line in out.splitlines() if line.startswith("invalid: ")]
    assert len(out.splitlines()) == len(files)


def test_the_probe_of_an_output_folder_leaves_nothing(tripwires, place):
    for sub in ("out", "new/deeper/still"):
        status, _, err = _call(["run", "--scenario", PG, "--perception", "model", "--out", f"{place}/{sub}"])
        assert status == "reached", err
        assert not (place / sub.split("/")[0]).exists()


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        # a cell twice: the sweep refused it only after the command had set it up, naming no option
        (["paper-tables", "--paths=pg-1,pg-1"], "--paths"),
        (["paper-tables", "--approaches=ekf, ekf"], "--approaches"),
        (["robustness", "--path=pg-1", "--faults=none,none"], "--faults"),
        (["robustness", "--path=pg-1", "--approaches=ekf,ekf"], "--approaches"),
        # not UTF-8 (an undecodable byte of the command line): the sweep ran, then robustness.md's write failed
        (["robustness", "--path=pg-1", "--note=\udcff"], "--note"),
        # a line break in --command: it was the top-level `command` too, so an error's prefix held it (two lines)
        (["robustness", "--path=nope", "--command=a\nb"], "--command"),
        (["robustness", "--path=nope", "--command=x"], "--path"),
        # a seed `secnav run --seed` refuses, and the same episode twice
        (["fit-process-noise", "--paths=pg-1", "--seeds=4294967296"], "--seeds"),
        (["fit-process-noise", "--paths=pg-1", "--seeds=7,07"], "--seeds"),
        (["fit-process-noise", "--paths=pg-1,pg-1"], "--paths"),
    ],
)
def test_the_experiment_regressions_are_refused(tripwires, place, argv, flag):
    out = f"{place}/o.json" if argv[0].startswith("fit-") else f"{place}/o"
    before = _listing(place)
    status, stdout, err = _call(["experiment", argv[0], "--scenario", PG, *argv[1:], "--out", out])
    assert status == 2 and stdout == "" and _listing(place) == before, (status, err)
    assert err.count("\n") == 1 and err.startswith(f"secnav experiment {argv[0]}: error: ") and flag in err, err


def test_a_robustness_cell_that_clashes_with_the_scenario_is_refused(tripwires, tmp_path):
    """The scenario's own ``baseline_error`` and the grid's: the sweep used to start, write results.csv and only
    then fail; the other faults' cells with that scenario are fine."""
    scenario = tmp_path / "with_fault.yaml"
    scenario.write_text(PROVING_GROUND.read_text(encoding="utf-8") + "\nfaults: [baseline_error=1.05]\n")
    base = ["experiment", "robustness", "--scenario", str(scenario), "--path", "pg-1", "--out", str(tmp_path / "o")]
    status, out, err = _call([*base, "--faults", "none,baseline_error"])
    assert status == 2 and out == "" and err.count("\n") == 1 and "--faults baseline_error" in err, err
    assert _call([*base, "--faults", "none,spoof,slip"])[0] == "reached"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["with_fault.yaml"]


def test_the_default_report_command_is_utf8(tripwires, place, monkeypatch):
    """robustness.md's first line is, by default, this process's command line: a byte of it that is not UTF-8 (a
    lone surrogate in sys.argv) made the report's UTF-8 write fail after the whole sweep had run."""
    seen: list[str] = []

    def record(config, out, command, **kwargs):
        seen.append(command)
        raise Reached

    monkeypatch.setattr(importlib.import_module("secnav.robustness"), "run_robustness", record)
    argv = ["experiment", "robustness", "--scenario", PG, "--path", "pg-1", "--out", f"{place}/o\udcff"]
    monkeypatch.setattr(sys, "argv", ["secnav", *argv])
    status, _, err = _call(argv)
    assert status == "reached", err
    assert "/o\\udcff" in seen[0].encode("utf-8").decode("utf-8"), seen  # escaped, and it encodes


# ------------------------------------------------------------------------------------------------------------------
# The real thing: exit status, no traceback, and no simulator module loaded for bad input

SIMULATOR = ("mujoco", "dm_control")

PROBE = f"""
SIMULATOR = {SIMULATOR!r}
import contextlib, io, json, sys
from secnav.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as stop:
            status = stop.code
    results.append([status, err.getvalue()])
loaded = [m for m in SIMULATOR if m in sys.modules]
import mujoco  # the probe can see it: a simulator module is in sys.modules after this
print(json.dumps({{"results": results, "loaded": loaded, "after": [m for m in SIMULATOR if m in sys.modules]}}))
"""


def test_bad_input_loads_no_simulator(tmp_path):
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("name: x\nseed: -1\n")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"\x00" * 16)
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("x")
    lines = [
        ["run", "--scenario", PG, "--time-limit", "-3"],
        ["run", "--scenario", PG, "--out", "/proc/x"],
        ["run", "--scenario", str(bad_yaml)],
        ["run", "--scenario", PG, "--path", "nope"],
        ["render", "--scenario", PG, "--path", "nope"],
        ["dataset", "--scenario", PG, "--out", str(full)],
        ["eval-perception", "--scenario", PG, "--weights", str(garbage), "--out", str(tmp_path / "o")],
        ["experiment", "paper-tables", "--scenario", PG, "--paths", "nope", "--out", str(tmp_path / "o")],
        ["experiment", "robustness", "--scenario", PG, "--path", "nope", "--out", str(tmp_path / "o")],
        ["experiment", "fit-paper-noise", "--scenario", PG, "--target", "100", "--out", str(tmp_path / "o" / "p.json")],
        [
            "experiment",
            "fit-process-noise",
            "--scenario",
            PG,
            "--paths",
            "nope",
            "--out",
            str(tmp_path / "o" / "p.json"),
        ],
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(lines)], capture_output=True, text=True, env=env, check=True
    )
    report = json.loads(done.stdout)
    for argv, (status, err) in zip(lines, report["results"], strict=True):
        assert status == 2 and err.count("\n") == 1 and "Traceback" not in err, (argv, status, err)
    assert report["loaded"] == [], "bad input loaded the simulator"
    assert report["after"] == ["mujoco"], "the probe would not have seen it"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["run", "--out", "/proc/x"], "--out"),
        (["run", "--time-limit", "-3"], "--time-limit"),
        (["run", "--record", "/proc/x/r.rrd"], "--record"),
    ],
)
def test_the_real_command_exits_2_with_one_line(tmp_path, args, names):
    argv = [args[0], "--scenario", PG, "--perception", "model", *args[1:]]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-m", "secnav", *argv], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and names in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert list(tmp_path.iterdir()) == [], "nothing written (not even the default out/run)"


@pytest.mark.parametrize("argv", [["run", "--baseline=--"], ["run", "--connect=--"], ["dataset", "--images=--"]])
def test_a_value_of_two_dashes_is_refused(argv):
    """Python 3.11's argparse drops a value of exactly '--' and stores [] without calling the type (the long fuzz
    run found it: `secnav run --baseline=--` reached the episode with baseline [])."""
    status, out, err = _call(argv)
    assert status == 2 and out == "" and err.count("\n") == 1 and argv[1].split("=")[0] in err, err
