"""Subcommands of the ``evstereo`` command, one module each (see :mod:`evstereo.cli`)."""

from __future__ import annotations

import argparse

from evstereo.errors import EvstereoError


class CommandError(EvstereoError):
    """An error to report to the user in one line, without a traceback (exit code 2)."""


def add_override_option(parser: argparse.ArgumentParser, description: str) -> None:
    """``--set KEY=VALUE`` (repeatable), collected into ``args.overrides``."""
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=description
    )
