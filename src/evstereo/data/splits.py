"""Which sequences belong to which split, and the city and night groups used to report results.

Splits (paper section "Dataset Selection"):

* ``train``: every sequence under ``ROOT/train/`` except the official test sequences.
* ``test``: every sequence under ``ROOT/test/`` (on DSEC: the 12 official test sequences,
  :data:`OFFICIAL_TEST_SEQUENCES`).
* ``ablation_train`` / ``ablation_val``: the training sequences divided 2/3 - 1/3 at random with a
  fixed seed (paper Tables 2-4).
* any of these with ``_night`` appended (``ablation_val_night``, ``test_night``): only its
  night sequences (paper Table 3 uses ``ablation_val_night``).
* any of these with a **family filter** after a colon, for the synthetic scene families (a
  sequence's family is the second word of its name, ``synth_<family>_<split>_<NN>``; see
  :func:`family_of`): ``test:indoor`` keeps the ``indoor`` sequences, ``train:flying+driving``
  those two families, ``train:-indoor`` every family but ``indoor`` (the training set of a model
  that is then tested on the held-out family, ``test:indoor``). Sequences without a family (DSEC's)
  are kept by a ``-`` filter and dropped by a ``+`` one.

The ablation split is **by sequence**, not by frame: DSEC frames come at 10 Hz from a moving car,
so neighbouring frames are almost the same picture, and a frame-level split would put
near-copies of training frames into validation and make it look better than it is. It is
stratified by city group, night and day, and synthetic family, with at least one validation
sequence per stratum, so that every column of the paper's Tables 2-4 (Interlaken, Thun, Zurich City,
night) has validation frames: DSEC's only Thun training sequence, ``thun_00_a``, is always a
validation sequence. A sequence's side within its stratum is decided by a hash of the seed and its
name: a DSEC sequence is placed as it would be in the full 41-sequence training set whether or not
the others are on disk (26 training and 15 validation sequences with the default seed; the lists
are in docs/data.md), and other sequences (synthetic ones) are divided among themselves the same
way, each synthetic family apart (``ablation_val:-indoor`` is the ablation validation set of the
families but ``indoor``).
"""

from __future__ import annotations

import hashlib
import math

from evstereo.data.errors import DatasetError
from evstereo.data.layout import SYNTHETIC_PREFIX, parse_synthetic_name

OFFICIAL_TEST_SEQUENCES = (
    "interlaken_00_a",
    "interlaken_00_b",
    "interlaken_01_a",
    "thun_01_a",
    "thun_01_b",
    "zurich_city_12_a",
    "zurich_city_13_a",
    "zurich_city_13_b",
    "zurich_city_14_a",
    "zurich_city_14_b",
    "zurich_city_14_c",
    "zurich_city_15_a",
)

DSEC_TRAIN_SEQUENCES = (
    "interlaken_00_c",
    "interlaken_00_d",
    "interlaken_00_e",
    "interlaken_00_f",
    "interlaken_00_g",
    "thun_00_a",
    "zurich_city_00_a",
    "zurich_city_00_b",
    "zurich_city_01_a",
    "zurich_city_01_b",
    "zurich_city_01_c",
    "zurich_city_01_d",
    "zurich_city_01_e",
    "zurich_city_01_f",
    "zurich_city_02_a",
    "zurich_city_02_b",
    "zurich_city_02_c",
    "zurich_city_02_d",
    "zurich_city_02_e",
    "zurich_city_03_a",
    "zurich_city_04_a",
    "zurich_city_04_b",
    "zurich_city_04_c",
    "zurich_city_04_d",
    "zurich_city_04_e",
    "zurich_city_04_f",
    "zurich_city_05_a",
    "zurich_city_05_b",
    "zurich_city_06_a",
    "zurich_city_07_a",
    "zurich_city_08_a",
    "zurich_city_09_a",
    "zurich_city_09_b",
    "zurich_city_09_c",
    "zurich_city_09_d",
    "zurich_city_09_e",
    "zurich_city_10_a",
    "zurich_city_10_b",
    "zurich_city_11_a",
    "zurich_city_11_b",
    "zurich_city_11_c",
)

DEFAULT_NIGHT_SEQUENCES = (
    "zurich_city_03_a",
    "zurich_city_09_a",
    "zurich_city_09_b",
    "zurich_city_09_c",
    "zurich_city_09_d",
    "zurich_city_09_e",
    "zurich_city_10_a",
    "zurich_city_10_b",
    "zurich_city_12_a",
)

BASE_SPLITS = ("train", "test", "ablation_train", "ablation_val")
NIGHT_SUFFIX = "_night"
SPLIT_NAMES = BASE_SPLITS + tuple(name + NIGHT_SUFFIX for name in BASE_SPLITS)

CITY_GROUPS = ("Interlaken", "Thun", "Zurich City")
SYNTHETIC_GROUP = "Synthetic"
OTHER_GROUP = "Other"
_CITY_PREFIXES = {
    "interlaken_": "Interlaken",
    "thun_": "Thun",
    "zurich_city_": "Zurich City",
    SYNTHETIC_PREFIX: SYNTHETIC_GROUP,  # the names evstereo.synthetic gives (evstereo.data.layout)
}


def city_of(sequence: str) -> str:
    """The city group of a sequence, from its name: ``"Interlaken"``, ``"Thun"``, ``"Zurich City"``,
    :data:`SYNTHETIC_GROUP` for the generator's sequences, :data:`OTHER_GROUP` for any other name."""
    for prefix, city in _CITY_PREFIXES.items():
        if sequence.startswith(prefix):
            return city
    return OTHER_GROUP


