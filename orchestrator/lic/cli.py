"""The ``lic`` command: a thin layer over the Python API.

Each sub-command lives in :mod:`lic.commands` as a module with ``register(subparsers)``,
which adds its parser and sets ``func`` to a function taking the parsed arguments and
returning the exit status.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from lic_controller.memory import MemoryFileError

from .results import ResultsError
from .scenario import PARAMETER_ERRORS, ScenarioError

COMMANDS = ("build", "run", "analyze", "sweep", "export_ssp")
"""Modules of :mod:`lic.commands`, in the order ``lic --help`` lists them."""

USER_ERRORS = PARAMETER_ERRORS + (ScenarioError, MemoryFileError, ResultsError, FileNotFoundError)
"""Errors of the user's input: exit status 2 and the one-line message, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lic", description="Learning impedance control (Cheah & Wang) as FMI co-simulation "
                                "components: build the FMUs, run the experiment, analyse, sweep.")
    parser.add_argument("--version", action="version", version="lic " + _version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"lic.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"lic.commands.{name}":
                continue  # a command not (yet) shipped
            raise
        module.register(sub)
    return parser


def _version() -> str:
    from . import __version__
    return __version__


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        print(f"lic {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # disk full, permissions: say what failed, no traceback
        print(f"lic {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"lic {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
