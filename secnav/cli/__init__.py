"""The ``secnav`` command: all argument parsing lives in this package, one module per group of commands.

Each module has ``register(subparsers)``, which adds its commands and sets ``func`` (parsed namespace ->
exit status) on each; the functions turn options into plain, typed calls of the domain modules, which
never import this package.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from importlib import metadata

from secnav.cli import assets, battlefield, dataset, experiment, perception, scenes, train
from secnav.cli import run as run_cmd
from secnav.cli.common import CliError, OneLineParser, print_error

COMMAND_MODULES = (scenes, run_cmd, dataset, perception, train, assets, battlefield, experiment)


def package_version() -> str:
    """The installed distribution's version (pyproject.toml's, written into the metadata at install)."""
    try:
        return metadata.version("secnav")
    except metadata.PackageNotFoundError:  # a checkout on PYTHONPATH that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(  # its subparsers are OneLineParsers too (argparse's parser_class default)
        prog="secnav", description="Physics-simulated UGV testbed for GPS-denied, landmark-based navigation."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMAND_MODULES:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # One BLAS thread: threaded OpenBLAS stalls the tiny LAPACK calls of L-BFGS-B on a busy 2-core machine. Set
    # before the commands import numpy; a value the user set is kept.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from secnav.description.scenario import ScenarioError

    # A bad option: argparse prints one line (OneLineParser) and raises SystemExit(2), as it always has.
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, CliError, ValueError) as err:
        print_error(args, err)
        return 2


if __name__ == "__main__":
    sys.exit(main())
