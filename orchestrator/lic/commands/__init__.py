"""The sub-commands of ``lic``, one module each with ``register(subparsers)`` (see :mod:`lic.cli`),
and what several of them share: an option's old spelling kept for a while
(:func:`deprecated_option`)."""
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
