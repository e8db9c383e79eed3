"""The ``lic`` command: a thin layer over the Python API.

Each sub-command lives in :mod:`lic.commands` as a module with ``register(subparsers)``,
which adds its parser and sets ``func`` to a function taking the parsed arguments and
returning the exit status.

Every parser is a :class:`LicArgumentParser`: options are never abbreviated (``--tri`` is
not ``--trials``), and a mistyped command, option or choice ends with exit status 2 and one
line that suggests the nearest valid spelling (``lic run --trails 5``: did you mean
``--trials``?). Errors of the user's input raised by the commands (:data:`USER_ERRORS`) end
the same way: status 2, one line, no traceback.
"""
from __future__ import annotations

import argparse
import difflib
import importlib
import re
import sys

from lic_controller.memory import MemoryFileError
from robot_plant.model import RobotDependencyError

from .results import ResultsError
from .scenario import PARAMETER_ERRORS, ScenarioError

COMMANDS = ("build", "run", "analyze", "sweep", "plot", "export_ssp")
"""Modules of :mod:`lic.commands`, in the order ``lic --help`` lists them."""

USER_ERRORS = PARAMETER_ERRORS + (ScenarioError, MemoryFileError, ResultsError, FileNotFoundError,
                                  RobotDependencyError)
"""Errors of the user's input: exit status 2 and the one-line message, no traceback."""

ANNOUNCE_BUILD = ("run", "export-ssp")
"""Commands that build the FMUs inside the Python API when they are missing or stale; the
command line says so first (``lic build`` and ``lic sweep`` say it themselves)."""


class LicArgumentParser(argparse.ArgumentParser):
    """An argument parser that takes no abbreviations and whose errors are one line with a
    "did you mean" (exit status 2)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def parse_args(self, args=None, namespace=None):
        """Parse; unknown options are reported by the sub-command's parser they were given
        to, with the nearest of its options."""
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            parser = _chosen_subparser(self, namespace) or self
            hint = _nearest([e.split("=", 1)[0] for e in extras if e.startswith("-")],
                            _option_strings(parser))
            parser.error(f"unrecognized argument{'s' if len(extras) > 1 else ''}: "
                         f"{' '.join(extras)}{hint}")
        return namespace

    def error(self, message):
        """Exit with status 2 and one line: the message, a suggestion, where to look."""
        match = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if match:
            choices = [c.strip().strip("'") for c in match.group(2).split(",")]
            message = message[:match.start(2) - len("(choose from ")].rstrip()
            hint = _nearest([match.group(1)], choices, quote=True)
            message += hint or f"; choose from {', '.join(choices)}"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _chosen_subparser(parser: argparse.ArgumentParser, namespace):
    for action in parser._actions:  # argparse keeps its sub-parsers only here
        if isinstance(action, argparse._SubParsersAction):
            return action.choices.get(getattr(namespace, action.dest, None) or "")
    return None


def _option_strings(parser: argparse.ArgumentParser) -> list[str]:
    """The options ``--help`` shows (deprecated spellings are hidden and not suggested)."""
    return [s for a in parser._actions if a.help is not argparse.SUPPRESS
            for s in a.option_strings]


def _nearest(words, candidates, quote: bool = False) -> str:
    """``"; did you mean --trials?"`` for the first word with a close candidate, else ""."""
    for word in words:
        close = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
        if close:
            return f"; did you mean {close[0]!r}?" if quote else f"; did you mean {close[0]}?"
    return ""


def build_parser() -> argparse.ArgumentParser:
    parser = LicArgumentParser(
        prog="lic", description="Learning impedance control (Cheah & Wang) as FMI co-simulation "
                                "components: build the FMUs, run the experiment, analyse, sweep, "
                                "plot.")
    parser.add_argument("--version", action="version", version="lic " + _version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=LicArgumentParser)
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


def _announce_build(args) -> None:
    """One line before a command builds the FMUs (first use, or their sources changed): the
    build takes seconds and prints nothing itself."""
    if args.command not in ANNOUNCE_BUILD or not getattr(args, "build_dir", None):
        return
    engine = getattr(args, "engine", None) or "fmu"
    if getattr(args, "resume", None):   # lic run --resume: the engine the run was started with
        from .results import read_summary
        try:
            engine = read_summary(args.resume).get("engine", "fmu")
        except ResultsError:
            return                      # the command itself says what is wrong
    if engine != "fmu" or (args.command == "export-ssp" and getattr(args, "fmi", 2) != 2):
        return
    from .build import build_notice, sources_for
    fmi = getattr(args, "fmi", 2)
    sources = None
    if getattr(args, "config", None):
        try:                            # the FMUs of the scenario (a robot's, N axes)
            from .scenario import load_scenario
            sources = sources_for(load_scenario(args.config), fmi)
        except Exception:               # noqa: BLE001 - the command itself says what is wrong
            return
    notice = build_notice(args.build_dir, sources, fmi)
    if notice:
        print(f"lic {args.command}: {notice}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """Run ``lic`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    Called with ``argv=None`` it is the process's entry point (the ``lic`` script): a run that
    has written its files keeps SIGINT/SIGTERM pending until the process exits. Called with
    an argument list (from Python, e.g. a test), the caller's signal mask is given back."""
    from .engines import restore_signal_mask
    try:
        return _main(argv)
    finally:
        if argv is not None:
            restore_signal_mask()


def _main(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help, --version, a usage error (status 2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        _announce_build(args)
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
