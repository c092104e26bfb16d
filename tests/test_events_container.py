import numpy as np
import pytest

from evstereo.events import Events, EventsError, concatenate


def make(x, y, t, p, height=4, width=5, **kwargs):
    return Events.from_arrays(np.array(x), np.array(y), np.array(t), np.array(p), height, width, **kwargs)


def test_converts_dtypes_and_polarity():
    events = make([0, 4], [3, 0], [1, 2], [-1, 1])
    assert events.x.dtype == np.uint16 and events.t.dtype == np.int64 and events.p.dtype == np.uint8
    assert events.p.tolist() == [0, 1]
    assert len(events) == 2 and events.duration_us == 1


def test_unequal_lengths_name_the_fields():
    with pytest.raises(EventsError, match="unequal lengths"):
        make([0, 1], [0], [0, 1], [0, 1])


def test_unsorted_timestamps_name_the_first_offending_index():
    with pytest.raises(EventsError, match=r"t\[2\]=3 < t\[1\]=5"):
        make([0, 0, 0, 0], [0, 0, 0, 0], [1, 5, 3, 7], [0, 0, 0, 0])


def test_non_integer_coordinates_are_rejected():
    with pytest.raises(EventsError, match="'x' must hold integers"):
        make([0.5], [0], [0], [0])


def test_bad_polarity_is_rejected():
    with pytest.raises(EventsError, match=r"p\[1\]=2"):
        make([0, 0], [0, 0], [0, 1], [1, 2])


def test_outside_coordinates_raise_or_are_dropped_and_counted():
    args = ([0, 5, 1, 2], [0, 0, 4, 1], [0, 1, 2, 3], [1, 1, 0, 0])
    with pytest.raises(
        EventsError, match=r"2 events lie outside the 4x5 sensor; first at index 1 \(x=5, y=0\)"
    ):
        make(*args)
    with pytest.warns(UserWarning, match="dropped 2 events"):
        events = make(*args, on_outside="drop")
    assert events.dropped_outside == 2
    assert events.x.tolist() == [0, 2] and events.t.tolist() == [0, 3]


def test_slicing_by_time_and_count_returns_views():
    events = make([0, 1, 2, 3, 4], [0] * 5, [10, 20, 20, 30, 40], [1] * 5)
    window = events.time_window(20, 40)
    assert window.t.tolist() == [20, 20, 30]
    assert np.shares_memory(window.t, events.t)
    assert events.newest(2, before=30).t.tolist() == [20, 20]
    assert events.newest(10).t.tolist() == [10, 20, 20, 30, 40]
    assert len(events.time_window(100, 200)) == 0


def test_concatenate_checks_order_and_sensor():
    a = make([0], [0], [5], [1])
    b = make([1], [1], [7], [0])
    assert concatenate([a, b]).t.tolist() == [5, 7]
    with pytest.raises(EventsError, match="not sorted"):
        concatenate([b, a])
    with pytest.raises(EventsError, match="different sizes"):
        concatenate([a, make([0], [0], [9], [1], height=8)])


def test_empty_events():
    events = Events.empty(4, 5)
    assert len(events) == 0 and events.duration_us == 0
    assert "n=0" in repr(events)
