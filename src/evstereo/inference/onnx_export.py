"""``evstereo export``: a trained model as an ONNX graph, verified against PyTorch before it is kept.

The graph maps the four input tensors of the model's contract, and the two hint maps for a model
that reads hints, to the disparity (:mod:`evstereo.inference.onnx_runtime` lists names and shapes). It is exported with
``torch.onnx.export(dynamo=True)`` inside :func:`~evstereo.models.ops.export_mode`, so the
deformable attention takes its gather formulation. The file is written beside ``OUT`` under a
temporary name, run through onnxruntime on the representation of a random event window and compared
with the eager PyTorch model; only when the largest difference is within the tolerance is it renamed
to ``OUT``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from evstereo.data.config import RepresentationConfig
from evstereo.data.layout import CAMERAS, SENSOR_SIZE
from evstereo.data.representation import camera_representation, network_tensors
from evstereo.errors import EvstereoError, InvalidArgumentError
from evstereo.events import Events
from evstereo.experiment.loading import load_trained_model
from evstereo.inference.fast_mode import FAST_SCALE, internal_size
from evstereo.inference.onnx_runtime import (
    CHECKPOINT_SHA256_KEY,
    FAST_SCALE_KEY,
    GUIDED_INPUT_NAMES,
    INPUT_NAMES,
    OUTPUT_NAMES,
    OnnxDisparityModel,
    require,
)
from evstereo.io_utils import atomic_output, check_output_path
from evstereo.limits import check_image_size, check_memory
from evstereo.models import EVMGDispNet
from evstereo.models.ops import export_mode
from evstereo.models.pretrained import resolve_model_file, sha256_of

#: Largest accepted difference between onnxruntime's and PyTorch's disparity, pixels.
TOLERANCE_PX = 1e-3
#: A lower bound of the memory an export takes per input pixel (the eager run, the trace and
#: onnxruntime's run each hold the activations), bytes: sizes that cannot fit are refused up front.
EXPORT_BYTES_PER_PIXEL = 4096
#: The logger of torch's table of ONNX functions: on every export it says, once per operator, that it
#: skips torchvision's operators when torchvision is not installed (the package never uses them).
REGISTRY_LOGGER = "torch.onnx._internal.exporter._registration"
TORCHVISION_SKIP = "torchvision is not installed. Skipping torchvision::"
#: torch's exporter tests its own trees with the class it deprecated (a FutureWarning, torch 2.13).
LEAF_SPEC_DEPRECATION = r"`isinstance\(treespec, LeafSpec\)` is deprecated"


class ExportVerificationError(EvstereoError, ValueError):
    """onnxruntime's disparity differs from PyTorch's by more than the tolerance."""


@dataclass(frozen=True)
class ExportResult:
    """The file written, its input size, onnxruntime's largest difference from PyTorch, the export's time."""

    path: Path
    height: int
    width: int
    max_difference_px: float
    export_s: float


class DisparityGraph(nn.Module):
    """The eval model as a function of its input tensors: what is exported.

    ``forward(left_mes, right_mes, left_motion, right_motion[, hint_disparity, hint_confidence])``:
    (B, L, H, W) twice, (B, 1, H, W) twice (and twice more for a model that reads hints) ->
    disparity (B, 1, H, W) in pixels.
    """

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model
        self.input_names = GUIDED_INPUT_NAMES if model.config.uses_hints else INPUT_NAMES

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        return self.model(dict(zip(self.input_names, tensors)))["disparity"]


def check_export_size(height: int, width: int) -> None:
    """Raise ValueError unless ``height x width`` is an image size the model can take.

    The model pads any size to a multiple of :attr:`EVMGDispNet.size_multiple` inside the graph,
    so every positive size works (multiples of 24 without padding).
    """
    if height < 1 or width < 1:
        multiple = EVMGDispNet.size_multiple
        raise InvalidArgumentError(
            f"cannot export for {height}x{width}: height and width must be at least 1; any size works "
            f"(padded to a multiple of {multiple} inside the graph), e.g. the sensor's: "
            f"{SENSOR_SIZE[0]}x{SENSOR_SIZE[1]} for DSEC"
        )
    check_image_size(height, width, "export size")
    check_memory(EXPORT_BYTES_PER_PIXEL * height * width, f"an ONNX export at {height}x{width}")


def verification_input(
    height: int, width: int, representation: RepresentationConfig, seed: int = 0, hints: bool = False
) -> dict[str, torch.Tensor]:
    """The network input (a batch of one) of a random event window of ``height x width`` per camera.

    Each camera gets ``height * width / 4`` events uniform over the sensor and 50 ms, turned into MES
    and motion map as ``predict`` does; left and right are drawn independently. With ``hints``, 5 %
    of the pixels get a hint of a random disparity in [0, 30) px.
    """
    rng = np.random.default_rng(seed)
    count, duration_us = max(1, height * width // 4), 50_000
    maps = {}
    for side in CAMERAS:
        t = np.sort(rng.integers(0, duration_us, count))
        x, y, p = rng.integers(0, width, count), rng.integers(0, height, count), rng.integers(0, 2, count)
        events = Events.from_arrays(x, y, t, p, height, width)
        maps[f"{side}_code"], maps[f"{side}_motion"] = camera_representation(
            events, height, width, representation
        )
    batch = {key: value[None] for key, value in network_tensors(maps, representation.num_channels).items()}
    if not hints:
        return batch
    confidence = torch.from_numpy((rng.random((1, 1, height, width)) < 0.05).astype(np.float32))
    batch["hint_disparity"] = confidence * torch.from_numpy(
        rng.uniform(0, 30, (1, 1, height, width)).astype(np.float32)
    )
    batch["hint_confidence"] = confidence
    return batch


class _SkippedTorchvisionOperator(logging.Filter):
    """Drops the registry's record that it skips one of torchvision's operators; lets the rest pass."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(TORCHVISION_SKIP)


