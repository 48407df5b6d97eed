"""Argument types and defaults shared by the ``secnav`` commands, and the validation every option goes through.

Every option is checked while argparse parses it, before a command does any work (docs/design.md, "Command
line"): a bad value ends in one line ``secnav CMD: error: argument --OPT: …`` naming the allowed range, exit
status 2, no traceback, nothing written, no simulation started. The type functions below make that one line
per option: ``number(lo, hi)``, ``integer(lo, hi)``, ``SEED``, ``output_dir``, ``output_file``, ``input_file``,
``input_dir``. A new option takes one of them as its ``type=`` (``type=number(0, 10, unit="m")``); its default
goes through the same function when it is a string.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from secnav.description.messages import one_line, shown
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import MAX_SEED  # what numpy, torch and OpenCV all accept

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario


class CliError(Exception):
    """A bad command-line input: printed as one line, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser, but an error is one line (``PROG: error: MESSAGE``) without the usage text above it."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")

    def _get_values(self, action: argparse.Action, arg_strings: list[str]) -> object:
        # Python 3.11's argparse drops an option's value when it is exactly '--' (`--seed=--`) and stores [] (or
        # the const) without calling the option's type: found by tests/test_fuzz_cli.py. Refuse it instead.
        if action.option_strings and action.nargs in (None, "?") and arg_strings == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected a value, got '--'")
        return super()._get_values(action, arg_strings)


def _range_text(lo: float, hi: float, open_lo: bool, open_hi: bool, unit: str) -> str:
    unit = f" {unit}" if unit else ""
    return f"{'(' if open_lo else '['}{lo:.12g}, {hi:.12g}{')' if open_hi else ']'}{unit}"


def number(
    lo: float, hi: float, *, open_lo: bool = False, open_hi: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """A type function: a finite number in ``[lo, hi]`` (``open_lo``/``open_hi``: that end excluded)."""
    allowed = _range_text(lo, hi, open_lo, open_hi, unit)

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {allowed}, got {shown(text)}") from None
        if not (math.isfinite(v) and (lo < v if open_lo else lo <= v) and (v < hi if open_hi else v <= hi)):
            raise argparse.ArgumentTypeError(f"{shown(text)} is outside {allowed}")
        return v

    return parse


def integer(lo: int, hi: int, *, unit: str = "") -> Callable[[str], int]:
    """A type function: an integer in ``[lo, hi]``."""
    allowed = _range_text(lo, hi, False, False, unit)

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:  # also more than 4300 digits
            raise argparse.ArgumentTypeError(f"expected an integer in {allowed}, got {shown(text)}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{shown(text)} is outside {allowed}")
        return v

    return parse


SEED = integer(0, MAX_SEED)
"""The type of every ``--seed``."""

BASELINE = number(0.02, 2.0, unit="m")
"""The type of every ``--baseline``: the scenario's ``camera.baseline_m`` range."""


def parse_resolution(text: str) -> tuple[int, int]:
    """``WxH`` such as ``640x480``, each side in 16..4096 pixels."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected WxH such as 640x480, got {shown(text)}") from err
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"resolution {w}x{h} outside 16..4096 pixels per side")
    return w, h


def positive_int(text: str) -> int:
    """An integer in [1, 10^9] (a count: views, images, trials)."""
    return _POSITIVE(text)


_POSITIVE = integer(1, 10**9)


def _path(text: str) -> Path:
    if not text or "\x00" in text:
        raise argparse.ArgumentTypeError(f"expected a path, got {shown(text)}")
    return Path(text)


def check_writable_dir(path: Path) -> None:
    """Raise :class:`argparse.ArgumentTypeError` unless ``path`` is, or can be created as, a folder one can write
    files into. It tries for real (``os.access`` says yes to root everywhere, and ``/proc`` lies): it creates the
    missing folders and a probe file, then removes all it made, so a check leaves nothing behind."""
    missing: list[Path] = []
    top = path
    while not os.path.lexists(top):  # a dangling symlink "exists" here and fails below, as it would later
        missing.append(top)
        if top.parent == top:
            break
        top = top.parent
    if os.path.lexists(top) and not top.is_dir():
        what = "it" if top == path else shown(str(top))
        raise argparse.ArgumentTypeError(f"cannot write into {shown(str(path))}: {what} exists and is not a folder")
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.append(folder)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".secnav-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise argparse.ArgumentTypeError(f"cannot write into {shown(str(path))}: {err.strerror or err}") from None
    finally:
        for folder in reversed(created):
            with contextlib.suppress(OSError):  # something else wrote there meanwhile: keep it
                folder.rmdir()


def output_dir(text: str) -> str:
    """A type function: a folder the command will write into (it need not exist yet)."""
    check_writable_dir(_path(text))
    return text


def output_file(text: str) -> str:
    """A type function: a file the command will write (atomically: a temporary file beside it, renamed)."""
    path = _path(text)
    if path.is_dir() or text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"{shown(text)} is a folder; expected a file name")
    if os.path.lexists(path) and not path.is_file():  # /dev/null: the rename would replace the device
        raise argparse.ArgumentTypeError(f"{shown(text)} exists and is not a regular file")
    check_writable_dir(path.parent)
    return text


def input_file(text: str) -> str:
    """A type function: an existing, readable regular file."""
    path = _path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{shown(text)}: {'not a file' if path.exists() else 'no such file'}")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{shown(text)}: not readable")
    return text


def input_dir(text: str) -> str:
    """A type function: an existing folder."""
    path = _path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{shown(text)}: {'not a folder' if path.exists() else 'no such folder'}")
    return text


def dataset_dir(text: str) -> str:
    """A type function: a dataset folder of ``secnav dataset`` (it holds ``data.yaml``)."""
    input_dir(text)
    if not (Path(text) / "data.yaml").is_file():
        raise argparse.ArgumentTypeError(f"{shown(text)}: no data.yaml in it; make one with `secnav dataset`")
    return text


def check_path_ids(scenario: Scenario, ids: Sequence[str], option: str = "--path") -> None:
    """Raise :class:`CliError` naming ``option`` unless every id is one of the scenario's safe paths."""
    known = [p.id for p in scenario.safe_paths]
    for path_id in ids:
        if path_id not in known:
            raise CliError(
                f"{option}: no path with id {shown(path_id)} in {scenario.source}; known: {', '.join(known)}"
            )


def add_scenario_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario file (default: the battlefield)")


def parse_fault_arg(text: str):  # -> secnav.description.faults.FaultSpec
    """One ``--fault NAME=VALUE[,key=value...]`` (docs/faults.md)."""
    from secnav.description.faults import FaultSpecError, parse_fault

    try:
        return parse_fault(text)
    except FaultSpecError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None


def add_fault_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--fault",
        dest="faults",
        action="append",
        type=parse_fault_arg,
        default=[],
        metavar="NAME=VALUE[,key=value...]",
        help="inject a fault or attack (repeatable; docs/faults.md), e.g. spoof=15,at=30,landmark=L3",
    )


