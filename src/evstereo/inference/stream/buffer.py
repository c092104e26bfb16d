"""One camera's side of a stream: the events it delivered that a coming frame may still need."""

from __future__ import annotations

import numpy as np

from evstereo.events import Events, EventsError, concatenate


class CameraBuffer:
    """The events of one camera, in the order received; the oldest are dropped on request.

    Args:
        name: what errors call the camera (``"left camera"``).
        height, width: its sensor size.

    Attributes:
        first_us, last_us: the first and the newest event time ever received, µs (None before any
            event): the camera's recorded time, also once its first events are dropped.
        packets: how many packets it accepted (the number of the next one).
    """

    def __init__(self, name: str, height: int, width: int):
        self.name = name
        self.height, self.width = height, width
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

    def append(self, events: Events) -> None:
        """Accept one checked packet (:meth:`check_continues`)."""
        self.packets += 1
        if not len(events):
            return
        if self.first_us is None:
            self.first_us = int(events.t[0])
        self.last_us = int(events.t[-1])
        self._parts.append(events)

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
