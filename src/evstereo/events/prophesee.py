"""Prophesee EVT 2.0 ``.raw`` reader, vectorised with NumPy.

File = ASCII header lines starting with ``%`` (for example ``% evt 2.0``, ``% geometry 640x480``)
followed by little-endian 32-bit words. The top four bits of a word give its type:

    0x0 CD_OFF, 0x1 CD_ON : [27:22] timestamp LSBs (6 bits), [21:11] x, [10:0] y
    0x8 EV_TIME_HIGH     : [27:0] timestamp MSBs; a CD timestamp is (MSBs << 6) | LSBs (µs)
    0xA EXT_TRIGGER, 0xE OTHERS, 0xF CONTINUED : skipped

CD events that come before the first EV_TIME_HIGH have no complete timestamp and are skipped.

A camera writes its events in time order, so time that runs backwards means a damaged word (one
EV_TIME_HIGH with a wrong value moves every event after it until the next one): such a file is
refused with a :class:`RawFormatError` that gives the byte offset of the first event earlier than
its predecessor, instead of a silently wrong duration. ``allow_unsorted=True`` sorts it instead,
with a warning.
"""

from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evstereo.errors import EvstereoError
from evstereo.events.container import Events, check_own_sensor_size
from evstereo.events.dsec_h5 import check_regular_file
from evstereo.limits import LimitError, check_image_size

EVT2_CD_ON = 0x1
EVT2_TIME_HIGH = 0x8
EVT2_SKIPPED = (0xA, 0xE, 0xF)
GEN3_VGA = (480, 640)
#: The longest header line read (a camera writes lines of a few dozen bytes).
MAX_HEADER_LINE = 65536
_CHUNK_WORDS = 1 << 24


class RawFormatError(EvstereoError, ValueError):
    """A ``.raw`` file that is not EVT 2.0 or is truncated; the message gives the byte offset."""


@dataclass(frozen=True)
class RawHeader:
    """What the ``%`` header of a Prophesee ``.raw`` file says."""

    fields: dict
    size_bytes: int
    height: int | None
    width: int | None
    #: False when the last header line has no newline yet (a camera still writing the header).
    complete: bool = True


def read_raw_header(path: str | os.PathLike) -> RawHeader:
    """Parse the ``%`` header lines (the data starts right after them).

    A sensor size the header gives (``% geometry WxH``, or ``height=H`` and ``width=W`` in
    ``% format``) must be two whole numbers from 1 to :data:`~evstereo.limits.MAX_IMAGE_SIDE`.

    Raises:
        RawFormatError: naming the file and the field: a size that is not such numbers, or a
            header line longer than :data:`MAX_HEADER_LINE` bytes.
    """
    fields: dict[str, str] = {}
    offset = 0
    complete = True
    with open(path, "rb") as f:
        while True:
            line = f.readline(MAX_HEADER_LINE + 1)
            if not line.startswith(b"%"):
                break
            if len(line) > MAX_HEADER_LINE:
                raise RawFormatError(
                    f"{path}: header line at byte offset {offset} is longer than {MAX_HEADER_LINE} bytes"
                )
            offset += len(line)
            if not line.endswith(b"\n"):
                complete = False
                break
            text = line[1:].decode("ascii", errors="replace").strip()
            if text == "end":
                break
            key, _, value = text.partition(" ")
            if key:
                fields[key] = value.strip()
    height, width = _header_size(Path(path), fields) if complete else (None, None)
    return RawHeader(fields, offset, height, width, complete)


def _header_size(path: Path, fields: dict[str, str]) -> tuple[int | None, int | None]:
    """The sensor (height, width) the header fields give, (None, None) when they give none."""
    height = width = None
    if "geometry" in fields:
        match = re.fullmatch(r"(\d+)x(\d+)", fields["geometry"])
        if not match:
            raise RawFormatError(
                f"{path}: header field 'geometry' is {fields['geometry']!r}, expected WIDTHxHEIGHT in pixels"
            )
        height, width = _bounded_size(path, "geometry", match.group(2), match.group(1))
    if "format" in fields:
        sizes = dict(re.findall(r"\b(height|width)=([^;,\s]*)", fields["format"]))
        if sizes:
            if set(sizes) != {"height", "width"} or not all(v.isdigit() for v in sizes.values()):
                raise RawFormatError(
                    f"{path}: header field 'format' gives {sizes}; expected height=H and width=W in pixels"
                )
            height, width = _bounded_size(path, "format", sizes["height"], sizes["width"])
    return height, width


def _bounded_size(path: Path, field: str, height: str, width: str) -> tuple[int, int]:
    try:
        return check_image_size(int(height), int(width), f"{path}: header field {field!r}")
    except LimitError as exc:
        raise RawFormatError(str(exc)) from None


