"""A command's output folder: checked before the work, built aside, swapped in whole, replaced only with ``--force``.

Commands that write a folder of results (``predict``, ``evaluate``) follow one policy:

* before any work, the folder must be absent or empty, or ``force`` be given; it must be writable;
  the places its results go (``disparity/``, ``timestamps.csv``, ...) must be absent, real folders
  and regular files: a link there, or a file where a folder goes, is refused by name; so is, with
  ``force``, any entry matching the command's own names (``disparity/000005.png``) that is a link
  or not a regular file, or that the command's ``judge`` says it did not write (a user's text
  file under a PNG's name): it is kept, and nothing is done;
* from the moment the results are staged until they are in place the folder is locked (an
  ``flock`` on the folder itself, so no lock file is left in it): a second command writing into
  the same folder meanwhile is refused, naming the folder;
* the results are built in a :class:`~evstereo.locking.StagingFolder` inside the folder, so a
  failure or an interruption leaves the folder as it was;
* on success the destinations are checked again, the files the command wrote before (its
  ``owned`` patterns, with ``force``) are moved aside, and the new ones moved in; if any move
  fails, the new files are taken out and the old ones put back. Other files are never touched, and
  nothing is ever followed through a link: no file outside the folder is read, moved or deleted.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
from collections.abc import Callable, Sequence
from pathlib import Path

from evstereo.errors import EvstereoError
from evstereo.io_utils import check_output_path
from evstereo.locking import FolderInUseError, StagingFolder, remove_abandoned_staging


class OutputFolderError(EvstereoError, FileExistsError):
    """An output folder that holds files and may not be replaced, or whose layout is unsafe to write."""


def _lstat_mode(path: Path) -> int | None:
    try:
        return os.lstat(path).st_mode
    except FileNotFoundError:
        return None


#: Tells which of the files matching a command's names it did not write: ``{path: why}``.
FileJudge = Callable[[list[Path]], dict[Path, str]]


class OutputFolder:
    """The output folder ``target`` of ``command``, whose own files match the globs ``owned`` and,
    with a ``judge``, are what the command writes (judged by their contents, not their names).

    Use::

        output = OutputFolder(out, ("disparity/*.png", "timestamps.csv"), force, "evstereo predict")
        with output as staging:       # checked on construction and again, locked, on entry
            write_results(staging)
        # here the results are in ``out`` (or, after an exception, ``out`` is unchanged)

    Raises:
        OutputFolderError: ``target`` holds files and ``force`` is false, or a destination inside
            it is a link, or a file where a folder goes (or the reverse).
        FolderInUseError: another command is writing into ``target`` now.
        OSError: ``target`` cannot be written (it is a file, or its folder is read-only).
    """

    def __init__(
        self,
        target: str | os.PathLike,
        owned: Sequence[str],
        force: bool,
        command: str,
        judge: FileJudge | None = None,
    ):
        self.target = check_output_path(target, "folder").absolute()
        self.owned = tuple(owned)
        self.judge = judge
        self.force = force
        self.command = command
        self._staging: StagingFolder | None = None
        self._lock_fd: int | None = None
        self._created = False
        self._check()

    # -- checks ---------------------------------------------------------------------------------
    def _check(self) -> None:
        """Refuse a used folder without ``force``, and any unsafe destination (see the module doc)."""
        if not self.target.is_dir():
            return
        remove_abandoned_staging(self.target, self.target)
        if not self.force and any(self._visible_entries()):
            raise OutputFolderError(
                f"output folder {self.target} is not empty: choose another, or use --force to replace "
                f"what {self.command} wrote there (other files are kept)"
            )
        for pattern in self.owned:
            *folders, name = Path(pattern).parts
            path = self.target
            for part in folders:
                path = path / part
                self._expect(path, stat.S_ISDIR, "a folder")
            if not any(c in name for c in "*?["):
                self._expect(path / name, stat.S_ISREG, "a regular file")
        self._check_matches()

    def _check_matches(self) -> None:
        """Every entry under one of the command's names is a regular file it wrote (see the module doc)."""
        matches = sorted({path for pattern in self.owned for path in self.target.glob(pattern)})
        for path in matches:
            self._expect(path, stat.S_ISREG, "a regular file")
        foreign = self.judge(matches) if self.judge is not None and matches else {}
        if foreign:
            path = min(foreign)
            raise OutputFolderError(
                errno.EEXIST,
                f"not a file {self.command} wrote ({foreign[path]}), though it has the name of one: it is "
                f"kept and nothing was written; move it away, or choose another output folder"
                + (f" ({len(foreign) - 1} more such file(s))" if len(foreign) > 1 else ""),
                str(path),
            )

    def _visible_entries(self):
        prefix = StagingFolder.prefix(self.target)
        return (p for p in self.target.iterdir() if not p.name.startswith(prefix))

    def _expect(self, path: Path, is_kind, kind: str) -> None:
        mode = _lstat_mode(path)
        if mode is None or is_kind(mode):
            return
        found = "a symbolic link" if stat.S_ISLNK(mode) else "something else"
        raise OutputFolderError(
            errno.EEXIST,
            f"{self.command} writes {kind} here, but it is {found}; nothing was written "
            "(links in an output folder are never followed)",
            str(path),
        )

    def owned_files(self) -> list[Path]:
        """The regular files in the folder that this command writes (what ``force`` replaces);
        a file reached through a link is never one of them."""
        if not self.target.is_dir():
            return []
        found = set()
        for pattern in self.owned:
            for path in self.target.glob(pattern):
                inside = [path, *path.relative_to(self.target).parents]
                if all(not (self.target / p).is_symlink() for p in inside) and stat.S_ISREG(
                    _lstat_mode(path) or 0
                ):
                    found.add(path)
        return sorted(found)

    # -- the context ----------------------------------------------------------------------------
    def __enter__(self) -> Path:
        try:
            self.target.mkdir(parents=True)
            self._created = True
        except FileExistsError:
            pass
        fd = os.open(self.target, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderInUseError(
                errno.EBUSY,
                f"output folder is in use by another {self.command}: wait for it to end, or choose another",
                str(self.target),
            ) from None
        self._lock_fd = fd
        try:
            self._check()  # again, under the lock: the folder may have changed since
            self._staging = StagingFolder(self.target, self.target)
        except BaseException:
            self._unlock(remove_if_created=True)
            raise
        return self._staging.path

    def __exit__(self, kind, value, traceback) -> None:
        staging, self._staging = self._staging, None
        try:
            if kind is None:
                self._check()
                self._install(staging.path)
        finally:
            staging.discard()
            self._unlock(remove_if_created=True)

    def _unlock(self, remove_if_created: bool) -> None:
        if remove_if_created and self._created:
            try:
                self.target.rmdir()  # only when still empty: a failed first run leaves no folder
            except OSError:
                pass
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def _install(self, staging: Path) -> None:
        """Swap the staged results in; on any failure, undo every move (see the module doc)."""
        new_files = sorted(p for p in staging.rglob("*") if p.is_file())
        replaced = staging.with_name(staging.name + "-old")
        old_files = self.owned_files() if self.force else []
        moved_aside: list[tuple[Path, Path]] = []
        moved_in: list[tuple[Path, Path]] = []
        made_folders: list[Path] = []
        try:
            for path in old_files:
                aside = replaced / path.relative_to(self.target)
                aside.parent.mkdir(parents=True, exist_ok=True)
                os.replace(path, aside)
                moved_aside.append((path, aside))
            for source in new_files:
                destination = self.target / source.relative_to(staging)
                self._make_folders(destination.parent, made_folders)
                if _lstat_mode(destination) is not None:
                    raise OutputFolderError(
                        errno.EEXIST,
                        "appeared while the results were written; nothing was replaced",
                        str(destination),
                    )
                os.replace(source, destination)
                moved_in.append((destination, source))
        except BaseException:
            for destination, source in reversed(moved_in):
                os.replace(destination, source)
            for folder in reversed(made_folders):
                try:
                    folder.rmdir()
                except OSError:
                    pass
            for path, aside in reversed(moved_aside):
                os.replace(aside, path)
            raise
        finally:
            _remove_tree_of_files(replaced)
        for path, _ in moved_aside:
            _remove_empty_parents(path.parent, self.target)

    def _make_folders(self, folder: Path, made: list[Path]) -> None:
        missing = []
        while folder != self.target and _lstat_mode(folder) is None:
            missing.append(folder)
            folder = folder.parent
        self._expect(folder, stat.S_ISDIR, "a folder")
        for path in reversed(missing):
            path.mkdir()
            made.append(path)


def _remove_tree_of_files(folder: Path) -> None:
    """Remove ``folder`` (a folder of the package's own making) and the files in it, bottom up."""
    if _lstat_mode(folder) is None:
        return
    for path in sorted(folder.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        if path.is_dir() and not path.is_symlink():
            path.rmdir()
        else:
            path.unlink()
    folder.rmdir()


def _remove_empty_parents(folder: Path, top: Path) -> None:
    while folder != top and folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent
