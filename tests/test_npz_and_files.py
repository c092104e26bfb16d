import numpy as np
import pytest

from conftest import random_events
from evstereo.events import Events, EventsError, read_events, read_npz, summarize_event_file, write_npz
from evstereo.events.dsec_h5 import DsecEventReader, EventFileError, write_dsec_events


def test_npz_round_trip(tmp_path):
    events = random_events(1000, 30, 40, seed=4)
    path = write_npz(tmp_path / "e.npz", events)
    assert read_npz(path).equals(events)
    assert read_events(path, t0_us=1000, t1_us=2000).equals(events.time_window(1000, 2000))


def test_npz_with_signed_polarity_and_explicit_size(tmp_path):
    np.savez(tmp_path / "user.npz", x=[1, 2], y=[0, 1], t=[5, 6], p=[-1, 1])
    events = read_npz(tmp_path / "user.npz", height=2, width=3)
    assert events.p.tolist() == [0, 1] and (events.height, events.width) == (2, 3)


def test_npz_missing_array_or_size(tmp_path):
    np.savez(tmp_path / "bad.npz", x=[1], y=[0], t=[5])
    with pytest.raises(EventsError, match=r"bad\.npz: missing array 'p'"):
        read_npz(tmp_path / "bad.npz")
    np.savez(tmp_path / "nosize.npz", x=[1], y=[0], t=[5], p=[1])
    with pytest.raises(EventsError, match="pass the sensor size"):
        read_npz(tmp_path / "nosize.npz")


def test_summary_of_each_format(tmp_path):
    events = Events.from_arrays([0, 1, 2], [0, 1, 2], [1000, 2000, 3000], [1, 0, 1], 480, 640)
    npz = write_npz(tmp_path / "e.npz", events)
    h5 = write_dsec_events(tmp_path / "events.h5", events)
    for path in (npz, h5):
        summary = summarize_event_file(path)
        assert summary.num_events == 3 and summary.duration_us == 2000
        assert (summary.width, summary.height) == (640, 480)
        assert abs(summary.rate_mev_s - 3 / 2000) < 1e-12
        assert summary.on_fraction == pytest.approx(2 / 3)


def test_a_dsec_summary_counts_on_events_across_chunks(tmp_path):
    events = random_events(1000, 30, 40, seed=5)
    with DsecEventReader(write_dsec_events(tmp_path / "events.h5", events), 30, 40) as reader:
        assert reader.check_every_event(chunk_size=7) == pytest.approx(events.p.mean())


def test_unknown_suffix_and_missing_file(tmp_path):
    (tmp_path / "e.txt").write_text("1 2 3 4")
    with pytest.raises(EventFileError, match="unknown event file type '.txt'"):
        read_events(tmp_path / "e.txt")
    with pytest.raises(EventFileError, match="not found"):
        read_events(tmp_path / "absent.raw")


def test_written_files_follow_the_umask(tmp_path):
    import os

    path = write_npz(tmp_path / "e.npz", random_events(10, 4, 4))
    mask = os.umask(0)
    os.umask(mask)
    assert (path.stat().st_mode & 0o777) == (0o666 & ~mask)
