"""Typed configuration of EV-MGDispNet, with the ``paper`` and ``small`` size presets.

A :class:`ModelConfig` is a preset plus overrides: every field left at ``None`` takes the value of
the preset named by ``preset``, so ``{"preset": "small", "use_mga": False}`` read from YAML means the
small model without MGA. :meth:`ModelConfig.resolved` fills the ``None`` fields in; the model
always keeps a resolved copy.

>>> config = ModelConfig(preset="small", use_mga=False).resolved()
>>> config.max_disparity, config.use_mga, config.mga_layers
(48, False, 1)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from evstereo.config import ConfigError, quoted
from evstereo.limits import MAX_IMAGE_SIDE, MAX_MODEL_REPEATS, MAX_MODEL_WIDTH, check_count
from evstereo.models.disparity import DEFAULT_LOCAL_RADIUS, ESTIMATORS

#: Disparity is estimated at 1/3, 1/6 and 1/12 of the input: the maximum must split evenly.
DISPARITY_DIVISOR = 12


@dataclass(frozen=True)
class ModelConfig:
    """What to build. Fields at ``None`` come from the preset (see :data:`PRESETS`).

    Ablations of the paper's Table 2: ``use_eaa`` (the event frame from the same UNet without
    motion-map modulation when false), ``use_mga`` (FPN features straight to the cost volume when
    false); the census loss is a loss setting (``LossConfig.census_weight``).

    ``max_disparity`` is the one disparity range of a run: the cost volume's size, the range the
    loss supervises (``0 < d < max_disparity``) and the colour scale of pictures. ``num_channels`` is
    the MES depth L the network takes; in an experiment config it comes from
    ``data.representation.num_channels`` (leave it unset there).

    How disparity is read from the aggregated costs (:mod:`evstereo.models.disparity`):
    ``disparity_head`` in training and, unless ``inference`` says otherwise, at inference:
    ``soft`` (the paper's soft arg-max) or ``local`` (soft arg-max over the ``2 * local_radius + 1``
    candidates around the best one, sharper at depth edges; docs/model.md). ``inference``: ``soft``,
    ``local`` or ``wta`` (winner-take-all) to read the costs another way in eval mode; ``None``:
    as ``disparity_head`` (:meth:`resolved` fills it in).

    ``upsampling``: how the 1/2-resolution refinement's disparity reaches full resolution before
    the last refinement: ``bilinear`` (the paper's) or ``convex`` (RAFT's convex combination of the
    3x3 coarse neighbours, weights predicted from the 1/2 refinement's features; keeps depth edges
    as steps).

    ``checkpoint_mga``: activation checkpointing of the MGA encoder layers in training: each layer
    keeps only its input for backward and runs again there (about a third more MGA compute, a
    fraction of its memory; the same gradients). Memory only: the weights do not change, so a
    checkpoint trained either way loads into either. Off unless a GPU needs it (``evstereo plan``).
    """

    preset: str = "paper"
    num_channels: int | None = None
    use_eaa: bool = True
    use_mga: bool = True
    disparity_head: Literal["soft", "local"] = "soft"
    local_radius: int = DEFAULT_LOCAL_RADIUS
    inference: Literal["soft", "local", "wta"] | None = None
    upsampling: Literal["bilinear", "convex"] = "bilinear"
    checkpoint_mga: bool = False
    hint_cost: bool | None = None
    hint_refinement: bool | None = None
    hint_hallucination: bool | None = None
    hint_gain: float = 1.0
    hint_width: float = 1.0
    hallucination_radius: int = 1
    max_disparity: int | None = None
    eaa_channels: int | None = None
    eaa_spade_hidden: int | None = None
    feature_channels: int | None = None
    feature_blocks: tuple[int, int, int] | None = None
    fpn_channels: int | None = None
    mga_layers: int | None = None
    mga_heads: int | None = None
    mga_points: int | None = None
    mga_ffn_channels: int | None = None
    mga_dropout: float | None = None
    aggregation_fusions: int | None = None
    aggregation_deformable_fusions: int | None = None
    deformable_groups: int | None = None
    refinement_channels: int | None = None

    def __post_init__(self):
        if self.preset not in PRESETS:
            raise ConfigError(
                f"preset: unknown preset {quoted(self.preset)}; known presets: {', '.join(PRESETS)}"
            )
        if self.disparity_head not in ("soft", "local"):
            raise ConfigError(f"disparity_head: must be 'soft' or 'local', got {self.disparity_head!r}")
        if self.upsampling not in ("bilinear", "convex"):
            raise ConfigError(f"upsampling: must be 'bilinear' or 'convex', got {self.upsampling!r}")
        if self.inference is not None and self.inference not in ESTIMATORS:
            raise ConfigError(
                f"inference: must be one of {', '.join(ESTIMATORS)} or null, got {self.inference!r}"
            )
        if (
            isinstance(self.local_radius, bool)
            or not isinstance(self.local_radius, int)
            or self.local_radius < 1
        ):
            raise ConfigError(f"local_radius: must be a positive integer, got {self.local_radius!r}")
        if not isinstance(self.checkpoint_mga, bool):
            raise ConfigError(f"checkpoint_mga: must be true or false, got {self.checkpoint_mga!r}")
        _check_hints(self)
        _check(self)

    def resolved(self) -> ModelConfig:
        """A copy with every ``None`` field taken from the preset."""
        values = dict(PRESETS[self.preset])
        values.update({k: v for k, v in dataclasses.asdict(self).items() if v is not None})
        values.setdefault("inference", values["disparity_head"])
        return ModelConfig(**values)

    @property
    def uses_hints(self) -> bool:
        """Whether the network reads hints (``hint_disparity``, ``hint_confidence``) in any way."""
        config = self.resolved()
        return bool(config.hint_cost or config.hint_refinement or config.hint_hallucination)


#: The preset values of the fields that default to ``None``. ``paper``: the sizes of the paper and of
#: the AANet / Concentration Net code it builds on, with the choices the paper leaves open (MGA depth
#: and FFN width, SPADE hidden width) documented in docs/model.md. ``small``: the same stages with
#: fewer channels, blocks, fusion stages and sampling points, for CPU training on synthetic data;
#: 48 px maximum disparity is DSEC's 192 px scaled to a 160 px wide image.
PRESETS: dict[str, dict[str, object]] = {
    "paper": dict(
        num_channels=10,
        max_disparity=192,
        eaa_channels=32,
        eaa_spade_hidden=32,
        feature_channels=32,
        feature_blocks=(3, 4, 6),
        fpn_channels=128,
        mga_layers=1,
        mga_heads=8,
        mga_points=4,
        mga_ffn_channels=256,
        mga_dropout=0.1,
        aggregation_fusions=6,
        aggregation_deformable_fusions=3,
        deformable_groups=2,
        refinement_channels=32,
        hint_cost=False,
        hint_refinement=False,
        hint_hallucination=False,
    ),
    "small": dict(
        num_channels=10,
        max_disparity=48,
        eaa_channels=4,
        eaa_spade_hidden=4,
        feature_channels=8,
        feature_blocks=(1, 1, 1),
        fpn_channels=32,
        mga_layers=1,
        mga_heads=4,
        mga_points=2,
        mga_ffn_channels=64,
        mga_dropout=0.0,
        aggregation_fusions=3,
        aggregation_deformable_fusions=1,
        deformable_groups=2,
        refinement_channels=8,
        hint_cost=False,
        hint_refinement=False,
        hint_hallucination=False,
    ),
}
#: The hint-trained presets: the same networks reading hints the way docs/guided.md measured best
#: (virtual stack hallucination: with 5 % simulated LiDAR hints 0.30x the unguided MAE on the
#: held-out family, against 0.53x for cost modulation and 0.52x for refinement inputs).
GUIDED = dict(hint_cost=False, hint_refinement=False, hint_hallucination=True)
PRESETS["paper_guided"] = {**PRESETS["paper"], **GUIDED}
PRESETS["small_guided"] = {**PRESETS["small"], **GUIDED}

_POSITIVE = (
    "num_channels",
    "eaa_channels",
    "eaa_spade_hidden",
    "feature_channels",
    "fpn_channels",
    "mga_layers",
    "mga_heads",
    "mga_points",
    "mga_ffn_channels",
    "aggregation_fusions",
    "deformable_groups",
)


def _check_hints(config: ModelConfig) -> None:
    for name in ("hint_cost", "hint_refinement", "hint_hallucination"):
        value = getattr(config, name)
        if value is not None and not isinstance(value, bool):
            raise ConfigError(f"{name}: must be true or false, got {value!r}")
    for name in ("hint_gain", "hint_width"):
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= 1000:
            raise ConfigError(f"{name}: must be a number in (0, 1000], got {value!r}")
    radius = config.hallucination_radius
    if isinstance(radius, bool) or not isinstance(radius, int) or not 0 <= radius <= 8:
        raise ConfigError(f"hallucination_radius: must be an integer in 0..8, got {radius!r}")


def _check(config: ModelConfig) -> None:
    """Raise :class:`ConfigError` naming the first field whose set value cannot work."""
    for name in _POSITIVE:
        value = getattr(config, name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ConfigError(f"{name}: must be a positive integer, got {value!r}")
    _check_set_bounds(config)
    if config.max_disparity is not None and (
        config.max_disparity < DISPARITY_DIVISOR or config.max_disparity % DISPARITY_DIVISOR
    ):
        raise ConfigError(
            f"max_disparity: must be a positive multiple of {DISPARITY_DIVISOR} (disparity is estimated at "
            f"1/3, 1/6 and 1/12), got {config.max_disparity!r}"
        )
    if config.feature_blocks is not None and (
        not isinstance(config.feature_blocks, tuple)
        or len(config.feature_blocks) != 3
        or any(not isinstance(b, int) or b < 1 for b in config.feature_blocks)
    ):
        raise ConfigError(
            f"feature_blocks: must be a tuple of three positive integers, got {config.feature_blocks!r}"
        )
    if config.refinement_channels is not None and (
        not isinstance(config.refinement_channels, int)
        or config.refinement_channels < 2
        or config.refinement_channels % 2
    ):
        raise ConfigError(
            f"refinement_channels: must be an even integer >= 2 (half from the images, half from the "
            f"disparity), got {config.refinement_channels!r}"
        )
    if config.mga_dropout is not None and not 0 <= config.mga_dropout < 1:
        raise ConfigError(f"mga_dropout: must be in [0, 1), got {config.mga_dropout!r}")
    if config.aggregation_deformable_fusions is not None and (
        not isinstance(config.aggregation_deformable_fusions, int)
        or config.aggregation_deformable_fusions < 0
    ):
        raise ConfigError(
            f"aggregation_deformable_fusions: must be a non-negative integer, "
            f"got {config.aggregation_deformable_fusions!r}"
        )
    if (
        config.aggregation_deformable_fusions is not None
        and config.aggregation_fusions is not None
        and config.aggregation_deformable_fusions > config.aggregation_fusions
    ):
        raise ConfigError(
            f"aggregation_deformable_fusions: {config.aggregation_deformable_fusions} is more than "
            f"aggregation_fusions ({config.aggregation_fusions})"
        )
    if config.fpn_channels is not None and config.fpn_channels % 2:
        raise ConfigError(
            f"fpn_channels: must be even (MGA's sine position embedding splits it between y and x), "
            f"got {config.fpn_channels}"
        )
    if (
        config.fpn_channels is not None
        and config.mga_heads is not None
        and config.fpn_channels % config.mga_heads
    ):
        raise ConfigError(
            f"fpn_channels: {config.fpn_channels} (the MGA width) is not divisible by mga_heads ({config.mga_heads})"
        )


def build_config(preset_or_config: str | ModelConfig, **overrides) -> ModelConfig:
    """The resolved :class:`ModelConfig` for a preset name or a config, with field overrides.

    Raises:
        ConfigError: for an unknown preset, an unknown override name (listing the known fields) or a
            value that cannot work.
    """
    known = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(
            f"unknown model config field(s) {', '.join(map(repr, unknown))}; known fields: {', '.join(sorted(known))}"
        )
    if isinstance(preset_or_config, ModelConfig):
        config = dataclasses.replace(preset_or_config, **overrides)
    elif isinstance(preset_or_config, str):
        config = ModelConfig(preset=preset_or_config, **overrides)
    else:
        raise TypeError(f"expected a preset name or a ModelConfig, got {type(preset_or_config).__name__}")
    return config.resolved()


#: The model's widths (channels), bounded by :data:`~evstereo.limits.MAX_MODEL_WIDTH`.
MODEL_WIDTHS = (
    "eaa_channels",
    "eaa_spade_hidden",
    "feature_channels",
    "fpn_channels",
    "mga_ffn_channels",
    "refinement_channels",
)
#: The model's counts of repeated parts, bounded by :data:`~evstereo.limits.MAX_MODEL_REPEATS`.
MODEL_REPEATS = (
    "mga_layers",
    "mga_heads",
    "mga_points",
    "aggregation_fusions",
    "aggregation_deformable_fusions",
    "deformable_groups",
    "local_radius",
)


def check_model_bounds(model: ModelConfig) -> None:
    """Refuse a model whose widths, counts or disparity range lie beyond the bounds of
    :mod:`evstereo.limits`, before anything is allocated (a config's or a received checkpoint's).

    Raises:
        LimitError: naming the field (``model.fpn_channels``), the value and the bound.
    """
    resolved = model.resolved()
    for name in MODEL_WIDTHS:
        check_count(getattr(resolved, name), f"model.{name}", MAX_MODEL_WIDTH)
    for name in MODEL_REPEATS:
        check_count(getattr(resolved, name), f"model.{name}", MAX_MODEL_REPEATS, minimum=0)
    for stage, blocks in enumerate(resolved.feature_blocks):
        check_count(blocks, f"model.feature_blocks[{stage}]", MAX_MODEL_REPEATS)
    check_count(resolved.max_disparity, "model.max_disparity", MAX_IMAGE_SIDE)


def _check_set_bounds(config: ModelConfig) -> None:
    """The bounds of :func:`check_model_bounds` on the fields ``config`` sets (the presets' own are
    within them): a model config built or received with ``fpn_channels: 1000000`` is refused
    where it is made, before any layer is allocated."""
    for names, bound, minimum in ((MODEL_WIDTHS, MAX_MODEL_WIDTH, 1), (MODEL_REPEATS, MAX_MODEL_REPEATS, 0)):
        for name in names:
            value = getattr(config, name)
            if value is not None:
                check_count(value, f"model.{name}", bound, minimum=minimum)
    if config.max_disparity is not None:
        check_count(config.max_disparity, "model.max_disparity", MAX_IMAGE_SIDE)
