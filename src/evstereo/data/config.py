"""Configuration of the DSEC data pipeline: the event representation and the data set.

Both are typed dataclasses for :mod:`evstereo.config` (every field has a default). The training
engine's experiment config holds a :class:`DataConfig` under its ``data:`` key; ``evstereo
preprocess`` reads either such a file or one whose top level is a :class:`DataConfig`
(:func:`load_data_config`).

Defaults and where they come from:

* ``num_channels = 10``, ``window = "count"`` and, with neither ``num_events`` nor
  ``events_per_pixel`` set, N_e = :data:`DEFAULT_NUM_EVENTS` = 5,000,000: the DSEC configuration of
  the Concentration Net code (``configs/config.yaml`` of yonseivnl/se-cff: ``stack_size: 10``,
  ``num_of_event: 5000000``), which the paper builds on (16.3 events per pixel at 480x640).
* The count window's size, in one place (:meth:`RepresentationConfig.events_for`): an explicit
  ``num_events`` wins; otherwise ``events_per_pixel`` k gives N_e = round(k * H * W) of the rectified
  image the window is taken for, so that a network sees the same density at any resolution;
  otherwise :data:`DEFAULT_NUM_EVENTS`.
* ``density_jitter = (1, 1)`` and ``event_dropout = 0``: no density augmentation (the paper has none).
* ``tau_us = 50_000`` (50 ms), the decay of the motion confidence map; the paper does not give it.
  With it the map tells apart the current edges (the finest MES channels, a few milliseconds old:
  M > 0.9), the motion of the previous ground-truth period (100 ms at DSEC's 10 Hz: M = 0.14) and
  anything older than about 250 ms (M < 0.01), which the coarse MES channels already carry.
* ``crop = (432, 576)`` and ``vflip_probability = 0.5``: the Concentration Net training config.
* ``pad_multiple = None``: in an experiment, the multiple the model pads its input to
  (``EVMGDispNet.size_multiple``, 24: its pyramid lies at 1/3, 1/6 and 1/12), filled in by
  :func:`evstereo.experiment.config.resolve`, so the model never pads again; 480x640 becomes 480x648,
  the size the Concentration Net test config uses. A data set built alone does not pad.
* Night sequences: the DSEC night recordings named in paper section "Dataset Selection".
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Literal

from evstereo.config import ConfigError, from_dict, load_yaml, quoted
from evstereo.data.splits import DEFAULT_NIGHT_SEQUENCES
from evstereo.limits import MAX_PAD_MULTIPLE, MAX_WORKERS, check_count

MAX_CHANNELS = 127  # the cache stores "how many channels" in one int8 per pixel
#: N_e of a count window whose config sets neither ``num_events`` nor ``events_per_pixel``.
DEFAULT_NUM_EVENTS = 5_000_000
#: Bounds of ``events_per_pixel`` (DSEC's default is 16.3) and of the jitter factors.
MAX_EVENTS_PER_PIXEL = 1000.0
MAX_JITTER_FACTOR = 10.0


@dataclass(frozen=True)
class RepresentationConfig:
    """How the events of one camera become the network input (MES and motion confidence map).

    Attributes:
        num_channels: L, the channels of the mixed-density event stack (1..127).
        window: ``"count"``: the newest N_e events before the timestamp (paper, Concentration
            Net; N_e from :meth:`events_for`); ``"time"``: the events of the last ``window_us``
            microseconds.
        num_events: an absolute N_e for ``window == "count"``; when set it wins over
            ``events_per_pixel``.
        events_per_pixel: k, N_e = round(k * H * W) of the rectified image, when ``num_events``
            is not set (``null``).
        window_us: the window length, used when ``window == "time"``.
        tau_us: decay constant of the motion confidence map, microseconds.

    Channel ``l`` of the MES holds the newest ``n >> l`` events of the window, ``n`` being the
    number of events the window really holds after clipping and rectification (N_e when the
    recording has enough events; fewer at its start or with a time window), as in the
    Concentration Net code.
    """

    num_channels: int = 10
    window: Literal["count", "time"] = "count"
    num_events: int | None = None
    window_us: int = 50_000
    tau_us: float = 50_000.0
    events_per_pixel: float | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.num_channels <= MAX_CHANNELS:
            raise ConfigError(
                f"representation.num_channels must be in 1..{MAX_CHANNELS}, got {self.num_channels}"
            )
        if self.window not in ("count", "time"):
            raise ConfigError(f"representation.window must be 'count' or 'time', got {self.window!r}")
        if self.num_events is not None and self.num_events < 1:
            raise ConfigError(
                f"representation.num_events must be >= 1, got {self.num_events} (or null: N_e from events_per_pixel)"
            )
        if self.events_per_pixel is not None and not 0 < self.events_per_pixel <= MAX_EVENTS_PER_PIXEL:
            raise ConfigError(
                f"representation.events_per_pixel must be in (0, {MAX_EVENTS_PER_PIXEL:g}] or null, "
                f"got {self.events_per_pixel}"
            )
        if self.window_us < 1:
            raise ConfigError(f"representation.window_us must be >= 1, got {self.window_us}")
        if not self.tau_us > 0:
            raise ConfigError(f"representation.tau_us must be > 0, got {self.tau_us}")

    def events_for(self, height: int, width: int) -> int:
        """N_e of a count window over a rectified ``height x width`` image: ``num_events`` when set,
        else ``round(events_per_pixel * height * width)`` (at least 1), else :data:`DEFAULT_NUM_EVENTS`.

        >>> RepresentationConfig(events_per_pixel=1.085).events_for(144, 192)
        29998
        >>> RepresentationConfig(num_events=30_000, events_per_pixel=2.0).events_for(480, 640)
        30000
        """
        if self.num_events is not None:
            return int(self.num_events)
        if self.events_per_pixel is not None:
            return max(1, round(self.events_per_pixel * int(height) * int(width)))
        return DEFAULT_NUM_EVENTS

    def describe_window(self, height: int | None = None, width: int | None = None) -> str:
        """Which window is in force, in words (``"30000-event window (events_per_pixel 1.085 at 144x192)"``)."""
        if self.window == "time":
            return f"{self.window_us} us window"
        if self.num_events is not None:
            return f"{self.num_events}-event window (num_events)"
        if self.events_per_pixel is None:
            return f"{DEFAULT_NUM_EVENTS}-event window (the default)"
        if height is None or width is None:
            return f"{self.events_per_pixel:g} events per pixel"
        return (
            f"{self.events_for(height, width)}-event window "
            f"(events_per_pixel {self.events_per_pixel:g} at {height}x{width})"
        )

    def key_fields(self) -> dict:
        """The settings that determine the output, with normalised types (for the cache key)."""
        fields = {"num_channels": int(self.num_channels), "window": self.window, "tau_us": float(self.tau_us)}
        if self.window == "count" and self.num_events is None and self.events_per_pixel is not None:
            fields["events_per_pixel"] = float(self.events_per_pixel)
        elif self.window == "count":
            fields["num_events"] = int(self.num_events or DEFAULT_NUM_EVENTS)
        else:
            fields["window_us"] = int(self.window_us)
        return fields


@dataclass(frozen=True)
class HintConfig:
    """Hints for training samples (``data.hints``), so that one model learns to use hints and to do
    without them. Off unless ``probability`` > 0.

    Attributes:
        probability: the share of training samples given hints; the others have none.
        proxy_share: of the hinted samples, the share whose hints are the proxy labels of the
            sample's own event windows (they carry the matcher's error structure); the rest get a
            simulated LiDAR from the ground truth.
        density: (low, high): the simulated LiDAR's share of the valid ground-truth pixels,
            drawn log-uniformly per sample.
        noise_px: the simulated LiDAR's Gaussian noise has a standard deviation drawn uniformly
            from [0, noise_px] per sample.
        outliers: a share of the simulated hints drawn uniformly from [0, outliers] per sample
            is replaced by disparities drawn uniformly from the model's range.
    """

    probability: float = 0.0
    proxy_share: float = 0.5
    density: tuple[float, float] = (0.005, 0.1)
    noise_px: float = 0.5
    outliers: float = 0.05

    def __post_init__(self) -> None:
        for name in ("probability", "proxy_share"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"data.hints.{name} must be in [0, 1], got {value}")
        low, high = self.density if len(self.density) == 2 else (-1.0, -1.0)
        if not 0.0 < low <= high <= 1.0:
            raise ConfigError(
                f"data.hints.density must be two shares 0 < low <= high <= 1, got {list(self.density)}"
            )
        if not 0.0 <= self.noise_px <= 100.0:
            raise ConfigError(f"data.hints.noise_px must be in [0, 100], got {self.noise_px}")
        if not 0.0 <= self.outliers <= 1.0:
            raise ConfigError(f"data.hints.outliers must be in [0, 1], got {self.outliers}")

    @property
    def enabled(self) -> bool:
        return self.probability > 0


@dataclass(frozen=True)
class DataConfig:
    """A DSEC-layout data set, its splits, augmentation, padding and cache.

    Attributes:
        root: the data set's root: DSEC-layout (holding ``train/`` and ``test/``; real DSEC or
            synthetic), MVSEC or M3ED as downloaded (``docs/datasets.md``).
        dataset: which benchmark's layout the root has (``dsec``, ``mvsec``, ``m3ed``:
            :mod:`evstereo.data.datasets`), or ``auto``: detected from the root's files.
        train_split, val_split, test_split: split names for the engine's three roles (see
            :mod:`evstereo.data.splits`); ``""`` means no such role. The defaults are the ablation
            split, which works on any tree; the paper's main experiment sets ``train_split: train``.
        sequences: when not empty, only these sequences of each split are used.
        representation: the event representation.
        crop: random crop (height, width) for training; ``None`` trains on whole frames.
        vflip_probability: probability of flipping both views upside down in training.
        density_jitter: (low, high) factors: in training each sample's count window holds N_e
            times a factor drawn log-uniformly from this range (the same for both cameras);
            ``(1, 1)``: off.
        event_dropout: in training each camera independently drops a share of its window's
            events drawn uniformly from ``[0, event_dropout]`` (a camera that fires less); 0: off.
        hints: hints drawn for training samples (:class:`HintConfig`; off by default).
        pad_multiple: frames are padded at the bottom and right to multiples of this (1 or
            ``None``: never; an experiment sets it to the model's multiple).
        cache_dir: where ``evstereo preprocess`` writes and the data set reads cached
            representations; ``""``: no cache, always build on the fly.
        num_workers: DataLoader workers (and ``evstereo preprocess`` processes).
        skip_bad_sequences: skip a sequence whose files are missing or invalid (one warning each,
            then a summary) instead of stopping with an error.
        night_sequences: the sequences the ``*_night`` splits keep.
        ablation_seed, ablation_val_fraction: the ablation split of the training sequences.
    """

    root: str = ""
    dataset: str = "auto"
    train_split: str = "ablation_train"
    val_split: str = "ablation_val"
    test_split: str = "test"
    sequences: tuple[str, ...] = ()
    representation: RepresentationConfig = field(default_factory=RepresentationConfig)
    crop: tuple[int, int] | None = (432, 576)
    vflip_probability: float = 0.5
    density_jitter: tuple[float, float] = (1.0, 1.0)
    event_dropout: float = 0.0
    hints: HintConfig = field(default_factory=HintConfig)
    pad_multiple: int | None = None
    cache_dir: str = ""
    num_workers: int = 2
    skip_bad_sequences: bool = False
    night_sequences: tuple[str, ...] = DEFAULT_NIGHT_SEQUENCES
    ablation_seed: int = 0
    ablation_val_fraction: float = 1.0 / 3.0

    def __post_init__(self) -> None:
        if not (isinstance(self.dataset, str) and self.dataset.isidentifier()):
            raise ConfigError(f"data.dataset must be a data set's name or 'auto', got {quoted(self.dataset)}")
        if self.crop is not None and (len(self.crop) != 2 or min(self.crop) < 1):
            raise ConfigError(f"data.crop must be two positive integers or null, got {self.crop}")
        if not 0.0 <= self.vflip_probability <= 1.0:
            raise ConfigError(f"data.vflip_probability must be in [0, 1], got {self.vflip_probability}")
        low, high = self.density_jitter if len(self.density_jitter) == 2 else (0.0, 0.0)
        if not (1.0 / MAX_JITTER_FACTOR <= low <= high <= MAX_JITTER_FACTOR):
            raise ConfigError(
                f"data.density_jitter must be two factors low <= high in [{1 / MAX_JITTER_FACTOR:g}, "
                f"{MAX_JITTER_FACTOR:g}], got {list(self.density_jitter)}"
            )
        if not 0.0 <= self.event_dropout < 1.0:
            raise ConfigError(f"data.event_dropout must be in [0, 1), got {self.event_dropout}")
        if self.pad_multiple is not None:
            check_count(self.pad_multiple, "data.pad_multiple", MAX_PAD_MULTIPLE)
        check_count(self.num_workers, "data.num_workers", MAX_WORKERS, minimum=0)
        if not 0.0 < self.ablation_val_fraction < 1.0:
            raise ConfigError(
                f"data.ablation_val_fraction must be in (0, 1), got {self.ablation_val_fraction}"
            )

    @property
    def jitters_density(self) -> bool:
        """Whether training samples get density jitter or event dropout (built from the events, not the cache)."""
        return tuple(self.density_jitter) != (1.0, 1.0) or self.event_dropout > 0

    @property
    def role_splits(self) -> tuple[str, ...]:
        """The non-empty split names among ``train_split, val_split, test_split``, without repeats."""
        names = (self.train_split, self.val_split, self.test_split)
        return tuple(dict.fromkeys(name for name in names if name))


def load_data_config(path: str | os.PathLike, overrides: list[str] | tuple[str, ...] = ()) -> DataConfig:
    """Read a :class:`DataConfig` from YAML: the file's ``data:`` section if it has one, else its top level.

    Args:
        path: the YAML file.
        overrides: ``key=value`` items relative to the data config (``cache_dir=/tmp/c``,
            ``representation.tau_us=2e4``); a ``data.`` prefix is accepted and ignored.

    Raises:
        ConfigError: naming the file and the offending key.
    """
    return load_yaml(DataConfig, path, data_relative(overrides), build=_data_section)


def data_relative(overrides: list[str] | tuple[str, ...]) -> list[str]:
    """``key=value`` overrides relative to a data config: a leading ``data.`` is dropped."""
    return [item[len("data.") :] if item.startswith("data.") else item for item in overrides]


def _data_section(document: dict) -> DataConfig:
    if "data" in document:
        return from_dict(DataConfig, document["data"], "data")
    return from_dict(DataConfig, document)
