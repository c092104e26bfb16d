"""``evstereo predict --follow``: two ``.raw`` files read while they grow give predict's frames."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from conftest import random_events
from evstereo.cli import main
from evstereo.events import Evt2Follower, concatenate, read_events
from evstereo.events.prophesee import RawFormatError
from test_prophesee import encode_evt2

SEQUENCE = "synth_planes_test_00"
HEADER = b"% evt 2.0\n% geometry 64x48\n% end\n"
CAMERAS = ("left", "right")


def byte_pieces(data: bytes, count: int, rng: np.random.Generator) -> list[bytes]:
    """``data`` cut at random bytes (mostly inside a 32-bit word) into ``count`` pieces."""
    cuts = np.sort(rng.integers(0, len(data) + 1, count - 1)).tolist()
    bounds = [0, *cuts, len(data)]
    return [data[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def write_as_cameras(paths, pieces, right_lag: int, pause_s: float, start_when, seen: list) -> None:
    """Once the path ``start_when`` exists, append the pieces to the files as two cameras would,
    the right ``right_lag`` pieces behind; then append to ``seen`` which files were there."""
    while not start_when.exists():
        time.sleep(0.01)
    for step in range(len(pieces[0]) + right_lag):
        for camera, lag in ((0, 0), (1, right_lag)):
            if 0 <= step - lag < len(pieces[camera]):
                with open(paths[camera], "ab") as f:
                    f.write(pieces[camera][step - lag])
        time.sleep(pause_s)
    seen.extend(sorted(p.name for p in start_when.rglob("*")))


def test_a_follower_reads_a_growing_file_in_whole_words(tmp_path):
    events = random_events(2_000, 48, 64, seed=3, duration_us=30_000).shifted(10**9)
    path = tmp_path / "growing.raw"
    path.write_bytes(HEADER)
    follower = Evt2Follower(path)
    parts = []
    for piece in byte_pieces(encode_evt2(events, b""), 25, np.random.default_rng(4)):
        with open(path, "ab") as f:
            f.write(piece)
        parts.append(follower.read_new())
    assert (follower.height, follower.width) == (48, 64)
    assert concatenate(parts).equals(events)


def test_a_follower_refuses_a_file_that_shrinks_or_is_replaced(tmp_path):
    """Either would mix the old file's time base into the new one's events."""
    data = encode_evt2(random_events(500, 48, 64, seed=5).shifted(10**9), b"")
    path = tmp_path / "camera.raw"
    path.write_bytes(HEADER + data)
    follower = Evt2Follower(path)
    assert len(follower.read_new()) == 500
    path.write_bytes(HEADER + data[: len(data) // 2])  # truncated in place
    with pytest.raises(RawFormatError, match=r"camera.raw: shrank to \d+ bytes while it was followed"):
        follower.read_new()
    replaced = Evt2Follower(path)
    replaced.read_new()
    fresh = tmp_path / "new.raw"
    fresh.write_bytes(HEADER + data)
    fresh.replace(path)  # a new recording under the same name
    with pytest.raises(RawFormatError, match="replaced by another file while it was followed"):
        replaced.read_new()


@pytest.mark.slow
def test_follow_writes_the_frames_predict_writes_for_the_finished_files(
    untrained_checkpoint, tiny_tree, tmp_path
):
    folder = tiny_tree / "test" / SEQUENCE
    data = [encode_evt2(read_events(folder / "events" / c / "events.h5", 48, 64), b"") for c in CAMERAS]
    maps = [str(folder / "events" / c / "rectify_map.h5") for c in CAMERAS]
    options = [
        "--rate",
        "40",
        "--rectify-maps",
        *maps,
        "--calibration",
        str(folder / "calibration" / "cam_to_cam.yaml"),
    ]
    finished = [tmp_path / "finished" / f"{c}.raw" for c in CAMERAS]
    finished[0].parent.mkdir()
    for path, words in zip(finished, data):
        path.write_bytes(HEADER + words)
    offline = tmp_path / "offline"
    assert (
        main(["predict", str(untrained_checkpoint), *map(str, finished), "--out", str(offline), *options])
        == 0
    )

    growing = [tmp_path / "live" / f"{c}.raw" for c in CAMERAS]
    growing[0].parent.mkdir()
    for path in growing:
        path.write_bytes(HEADER)
    rng = np.random.default_rng(5)
    pieces = [byte_pieces(words, 30, rng) for words in data]
    live = tmp_path / "live_out"
    before_the_end = []
    cameras = threading.Thread(target=write_as_cameras, args=(growing, pieces, 4, 0.05, live, before_the_end))
    cameras.start()
    follow = ["--follow", "--follow-idle", "3"]
    try:
        assert (
            main(
                [
                    "predict",
                    str(untrained_checkpoint),
                    *map(str, growing),
                    "--out",
                    str(live),
                    *options,
                    *follow,
                ]
            )
            == 0
        )
    finally:
        cameras.join()
    assert "timestamps.csv" in before_the_end  # frames came while the files grew
    written = sorted(p.relative_to(offline) for p in offline.rglob("*") if p.is_file())
    assert len(written) > 30 and written == sorted(
        p.relative_to(live) for p in live.rglob("*") if p.is_file()
    )
    for name in written:
        assert (live / name).read_bytes() == (offline / name).read_bytes(), name
