"""``StereoStream``, where the public API has always had it; it lives in :mod:`evstereo.inference.stream`."""

from evstereo.inference.stream import (
    PACKET_FIELDS,
    BufferBound,
    CameraBuffer,
    StereoStream,
    StreamFrame,
    packet_events,
)

__all__ = ["PACKET_FIELDS", "BufferBound", "CameraBuffer", "StereoStream", "StreamFrame", "packet_events"]
