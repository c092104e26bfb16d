"""Event packets as a camera driver hands them over, checked and turned into :class:`Events`."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from evstereo.events import Events, EventsError

PACKET_FIELDS = ("x", "y", "t", "p")


def packet_events(packet, height: int, width: int, source: str) -> Events:
    """One packet of a camera's events, validated, as :class:`Events` of a ``height`` x ``width`` sensor.

    Args:
        packet: :class:`Events`, a numpy structured array with fields ``x, y, t, p`` (a Prophesee
            ``EventCD`` buffer, say) or a mapping of those names to equal-length arrays; ``x, y, t``
            integers (``t`` in µs, non-decreasing), ``p`` in {0, 1} (or {-1, +1}, -1 read as 0).
        height, width: the sensor size.
        source: what errors call the packet (the camera and the packet's number).

    Raises:
        EventsError: naming ``source`` and, for a bad value, the first offending index in the packet:
            a packet of another kind or without one of the fields, fields that are not integers,
            unsorted times, pixels outside the sensor, polarities not 0/1.
    """
    if isinstance(packet, Events):
        if (packet.height, packet.width) != (height, width):
            raise EventsError(
                f"{source}: events of a {packet.height}x{packet.width} sensor, the stream's is {height}x{width}"
            )
        fields = [packet.x, packet.y, packet.t, packet.p]
    elif isinstance(packet, np.ndarray) and packet.dtype.names is not None:
        fields = _named_fields(packet, packet.dtype.names, source)
    elif isinstance(packet, Mapping):
        fields = _named_fields(packet, packet.keys(), source)
    else:
        raise EventsError(
            f"{source}: a packet must be Events, a structured array or a mapping with fields x, y, t, p; "
            f"got {type(packet).__name__}"
        )
    return Events.from_arrays(*fields, height, width, source=source)


def _named_fields(packet, names, source: str) -> list:
    missing = [name for name in PACKET_FIELDS if name not in names]
    if missing:
        raise EventsError(f"{source}: the packet has no field {', '.join(map(repr, missing))}")
    return [packet[name] for name in PACKET_FIELDS]
