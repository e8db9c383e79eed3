"""The sub-commands of ``lic``, one module each with ``register(subparsers)`` (see :mod:`lic.cli`),
and what several of them share: an option's old spelling kept for a while
(:func:`deprecated_option`), the FMI version(s) of ``--fmi`` (:func:`fmi_versions`)."""
from __future__ import annotations

import argparse
import sys


def deprecated_option(parser: argparse.ArgumentParser, old: str, new: str, dest: str,
                      **kwargs) -> None:
    """Accept ``old`` as a hidden spelling of the option ``new`` (same ``dest``): it works as
    before and prints a note on stderr; ``--help`` shows only ``new``."""

    class _Deprecated(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            print(f"{parser.prog}: note: {old} is deprecated, use {new}", file=sys.stderr)
            setattr(namespace, self.dest, values)

    parser.add_argument(old, dest=dest, action=_Deprecated, help=argparse.SUPPRESS,
                        default=argparse.SUPPRESS, **kwargs)


def fmi_versions(text: str) -> tuple[int, ...]:
    """``--fmi``'s value: ``"2"``, ``"3"`` or ``"2,3"`` -> ``(2,)``, ``(3,)``, ``(2, 3)``."""
    versions = []
    for part in text.split(","):
        part = part.strip()
        if part not in ("2", "3"):
            raise argparse.ArgumentTypeError(
                f"{text!r}: the FMI versions are 2 (FMI 2.0) and 3 (FMI 3.0), e.g. 3 or 2,3")
        if int(part) not in versions:
            versions.append(int(part))
    return tuple(versions)


def fmi_version(text: str) -> int:
    """``--fmi``'s value for a command that runs one version: ``"2"`` or ``"3"``."""
    versions = fmi_versions(text)
    if len(versions) != 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give one FMI version, 2 or 3")
    return versions[0]
