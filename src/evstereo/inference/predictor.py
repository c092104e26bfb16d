"""Running a trained model on one frame, as ``predict``, ``--follow`` and the stream do."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import torch

from evstereo.data import RepresentationConfig
from evstereo.errors import InvalidArgumentError
from evstereo.experiment.checkpoint import CheckpointError
from evstereo.experiment.config import ExperimentConfig, check_input_channels
from evstereo.experiment.device import DeviceError, autocast
from evstereo.experiment.loading import load_trained_model
from evstereo.models.folding import fold_batchnorm

#: How ``predict`` and the stream may run the network: float32, or bfloat16 autocast (its error and
#: speed are measured in docs/performance.md; it pays only on CPUs with native bfloat16).
PRECISIONS = ("fp32", "bf16")


class InferenceModel(torch.nn.Module):
    """A model in eval mode run as ``predict`` runs it: under bfloat16 autocast for ``bf16``,
    through ``torch.compile`` when ``compiled``; the disparity always comes back in float32.

    Shapes: the model's own (a batch dict in, a dict with ``disparity`` (B, 1, H, W) out).
    """

    def __init__(
        self, model: torch.nn.Module, device: torch.device, precision: str = "fp32", compiled: bool = False
    ):
        super().__init__()
        if precision not in PRECISIONS:
            raise InvalidArgumentError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
        self.network = torch.compile(model, dynamic=False) if compiled else model
        self.device = device
        self.precision = precision
        self.compiled = compiled

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Raises ValueError where ``torch.compile`` fails (no C++ compiler, say), saying so."""
        with autocast(self.device, "bf16" if self.precision == "bf16" else "off"):
            try:
                outputs = self.network(batch)
            except Exception as exc:
                if self.compiled and type(exc).__module__.startswith("torch._"):  # dynamo / inductor errors
                    raise DeviceError(
                        f"torch.compile failed ({type(exc).__name__}: {exc}); run without --compile"
                    ) from exc
                raise
        return {**outputs, "disparity": outputs["disparity"].float()}


@torch.no_grad()
def frame_disparity(model: torch.nn.Module, batch: dict[str, torch.Tensor], frame: str) -> np.ndarray:
    """The disparity of one frame, what ``predict`` writes and the stream yields.

    Args:
        model: in eval mode, or an :class:`~evstereo.inference.onnx_runtime.OnnxDisparityModel`
            (anything that maps the batch to a dict with ``disparity`` (1, 1, H, W)).
        batch: a batch of one, :meth:`~evstereo.data.StereoEventSource.network_input`.
        frame: what the error calls the frame.

    Returns:
        float32 (H, W) on the CPU, negative values set to 0.

    Raises:
        ValueError: the model's disparity is NaN or infinite somewhere (naming ``frame``).
    """
    disparity = model(batch)["disparity"][0, 0].float().cpu().numpy()
    bad = int(np.count_nonzero(~np.isfinite(disparity)))
    if bad:
        raise CheckpointError(
            f"{frame}: the model's disparity is NaN or infinite at {bad} of {disparity.size} pixels "
            "(damaged weights or a diverged training?)"
        )
    return np.maximum(disparity, 0.0)


def load_for_prediction(
    path: str | os.PathLike,
    device: torch.device | str = "cpu",
    inference: str | None = None,
    representation: dict | None = None,
    precision: str = "fp32",
    compiled: bool = False,
) -> tuple[torch.nn.Module, ExperimentConfig, RepresentationConfig]:
    """What ``predict`` and the stream run: the model of a checkpoint in eval mode
    (:func:`load_trained_model`) with its BatchNorms folded into its convolutions
    (:func:`~evstereo.models.folding.fold_batchnorm`), run at ``precision`` and compiled if asked
    (:class:`~evstereo.inference.predictor.InferenceModel`); its experiment config; and its
    representation config with ``representation``'s changes (``{"window": "time", "window_us": 50000}``, say).

    Raises:
        CheckpointError: as :func:`load_trained_model`.
        ConfigError: changes that make an impossible representation, or one whose number of MES
            channels the model was not built for.
        ValueError: an unknown ``precision``.
    """
    model, config, _ = load_trained_model(path, device, inference)
    rep = dataclasses.replace(config.data.representation, **(representation or {}))
    check_input_channels(config.model, rep)
    fold_batchnorm(model)
    return InferenceModel(model, torch.device(device), precision, compiled).eval(), config, rep
