"""Split membership, the ablation split, night subsets and city groups."""

from __future__ import annotations

import shutil
import warnings

import pytest

from evstereo.data import (
    CITY_GROUPS,
    DEFAULT_NIGHT_SEQUENCES,
    DSEC_TRAIN_SEQUENCES,
    OFFICIAL_TEST_SEQUENCES,
    OTHER_GROUP,
    SYNTHETIC_GROUP,
    DatasetError,
    DsecStereo,
    UnknownFamilyWarning,
    ablation_split,
    city_of,
    family_of,
    parse_split,
    select_sequences,
    split_families,
)
from test_data_helpers import TEST, TRAIN, build_tree

SPEC_TEST = (
    "interlaken_00_a interlaken_00_b interlaken_01_a thun_01_a thun_01_b zurich_city_12_a zurich_city_13_a "
    "zurich_city_13_b zurich_city_14_a zurich_city_14_b zurich_city_14_c zurich_city_15_a"
).split()
REPRESENTATION = {"num_channels": 3, "num_events": 4_000}


def test_official_lists():
    assert list(OFFICIAL_TEST_SEQUENCES) == SPEC_TEST
    assert len(DSEC_TRAIN_SEQUENCES) == 41 and not set(DSEC_TRAIN_SEQUENCES) & set(SPEC_TEST)
    night = {"zurich_city_03_a", "zurich_city_10_a", "zurich_city_10_b", "zurich_city_12_a"}
    assert set(DEFAULT_NIGHT_SEQUENCES) == night | {f"zurich_city_09_{c}" for c in "abcde"}


def test_train_is_everything_under_train_but_the_test_sequences():
    found = [*DSEC_TRAIN_SEQUENCES, "zurich_city_13_a"]  # a test sequence misplaced under train/
    assert select_sequences("train", found, []) == sorted(DSEC_TRAIN_SEQUENCES)
    assert select_sequences("test", [], list(reversed(SPEC_TEST))) == SPEC_TEST


def test_ablation_split_of_dsec_is_two_thirds_one_third_fixed_and_stratified():
    train, val = ablation_split(DSEC_TRAIN_SEQUENCES)
    assert (len(train), len(val)) == (26, 15)
    assert sorted(train + val) == sorted(DSEC_TRAIN_SEQUENCES) and not set(train) & set(val)
    assert ablation_split(DSEC_TRAIN_SEQUENCES) == (train, val)
    night_train = [n for n in DSEC_TRAIN_SEQUENCES if n in DEFAULT_NIGHT_SEQUENCES]
    assert len([n for n in val if n in night_train]) == 3  # round(8 / 3)
    assert ablation_split(DSEC_TRAIN_SEQUENCES, seed=1) != (train, val)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_every_city_group_and_the_night_have_validation_sequences(seed):
    train, val = ablation_split(DSEC_TRAIN_SEQUENCES, seed=seed)
    assert {city_of(name) for name in val} == set(CITY_GROUPS)
    assert "thun_00_a" in val  # the only Thun training sequence
    assert {city_of(name) for name in train} == {"Interlaken", "Zurich City"}
    assert any(name in DEFAULT_NIGHT_SEQUENCES for name in val)
    assert any(name in DEFAULT_NIGHT_SEQUENCES for name in train)


def test_a_dsec_sequence_keeps_its_side_when_others_are_missing():
    _, val = ablation_split(DSEC_TRAIN_SEQUENCES)
    subset = DSEC_TRAIN_SEQUENCES[::3]
    sub_train, sub_val = ablation_split(subset)
    assert set(sub_val) == set(val) & set(subset) and set(sub_train) == set(subset) - set(val)


def test_other_names_are_divided_among_themselves():
    names = [f"synthetic_{i:02d}" for i in range(9)]
    train, val = ablation_split(names)
    assert (len(train), len(val)) == (6, 3)


def test_night_subsets():
    _, val = ablation_split(DSEC_TRAIN_SEQUENCES)
    night_val = select_sequences("ablation_val_night", DSEC_TRAIN_SEQUENCES, [])
    assert night_val == [n for n in val if n in DEFAULT_NIGHT_SEQUENCES] and night_val
    assert select_sequences("test_night", [], SPEC_TEST) == ["zurich_city_12_a"]
    custom = select_sequences("train_night", DSEC_TRAIN_SEQUENCES, [], night_sequences=("thun_00_a",))
    assert custom == ["thun_00_a"]


def test_city_groups():
    assert city_of("interlaken_00_a") == "Interlaken" and city_of("thun_01_b") == "Thun"
    assert city_of("zurich_city_14_c") == "Zurich City"
    assert city_of("synth_train_00") == SYNTHETIC_GROUP == city_of("synth_test_03")
    assert city_of("my_recording") == OTHER_GROUP


def test_unknown_split_names_the_known_ones():
    assert parse_split("ablation_val_night") == ("ablation_val", True)
    with pytest.raises(ValueError, match="known splits: train, test"):
        parse_split("validation")


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return build_tree(tmp_path_factory.mktemp("dsec"))


