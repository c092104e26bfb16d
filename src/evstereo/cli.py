"""The ``evstereo`` command: one entry point, one module per subcommand in ``evstereo.commands``.

A subcommand module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are found by name, so adding a file to ``evstereo/commands/`` adds a subcommand.

The error boundary: an :class:`~evstereo.errors.EvstereoError` (the package refusing its input) or
an ``OSError`` (a file that cannot be read or written) becomes one line on stderr and exit code 2;
any other exception is a defect and keeps its traceback. Under ``torchrun`` a process other than the
main one exits with code 2 without a word when the main process says the same error
(:func:`~evstereo.training.distributed.said_by_main`), so that a refusal is said once.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import warnings

import evstereo
import evstereo.commands
from evstereo.errors import EvstereoError
from evstereo.training.distributed import said_by_main


def _command_modules() -> dict:
    names = sorted(
        m.name for m in pkgutil.iter_modules(evstereo.commands.__path__) if not m.name.startswith("_")
    )
    return {name.replace("_", "-"): importlib.import_module(f"evstereo.commands.{name}") for name in names}


class _OneLineErrorParser(argparse.ArgumentParser):
    """Command-line mistakes in one line, ``evstereo CMD: error: ...``, pointing at ``--help``
    (argparse prints the whole usage first, ten lines for ``predict``)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineErrorParser(
        prog="evstereo",
        description="Stereo disparity from event cameras: EV-MGDispNet on DSEC and on synthetic events.",
    )
    parser.add_argument("--version", action="version", version=f"evstereo {evstereo.__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in _command_modules().items():
        sub = subparsers.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(_run=module.run)
    return parser


def error_message(exc: BaseException) -> str:
    """One line for the user: ``PATH: reason`` for an OSError that names its file, else the message."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc)


def main(argv: list[str] | None = None) -> int:
    """Run ``evstereo`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 0
    formatwarning = warnings.formatwarning
    warnings.formatwarning = _one_line_warning(args.command)
    try:
        return int(args._run(args) or 0)
    except (EvstereoError, OSError) as exc:
        if not said_by_main(exc):
            _say(f"evstereo {args.command}: error: {error_message(exc)}")
        return 2
    except KeyboardInterrupt:
        _say(f"evstereo {args.command}: interrupted")
        return 130
    finally:
        warnings.formatwarning = formatwarning


def _one_line_warning(command: str):
    """``warnings.formatwarning`` for the command line: ``evstereo CMD: warning: MESSAGE``, one
    line (Python's own adds the file, the line number and the source line that warned)."""

    def format_warning(message, category, filename, lineno, line=None) -> str:
        text = " ".join(str(message).split())
        return f"evstereo {command}: warning: {text}\n"

    return format_warning


def _say(line: str) -> None:
    """``line`` on standard error in one write, so that the lines of processes sharing it (the ranks
    of a ``torchrun``) never run into each other."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()
