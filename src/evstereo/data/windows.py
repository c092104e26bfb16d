"""Choosing the left and right event windows of one frame, for any pair of event sources.

An event source is anything with ``read_newest(count, before_us)`` and ``read_window(t0_us, t1_us)``
returning :class:`~evstereo.events.Events`, and ``time_range()`` giving (first, last) µs: a
:class:`~evstereo.events.DsecEventReader` (lazy, on disk) or an :class:`InMemoryEventSource`.
"""

from __future__ import annotations

from evstereo.data.config import RepresentationConfig
from evstereo.events import Events


class InMemoryEventSource:
    """The event-source interface over events already in memory (a ``.raw`` or ``.npz`` file)."""

    def __init__(self, events: Events, source: str = "the event source"):
        self.events = events
        self.source = source
        self.height, self.width = events.height, events.width

    def __len__(self) -> int:
        return len(self.events)

    def time_range(self) -> tuple[int, int]:
        if not len(self.events):
            raise ValueError(f"{self.source}: holds no events")
        return int(self.events.t[0]), int(self.events.t[-1])

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        return self.events.time_window(t0_us, t1_us)

    def read_newest(self, count: int, before_us: int) -> Events:
        return self.events.newest(count, before_us)


def common_time_range(left, right) -> tuple[int, int]:
    """(first, last) µs that both sources recorded; raises ValueError when one is empty or they do not overlap."""
    for source in (left, right):
        if len(source) == 0:
            raise ValueError(
                f"{getattr(source, 'path', None) or getattr(source, 'source', 'an event source')}: holds no events"
            )
    (l0, l1), (r0, r1) = left.time_range(), right.time_range()
    first, last = max(l0, r0), min(l1, r1)
    if first > last:
        raise ValueError(f"the right events [{r0}, {r1}] us do not overlap the left events [{l0}, {l1}] us")
    return first, last


def stereo_windows(
    left, right, timestamp_us: int, config: RepresentationConfig, common_range: tuple[int, int]
) -> tuple[Events, Events]:
    """The raw (unrectified) left and right windows before ``timestamp_us``.

    ``"count"``: the newest ``num_events`` events of each camera before the timestamp, both then
    clipped to the time span both windows cover. ``"time"``: ``[t - window_us, t)`` clipped to
    ``common_range``, the time both cameras recorded.
    """
    if config.window == "count":
        left_events = left.read_newest(config.num_events, timestamp_us)
        right_events = right.read_newest(config.num_events, timestamp_us)
        if not (len(left_events) and len(right_events)):
            return Events.empty(left_events.height, left_events.width), Events.empty(
                right_events.height, right_events.width
            )
        start = max(int(left_events.t[0]), int(right_events.t[0]))
        stop = min(int(left_events.t[-1]), int(right_events.t[-1])) + 1
        return left_events.time_window(start, stop), right_events.time_window(start, stop)
    start = max(timestamp_us - config.window_us, common_range[0])
    stop = min(timestamp_us, common_range[1] + 1)
    return left.read_window(start, stop), right.read_window(start, stop)
