"""One camera's side of a stream: the events it delivered that a coming frame may still need.

A buffer holds at most ``max_events`` events (default :data:`DEFAULT_MAX_BUFFERED_EVENTS`, about
2 s of a busy camera at 5 Mev/s, 130 MB). It grows past what frames need only when the other camera
stalls (no frame can be made, so nothing is dropped). A packet that would take it past the bound is
refused with an :class:`~evstereo.events.EventsError` (``on_overflow="raise"``, the default; the
buffer is left as it was), or accepted after the oldest events are dropped, with a warning
(``"drop"``: frames made then lack those events). ``max_events=None`` removes the bound.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from evstereo.errors import InvalidArgumentError
from evstereo.events import Events, EventsError, concatenate
from evstereo.limits import check_image_size

#: The most events one camera's buffer holds by default.
DEFAULT_MAX_BUFFERED_EVENTS = 10_000_000
OVERFLOW_POLICIES = ("raise", "drop")


@dataclass(frozen=True)
class BufferBound:
    """How many events each camera's buffer of a stream may hold, and what a packet past it does.

    Attributes:
        max_events: the most events per camera (None: no bound; see the module doc).
        on_overflow: ``"raise"`` (refuse the packet, the stream unchanged) or ``"drop"`` (drop the
            oldest events, with a warning).
    """

    max_events: int | None = DEFAULT_MAX_BUFFERED_EVENTS
    on_overflow: str = "raise"


DEFAULT_BUFFER_BOUND = BufferBound()


class CameraBuffer:
    """The events of one camera, in the order received; the oldest are dropped on request.

    Args:
        name: what errors call the camera (``"left camera"``).
        height, width: its sensor size (1 to :data:`~evstereo.limits.MAX_IMAGE_SIDE` each).
        max_events: the most events it holds (None: no bound); see the module doc.
        on_overflow: ``"raise"`` or ``"drop"``: what a packet that would pass the bound does.

    Attributes:
        first_us, last_us: the first and the newest event time ever received, µs (None before any
            event): the camera's recorded time, also once its first events are dropped.
        packets: how many packets it accepted (the number of the next one).
    """

    def __init__(
        self,
        name: str,
        height: int,
        width: int,
        max_events: int | None = DEFAULT_MAX_BUFFERED_EVENTS,
        on_overflow: str = "raise",
    ):
        self.name = name
        self.height, self.width = check_image_size(height, width, "sensor_size")
        if max_events is not None and not (isinstance(max_events, int) and max_events >= 1):
            raise InvalidArgumentError(
                f"max_buffered_events must be a positive whole number or None, got {max_events!r}"
            )
        if on_overflow not in OVERFLOW_POLICIES:
            raise InvalidArgumentError(f"on_overflow must be one of {OVERFLOW_POLICIES}, got {on_overflow!r}")
        self.max_events = max_events
        self.on_overflow = on_overflow
        self.dropped_for_bound = 0
        self.first_us: int | None = None
        self.last_us: int | None = None
        self.packets = 0
        self._parts: list[Events] = []

    def __len__(self) -> int:
        """How many events it holds now."""
        return sum(len(part) for part in self._parts)

    def check_continues(self, events: Events, source: str) -> None:
        """Raise EventsError, naming ``source``, when ``events`` start before the newest event held."""
        if len(events) and self.last_us is not None and int(events.t[0]) < self.last_us:
            raise EventsError(
                f"{source}: time went backwards: t[0]={int(events.t[0])} us is before the previous "
                f"packet's last event at {self.last_us} us"
            )

    def check_room(self, events: Events, source: str) -> None:
        """With ``on_overflow="raise"``: raise EventsError, naming ``source``, when ``events`` would
        take the buffer past ``max_events`` (nothing changes)."""
        held = len(self)
        if self.max_events is None or self.on_overflow != "raise" or held + len(events) <= self.max_events:
            return
        raise EventsError(
            f"{source}: refused: the {self.name} would buffer {held + len(events):,} events, over its "
            f"bound of {self.max_events:,} (max_buffered_events): the other camera is behind, and no frame "
            "can be made until it catches up; feed it, or use on_overflow='drop'"
        )

    def append(self, events: Events) -> None:
        """Accept one checked packet (:meth:`check_continues`, :meth:`check_room`)."""
        self.packets += 1
        if not len(events):
            return
        if self.first_us is None:
            self.first_us = int(events.t[0])
        self.last_us = int(events.t[-1])
        self._parts.append(events)
        excess = len(self) - self.max_events if self.max_events is not None else 0
        if excess > 0:  # on_overflow == "drop" (check_room refused the packet otherwise)
            if self.dropped_for_bound == 0:
                warnings.warn(
                    f"{self.name}: more than {self.max_events:,} events buffered (the other camera is "
                    "behind); dropping the oldest, so frames lack them",
                    stacklevel=3,
                )
            self.dropped_for_bound += excess
            self.drop_before(excess)

    def events(self) -> Events:
        """Everything held, as one :class:`Events` (joined once, then kept joined)."""
        if not self._parts:
            return Events.empty(self.height, self.width)
        if len(self._parts) > 1:
            self._parts = [concatenate(self._parts)]
        return self._parts[0]

    def drop_before(self, keep_from: int) -> None:
        """Forget the events before index ``keep_from`` of :meth:`events`; the rest are copied so
        that the memory of the dropped ones is freed."""
        if keep_from <= 0:
            return
        kept = self.events()[keep_from:]
        self._parts = [
            Events.unchecked(*(np.array(getattr(kept, f)) for f in "xytp"), self.height, self.width)
        ]
