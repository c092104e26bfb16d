"""EV-MGDispNet (Jiang et al., IEEE TIM 2024) in plain PyTorch.

Build it by name with :func:`create_model`; it reads ``left_mes``, ``right_mes`` (B, L, H, W) and
``left_motion``, ``right_motion`` (B, 1, H, W) from a batch dict:

>>> model = create_model("small", use_mga=False).eval()
>>> outputs = model(random_batch(1, 30, 40))  # any size: padded inside, cropped back
>>> outputs["disparity"].shape
torch.Size([1, 1, 30, 40])

Trained weights ship with the package: ``load_pretrained("small-synthetic")`` (docs/weights.md).
"""

from __future__ import annotations

from evstereo.models.config import PRESETS, ModelConfig, build_config
from evstereo.models.evmgdispnet import EVMGDispNet
from evstereo.models.example_input import random_batch
from evstereo.models.pretrained import load_pretrained, shipped_names


def create_model(preset_or_config: str | ModelConfig = "paper", **overrides) -> EVMGDispNet:
    """The network for a preset name (``"paper"``, ``"small"``) or a :class:`ModelConfig`, with field overrides.

    Example: ``create_model("small", use_mga=False)``, ``create_model(ModelConfig(preset="small"))``.

    Raises:
        evstereo.config.ConfigError: for an unknown preset or override name, or a bad value (the
            message names the field).
    """
    return EVMGDispNet(build_config(preset_or_config, **overrides))


__all__ = [
    "PRESETS",
    "EVMGDispNet",
    "ModelConfig",
    "create_model",
    "load_pretrained",
    "random_batch",
    "shipped_names",
]
