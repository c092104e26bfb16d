"""Cache of frame representations, written by ``evstereo preprocess`` and read by the data set.

Layout::

    CACHE_DIR/<key>/representation.yaml            the settings behind <key>, and the format version
    CACHE_DIR/<key>/<train|test>/<seq>/source.json the fingerprint of the files the frames came from
    CACHE_DIR/<key>/<train|test>/<seq>/NNNNNN.npz  one frame, named by its DSEC file index

``<key>`` is the first 16 hex digits of the SHA-256 of the format version and the representation
settings that shape the output (:meth:`RepresentationConfig.key_fields`), so caches of different
settings live side by side and a changed setting never reads a stale cache. ``source.json`` holds
the sequence's fingerprint (event counts, time ranges, rectify-map digests, frame list): a
sequence whose files changed since is not read from the cache.

A frame file (uncompressed ``.npz``) holds ``left_code``, ``right_code`` (int8 (H, W), the MES codes
of :mod:`evstereo.data.representation`), ``left_motion``, ``right_motion`` (float32 (H, W)),
``timestamp_us`` and ``events`` (the two window sizes): 10 bytes per pixel instead of the 88 of
two float32 stacks of 10 channels and two maps, 3.1 MB per 480x640 frame, and equal to the
on-the-fly result bit for bit. Crop, flip and padding are applied after reading, so one cache serves training and evaluation.

Nothing is written or deleted through a link: a link (or a file) where a folder of the cache goes,
or under a file's name, is refused by name before anything is written. Every file is written
atomically (temporary file + rename), so an interrupted run leaves only complete files and a rerun
writes just the missing ones. A rerun also reads back every frame already cached (its arrays, their
CRC-32 checksums, shapes and timestamp) and rewrites the damaged ones, so "already cached" means
"verified". The data set only reads.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import re
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from evstereo.config import dump_yaml, parse_yaml
from evstereo.data.catalog import open_split
from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.errors import CacheError
from evstereo.data.representation import FrameRepresentation
from evstereo.data.sequence import DsecSequence
from evstereo.io_utils import (
    atomic_output,
    atomic_write_text,
    make_folder_inside,
    refuse_links_below,
    refuse_non_regular,
)
from evstereo.limits import MAX_WORKERS, check_count
from evstereo.parent_watch import exit_when_parent_dies

CACHE_FORMAT_VERSION = 1
MANIFEST_NAME = "representation.yaml"
SOURCE_NAME = "source.json"
_FRAME_FILE = re.compile(r"^(\d+)\.npz$")
_ARRAYS = ("left_code", "right_code", "left_motion", "right_motion")


def cache_key(config: RepresentationConfig) -> str:
    """16 hex digits identifying the representation settings and the cache format."""
    description = {"format": CACHE_FORMAT_VERSION, **config.key_fields()}
    return hashlib.sha256(json.dumps(description, sort_keys=True).encode()).hexdigest()[:16]


class RepresentationCache:
    """The cache of one representation setting under ``cache_dir``.

    Args:
        cache_dir: the cache root (``DataConfig.cache_dir``).
        config: the representation settings; they choose the subfolder.
    """

    def __init__(self, cache_dir: str | os.PathLike, config: RepresentationConfig):
        self.config = config
        self.key = cache_key(config)
        self.root = Path(cache_dir)
        self.directory = self.root / self.key

    def manifest(self) -> dict:
        return {"format": CACHE_FORMAT_VERSION, "key": self.key, "representation": self.config.key_fields()}

    def exists(self) -> bool:
        """True when the cache folder holds a manifest of these settings.

        Raises:
            CacheError: when the manifest is there but describes other settings.
        """
        path = self.directory / MANIFEST_NAME
        if not path.is_file():
            return False
        try:
            found = parse_yaml(path.read_text(), aliases=True)
        except (OSError, yaml.YAMLError) as exc:
            raise CacheError(f"{path}: unreadable cache manifest ({exc})") from exc
        if found != self.manifest():
            raise CacheError(f"{path}: the manifest does not match key {self.key}; delete {self.directory}")
        return True

    def create(self) -> None:
        """Write the manifest (once)."""
        make_folder_inside(self.root, self.directory)
        if not self.exists():
            atomic_write_text(self.directory / MANIFEST_NAME, dump_yaml(self.manifest()))

    def check_destinations(self, sequence: DsecSequence) -> None:
        """Refuse, before anything is written, a link (or a file) where the sequence's cache folders
        go and a link, FIFO or device under one of its file names."""
        folder = self.sequence_dir(sequence)
        refuse_links_below(self.root, folder)
        for path in (self.directory / MANIFEST_NAME, folder / SOURCE_NAME):
            refuse_non_regular(path)
        if folder.is_dir():
            for index in range(len(sequence)):
                refuse_non_regular(self.frame_path(sequence, index))

    # -- sequences -----------------------------------------------------------------------------
    def sequence_dir(self, sequence: DsecSequence) -> Path:
        return self.directory / sequence.split_dir / sequence.name

    def frame_path(self, sequence: DsecSequence, index: int) -> Path:
        return self.sequence_dir(sequence) / f"{int(sequence.file_indices[index]):06d}.npz"

    def cached_file_indices(self, sequence: DsecSequence) -> set[int] | None:
        """File indices cached for ``sequence``, or None when its cache was built from other files."""
        folder = self.sequence_dir(sequence)
        source = folder / SOURCE_NAME
        if not source.is_file():
            return set()
        try:
            recorded = json.loads(source.read_text())
        except (OSError, ValueError) as exc:
            raise CacheError(f"{source}: unreadable ({exc})") from exc
        if recorded != sequence.fingerprint:
            return None
        return _frame_files(folder)

    def prepare_sequence(self, sequence: DsecSequence) -> set[int]:
        """Make the sequence's folder current (for writing): stale frames of other input files and
        leftover temporary files are removed, the fingerprint written. Returns the cached indices."""
        folder = make_folder_inside(self.root, self.sequence_dir(sequence))
        for leftover in folder.glob(".*.npz"):
            leftover.unlink(missing_ok=True)
        cached = self.cached_file_indices(sequence)
        if cached is None:
            for index in _frame_files(folder):
                (folder / f"{index:06d}.npz").unlink()
            cached = set()
        atomic_write_text(folder / SOURCE_NAME, json.dumps(sequence.fingerprint, indent=1, sort_keys=True))
        return cached

    # -- frames --------------------------------------------------------------------------------
    def write(self, sequence: DsecSequence, index: int, representation: FrameRepresentation) -> Path:
        """Store frame ``index`` of ``sequence`` atomically."""
        path = self.frame_path(sequence, index)
        arrays = {name: getattr(representation, name) for name in _ARRAYS}
        with atomic_output(path) as tmp:
            np.savez(
                tmp,
                timestamp_us=np.int64(sequence.timestamps[index]),
                events=np.array([representation.left_events, representation.right_events], np.int64),
                **arrays,
            )
        return path

    def read(self, sequence: DsecSequence, index: int) -> FrameRepresentation:
        """Frame ``index`` of ``sequence`` as stored.

        Raises:
            CacheError: naming the file when it is unreadable or holds another frame or size.
        """
        path = self.frame_path(sequence, index)
        try:
            with np.load(path) as stored:
                arrays = {name: stored[name] for name in (*_ARRAYS, "timestamp_us", "events")}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise CacheError(
                f"{path}: unreadable cache file ({exc}); delete it and rerun evstereo preprocess"
            ) from exc
        expected = int(sequence.timestamps[index])
        if int(arrays["timestamp_us"]) != expected:
            raise CacheError(
                f"{path}: holds timestamp {int(arrays['timestamp_us'])} us, expected {expected} us"
            )
        shape = (sequence.height, sequence.width)
        for name in _ARRAYS:
            if arrays[name].shape != shape:
                raise CacheError(f"{path}: {name} has shape {arrays[name].shape}, expected {shape}")
        left_events, right_events = (int(v) for v in arrays["events"])
        return FrameRepresentation(
            arrays["left_code"],
            arrays["right_code"],
            arrays["left_motion"],
            arrays["right_motion"],
            left_events,
            right_events,
        )


def _frame_files(folder: Path) -> set[int]:
    if not folder.is_dir():
        return set()
    return {int(match.group(1)) for p in folder.iterdir() if (match := _FRAME_FILE.match(p.name))}


# -- evstereo preprocess ---------------------------------------------------------------------------
@dataclass
class PreprocessReport:
    """What :func:`preprocess` did."""

    directory: Path
    sequences: int = 0
    frames: int = 0
    written: int = 0
    already_cached: int = 0
    repaired: int = 0
    frames_without_events: int = 0
    skipped: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0

    def lines(self) -> list[str]:
        rate = self.written / self.seconds if self.seconds > 0 else 0.0
        lines = [
            f"cache: {self.directory}",
            f"sequences: {self.sequences}, frames: {self.frames} ({self.frames_without_events} listed "
            "frames had no events before them)",
            f"written: {self.written} frames in {self.seconds:.1f} s ({rate:.2f} frames/s), "
            f"already cached: {self.already_cached} (verified), damaged and rewritten: {self.repaired}",
        ]
        lines += [f"skipped bad sequence {name}: {reason}" for name, reason in self.skipped.items()]
        return lines


def preprocess(
    config: DataConfig,
    splits: list[str] | tuple[str, ...] | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> PreprocessReport:
    """Write the cached representations of every frame of ``splits`` (default: the config's
    train, val and test splits) to ``config.cache_dir``; frames already cached are verified (read
    back whole) and rewritten when damaged.

    Args:
        config: the data config; ``cache_dir`` must be set.
        splits: split names.
        workers: processes (default ``config.num_workers``; 0 or 1 works in this process).
        progress: show a progress bar.
    """
    if not config.cache_dir:
        raise CacheError("data.cache_dir is not set: say where the cache goes")
    if workers is not None and (isinstance(workers, bool) or workers < 0):
        raise CacheError(f"workers must be >= 0 (0: in this process), got {workers}")
    if workers is not None:
        check_count(workers, "--workers", MAX_WORKERS, minimum=0)
    started = time.perf_counter()
    cache = RepresentationCache(config.cache_dir, config.representation)
    report = PreprocessReport(cache.directory)
    sequences: dict[tuple[str, str], DsecSequence] = {}
    for split in splits or config.role_splits:
        opened = open_split(config, split)
        report.skipped.update(opened.skipped)
        for sequence in opened.sequences:
            sequences.setdefault((sequence.split_dir, sequence.name), sequence)
    for sequence in sequences.values():
        cache.check_destinations(sequence)
    cache.create()
    tasks = []
    for key, sequence in sequences.items():
        cached = cache.prepare_sequence(sequence)
        report.frames += len(sequence)
        report.frames_without_events += sequence.frames_without_events
        tasks += [(key, index, int(sequence.file_indices[index]) in cached) for index in range(len(sequence))]
    report.sequences = len(sequences)
    workers = config.num_workers if workers is None else workers
    outcomes = {"written": 0, "cached": 0, "repaired": 0}
    with tqdm(total=len(tasks), desc="preprocess", unit="frame", disable=not progress) as bar:
        if workers <= 1 or len(tasks) <= 1:
            _init_worker(sequences, cache)
            for task in tasks:
                outcomes[_ensure_frame(task)] += 1
                bar.update()
        else:
            context = multiprocessing.get_context()
            with context.Pool(workers, _init_pool_worker, (os.getpid(), sequences, cache)) as pool:
                for outcome in pool.imap_unordered(_ensure_frame, tasks, chunksize=4):
                    outcomes[outcome] += 1
                    bar.update()
    report.written = outcomes["written"] + outcomes["repaired"]
    report.already_cached = outcomes["cached"]
    report.repaired = outcomes["repaired"]
    report.seconds = time.perf_counter() - started
    return report


_worker_state: dict = {}


def _init_worker(sequences: dict, cache: RepresentationCache) -> None:
    _worker_state["sequences"] = sequences
    _worker_state["cache"] = cache


def _init_pool_worker(parent_pid: int, sequences: dict, cache: RepresentationCache) -> None:
    exit_when_parent_dies(parent_pid)
    _init_worker(sequences, cache)


def _ensure_frame(task: tuple[tuple[str, str], int, bool]) -> str:
    """Write frame ``index`` of a sequence, or verify its cached file and rewrite it when damaged."""
    key, index, cached = task
    sequence = _worker_state["sequences"][key]
    cache = _worker_state["cache"]
    if cached:
        try:
            cache.read(sequence, index)
            return "cached"
        except CacheError:
            pass
    cache.write(sequence, index, sequence.representation(index, cache.config))
    return "repaired" if cached else "written"
