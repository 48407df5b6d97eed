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
