"""Errors of the data pipeline. All are ``ValueError`` so that the ``evstereo`` command reports them in one line."""

from __future__ import annotations

import os
from pathlib import Path

from evstereo.errors import EvstereoError


class DatasetError(EvstereoError, ValueError):
    """A data set that cannot be built: no such root or split folder, an empty split, mixed frame sizes."""


class SequenceError(DatasetError):
    """A sequence with a missing or invalid file; the message names the sequence and the file.

    Build it with :meth:`about`. It can also be built from a message alone, which is what PyTorch's
    DataLoader does to re-raise a worker's exception in the main process.

    Attributes:
        sequence: the sequence name.
        path: the offending file or folder.
    """

    def __init__(self, message: str, sequence: str = "", path: str | os.PathLike | None = None):
        super().__init__(message)
        self.sequence = sequence
        self.path = None if path is None else Path(path)

    @classmethod
    def about(cls, sequence: str, path: str | os.PathLike, problem: str) -> SequenceError:
        """``sequence 'NAME': PATH: PROBLEM``; a ``PATH: `` already leading ``problem`` is not repeated."""
        prefix = f"{path}: "
        problem = problem[len(prefix) :] if problem.startswith(prefix) else problem
        return cls(f"sequence {sequence!r}: {path}: {problem}", sequence, path)

    def __reduce__(self):
        return type(self), (str(self), self.sequence, self.path)


class CacheError(DatasetError):
    """A cache file that exists but cannot be used (unreadable, or holding another frame)."""


class SkippedSequenceWarning(UserWarning):
    """A bad sequence was skipped because ``skip_bad_sequences`` is set."""


class UnknownFamilyWarning(UserWarning):
    """A split's family filter leaves out a family that no sequence of the data set is of."""
