"""A command's output folder: checked before the work, built aside, moved in whole, replaced only with ``--force``.

Commands that write a folder of results (``predict``, ``evaluate``) follow one policy:

* before any work, the folder must be absent or empty, or ``force`` be given; it must be writable;
* the results are built in a :class:`~evstereo.locking.StagingFolder` (inside the folder when it
  exists, else beside it), so a failure or an interruption leaves the folder as it was;
* on success, with ``force``, the files the command writes (its ``owned`` patterns) are removed
  from the folder, and the new results moved in. Other files in the folder are never touched.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from evstereo.errors import EvstereoError
from evstereo.io_utils import check_output_path
from evstereo.locking import StagingFolder, remove_abandoned_staging


class OutputFolderError(EvstereoError, FileExistsError):
    """An output folder that holds files and may not be replaced (no ``--force``)."""


class OutputFolder:
    """The output folder ``target`` of ``command``, whose own files match the globs ``owned``.

    Use::

        output = OutputFolder(out, ("disparity/*.png", "timestamps.csv"), force, "evstereo predict")
        with output as staging:       # checked on construction; staging: a Path to write into
            write_results(staging)
        # here the results are in ``out`` (or, after an exception, ``out`` is unchanged)

    Raises:
        OutputFolderError: ``target`` holds files and ``force`` is false.
        OSError: ``target`` cannot be written (it is a file, or its folder is read-only).
    """

    def __init__(self, target: str | os.PathLike, owned: Sequence[str], force: bool, command: str):
        self.target = check_output_path(target, "folder").absolute()
        self.owned = tuple(owned)
        self.force = force
        self.command = command
        # An existing folder holds its own staging folder: its parent need not be writable.
        self.location = self.target if self.target.is_dir() else self.target.parent
        remove_abandoned_staging(self.target, self.location)
        if self.target.is_dir() and any(self.target.iterdir()) and not force:
            raise OutputFolderError(
                f"output folder {self.target} is not empty: choose another, or use --force to replace "
                f"what {command} wrote there (other files are kept)"
            )
        self._staging: StagingFolder | None = None

    def __enter__(self) -> Path:
        self._staging = StagingFolder(self.target, self.location)
        return self._staging.path

    def __exit__(self, kind, value, traceback) -> None:
        staging, self._staging = self._staging, None
        try:
            if kind is None:
                self._install(staging.path)
        finally:
            staging.discard()

    def owned_files(self) -> list[Path]:
        """The files in the folder that this command writes (what ``force`` replaces)."""
        if not self.target.is_dir():
            return []
        found = {p for pattern in self.owned for p in self.target.glob(pattern) if p.is_file()}
        return sorted(found)

    def _install(self, staging: Path) -> None:
        if self.force:
            for path in self.owned_files():
                path.unlink()
                _remove_empty_parents(path.parent, self.target)
        for source in sorted(p for p in staging.rglob("*") if p.is_file()):
            destination = self.target / source.relative_to(staging)
            destination.parent.mkdir(parents=True, exist_ok=True)
            os.replace(source, destination)


def _remove_empty_parents(folder: Path, top: Path) -> None:
    while folder != top and folder.is_dir() and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent
