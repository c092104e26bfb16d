"""Event files of any supported kind, chosen by suffix: DSEC ``.h5``, Prophesee ``.raw``, ``.npz``."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from evstereo.events.container import Events
from evstereo.events.dsec_h5 import (
    DSEC_HEIGHT,
    DSEC_WIDTH,
    DsecEventReader,
    EventFileError,
    check_regular_file,
)
from evstereo.events.npz import read_npz
from evstereo.events.prophesee import read_evt2

SUFFIXES = {
    ".h5": "DSEC events.h5",
    ".hdf5": "DSEC events.h5",
    ".raw": "Prophesee EVT 2.0",
    ".npz": "NumPy npz",
}


@dataclass(frozen=True)
class EventFileSummary:
    """What an event file holds."""

    path: str
    kind: str
    num_events: int
    t_first_us: int
    t_last_us: int
    height: int
    width: int
    on_fraction: float | None

    @property
    def duration_us(self) -> int:
        return self.t_last_us - self.t_first_us

    @property
    def rate_mev_s(self) -> float:
        """Event rate in millions of events per second (0 for an empty or instantaneous file)."""
        return self.num_events / self.duration_us if self.duration_us > 0 else 0.0

    def lines(self) -> list[str]:
        on = "n/a" if self.on_fraction is None else f"{100 * self.on_fraction:.1f} %"
        return [
            f"file        {self.path}",
            f"format      {self.kind}",
            f"events      {self.num_events:,}",
            f"time        [{self.t_first_us}, {self.t_last_us}] us",
            f"duration    {self.duration_us / 1000:.1f} ms",
            f"resolution  {self.height}x{self.width} (H x W)",
            f"event rate  {self.rate_mev_s:.3f} Mev/s",
            f"ON events   {on}",
        ]


def _kind(path: Path) -> str:
    kind = SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise EventFileError(
            f"{path}: unknown event file type {path.suffix!r}; expected one of {sorted(SUFFIXES)}"
        )
    check_regular_file(path)
    return kind


def read_events(
    path: str | os.PathLike,
    height: int | None = None,
    width: int | None = None,
    t0_us: int | None = None,
    t1_us: int | None = None,
) -> Events:
    """Read the events of ``path`` (optionally only ``t0_us <= t < t1_us``), any supported format.

    The sensor size (H x W) defaults to DSEC's for DSEC files, to the header for ``.raw`` and to the
    file's entries for ``.npz``.
    """
    path = Path(path)
    kind = _kind(path)
    if path.suffix.lower() == ".raw":
        return read_evt2(path, height, width, t0_us, t1_us)
    if path.suffix.lower() == ".npz":
        events = read_npz(path, height, width)
        if t0_us is not None or t1_us is not None:
            lo = events.t[0] if t0_us is None or not len(events) else t0_us
            hi = (events.t[-1] + 1) if t1_us is None or not len(events) else t1_us
            events = events.time_window(int(lo), int(hi))
        return events
    assert kind.startswith("DSEC")
    with DsecEventReader(path, height or DSEC_HEIGHT, width or DSEC_WIDTH) as reader:
        if t0_us is None and t1_us is None:
            return reader.read_indices(0, len(reader))
        first, last = reader.time_range()
        return reader.read_window(first if t0_us is None else t0_us, last + 1 if t1_us is None else t1_us)


def summarize_event_file(path: str | os.PathLike) -> EventFileSummary:
    """Count, time span, resolution and ON fraction of an event file.

    Raises:
        EventFileError / EventsError: naming the file, for a damaged file or timestamps out of order
            (DSEC files are read whole, in chunks, to check that and their polarities; ``.raw`` files are sorted with a warning).
    """
    path = Path(path)
    kind = _kind(path)
    if kind.startswith("DSEC"):
        with DsecEventReader(path) as reader:
            on_fraction = reader.check_every_event() if len(reader) else None
            first, last = reader.time_range()
            return EventFileSummary(
                str(path), kind, len(reader), first, last, reader.height, reader.width, on_fraction
            )
    events = read_events(path)
    first = int(events.t[0]) if len(events) else 0
    last = int(events.t[-1]) if len(events) else 0
    on = float(events.p.mean()) if len(events) else None
    return EventFileSummary(str(path), kind, len(events), first, last, events.height, events.width, on)
