"""DsecStereo samples on the hand-made tree: keys, shapes, values, alignment, augmentation, padding."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import default_collate

from evstereo.data import DsecStereo, expand_mes_batch, random_crop_origin
from evstereo.events import (
    DsecEventReader,
    load_rectify_map,
    mixed_density_stack,
    motion_confidence,
    rectify_events,
)
from evstereo.padding import Padding, unpad
from test_data_helpers import (
    FRAME_US,
    HEIGHT,
    SHIFTED_MAP_SEQUENCE,
    T0_US,
    TEST,
    TRAIN,
    WIDTH,
    build_tree,
    ground_truth,
)

REPRESENTATION = {"num_channels": 5, "num_events": 8_000, "tau_us": 20_000.0}
CROP = (24, 40)
PAD = 24  # what an experiment pads to: the model's size multiple (engine.config.resolve)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return build_tree(tmp_path_factory.mktemp("dsec"))


def dataset(tree, split="train", augment=False, **options):
    options.setdefault("representation", REPRESENTATION)
    options.setdefault("crop", CROP)
    options.setdefault("pad_multiple", PAD)
    return DsecStereo(tree, split, augment, **options)


def test_training_sample_keys_shapes_and_dtypes(tree):
    sample = dataset(tree)[0]
    padded = (HEIGHT, 72)  # 64 columns padded to a multiple of 24
    assert sample["left_mes"].shape == sample["right_mes"].shape == (5, *padded)
    for key in ("left_mes", "right_mes", "left_motion", "right_motion", "disparity"):
        assert sample[key].dtype == torch.float32, key
    for key in ("left_motion", "right_motion", "disparity", "valid"):
        assert sample[key].shape == (1, *padded), key
    assert sample["valid"].dtype == torch.bool
    assert sample["padding"].dtype == torch.int64 and sample["padding"].tolist() == [HEIGHT, WIDTH, 0, 8]
    assert isinstance(sample["sequence"], str) and isinstance(sample["timestamp_us"], int)
    assert isinstance(sample["file_index"], int)
    assert set(torch.unique(sample["left_mes"]).tolist()) == {-1.0, 0.0, 1.0}
    assert 0 <= float(sample["left_motion"].min()) and float(sample["left_motion"].max()) == 1.0


def test_first_frame_without_events_is_skipped_and_counted(tree):
    data = dataset(tree)
    assert len(data) == len(TRAIN) * 7
    first = data[0]
    assert (first["sequence"], first["timestamp_us"], first["file_index"]) == (TRAIN[0], T0_US + FRAME_US, 2)
    assert all(s.frames_without_events == 1 for s in data.sequences)
    assert "frames with no events before them: 4 (skipped)" in data.summary()


def test_ground_truth_and_valid_mask(tree):
    data = dataset(tree)
    for index in (0, len(data) - 1):
        sample = data[index]
        shift = 1 if sample["sequence"] == SHIFTED_MAP_SEQUENCE else 0
        expected = ground_truth(x_shift=shift)
        assert np.array_equal(sample["disparity"][0, :, :WIDTH].numpy(), expected)
        assert torch.equal(sample["valid"], sample["disparity"] > 0)
        assert not sample["valid"][..., WIDTH:].any()


@pytest.mark.parametrize(
    "sequence, index, clipped",
    [
        (TRAIN[0], 0, "left"),  # the right camera starts 30 ms later
        (TRAIN[0], 2, "right"),  # the right camera has fewer events: its window reaches further back
        (SHIFTED_MAP_SEQUENCE, 2, "right"),
    ],
)
def test_representations_equal_the_event_core_on_the_clipped_rectified_windows(
    tree, sequence, index, clipped
):
    """The specification written out with the event core's own functions."""
    data = dataset(tree, sequences=(sequence,))
    sample = data[index]
    timestamp = sample["timestamp_us"]
    folder = tree / "train" / sequence / "events"
    left, right = (
        DsecEventReader(folder / camera / "events.h5", HEIGHT, WIDTH).read_newest(8_000, timestamp)
        for camera in ("left", "right")
    )
    start, stop = max(left.t[0], right.t[0]), min(left.t[-1], right.t[-1]) + 1
    assert start > (left if clipped == "left" else right).t[0]
    for camera, events in (("left", left), ("right", right)):
        window = rectify_events(
            events.time_window(start, stop), load_rectify_map(folder / camera / "rectify_map.h5")
        )
        mes = mixed_density_stack(window, HEIGHT, WIDTH, 5, None)
        motion = motion_confidence(window, HEIGHT, WIDTH, 20_000.0)
        assert np.array_equal(sample[f"{camera}_mes"][:, :, :WIDTH].numpy(), mes), camera
        assert np.array_equal(sample[f"{camera}_motion"][:, :, :WIDTH].numpy(), motion), camera


