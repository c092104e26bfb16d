"""Bad input: each case a clear error naming the sequence and the file, or a skip with a warning."""

from __future__ import annotations

import shutil

import cv2
import h5py
import numpy as np
import pytest

from evstereo.data import DatasetError, DsecStereo, SequenceError, SkippedSequenceWarning
from evstereo.disparity_io import write_disparity_png
from evstereo.events import write_dsec_events
from test_data_helpers import FRAME_US, T0_US, TEST, TRAIN, build_tree, stereo_events, write_sequence

REPRESENTATION = {"num_channels": 3, "num_events": 4_000}
BAD = TRAIN[1]


@pytest.fixture
def root(tmp_path):
    return build_tree(tmp_path / "dsec")


def open_train(root, **options):
    return DsecStereo(root, "train", representation=REPRESENTATION, crop=(24, 40), **options)


def expect_error(root, relative_file, problem, split="train", sequence=BAD):
    """Opening the split fails with a SequenceError naming the sequence, the file and the problem."""
    with pytest.raises(SequenceError, match=problem) as caught:
        DsecStereo(root, split, representation=REPRESENTATION)
    error = caught.value
    assert error.sequence == sequence and f"sequence {sequence!r}" in str(error)
    assert str(root / split / sequence / relative_file) in str(error) or relative_file in str(error)
    return error


def test_missing_root_and_split_folder(tmp_path):
    with pytest.raises(DatasetError, match="data.root is not set"):
        DsecStereo("", "train")
    with pytest.raises(DatasetError, match=r"dsec/train: folder not found"):
        DsecStereo(tmp_path / "dsec", "train")


@pytest.mark.parametrize(
    "relative_file, problem",
    [
        ("events/left/events.h5", "event file not found"),
        ("events/right/rectify_map.h5", "rectify map not found"),
        ("disparity/timestamps.txt", "file not found"),
        ("disparity/event", "ground-truth folder not found"),
    ],
)
def test_missing_files(root, relative_file, problem):
    path = root / "train" / BAD / relative_file
    shutil.rmtree(path) if path.is_dir() else path.unlink()
    expect_error(root, relative_file, problem)


def test_missing_event_folder_of_a_sequence(root):
    shutil.rmtree(root / "train" / BAD / "events")
    expect_error(root, "events/left/rectify_map.h5", "rectify map not found")


def test_missing_test_csv_names_both_places(root):
    (root / "test" / TEST[0] / f"{TEST[0]}.csv").unlink()
    error = expect_error(
        root, f"{TEST[0]}.csv", "test timestamps csv not found", split="test", sequence=TEST[0]
    )
    assert "test_disparity_timestamps" in str(error)


def test_ground_truth_png_that_is_not_16_bit(root):
    path = root / "train" / BAD / "disparity" / "event" / "000004.png"
    cv2.imwrite(str(path), np.full((48, 64), 7, np.uint8))
    expect_error(root, "disparity/event/000004.png", "expected a 16-bit grayscale PNG, got bit depth 8")


def test_ground_truth_png_of_the_wrong_size(root):
    write_disparity_png(root / "train" / BAD / "disparity" / "event" / "000006.png", np.ones((40, 64)))
    expect_error(root, "disparity/event/000006.png", "ground truth is 40x64 but the rectify maps are 48x64")


def test_ground_truth_file_that_is_not_a_png(root):
    (root / "train" / BAD / "disparity" / "event" / "000006.png").write_bytes(b"not an image")
    expect_error(root, "disparity/event/000006.png", "not a PNG file")


def test_timestamps_and_ground_truth_counts_differ(root):
    (root / "train" / BAD / "disparity" / "event" / "000014.png").unlink()
    expect_error(root, "disparity/timestamps.txt", "lists 8 timestamps but .* holds 7 PNGs")


def test_unreadable_and_unsorted_timestamps(root):
    path = root / "train" / BAD / "disparity" / "timestamps.txt"
    lines = path.read_text().splitlines()
    path.write_text("\n".join([*lines[:3], "12ab", *lines[4:]]))
    expect_error(root, "disparity/timestamps.txt", "line 4: expected one integer, got '12ab'")
    path.write_text("\n".join([lines[1], lines[0], *lines[2:]]))
    expect_error(root, "disparity/timestamps.txt", "timestamps must increase")


def test_timestamps_after_the_events_end(root):
    path = root / "train" / BAD / "disparity" / "timestamps.txt"
    lines = path.read_text().splitlines()
    lines[-1] = str(T0_US + 20 * FRAME_US)
    path.write_text("\n".join(lines))
    expect_error(
        root, "disparity/timestamps.txt", r"timestamp 1002000000 us \(frame 7\) lies outside the events"
    )


