"""The DSEC data pipeline: splits, sequences, stereo samples, augmentation, cache and loaders.

Entry points: :class:`DsecStereo` (samples of one split; keys in :mod:`evstereo.data.dataset`),
:class:`StereoEventSource` (two cameras' events to network input, for any event source),
:class:`DataConfig` / :class:`RepresentationConfig` (its configuration), :func:`make_loader`,
:func:`preprocess` (what ``evstereo preprocess`` runs). See ``docs/data.md``.
"""

from evstereo.data.cache import (
    CACHE_FORMAT_VERSION,
    PreprocessReport,
    RepresentationCache,
    cache_key,
    preprocess,
)
from evstereo.data.catalog import OpenedSplit, open_split, sequence_names, split_sequence_names
from evstereo.data.config import DataConfig, RepresentationConfig, load_data_config
from evstereo.data.dataset import DsecStereo, expand_mes_batch
from evstereo.data.errors import CacheError, DatasetError, SequenceError, SkippedSequenceWarning
from evstereo.data.loader import make_loader
from evstereo.data.rectification import RectifyLookup
from evstereo.data.representation import (
    CAMERAS,
    FrameRepresentation,
    camera_representation,
    decode_mes,
    encode_mes,
    expand_mes_codes,
    network_tensors,
)
from evstereo.data.sequence import LATE_TOLERANCE_US, DsecSequence
from evstereo.data.source import StereoEventSource, choose_rectification
from evstereo.data.splits import (
    CITY_GROUPS,
    DEFAULT_NIGHT_SEQUENCES,
    DSEC_TRAIN_SEQUENCES,
    OFFICIAL_TEST_SEQUENCES,
    OTHER_GROUP,
    SPLIT_NAMES,
    SYNTHETIC_GROUP,
    ablation_split,
    city_of,
    family_of,
    is_night,
    keep_families,
    parse_split,
    select_sequences,
    split_directory,
    split_families,
)
from evstereo.data.transforms import augment, crop, pad_frame, random_crop_origin, vertical_flip

__all__ = [
    "CACHE_FORMAT_VERSION",
    "CAMERAS",
    "CITY_GROUPS",
    "DEFAULT_NIGHT_SEQUENCES",
    "DSEC_TRAIN_SEQUENCES",
    "LATE_TOLERANCE_US",
    "OFFICIAL_TEST_SEQUENCES",
    "OTHER_GROUP",
    "SPLIT_NAMES",
    "SYNTHETIC_GROUP",
    "CacheError",
    "DataConfig",
    "DatasetError",
    "DsecSequence",
    "DsecStereo",
    "FrameRepresentation",
    "OpenedSplit",
    "PreprocessReport",
    "RectifyLookup",
    "RepresentationCache",
    "RepresentationConfig",
    "SequenceError",
    "SkippedSequenceWarning",
    "StereoEventSource",
    "ablation_split",
    "augment",
    "cache_key",
    "camera_representation",
    "choose_rectification",
    "city_of",
    "family_of",
    "crop",
    "decode_mes",
    "encode_mes",
    "expand_mes_batch",
    "expand_mes_codes",
    "is_night",
    "load_data_config",
    "make_loader",
    "network_tensors",
    "open_split",
    "pad_frame",
    "keep_families",
    "parse_split",
    "preprocess",
    "random_crop_origin",
    "select_sequences",
    "sequence_names",
    "split_directory",
    "split_families",
    "split_sequence_names",
    "vertical_flip",
]