def test_time_windows_hold_only_the_last_window_us(tree):
    representation = {**REPRESENTATION, "window": "time", "window_us": 10_000}
    data = dataset(tree, representation=representation, sequences=(TRAIN[0],))
    left, _ = data.sequences[0].source.windows(
        int(data.sequences[0].timestamps[3]), data.config.representation
    )
    timestamp = int(data.sequences[0].timestamps[3])
    assert len(left) > 0 and left.t.min() >= timestamp - 10_000 and left.t.max() < timestamp


def shifted_mismatch(sample, shift_by_disparity: bool) -> float:
    """Mean |left MES - right MES at x - d| over valid pixels (d = 0 when not shifting)."""
    left, right = sample["left_mes"].numpy(), sample["right_mes"].numpy()
    ys, xs = np.nonzero(sample["valid"][0].numpy())
    d = sample["disparity"][0].numpy()[ys, xs].astype(int) if shift_by_disparity else 0
    return float(np.abs(left[:, ys, xs] - right[:, ys, xs - d]).mean())


@pytest.mark.parametrize("augment", [False, True])
def test_ground_truth_disparity_aligns_the_left_and_right_stacks(tree, augment):
    data = dataset(tree, augment=augment, vflip_probability=1.0)
    torch.manual_seed(0)
    for index in range(0, len(data), 5):
        sample = data[index]
        aligned, unaligned = shifted_mismatch(sample, True), shifted_mismatch(sample, False)
        assert aligned < 0.5 * unaligned, (index, aligned, unaligned)


def test_crop_and_flip_take_the_same_window_of_both_views_and_the_ground_truth(tree):
    whole = dataset(tree, pad_multiple=1)
    augmented = dataset(tree, augment=True, pad_multiple=1, vflip_probability=1.0)
    for seed, index in ((0, 0), (1, 9), (2, 20)):
        torch.manual_seed(seed)
        top, left = random_crop_origin(HEIGHT, WIDTH, *CROP)
        torch.manual_seed(seed)
        sample = augmented[index]
        reference = whole[index]
        for key in ("left_mes", "right_mes", "left_motion", "right_motion", "disparity", "valid"):
            window = reference[key][:, top : top + CROP[0], left : left + CROP[1]]
            assert torch.equal(sample[key], window.flip(-2)), (key, seed)
        assert sample["padding"].tolist() == [*CROP, 0, 0]


def test_no_flip_without_augmentation_and_flip_probability_zero(tree):
    plain = dataset(tree, crop=None)
    never = dataset(tree, augment=True, crop=None, vflip_probability=0.0)
    for index in (0, 7):
        a, b = plain[index], never[index]
        assert all(torch.equal(a[k], b[k]) for k in ("left_mes", "right_motion", "disparity"))


def test_padding_crops_back_to_the_frame(tree):
    sample = dataset(tree)[4]
    padding = Padding.from_tensor(sample["padding"])
    assert unpad(sample["left_mes"], padding).shape == (5, HEIGHT, WIDTH)
    assert not sample["left_mes"][..., WIDTH:].any() and not sample["right_motion"][..., WIDTH:].any()
    unpadded = dataset(tree, pad_multiple=1)[4]
    assert torch.equal(unpad(sample["right_mes"], padding), unpadded["right_mes"])


@pytest.mark.parametrize("csv_beside_sequence", [True, False])
def test_test_split_reads_the_csv_and_has_no_ground_truth(tmp_path, csv_beside_sequence):
    root = build_tree(tmp_path, csv_beside_sequence=csv_beside_sequence)
    data = dataset(root, "test")
    assert not data.has_ground_truth and len(data) == 3
    sample = data[1]
    assert "disparity" not in sample and "valid" not in sample
    assert (sample["sequence"], sample["file_index"]) == (TEST[0], 6)
    assert sample["timestamp_us"] == T0_US + 3 * FRAME_US
    assert sample["left_mes"].shape == (5, HEIGHT, 72)


def test_sequence_calibration_is_read_from_the_sequence_folder(tree, shared_data):
    data = dataset(tree, sequences=(TRAIN[0],))
    sequence = data.sequences[0]
    sequence.calibration_path.parent.mkdir(parents=True, exist_ok=True)
    sequence.calibration_path.write_bytes((shared_data / "dsec_calibration" / "cam_to_cam.yaml").read_bytes())
    assert sequence.load_calibration().focal_baseline == pytest.approx(349.54, abs=0.01)


def test_compact_samples_expand_to_the_same_batch(tree):
    plain = dataset(tree, augment=True)
    compact = DsecStereo(
        tree, "train", True, True, representation=REPRESENTATION, crop=CROP, pad_multiple=PAD
    )
    plain.augmentation_seed = compact.augmentation_seed = 0
    indices = [0, 5, 13]
    sample = compact[5]
    assert sample["left_mes_code"].dtype == torch.int8 and sample["left_mes_code"].shape == (1, 24, 48)
    assert "left_mes" not in sample
    batch = expand_mes_batch(default_collate([compact[i] for i in indices]), 5)
    reference = default_collate([plain[i] for i in indices])
    assert batch.keys() == reference.keys()
    for key in ("left_mes", "right_mes", "left_motion", "disparity", "valid", "padding"):
        assert torch.equal(batch[key], reference[key]), key
