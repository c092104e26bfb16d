"""Event core: the :class:`Events` container, event sources, file I/O, rectification and representations."""

from evstereo.events.container import Events, EventsError, concatenate
from evstereo.events.dsec_h5 import (
    DSEC_HEIGHT,
    DSEC_WIDTH,
    DsecEventReader,
    EventFileError,
    check_ms_to_idx,
    compute_ms_to_idx,
    write_dsec_events,
)
from evstereo.events.files import EventFileSummary, read_events, summarize_event_file
from evstereo.events.npz import read_npz, write_npz
from evstereo.events.prophesee import Evt2Follower, RawFormatError, read_evt2, read_raw_header
from evstereo.events.rectify import (
    identity_rectify_map,
    load_rectify_map,
    rectified_points,
    rectify_events,
    rectify_map_from_calibration,
    write_rectify_map,
)
from evstereo.events.representations import (
    event_count_images,
    mes_and_motion,
    mixed_density_stack,
    motion_confidence,
    newest_event_index,
)
from evstereo.events.source import (
    EventSource,
    InMemoryEventSource,
    common_time_range,
    open_event_source,
)

__all__ = [
    "DSEC_HEIGHT",
    "DSEC_WIDTH",
    "DsecEventReader",
    "EventFileError",
    "EventFileSummary",
    "EventSource",
    "Evt2Follower",
    "Events",
    "EventsError",
    "InMemoryEventSource",
    "RawFormatError",
    "check_ms_to_idx",
    "common_time_range",
    "compute_ms_to_idx",
    "concatenate",
    "event_count_images",
    "identity_rectify_map",
    "load_rectify_map",
    "mes_and_motion",
    "mixed_density_stack",
    "motion_confidence",
    "newest_event_index",
    "open_event_source",
    "read_events",
    "read_evt2",
    "read_npz",
    "read_raw_header",
    "rectify_events",
    "rectify_map_from_calibration",
    "rectified_points",
    "summarize_event_file",
    "write_dsec_events",
    "write_npz",
    "write_rectify_map",
]
