"""The base of every error the package raises on purpose, and the error for a bad argument.

The ``evstereo`` command prints an :class:`EvstereoError` (and an ``OSError``) as one line and exits
with code 2; any other exception is a defect and keeps its traceback. Every package error class
derives from :class:`EvstereoError`, most also from ``ValueError`` or ``OSError`` so that callers
catching those keep working::

    EvstereoError
    ├── InvalidArgumentError (ValueError)   a number out of its bounds, an unknown name
    ├── ConfigError (ValueError)            evstereo.config
    ├── DatasetError (ValueError)           evstereo.data.errors (SequenceError, CacheError)
    ├── EventsError (ValueError)            evstereo.events.container
    ├── EventFileError (OSError)            evstereo.events.dsec_h5
    └── ...                                 one per module that refuses its input

This module imports nothing, so that every layer may use it.
"""

from __future__ import annotations


class EvstereoError(Exception):
    """An error the package raises for input it refuses; its message is one line for the user."""


class InvalidArgumentError(EvstereoError, ValueError):
    """An argument of a package function or command that is out of its bounds or not one of its choices."""
