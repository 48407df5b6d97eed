"""Argument types and defaults shared by the ``secnav`` commands."""

from __future__ import annotations

import argparse

from secnav.description.resources import DEFAULT_SCENARIO


class CliError(Exception):
    """A bad command-line input: printed as one line, exit status 2."""


def parse_resolution(text: str) -> tuple[int, int]:
    """``WxH`` such as ``640x480``, each side in 16..4096 pixels."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected WxH such as 640x480, got {text!r}") from err
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"resolution {w}x{h} outside 16..4096 pixels per side")
    return w, h


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from err
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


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
