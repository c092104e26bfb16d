"""Streaming: disparity and depth frames from live event packets of two cameras.

:class:`StereoStream` takes each camera's packets as they arrive and returns a
:class:`StreamFrame` as soon as both cameras have delivered the events of its window; the frames
are those ``predict`` computes from the recorded files. See ``docs/engine.md``, "Streaming".
"""

from evstereo.inference.stream.buffer import BufferBound, CameraBuffer
from evstereo.inference.stream.packets import PACKET_FIELDS, packet_events
from evstereo.inference.stream.stream import StereoStream, StreamFrame

__all__ = ["PACKET_FIELDS", "BufferBound", "CameraBuffer", "StereoStream", "StreamFrame", "packet_events"]