def sequences_of(tree, split, **options):
    return [s.name for s in DsecStereo(tree, split, representation=REPRESENTATION, **options).sequences]


def test_split_membership_on_disk(tree):
    assert sequences_of(tree, "train") == sorted(TRAIN)
    assert sequences_of(tree, "test") == list(TEST)
    ablation_train, ablation_val = sequences_of(tree, "ablation_train"), sequences_of(tree, "ablation_val")
    assert sorted(ablation_train + ablation_val) == sorted(TRAIN)
    assert not set(ablation_train) & set(ablation_val)
    assert (ablation_train, ablation_val) == ablation_split(TRAIN)
    assert sequences_of(tree, "train_night") == ["zurich_city_09_a"]
    assert sequences_of(tree, "test_night") == ["zurich_city_12_a"]
    assert sequences_of(tree, "train", sequences=("thun_00_a",)) == ["thun_00_a"]


def test_requested_sequences_must_exist_and_belong_to_the_split(tree):
    with pytest.raises(DatasetError, match="zurich_city_99_a: sequence folder not found"):
        sequences_of(tree, "train", sequences=("zurich_city_99_a",))
    with pytest.raises(DatasetError, match="is not in split 'train_night'"):
        sequences_of(tree, "train_night", sequences=("thun_00_a",))


def test_a_test_sequence_under_train_is_not_trained_on(tmp_path):
    root = build_tree(tmp_path)
    shutil.copytree(root / "train" / TRAIN[0], root / "train" / "zurich_city_14_a")
    assert "zurich_city_14_a" not in sequences_of(root, "train")


FAMILY_NAMES = [
    f"synth_{family}_train_{i:02d}" for family in ("planes", "indoor", "driving") for i in range(3)
]
FAMILY_TESTS = [f"synth_{family}_test_00" for family in ("planes", "indoor", "driving")]


def test_family_of_reads_the_synthetic_names():
    assert family_of("synth_indoor_test_03") == "indoor" and family_of("synth_planes_train_00") == "planes"
    assert family_of("zurich_city_14_c") is None and family_of("synth_train_00") is None


def test_family_filters_keep_or_drop_families():
    assert select_sequences("test:indoor", [], FAMILY_TESTS) == ["synth_indoor_test_00"]
    assert select_sequences("test:-indoor", [], FAMILY_TESTS) == [
        "synth_driving_test_00",
        "synth_planes_test_00",
    ]
    assert select_sequences("train:planes+driving", FAMILY_NAMES, []) == sorted(
        n for n in FAMILY_NAMES if "indoor" not in n
    )
    # DSEC sequences have no family: a '-' filter keeps them, a '+' filter drops them.
    assert select_sequences("test:-indoor", [], SPEC_TEST) == SPEC_TEST
    assert select_sequences("test:indoor", [], SPEC_TEST) == []
    assert parse_split("ablation_val_night:-indoor") == ("ablation_val", True)
    assert split_families("train:-indoor+flying") == (None, ("indoor", "flying"))


@pytest.mark.parametrize("split", ["train:", "train:Indoor", "train:-", "train:in door"])
def test_a_malformed_family_filter_is_named(split):
    with pytest.raises(ValueError, match="family filter"):
        parse_split(split)


def test_the_ablation_split_divides_each_family_apart():
    train, val = ablation_split(FAMILY_NAMES)
    for family in ("planes", "indoor", "driving"):
        assert len([n for n in val if family in n]) == 1 and len([n for n in train if family in n]) == 2
    # Leaving a family out of the training split does not move the others' sequences.
    without = select_sequences("ablation_train:-indoor", FAMILY_NAMES, [])
    assert without == [n for n in train if "indoor" not in n]


def test_a_family_filter_that_keeps_nothing_names_the_families_found(tiny_tree):
    with pytest.raises(
        DatasetError,
        match=r"split 'test:kitchen': no sequence under .* is of family 'kitchen' \(families found: indoor, planes\)",
    ):
        DsecStereo(tiny_tree, "test:kitchen", representation=REPRESENTATION)
    assert [
        s.name for s in DsecStereo(tiny_tree, "test:indoor", representation=REPRESENTATION).sequences
    ] == ["synth_indoor_test_00"]


def test_a_family_filter_naming_a_family_the_data_set_lacks_is_refused_or_warned(tiny_tree):
    """``test:indoor+kitchen`` is refused (kitchen would be missing from what was asked for);
    ``test:-indor`` (a typo) warns that nothing is left out, since ``indoor`` stays in."""
    with pytest.raises(
        DatasetError,
        match=r"split 'test:indoor\+kitchen': .* family 'kitchen' \(families found: indoor, planes\)",
    ):
        DsecStereo(tiny_tree, "test:indoor+kitchen", representation=REPRESENTATION)
    with pytest.warns(
        UnknownFamilyWarning, match=r"split 'test:-indor': .* family 'indor', so nothing is left out"
    ):
        dataset = DsecStereo(tiny_tree, "test:-indor", representation=REPRESENTATION)
    assert "synth_indoor_test_00" in [s.name for s in dataset.sequences]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        DsecStereo(tiny_tree, "test:-indoor", representation=REPRESENTATION)