def parse_defences(text: str) -> Any:  # a secnav.defences.DefenceConfig
    """``--defences``: off, on, or a comma list of defences (secnav.defences.DEFENCES)."""
    from secnav.defences import DefenceConfig

    try:
        return DefenceConfig.parse(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


FIX_METHODS = ("trilateration", "resection")  # secnav.perception.identification's (not imported: it loads OpenCV)


def add_fix_method_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--fix-method",
        choices=FIX_METHODS,
        default="trilateration",
        help="LanBLoc's fix: trilateration from the ranges (the paper's, default) or resection from ranges and "
        "bearings together (physics world)",
    )


def add_defences_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--defences",
        type=parse_defences,
        default="off",
        help="off (default: the paper's navigator), on (all), or a comma list of raim,monitor,gate,integrity,scale",
    )


def check_faults(faults, scenario) -> tuple:  # (Sequence[FaultSpec], Scenario) -> tuple[FaultSpec, ...]
    """The ``--fault`` list checked against the scenario (landmark ids; one baseline_error with its own)."""
    from secnav.description.faults import FaultSpecError, check_fault_set

    ids = {lm.id for lm in scenario.landmarks}
    for f in faults:
        if f.landmark is not None and f.landmark not in ids:
            raise CliError(f"--fault {f.canonical}: landmark: no landmark with id {f.landmark!r} in {scenario.source}")
    try:
        check_fault_set([*scenario.faults, *faults])
    except FaultSpecError as err:
        raise CliError(f"--fault: {err} (counting the scenario's faults)") from None
    return tuple(faults)


def print_error(args: argparse.Namespace, err: BaseException) -> None:
    """The one line of a bad input that a command found after parsing (an invalid scenario, an unknown path)."""
    command = " ".join(str(c) for c in (args.command, getattr(args, "experiment", None)) if c)
    print(f"secnav {command}: error: {one_line(str(err))}", file=sys.stderr)
