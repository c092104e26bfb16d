"""Event sources: the interface every reader of one camera's events offers, and its in-memory form.

An :class:`EventSource` hands out slices of one camera's time-sorted events, by time or by count,
without saying where they live: :class:`~evstereo.events.DsecEventReader` reads them lazily from a
DSEC ``events.h5``, :class:`InMemoryEventSource` holds them in memory (a ``.raw`` or ``.npz`` file,
or a buffer that a stream appends to). Everything downstream (the stereo source of
:mod:`evstereo.data.source`, the data set, ``predict``) is written against the protocol only.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol, runtime_checkable

from evstereo.events.container import Events, EventsError
from evstereo.events.dsec_h5 import DSEC_HEIGHT, DSEC_WIDTH, DsecEventReader
from evstereo.events.files import read_events


@runtime_checkable
class EventSource(Protocol):
    """One camera's events, sorted by time, sliced on request.

    Attributes:
        name: what error messages call it (a file path, say).
        height, width: the sensor size of the events it returns.
    """

    name: str
    height: int
    width: int

    def __len__(self) -> int:
        """How many events it holds."""
        ...

    def time_range(self) -> tuple[int, int]:
        """(first, last) event timestamps, µs."""
        ...

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        """The events with ``t0_us <= t < t1_us``."""
        ...

    def read_newest(self, count: int, before_us: int) -> Events:
        """The newest ``count`` events with ``t < before_us`` (fewer where the source starts later)."""
        ...


class InMemoryEventSource:
    """An :class:`EventSource` over events already in memory.

    Args:
        events: the events; slices are views of them.
        name: what error messages call it.

    >>> import numpy as np
    >>> events = Events.from_arrays([0, 1, 2], [0, 0, 1], [10, 20, 30], [1, 0, 1], 2, 3)
    >>> source = InMemoryEventSource(events, "three events")
    >>> source.time_range(), len(source.read_window(15, 31)), source.read_newest(1, 30).t.tolist()
    ((10, 30), 2, [20])
    """

    def __init__(self, events: Events, name: str = "the event source"):
        self.events = events
        self.name = name
        self.height, self.width = events.height, events.width

    def __len__(self) -> int:
        return len(self.events)

    def time_range(self) -> tuple[int, int]:
        if not len(self.events):
            raise EventsError(f"{self.name}: holds no events")
        return int(self.events.t[0]), int(self.events.t[-1])

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        return self.events.time_window(t0_us, t1_us)

    def read_newest(self, count: int, before_us: int) -> Events:
        return self.events.newest(count, before_us)


def open_event_source(
    path: str | os.PathLike, height: int | None = None, width: int | None = None
) -> EventSource:
    """An event file as an :class:`EventSource`: a lazy reader for DSEC ``.h5`` (sensor size
    :data:`~evstereo.events.DSEC_HEIGHT` x :data:`~evstereo.events.DSEC_WIDTH` unless given), the
    whole file in memory for ``.raw`` and ``.npz`` (sensor size from the file unless given)."""
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        return DsecEventReader(path, height or DSEC_HEIGHT, width or DSEC_WIDTH)
    return InMemoryEventSource(read_events(path, height, width), str(path))


def common_time_range(left: EventSource, right: EventSource) -> tuple[int, int]:
    """(first, last) µs that both sources recorded.

    Raises:
        EventsError: naming the source that holds no events, or, when the two do not overlap, the
            left one (the message is about the right one's range).
    """
    for source in (left, right):
        if len(source) == 0:
            raise EventsError(f"{source.name}: holds no events")
    (l0, l1), (r0, r1) = left.time_range(), right.time_range()
    first, last = max(l0, r0), min(l1, r1)
    if first > last:
        raise EventsError(
            f"the right events [{r0}, {r1}] us do not overlap the left events [{l0}, {l1}] us of {left.name}"
        )
    return first, last
