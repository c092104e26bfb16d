"""The training loader: real worker processes, a DistributedSampler's share, default collation, pickling."""

from __future__ import annotations

import pickle

import pytest
import torch
from torch.utils.data import DistributedSampler, Subset

from evstereo.data import DsecStereo, make_loader
from test_data_helpers import HEIGHT, TRAIN, build_tree

REPRESENTATION = {"num_channels": 4, "num_events": 6_000}
CROP = (24, 48)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return build_tree(tmp_path_factory.mktemp("dsec"))


def frames_of(batches) -> list[tuple[str, int]]:
    return [
        (name, int(index)) for batch in batches for name, index in zip(batch["sequence"], batch["file_index"])
    ]


def test_two_workers_collate_whole_batches_of_every_frame(tree):
    data = DsecStereo(tree, "train", augment=True, representation=REPRESENTATION, crop=CROP)
    order = torch.randperm(len(data), generator=torch.Generator().manual_seed(3)).tolist()
    batches = list(make_loader(data, 4, order, num_workers=2))
    batch = batches[0]
    assert batch["left_mes"].shape == (4, 4, *CROP) and batch["right_motion"].shape == (4, 1, *CROP)
    assert batch["valid"].dtype == torch.bool and batch["padding"].shape == (4, 4)
    assert batch["timestamp_us"].dtype == torch.int64 and isinstance(batch["sequence"], list)
    frames = frames_of(batches)
    whole = len(data) // 4 * 4
    assert len(frames) == whole == len(set(frames)) and len(data) - whole < 4
    assert [(data[i]["sequence"], int(data[i]["file_index"])) for i in order[:whole]] == frames


def test_distributed_sampler_shares_the_frames_between_processes(tree):
    data = DsecStereo(tree, "train", representation=REPRESENTATION)
    shares = [
        frames_of(
            make_loader(data, 2, list(DistributedSampler(data, 2, rank, drop_last=True)), num_workers=w)
        )
        for rank, w in ((0, 2), (1, 0))
    ]
    assert len(shares[0]) == len(shares[1]) == len(data) // 2  # 14 frames each: 7 whole batches
    assert not set(shares[0]) & set(shares[1]) and len(set(shares[0]) | set(shares[1])) == len(data)


def test_workers_draw_different_augmentations(tree):
    data = DsecStereo(
        tree, "train", augment=True, representation=REPRESENTATION, crop=CROP, sequences=(TRAIN[0],)
    )
    same_frame = Subset(data, [0] * 8)
    torch.manual_seed(0)
    batches = list(make_loader(same_frame, 1, num_workers=2))
    crops = {batch["left_motion"].numpy().tobytes() for batch in batches}
    assert len(crops) > 2
    torch.manual_seed(0)
    again = list(make_loader(same_frame, 1, num_workers=2))
    assert all(torch.equal(a["left_mes"], b["left_mes"]) for a, b in zip(batches, again))


def test_seeded_augmentation_depends_on_seed_epoch_and_index_only(tree):
    data = DsecStereo(tree, "train", augment=True, representation=REPRESENTATION, crop=CROP)
    data.augmentation_seed = 5
    data.set_epoch(2)
    order = [3, 17, 0, 9]
    by_index = {i: data[i]["left_mes"] for i in order}
    workers = list(make_loader(data, 2, order, num_workers=2))
    assert torch.equal(torch.cat([b["left_mes"] for b in workers]), torch.stack([by_index[i] for i in order]))
    torch.manual_seed(123)  # the global generator plays no part
    assert torch.equal(data[17]["left_mes"], by_index[17])
    data.set_epoch(3)
    assert not all(torch.equal(data[i]["left_mes"], by_index[i]) for i in order)


def test_a_pickled_data_set_gives_the_same_samples(tree):
    data = DsecStereo(tree, "test", representation=REPRESENTATION)
    data[0]  # opens the event files in this process
    copy = pickle.loads(pickle.dumps(data))
    a, b = data[2], copy[2]
    assert torch.equal(a["left_mes"], b["left_mes"]) and a["left_mes"].shape[-2] == HEIGHT
