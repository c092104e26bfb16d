"""The DSEC data pipeline: splits, sequences, stereo samples, augmentation, cache and loaders.

Entry points: :class:`DsecStereo` (samples of one split; keys in :mod:`evstereo.data.dataset`),
:class:`StereoEventSource` (two cameras' events to network input, for any event source),
:class:`DataConfig` / :class:`RepresentationConfig` (its configuration), :func:`make_loader`,
:func:`preprocess` (what ``evstereo preprocess`` runs). See ``docs/data.md``.
"""

from __future__ import annotations

import importlib

# The names below are imported from their modules on first use, so that importing one light
# module of the package (``evstereo.data.layout``, which the synthetic writer uses) does not import
# torch and the whole pipeline with it.
_EXPORTS = {
    "cache": (
        "CACHE_FORMAT_VERSION",
        "PreprocessReport",
        "RepresentationCache",
        "cache_key",
        "preprocess",
    ),
    "catalog": (
        "OpenedSplit",
        "open_split",
        "sequence_names",
        "split_sequence_names",
    ),
    "config": (
        "DataConfig",
        "RepresentationConfig",
        "load_data_config",
    ),
    "dataset": (
        "DsecStereo",
        "expand_mes_batch",
    ),
    "errors": (
        "CacheError",
        "DatasetError",
        "SequenceError",
        "SkippedSequenceWarning",
        "UnknownFamilyWarning",
    ),
    "layout": ("CAMERAS",),
    "loader": ("make_loader",),
    "rectification": ("RectifyLookup",),
    "representation": (
        "FrameRepresentation",
        "camera_representation",
        "decode_mes",
        "encode_mes",
        "expand_mes_codes",
        "network_tensors",
    ),
    "sequence": (
        "DsecSequence",
        "LATE_TOLERANCE_US",
    ),
    "source": (
        "StereoEventSource",
        "choose_rectification",
    ),
    "splits": (
        "CITY_GROUPS",
        "DEFAULT_NIGHT_SEQUENCES",
        "DSEC_TRAIN_SEQUENCES",
        "OFFICIAL_TEST_SEQUENCES",
        "OTHER_GROUP",
        "SPLIT_NAMES",
        "SYNTHETIC_GROUP",
        "ablation_split",
        "city_of",
        "family_of",
        "is_night",
        "keep_families",
        "parse_split",
        "select_sequences",
        "split_directory",
        "split_families",
    ),
    "transforms": (
        "augment",
        "crop",
        "pad_frame",
        "random_crop_origin",
        "vertical_flip",
    ),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