def test_timestamps_all_before_the_events_start(root):
    path = root / "train" / BAD / "disparity" / "timestamps.txt"
    path.write_text("\n".join(str(T0_US - 10**7 + i * FRAME_US) for i in range(8)))
    expect_error(root, "disparity/timestamps.txt", "all 8 timestamps lie before the events start")


def test_left_and_right_ranges_that_do_not_overlap(root):
    left, right = stereo_events(0, 8)
    late = right.shifted(10 * FRAME_US)
    write_dsec_events(root / "train" / BAD / "events" / "right" / "events.h5", late, t_offset=T0_US)
    error = expect_error(root, "events/right/events.h5", "do not overlap the left events")
    assert "events/left/events.h5" in str(error)


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_corrupt_h5(root, damage):
    path = root / "train" / BAD / "events" / "left" / "events.h5"
    data = path.read_bytes()
    path.write_bytes(b"\x00garbage" * 100 if damage == "garbage" else data[: len(data) // 3])
    expect_error(root, "events/left/events.h5", "not a readable HDF5 file")


def zero_bytes(path, offset, size):
    data = bytearray(path.read_bytes())
    data[offset : offset + size] = bytes(size)
    path.write_bytes(bytes(data))


def test_damaged_object_header_inside_a_valid_h5(root):
    path = root / "train" / BAD / "events" / "left" / "events.h5"
    with h5py.File(path) as f:
        header = h5py.h5o.get_info(f["events/y"].id).addr
    zero_bytes(path, header, 64)
    expect_error(root, "events/left/events.h5", "damaged HDF5 file")


def test_damaged_event_data_inside_a_valid_h5_fails_when_read(root):
    path = root / "train" / BAD / "events" / "left" / "events.h5"
    with h5py.File(path) as f:
        chunk = f["events/x"].id.get_chunk_info(1)
    zero_bytes(path, chunk.byte_offset, chunk.size)
    dataset = open_train(root, sequences=(BAD,))
    with pytest.raises(
        SequenceError, match=rf"sequence '{BAD}': .*events/left/events.h5: cannot read 'events/x'"
    ):
        for index in range(len(dataset)):
            dataset[index]


def test_skip_bad_sequences_warns_once_each_and_sums_up(root):
    (root / "train" / TRAIN[0] / "events" / "left" / "events.h5").unlink()
    (root / "train" / TRAIN[2] / "disparity" / "timestamps.txt").unlink()
    with pytest.warns(SkippedSequenceWarning) as caught:
        dataset = open_train(root, skip_bad_sequences=True)
    messages = [str(w.message) for w in caught]
    assert len(messages) == 3
    assert TRAIN[0] in messages[0] and "events.h5" in messages[0]
    assert TRAIN[2] in messages[1] and "timestamps.txt" in messages[1]
    assert messages[2] == f"split 'train': skipped 2 of 4 sequences: {TRAIN[0]}, {TRAIN[2]}"
    assert [s.name for s in dataset.sequences] == [TRAIN[1], TRAIN[3]]
    assert set(dataset.skipped) == {TRAIN[0], TRAIN[2]}
    assert any(line.startswith(f"skipped bad sequence {TRAIN[0]}") for line in dataset.summary())
    assert dataset[0]["sequence"] == TRAIN[1]


def test_skipping_every_sequence_is_an_error(root):
    for name in TRAIN:
        (root / "train" / name / "disparity" / "timestamps.txt").unlink()
    with (
        pytest.warns(SkippedSequenceWarning),
        pytest.raises(DatasetError, match="every sequence was skipped"),
    ):
        open_train(root, skip_bad_sequences=True)


def test_a_split_mixing_sequences_with_and_without_ground_truth(root):
    second = root / "test" / "zurich_city_13_a"
    write_sequence(second, 7, test_csv=second / "zurich_city_13_a.csv")
    write_disparity_png(second / "disparity" / "event" / "000002.png", np.ones((48, 64)))
    for index in (6, 10):
        write_disparity_png(second / "disparity" / "event" / f"{index:06d}.png", np.ones((48, 64)))
    with pytest.raises(DatasetError, match=r"have ground truth but \['zurich_city_12_a'\] do not"):
        DsecStereo(root, "test", representation=REPRESENTATION)


def test_crop_larger_than_the_frames(root):
    with pytest.raises(DatasetError, match="data.crop 64x64 is larger than the 48x64 frames"):
        DsecStereo(root, "train", augment=True, representation=REPRESENTATION, crop=(64, 64))


def test_unknown_option(root):
    with pytest.raises(DatasetError, match="unknown DsecStereo option 'num_event'"):
        DsecStereo(root, "train", num_event=5)