def _check_format(path: Path, header: RawHeader) -> None:
    version = header.fields.get("evt")
    fmt = header.fields.get("format", "")
    if version is not None and version.strip() != "2.0":
        raise RawFormatError(
            f"{path}: EVT {version} data at byte offset {header.size_bytes}; only EVT 2.0 is read"
        )
    if fmt and not fmt.upper().startswith("EVT2"):
        raise RawFormatError(
            f"{path}: format {fmt!r} at byte offset {header.size_bytes}; only EVT 2.0 is read"
        )


def read_evt2(
    path: str | os.PathLike,
    height: int | None = None,
    width: int | None = None,
    t0_us: int | None = None,
    t1_us: int | None = None,
    allow_unsorted: bool = False,
) -> Events:
    """Decode a Prophesee EVT 2.0 file.

    Args:
        path: the ``.raw`` file.
        height, width: sensor size; default: the header's geometry, else Gen3 VGA (480 x 640).
        t0_us, t1_us: keep only events with ``t0_us <= t < t1_us`` (sensor clock, µs).
        allow_unsorted: sort a file whose time runs backwards (with a warning) instead of refusing it.

    Returns:
        Events in the sensor clock; events outside the sensor are dropped and counted.

    Raises:
        RawFormatError: another EVT version, a word of unknown type, a truncated file, or time
            running backwards (without ``allow_unsorted``); the message gives the byte offset.
    """
    path = check_regular_file(path)
    if path.stat().st_size == 0:
        raise RawFormatError(f"{path}: empty file (0 bytes): no EVT 2.0 header, no events")
    header = read_raw_header(path)
    _check_format(path, header)
    if height and width and header.height and header.width:
        check_own_sensor_size(path, (header.height, header.width), (height, width), "its header's geometry")
    height = height or header.height or GEN3_VGA[0]
    width = width or header.width or GEN3_VGA[1]
    data_bytes = path.stat().st_size - header.size_bytes
    if data_bytes % 4:
        cut = header.size_bytes + (data_bytes // 4) * 4
        raise RawFormatError(
            f"{path}: truncated: {data_bytes % 4} stray bytes of a 32-bit word at byte offset {cut}"
        )
    words = np.memmap(path, dtype="<u4", mode="r", offset=header.size_bytes, shape=(data_bytes // 4,))
    parts = []
    time_high = -1
    last_t = None
    for start in range(0, len(words), _CHUNK_WORDS):
        chunk = np.asarray(words[start : start + _CHUNK_WORDS])
        chunk_offset = header.size_bytes + 4 * start
        decoded, time_high = _decode_chunk(chunk, time_high, path, chunk_offset)
        if not allow_unsorted:
            last_t = _check_time_order(decoded[2], last_t, chunk, path, chunk_offset)
        parts.append(decoded)
        if t1_us is not None and len(decoded[2]) and decoded[2][-1] >= t1_us:
            break
    if parts:
        x, y, t, p = (np.concatenate([part[i] for part in parts]) for i in range(4))
    else:
        x = y = np.empty(0, np.uint16)
        t = np.empty(0, np.int64)
        p = np.empty(0, np.uint8)
    if allow_unsorted and len(t) > 1 and np.any(t[1:] < t[:-1]):
        order = np.argsort(t, kind="stable")
        warnings.warn(f"{path}: timestamps were out of order; events sorted by time", stacklevel=2)
        x, y, t, p = x[order], y[order], t[order], p[order]
    if t0_us is not None or t1_us is not None:
        lo = 0 if t0_us is None else int(np.searchsorted(t, t0_us, side="left"))
        hi = len(t) if t1_us is None else int(np.searchsorted(t, t1_us, side="left"))
        x, y, t, p = x[lo:hi], y[lo:hi], t[lo:hi], p[lo:hi]
    return Events.from_arrays(x, y, t, p, height, width, on_outside="drop", source=str(path))


def _check_time_order(t: np.ndarray, previous: int | None, words: np.ndarray, path: Path, byte_offset: int):
    """Raise :class:`RawFormatError` at the first event of ``t`` earlier than the one before it
    (``previous``: the last time of the words before these); returns the last time seen."""
    if not len(t):
        return previous
    joined = t if previous is None else np.concatenate([[previous], t])
    back = np.flatnonzero(joined[1:] < joined[:-1])
    if len(back):
        i = int(back[0])  # joined[i + 1] < joined[i]
        event = i + 1 if previous is None else i  # its index in t
        timed_cd_words = np.flatnonzero((words >> 28) <= EVT2_CD_ON)[-len(t) :]
        word = int(timed_cd_words[event])
        raise RawFormatError(
            f"{path}: time runs backwards at byte offset {byte_offset + 4 * word}: an event at "
            f"{int(joined[i + 1])} us after one at {int(joined[i])} us (a damaged EV_TIME_HIGH word, "
            "or events not written in time order); the file's times cannot be trusted"
        )
    return int(t[-1])


class Evt2Follower:
    """A Prophesee EVT 2.0 ``.raw`` file that a camera is still writing, read as it grows.

    Each :meth:`read_new` decodes the 32-bit words written since the previous call (a word not yet
    written whole waits for the next call), so the pieces it returns, joined, are the events
    :func:`read_evt2` reads from the finished file when the camera wrote them in time order.

    Args:
        path: the ``.raw`` file; its header must be written.
        height, width: sensor size; default: the header's geometry, else Gen3 VGA (480 x 640).

    Raises:
        RawFormatError: an empty file (no header yet) or another EVT version.
    """

    def __init__(self, path: str | os.PathLike, height: int | None = None, width: int | None = None):
        self.path = check_regular_file(path)
        if self.path.stat().st_size == 0:
            raise RawFormatError(f"{self.path}: empty file (0 bytes): no EVT 2.0 header yet")
        header = read_raw_header(self.path)
        if not header.complete:
            raise RawFormatError(
                f"{self.path}: its header is not written whole yet ({header.size_bytes} bytes so far, the last "
                "line unfinished): start following once the camera has written it"
            )
        _check_format(self.path, header)
        if height and width and header.height and header.width:
            check_own_sensor_size(
                self.path, (header.height, header.width), (height, width), "its header's geometry"
            )
        self.height = height or header.height or GEN3_VGA[0]
        self.width = width or header.width or GEN3_VGA[1]
        self._offset = header.size_bytes
        self._time_high = -1
        self._last_t: int | None = None
        self._identity = _file_identity(self.path)
        self._on_outside = "drop"

    def read_new(self) -> Events:
        """The events of the words written since the previous call (none: empty ``Events``).

        Raises:
            RawFormatError: a word of unknown type, or time running backwards (the byte offset
                given); the next call reads the same words again. A file that was replaced by
                another, or shrank below what was read: its events would mix two time bases.
        """
        with open(self.path, "rb") as f:
            identity = _file_identity(f.fileno())
            if identity != self._identity:
                raise RawFormatError(
                    f"{self.path}: replaced by another file while it was followed (a new recording?): "
                    "follow the new file from its start"
                )
            size = os.fstat(f.fileno()).st_size
            if size < self._offset:
                raise RawFormatError(
                    f"{self.path}: shrank to {size} bytes while it was followed ({self._offset} bytes "
                    "were read): a file being followed may only grow"
                )
            f.seek(self._offset)
            data = f.read()
        words = np.frombuffer(data[: len(data) // 4 * 4], dtype="<u4")
        (x, y, t, p), time_high = _decode_chunk(words, self._time_high, self.path, self._offset)
        last_t = _check_time_order(t, self._last_t, words, self.path, self._offset)
        events = Events.from_arrays(
            x, y, t, p, self.height, self.width, on_outside=self._on_outside, source=str(self.path)
        )
        if events.dropped_outside:
            self._on_outside = "drop_quietly"  # one warning per file, not one per packet
        self._offset += 4 * len(words)
        self._time_high = time_high
        self._last_t = last_t
        return events


def _file_identity(file: str | os.PathLike | int) -> tuple[int, int]:
    """(device, inode) of a path or an open file descriptor: the same while a file only grows."""
    status = os.fstat(file) if isinstance(file, int) else os.stat(file)
    return status.st_dev, status.st_ino


def _decode_chunk(words: np.ndarray, time_high: int, path: Path, byte_offset: int):
    """Decode one chunk of words; ``time_high`` carries the last EV_TIME_HIGH (-1: none yet)."""
    kinds = words >> 28
    known = (kinds <= EVT2_CD_ON) | (kinds == EVT2_TIME_HIGH) | np.isin(kinds, EVT2_SKIPPED)
    if not known.all():
        bad = int(np.argmin(known))
        raise RawFormatError(
            f"{path}: word of unknown type 0x{int(kinds[bad]):X} at byte offset {byte_offset + 4 * bad}; "
            "not an EVT 2.0 stream"
        )
    is_time_high = kinds == EVT2_TIME_HIGH
    positions = np.where(is_time_high, np.arange(len(words)), -1)
    np.maximum.accumulate(positions, out=positions)
    high_values = (words & 0x0FFFFFFF).astype(np.int64) << 6
    current_high = np.where(positions >= 0, high_values[np.maximum(positions, 0)], time_high)
    is_cd = (kinds <= EVT2_CD_ON) & (current_high >= 0)
    cd = words[is_cd]
    t = current_high[is_cd] | ((cd >> 22) & 0x3F).astype(np.int64)
    x = ((cd >> 11) & 0x7FF).astype(np.uint16)
    y = (cd & 0x7FF).astype(np.uint16)
    p = kinds[is_cd].astype(np.uint8)
    if is_time_high.any():
        time_high = int(high_values[np.flatnonzero(is_time_high)[-1]])
    return (x, y, t, p), time_high