@contextlib.contextmanager
def quiet_exporter():
    """While the block runs, drop the two messages torch's exporter prints on every export and that
    say nothing about the user's model: the torchvision operators it skips and its own deprecated
    ``LeafSpec``. Every other log record and warning passes as before."""
    registry = logging.getLogger(REGISTRY_LOGGER)
    skipped = _SkippedTorchvisionOperator()
    registry.addFilter(skipped)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=LEAF_SPEC_DEPRECATION, category=FutureWarning)
            yield
    finally:
        registry.removeFilter(skipped)


def write_onnx(graph: DisparityGraph, inputs: tuple[torch.Tensor, ...], path: Path) -> None:
    """Export ``graph`` traced on ``inputs`` (its tensors in ``graph.input_names`` order) to ``path``."""
    with torch.no_grad(), export_mode(), quiet_exporter():
        program = torch.onnx.export(
            graph,
            inputs,
            input_names=list(graph.input_names),
            output_names=list(OUTPUT_NAMES),
            dynamo=True,
            verbose=False,
        )
        program.save(os.fspath(path))


def export_checkpoint(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    height: int = SENSOR_SIZE[0],
    width: int = SENSOR_SIZE[1],
    tolerance_px: float = TOLERANCE_PX,
    fast: bool = False,
) -> ExportResult:
    """Export the eval model of ``checkpoint`` (loaded with :func:`load_trained_model`) to ``out``;
    with ``fast``, the graph of the fast mode for frames of ``height x width``: the network at the
    internal grid's size (:func:`~evstereo.inference.fast_mode.internal_size`), marked as such."""
    check_export_size(height, width)
    check_output_path(out, "file")
    model, config, _ = load_trained_model(checkpoint)
    digest = sha256_of(resolve_model_file(checkpoint))
    if fast:
        height, width = internal_size(height, width)
    return export_model(
        model,
        config.data.representation,
        out,
        height,
        width,
        tolerance_px,
        digest,
        FAST_SCALE if fast else None,
    )


def export_model(
    model: nn.Module,
    representation: RepresentationConfig,
    out: str | os.PathLike,
    height: int,
    width: int,
    tolerance_px: float = TOLERANCE_PX,
    checkpoint_sha256: str | None = None,
    fast_scale: float | None = None,
) -> ExportResult:
    """Export ``model`` (eval mode) for inputs of ``height x width``, verify it, and write ``out``.

    ``checkpoint_sha256`` (the digest of the checkpoint file the model came from) is stored in the
    graph's metadata, so ``predict CHECKPOINT --onnx OUT`` can tell a graph of another checkpoint;
    ``fast_scale`` too, marking a graph of the fast mode.

    Raises:
        MissingOnnxError: onnx, onnxscript or onnxruntime is missing (the message says what to install).
        ValueError: a size the model cannot take (:func:`check_export_size`).
        ExportVerificationError: onnxruntime's disparity differs from PyTorch's by more than
            ``tolerance_px``; ``out`` is then left as it was.
    """
    for module in ("onnx", "onnxscript", "onnxruntime"):
        require(module)
    check_export_size(height, width)
    graph = DisparityGraph(model).eval()
    batch = verification_input(height, width, representation, hints=model.config.uses_hints)
    inputs = tuple(batch[name] for name in graph.input_names)
    with torch.no_grad():
        expected = graph(*inputs)
    out = Path(out)
    with atomic_output(out) as tmp:
        start = time.perf_counter()
        write_onnx(graph, inputs, tmp)
        metadata = {} if checkpoint_sha256 is None else {CHECKPOINT_SHA256_KEY: checkpoint_sha256}
        if fast_scale is not None:
            metadata[FAST_SCALE_KEY] = repr(float(fast_scale))
        if metadata:
            _store_metadata(tmp, metadata)
        export_s = time.perf_counter() - start
        got = OnnxDisparityModel(tmp)(batch)["disparity"]
        difference = float((got - expected).abs().max())
        if not difference <= tolerance_px:
            raise ExportVerificationError(
                f"{out}: onnxruntime's disparity differs from PyTorch's by up to {difference:.3g} px "
                f"(tolerance {tolerance_px:g} px); nothing written"
            )
    return ExportResult(out, height, width, difference, export_s)


def _store_metadata(path: Path, entries: dict[str, str]) -> None:
    """Add ``entries`` to the metadata of the ONNX file ``path`` (rewritten in place)."""
    onnx = require("onnx")
    graph = onnx.load(os.fspath(path))
    onnx.helper.set_model_props(graph, {**{p.key: p.value for p in graph.metadata_props}, **entries})
    onnx.save(graph, os.fspath(path))