def is_night(sequence: str, night_sequences: tuple[str, ...] | list[str] = DEFAULT_NIGHT_SEQUENCES) -> bool:
    """Whether ``sequence`` is one of ``night_sequences``."""
    return sequence in night_sequences


FAMILY_SEPARATOR = ":"


def family_of(sequence: str) -> str | None:
    """The synthetic scene family of a sequence named ``synth_<family>_<split>_<NN>``, else None."""
    parts = parse_synthetic_name(sequence)
    return None if parts is None else parts.family


def split_families(split: str) -> tuple[tuple[str, ...] | None, tuple[str, ...]]:
    """The family filter of a split name: ``(kept, excluded)``.

    ``"test:indoor"`` -> ``(("indoor",), ())``; ``"train:-indoor"`` -> ``(None, ("indoor",))``;
    ``"train"`` -> ``(None, ())`` (no filter). Raises DatasetError for a malformed filter.
    """
    if FAMILY_SEPARATOR not in split:
        return None, ()
    _, text = split.split(FAMILY_SEPARATOR, 1)
    exclude = text.startswith("-")
    names = tuple(text[1:].split("+") if exclude else text.split("+"))
    if not all(name.isalpha() and name.islower() for name in names):
        raise DatasetError(
            f"split {split!r}: the family filter after ':' must be FAMILY[+FAMILY...] or -FAMILY[+FAMILY...] "
            f"(lower-case family names, e.g. test:indoor, train:-indoor)"
        )
    return (None, names) if exclude else (names, ())


def parse_split(split: str) -> tuple[str, bool]:
    """``"ablation_val_night"`` -> ``("ablation_val", True)`` (a family filter, ``":indoor"``, is
    checked and set aside); raises DatasetError for an unknown name."""
    split_families(split)
    base = split.split(FAMILY_SEPARATOR, 1)[0]
    if base not in SPLIT_NAMES:
        raise DatasetError(
            f"unknown split {split!r}; known splits: {', '.join(SPLIT_NAMES)}, each optionally with a "
            f"family filter such as ':indoor' or ':-indoor'"
        )
    if base.endswith(NIGHT_SUFFIX):
        return base[: -len(NIGHT_SUFFIX)], True
    return base, False


def keep_families(split: str, names: list[str]) -> list[str]:
    """The ``names`` that pass the family filter of ``split``."""
    kept, excluded = split_families(split)
    if kept is not None:
        return [name for name in names if family_of(name) in kept]
    return [name for name in names if family_of(name) not in excluded]


def split_directory(split: str) -> str:
    """The folder under the root that a split's sequences live in: ``"train"`` or ``"test"``."""
    base, _ = parse_split(split)
    return "test" if base == "test" else "train"


def ablation_split(
    train_sequences: list[str] | tuple[str, ...],
    seed: int = 0,
    val_fraction: float = 1.0 / 3.0,
    night_sequences: tuple[str, ...] | list[str] = DEFAULT_NIGHT_SEQUENCES,
) -> tuple[list[str], list[str]]:
    """Divide training sequences into ablation training and validation sequences (sorted lists).

    The sequences are stratified by city group, night or day, and synthetic family; in each stratum
    of ``n`` sequences the ``max(1, round(n * val_fraction))`` with the smallest
    ``sha256(f"{seed}/{name}")`` go to validation, so that every stratum is reported on (DSEC's one
    Thun training sequence, ``thun_00_a``, is a validation sequence). DSEC sequences are divided
    within the full :data:`DSEC_TRAIN_SEQUENCES` list, others among themselves.
    """
    present = set(train_sequences)
    dsec = [name for name in present if name in DSEC_TRAIN_SEQUENCES]
    others = [name for name in present if name not in DSEC_TRAIN_SEQUENCES]

    def stratum(name: str) -> tuple[str, bool, str]:
        return city_of(name), is_night(name, night_sequences), family_of(name) or ""

    validation = set()
    for population in (list(DSEC_TRAIN_SEQUENCES) if dsec else [], others):
        for key in sorted({stratum(n) for n in population}):
            group = sorted((n for n in population if stratum(n) == key), key=lambda name: _rank(seed, name))
            validation.update(group[: max(1, math.floor(len(group) * val_fraction + 0.5))])
    return sorted(present - validation), sorted(present & validation)


def select_sequences(
    split: str,
    train_sequences: list[str] | tuple[str, ...],
    test_sequences: list[str] | tuple[str, ...],
    seed: int = 0,
    val_fraction: float = 1.0 / 3.0,
    night_sequences: tuple[str, ...] | list[str] = DEFAULT_NIGHT_SEQUENCES,
) -> list[str]:
    """The sorted sequence names of ``split``, given the names found under ``train/`` and ``test/``."""
    base, night_only = parse_split(split)
    training = sorted(name for name in train_sequences if name not in OFFICIAL_TEST_SEQUENCES)
    if base == "train":
        names = training
    elif base == "test":
        names = sorted(test_sequences)
    else:
        ablation_train, ablation_val = ablation_split(training, seed, val_fraction, night_sequences)
        names = ablation_train if base == "ablation_train" else ablation_val
    if night_only:
        names = [name for name in names if is_night(name, night_sequences)]
    return keep_families(split, names)


def _rank(seed: int, name: str) -> str:
    return hashlib.sha256(f"{seed}/{name}".encode()).hexdigest()
