"""Read and write event files in DSEC's ``events.h5`` layout.

Layout (one file per camera):

    /events/x   uint16 (N,)      /events/y  uint16 (N,)
    /events/t   uint32 (N,)      microseconds since ``t_offset``, sorted
    /events/p   uint8  (N,)      1 = ON, 0 = OFF
    /ms_to_idx  uint64 (K,)      first event index of every millisecond
    /t_offset   int64  ()        add to ``t`` to reach the sequence clock

The ``ms_to_idx`` invariant: ``ms_to_idx[ms]`` is the index of the first event with
``t >= 1000 * ms``, so ``t[ms_to_idx[ms] - 1] < 1000 * ms <= t[ms_to_idx[ms]]``. Example: with
``t = [10, 990, 1000, 1500, 3200]`` it is ``[0, 2, 4, 4]`` (no event in ms 2, so entry 2 equals
entry 3). Every event after ``1000 * (K - 1)`` belongs to the last bucket.

A reader relies on that invariant, so it checks it cheaply when it opens a file: ``ms_to_idx`` must
be non-decreasing and within ``[0, N]``, and the invariant must hold at :data:`INDEX_SAMPLES`
buckets spread over the file (a few chunk reads). Every bucket a read then uses is checked at both
ends as it is read (one more event each side), so one bad bucket is refused, never used. A file
that fails is refused with an :class:`EventFileError` naming it; :func:`check_ms_to_idx` checks
every bucket.

The datasets are compressed with Blosc + ZSTD, so ``hdf5plugin`` must be imported before reading.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import h5py
import numpy as np

from evstereo.errors import EvstereoError
from evstereo.events.container import Events, EventsError
from evstereo.io_utils import atomic_output, check_input_file

try:
    import hdf5plugin
except ImportError:  # pragma: no cover - exercised in a subprocess test
    hdf5plugin = None

#: The sensor size of DSEC's event cameras (H x W), the one place the package says it.
DSEC_HEIGHT, DSEC_WIDTH = 480, 640
REQUIRED_KEYS = ("events/x", "events/y", "events/t", "events/p", "ms_to_idx", "t_offset")
#: Buckets of ``ms_to_idx`` compared with the timestamps when a file is opened.
INDEX_SAMPLES = 16
_HDF5PLUGIN_HINT = (
    "the file is compressed with Blosc/ZSTD: install hdf5plugin (pip install hdf5plugin) "
    "and import it before reading"
)


class EventFileError(EvstereoError, OSError):
    """An event file that cannot be read: missing, corrupt, wrong layout, or an absent HDF5 filter."""


def check_regular_file(path: str | os.PathLike, what: str = "event file") -> Path:
    """``path`` when it is a regular file (or a link to one); else an :class:`EventFileError` that
    says what it is: absent, a folder, a FIFO or a device (never opened: a FIFO would block)."""
    return check_input_file(path, what, EventFileError)


def blosc_zstd():
    """The compression filter DSEC uses (Blosc with ZSTD, byte shuffle), as h5py keyword arguments."""
    if hdf5plugin is None:
        raise EventFileError(f"cannot write DSEC event files: {_HDF5PLUGIN_HINT}")
    return dict(hdf5plugin.Blosc(cname="zstd", clevel=1, shuffle=hdf5plugin.Blosc.SHUFFLE))


def compute_ms_to_idx(t_rel: np.ndarray) -> np.ndarray:
    """``ms_to_idx`` for sorted relative timestamps ``t_rel`` (N,): uint64 (K,), K = t_last // 1000 + 1.

    >>> compute_ms_to_idx(np.array([10, 990, 1000, 1500, 3200])).tolist()  # the module's example
    [0, 2, 4, 4]
    """
    if len(t_rel) == 0:
        return np.zeros(0, np.uint64)
    num_ms = int(t_rel[-1]) // 1000 + 1
    boundaries = np.arange(num_ms, dtype=np.int64) * 1000
    return np.searchsorted(t_rel, boundaries, side="left").astype(np.uint64)


def write_dsec_events(
    path: str | os.PathLike,
    events: Events,
    t_offset: int | None = None,
    chunk_size: int = 1 << 15,
) -> Path:
    """Write ``events`` to ``path`` in the DSEC layout, atomically (temp file + rename).

    Args:
        path: the ``events.h5`` to create (parent folders are created).
        events: timestamps in the sequence clock (µs).
        t_offset: the value of ``/t_offset``; default: the first timestamp (0 when empty).
            Every timestamp must satisfy ``0 <= t - t_offset < 2**32``.
        chunk_size: HDF5 chunk length of the event datasets.
    """
    if t_offset is None:
        t_offset = int(events.t[0]) if len(events) else 0
    t_rel = events.t - np.int64(t_offset)
    if len(t_rel) and (int(t_rel[0]) < 0 or int(t_rel[-1]) >= 2**32):
        raise EventsError(
            f"{path}: timestamps [{int(events.t[0])}, {int(events.t[-1])}] do not fit uint32 after "
            f"t_offset={t_offset}"
        )
    compression = blosc_zstd()
    path = Path(path)
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w") as f:
            group = f.create_group("events")
            arrays = {
                "x": events.x.astype(np.uint16, copy=False),
                "y": events.y.astype(np.uint16, copy=False),
                "t": t_rel.astype(np.uint32),
                "p": events.p.astype(np.uint8, copy=False),
            }
            for name, data in arrays.items():
                chunks = (min(chunk_size, len(data)),) if len(data) else None
                group.create_dataset(name, data=data, chunks=chunks, **(compression if len(data) else {}))
            f.create_dataset("ms_to_idx", data=compute_ms_to_idx(t_rel))
            f.create_dataset("t_offset", data=np.int64(t_offset))
    return path


class DsecEventReader:
    """Lazy reader of one DSEC ``events.h5``: slices by time or by count without reading the file.

    The HDF5 file is opened on first use in each process (so a reader can be handed to DataLoader
    workers) and only ``ms_to_idx`` (8 bytes per millisecond) is loaded whole. Times given to and
    returned by the reader are in the sequence clock (``t_offset`` already added).

    Args:
        path: the ``events.h5``.
        height, width: the sensor size (default DSEC's); events outside are dropped and counted.
    """

    def __init__(self, path: str | os.PathLike, height: int = DSEC_HEIGHT, width: int = DSEC_WIDTH):
        self.path = Path(path)
        self.height = int(height)
        self.width = int(width)
        self._file: h5py.File | None = None
        self._pid: int | None = None
        self._ms_to_idx: np.ndarray | None = None
        self._t_offset = 0
        self._num_events = 0
        self._on_outside = "drop"

    # -- file handling -------------------------------------------------------------------------
    def _open(self) -> h5py.File:
        if self._file is not None and self._pid == os.getpid():
            return self._file
        check_regular_file(self.path)
        try:
            f = h5py.File(self.path, "r")
        except OSError as exc:
            raise EventFileError(f"{self.path}: not a readable HDF5 file ({exc})") from exc
        try:
            missing = [key for key in REQUIRED_KEYS if key not in f]
            if missing:
                raise EventFileError(
                    f"{self.path}: missing dataset {missing[0]!r} (expected {REQUIRED_KEYS})"
                )
            self._check_layout(f)
            lengths = {k: f[f"events/{k}"].shape[0] for k in "xytp"}
            if len(set(lengths.values())) != 1:
                raise EventFileError(f"{self.path}: event datasets have unequal lengths {lengths}")
            ms_to_idx = self._read(f, "ms_to_idx", slice(None))
            self._check_index(f, ms_to_idx, lengths["t"])
            t_offset = self._time_offset(f)
        except (KeyError, OSError) as exc:  # h5py raises KeyError for a damaged object header
            f.close()
            if isinstance(exc, EventFileError):
                raise
            raise EventFileError(f"{self.path}: damaged HDF5 file ({exc})") from exc
        self._ms_to_idx = ms_to_idx.astype(np.int64)
        self._t_offset = t_offset
        self._num_events = lengths["t"]
        self._file, self._pid = f, os.getpid()
        return f

    def _check_layout(self, f: h5py.File) -> None:
        """Refuse a required key that is a group, or an event dataset that is not 1-D integers."""
        for key in REQUIRED_KEYS:
            if not isinstance(f[key], h5py.Dataset):
                raise EventFileError(f"{self.path}: '{key}' is a group, not a dataset")
        for key in ("events/x", "events/y", "events/t", "events/p"):
            dataset = f[key]
            if dataset.ndim != 1 or dataset.dtype.kind not in "iub":
                raise EventFileError(
                    f"{self.path}: '{key}' holds {dataset.dtype} of shape {dataset.shape}, expected integers (N,)"
                )

    def _time_offset(self, f: h5py.File) -> int:
        """``/t_offset`` as an int: one whole number of microseconds (a float one must be whole)."""
        value = np.asarray(f["t_offset"][()])
        if value.size != 1 or value.dtype.kind not in "iuf":
            raise EventFileError(
                f"{self.path}: 't_offset' must be one number of microseconds, got {value.dtype} {value.shape}"
            )
        number = value.reshape(()).item()
        if isinstance(number, float) and not (math.isfinite(number) and number.is_integer()):
            raise EventFileError(f"{self.path}: 't_offset' is {number}, not a whole number of microseconds")
        if not -(2**62) <= number <= 2**62:
            raise EventFileError(f"{self.path}: 't_offset' is {number} us, beyond any clock")
        return int(number)

    def _check_index(self, f: h5py.File, ms_to_idx: np.ndarray, num_events: int) -> None:
        """Refuse an ``ms_to_idx`` that is not monotone, out of bounds, or inconsistent with ``t``."""
        if ms_to_idx.ndim != 1 or ms_to_idx.dtype.kind not in "iu":
            raise EventFileError(
                f"{self.path}: ms_to_idx must be a 1-D integer array, got {ms_to_idx.dtype} {ms_to_idx.shape}"
            )
        if len(ms_to_idx) == 0:
            return
        index = ms_to_idx.astype(np.float64)  # no wrap-around of huge uint64 values
        outside = np.flatnonzero((index < 0) | (index > num_events))
        if len(outside):
            ms = int(outside[0])
            raise EventFileError(
                f"{self.path}: ms_to_idx[{ms}] = {int(ms_to_idx[ms])} lies outside the {num_events} events"
            )
        backwards = np.flatnonzero(np.diff(index) < 0)
        if len(backwards):
            ms = int(backwards[0]) + 1
            raise EventFileError(
                f"{self.path}: ms_to_idx decreases at ms {ms} ({int(ms_to_idx[ms - 1])} then {int(ms_to_idx[ms])}); "
                "the index is corrupt (rebuild it with evstereo.events.compute_ms_to_idx)"
            )
        samples = np.unique(np.linspace(0, len(ms_to_idx) - 1, INDEX_SAMPLES).astype(np.int64))
        for ms in samples.tolist():
            start, bound = int(ms_to_idx[ms]), 1000 * ms
            pair = self._read(f, "events/t", slice(max(start - 1, 0), start + 1)).astype(np.int64)
            before = int(pair[0]) if start > 0 else None
            after = int(pair[-1]) if start < num_events else None
            if (after is not None and after < bound) or (before is not None and before >= bound):
                raise EventFileError(
                    f"{self.path}: ms_to_idx[{ms}] = {start} does not point at the first event of millisecond "
                    f"{ms} (t[{start - 1}] = {before}, t[{start}] = {after}, relative us); the index or the "
                    "timestamps are corrupt (evstereo.events.check_ms_to_idx finds the first bad bucket)"
                )

    def _read(self, f: h5py.File, key: str, index) -> np.ndarray:
        try:
            return f[key][index]
        except OSError as exc:
            # With hdf5plugin loaded, a failing filter means damaged data, not a missing plugin.
            if hdf5plugin is None and ("filter" in str(exc).lower() or "plugin" in str(exc).lower()):
                raise EventFileError(f"{self.path}: cannot decompress {key!r}: {_HDF5PLUGIN_HINT}") from exc
            raise EventFileError(f"{self.path}: cannot read {key!r} ({exc})") from exc

    def close(self) -> None:
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None

    def __enter__(self) -> DsecEventReader:
        self._open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_file"] = None
        state["_pid"] = None
        return state

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    # -- metadata ------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """The file, as error messages name it (the :class:`~evstereo.events.EventSource` protocol)."""
        return str(self.path)

    @property
    def t_offset(self) -> int:
        self._open()
        return self._t_offset

    def __len__(self) -> int:
        self._open()
        return self._num_events

    @property
    def ms_to_idx(self) -> np.ndarray:
        self._open()
        return self._ms_to_idx

    def time_range(self) -> tuple[int, int]:
        """(first, last) event timestamps in the sequence clock; (t_offset, t_offset) when empty."""
        f = self._open()
        if self._num_events == 0:
            return self._t_offset, self._t_offset
        first = int(self._read(f, "events/t", slice(0, 1))[0])
        last = int(self._read(f, "events/t", slice(self._num_events - 1, self._num_events))[0])
        return first + self._t_offset, last + self._t_offset

    def check_every_event(self, chunk_size: int = 1 << 22) -> float:
        """Read every timestamp and polarity (and signed coordinate), ``chunk_size`` at a time, and
        return the fraction of ON events (0.0 for an empty file).

        A reader assumes sorted timestamps and checks only the events it reads, so this is the check
        of a whole file.

        Raises:
            EventFileError: at the first timestamp that goes back in time, the first polarity that
                is not 0 or 1, or the first negative coordinate.
        """
        f = self._open()
        previous = None
        on = 0
        for start in range(0, self._num_events, chunk_size):
            t = self._read(f, "events/t", slice(start, start + chunk_size)).astype(np.int64)
            joined = t if previous is None else np.concatenate([[previous], t])
            back = np.flatnonzero(np.diff(joined) < 0)
            if len(back):
                i = start + int(back[0]) + (0 if previous is None else -1) + 1
                raise EventFileError(
                    f"{self.path}: timestamps are not sorted: t[{i}] = {int(joined[back[0] + 1])} < "
                    f"t[{i - 1}] = {int(joined[back[0]])} (relative us); the file's time span cannot be trusted"
                )
            previous = int(t[-1])
            on += self._count_on(f, start, start + chunk_size)
            self._check_not_negative(f, start, start + chunk_size)
        return on / self._num_events if self._num_events else 0.0

    def _check_not_negative(self, f: h5py.File, start: int, stop: int) -> None:
        """Refuse a negative coordinate among ``start:stop`` (read only from signed datasets)."""
        for key in ("events/x", "events/y"):
            if f[key].dtype.kind != "i":
                continue
            values = self._read(f, key, slice(start, stop))
            if len(values) and int(values.min()) < 0:
                i = int(np.argmax(values < 0))
                raise EventFileError(
                    f"{self.path}: field {key!r} holds {int(values[i])} at event {start + i}; a pixel "
                    "coordinate is never negative"
                )

    def _count_on(self, f: h5py.File, start: int, stop: int) -> int:
        """ON events among ``start:stop``; polarity 0/1, or -1/+1 as the event readers accept."""
        p = self._read(f, "events/p", slice(start, stop)).astype(np.int64)
        signed = len(p) and p.min() < 0
        bad = np.flatnonzero((p != -1) & (p != 1) if signed else (p < 0) | (p > 1))
        if len(bad):
            i = int(bad[0])
            raise EventFileError(
                f"{self.path}: field 'events/p' holds {p[i]} at event {start + i}; a polarity is 0 (OFF) "
                "and 1 (ON), or -1 and +1"
            )
        return int(np.count_nonzero(p > 0))

    # -- slicing -------------------------------------------------------------------------------
    def index_at(self, t_us: int) -> int:
        """Index of the first event with timestamp >= ``t_us`` (sequence clock), exact to the µs.

        Uses ``ms_to_idx`` to find the millisecond bucket and a search inside that bucket only. The
        bucket is read with one event on either side, and the invariant checked on both of its ends
        (``t[lo - 1] < 1000 ms <= t[lo]``, the same at ``hi``): a bucket that breaks it is refused
        with an :class:`EventFileError`, never used.
        """
        f = self._open()
        n = self._num_events
        t_rel = int(t_us) - self._t_offset
        if t_rel <= 0 or n == 0:
            return 0
        ms_to_idx = self._ms_to_idx
        num_ms = len(ms_to_idx)
        if num_ms == 0:
            lo, hi, ms = 0, n, None
        else:
            ms = min(t_rel // 1000, num_ms - 1)
            lo = int(ms_to_idx[ms])
            hi = int(ms_to_idx[ms + 1]) if ms + 1 < num_ms else n
        start, stop = max(lo - 1, 0), min(hi + 1, n)
        if lo > hi or start >= stop:
            return lo
        times = self._read(f, "events/t", slice(start, stop)).astype(np.int64)
        if ms is not None:
            self._check_bucket_end(times, start, lo, 1000 * ms, ms)
            if ms + 1 < num_ms:
                self._check_bucket_end(times, start, hi, 1000 * (ms + 1), ms + 1)
        bucket = times[lo - start : hi - start]
        return lo + int(np.searchsorted(bucket, t_rel, side="left"))

    def _check_bucket_end(self, times: np.ndarray, start: int, index: int, bound: int, ms: int) -> None:
        """Raise unless ``times[index - 1] < bound <= times[index]`` (``times`` begins at event ``start``)."""
        before = int(times[index - 1 - start]) if index - 1 >= start else None
        after = int(times[index - start]) if index - start < len(times) else None
        if (before is not None and before >= bound) or (after is not None and after < bound):
            raise EventFileError(
                f"{self.path}: ms_to_idx[{ms}] = {index} does not point at the first event of millisecond "
                f"{ms} (t[{index - 1}] = {before}, t[{index}] = {after}, relative us); the index or the "
                "timestamps are corrupt (evstereo.events.check_ms_to_idx finds the first bad bucket)"
            )

    def read_indices(self, start: int, stop: int) -> Events:
        """Events ``start:stop`` of the file (clipped to the file), timestamps in the sequence clock."""
        f = self._open()
        start = max(0, min(int(start), self._num_events))
        stop = max(start, min(int(stop), self._num_events))
        if start == stop:
            return Events.empty(self.height, self.width)
        window = slice(start, stop)
        x = self._read(f, "events/x", window)
        y = self._read(f, "events/y", window)
        t = self._read(f, "events/t", window).astype(np.int64)
        t += self._t_offset
        p = self._read(f, "events/p", window)
        events = Events.from_arrays(
            x, y, t, p, self.height, self.width, on_outside=self._on_outside, source=str(self.path)
        )
        if events.dropped_outside:
            self._on_outside = "drop_quietly"  # one warning per file, not one per window
        return events

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        """Events with ``t0_us <= t < t1_us`` (sequence clock); empty when outside the recording."""
        if t1_us <= t0_us:
            return Events.empty(self.height, self.width)
        return self.read_indices(self.index_at(t0_us), self.index_at(t1_us))

    def read_newest(self, count: int, before_us: int) -> Events:
        """The newest ``count`` events with ``t < before_us`` (fewer when the file starts later)."""
        stop = self.index_at(before_us)
        return self.read_indices(stop - int(count), stop)


def check_ms_to_idx(path: str | os.PathLike) -> None:
    """Verify the ``ms_to_idx`` invariant of a whole file (reads all timestamps; for checks only).

    Raises:
        EventFileError: naming the file and the first millisecond where the invariant fails.
    """
    with h5py.File(path, "r") as f:
        t = f["events/t"][:].astype(np.int64)
        ms_to_idx = f["ms_to_idx"][:].astype(np.int64)
    if len(t) > 1 and np.any(t[1:] < t[:-1]):
        i = int(np.argmax(t[1:] < t[:-1])) + 1
        raise EventFileError(f"{path}: timestamps not sorted at index {i}")
    expected = compute_ms_to_idx(t).astype(np.int64)
    if len(ms_to_idx) < len(expected) or not np.array_equal(ms_to_idx[: len(expected)], expected):
        size = min(len(ms_to_idx), len(expected))
        mismatch = np.flatnonzero(ms_to_idx[:size] != expected[:size])
        where = int(mismatch[0]) if len(mismatch) else size
        raise EventFileError(
            f"{path}: ms_to_idx breaks the invariant at ms {where} "
            f"(has {len(ms_to_idx)} entries, {len(expected)} expected)"
        )
    extra = ms_to_idx[len(expected) :]
    if len(extra) and np.any(extra != len(t)):
        raise EventFileError(f"{path}: ms_to_idx has trailing entries that do not point past the end")
