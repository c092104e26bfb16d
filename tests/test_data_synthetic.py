"""The data pipeline on a tree written by the synthetic generator (``tiny`` preset)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from evstereo.data import SYNTHETIC_GROUP, DataConfig, DsecStereo, city_of, make_loader, preprocess

synthetic = pytest.importorskip("evstereo.synthetic", reason="evstereo.synthetic (issue 3) is not installed")

CROP = (24, 48)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return synthetic.generate(
        "tiny", tmp_path_factory.mktemp("synthetic") / "tiny", seed=0, workers=1, progress=False
    )


def polarity_agreement(sample, shift_by_disparity: bool) -> float:
    """Mean of left polarity x right polarity at ``x - d`` over valid pixels where the left view fired
    (newest-event polarity, MES channel 0): 1 for a perfect match, about 0 for unrelated views."""
    left, right = sample["left_mes"][0].numpy(), sample["right_mes"][0].numpy()
    ys, xs = np.nonzero(sample["valid"][0].numpy() & (left != 0))
    d = np.rint(sample["disparity"][0].numpy()[ys, xs]).astype(int) if shift_by_disparity else 0
    inside = xs - d >= 0
    return float((left[ys[inside], xs[inside]] * right[ys[inside], (xs - d)[inside]]).mean())


def test_splits_and_groups_of_the_synthetic_tree(tree):
    names = {split: [s.name for s in DsecStereo(tree, split).sequences] for split in ("train", "test")}
    assert names == {
        "train": ["synth_indoor_train_00", "synth_planes_train_00", "synth_planes_train_01"],
        "test": ["synth_indoor_test_00", "synth_planes_test_00"],
    }
    ablation = [
        s.name for split in ("ablation_train", "ablation_val") for s in DsecStereo(tree, split).sequences
    ]
    assert sorted(ablation) == names["train"]
    assert {city_of(n) for n in ablation + names["test"]} == {SYNTHETIC_GROUP}


@pytest.mark.parametrize("split", ["train", "test"])
def test_samples_of_the_synthetic_tree(tree, split):
    data = DsecStereo(tree, split, pad_multiple=24)  # as an experiment pads (the model's multiple)
    assert data.has_ground_truth  # the synthetic test sequences have ground truth too
    sample = data[0]
    assert sample["left_mes"].shape == (10, 48, 72) and sample["left_mes"].dtype == torch.float32
    assert sample["disparity"].shape == sample["valid"].shape == (1, 48, 72)
    assert sample["valid"].any() and sample["sequence"].startswith("synth_")


def test_ground_truth_disparity_aligns_the_synthetic_stacks(tree):
    for split in ("train", "test"):
        data = DsecStereo(tree, split)
        for index in range(len(data)):
            sample = data[index]
            aligned, unaligned = polarity_agreement(sample, True), polarity_agreement(sample, False)
            assert aligned > unaligned + 0.03, (split, index, aligned, unaligned)


def test_cached_equals_on_the_fly_on_the_synthetic_tree(tree, tmp_path):
    config = DataConfig(root=str(tree), cache_dir=str(tmp_path / "cache"), crop=CROP)
    report = preprocess(config, workers=2, progress=False)
    assert report.written == report.frames > 0
    for split in config.role_splits:
        cached = DsecStereo.from_config(config, split, augment=True)
        fresh = DsecStereo.from_config(DataConfig(root=str(tree), crop=CROP), split, augment=True)
        assert cached.cached_frames == len(cached)
        for index in range(len(cached)):
            torch.manual_seed(index)
            a = cached[index]
            torch.manual_seed(index)
            b = fresh[index]
            assert all(torch.equal(a[k], b[k]) for k in a if isinstance(a[k], torch.Tensor)), (split, index)


def test_loader_with_two_workers_on_the_synthetic_tree(tree):
    data = DsecStereo(tree, "train", augment=True, crop=CROP)
    order = torch.randperm(len(data), generator=torch.Generator().manual_seed(0)).tolist()
    batches = list(make_loader(data, batch_size=2, indices=order, num_workers=2))
    assert sum(len(b["sequence"]) for b in batches) == len(data) // 2 * 2  # the last odd one is dropped
    assert batches[0]["left_mes"].shape == (2, 10, *CROP)
