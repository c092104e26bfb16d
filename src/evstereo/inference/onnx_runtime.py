"""An exported ONNX model run through onnxruntime, called like the PyTorch model in ``predict``.

The graph's contract (what :mod:`evstereo.inference.onnx_export` writes):

=================  =============  ==========================================================
name               dtype          shape
=================  =============  ==========================================================
``left_mes``       float32        (1, L, H, W): the left mixed-density event stack
``right_mes``      float32        (1, L, H, W)
``left_motion``    float32        (1, 1, H, W): the left motion confidence map in [0, 1]
``right_motion``   float32        (1, 1, H, W)
``hint_disparity`` float32        (1, 1, H, W): only in the graph of a model that reads hints
``hint_confidence`` float32       (1, 1, H, W): in [0, 1], 0 = no hint (all 0: unguided)
``disparity``      float32        (1, 1, H, W): output, left disparity in pixels
=================  =============  ==========================================================

H and W are the export size (padding to the network's multiple of 24 happens inside the graph).

The file's metadata holds the SHA-256 of the checkpoint it was exported from
(:data:`CHECKPOINT_SHA256_KEY`); given the checkpoint's digest, :class:`OnnxDisparityModel` refuses a
graph exported from another one. An output whose size is not the input's is refused too. A graph
exported with ``--fast`` says so (:data:`FAST_SCALE_KEY`): it is the network at the fast mode's
internal resolution, and ``predict --onnx`` runs it only with ``--fast``.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import numpy as np
import torch

from evstereo.errors import EvstereoError, InvalidArgumentError

INPUT_NAMES = ("left_mes", "right_mes", "left_motion", "right_motion")
#: The inputs of the graph of a model that reads hints (:data:`evstereo.data.hints.HINT_KEYS` last).
GUIDED_INPUT_NAMES = (*INPUT_NAMES, "hint_disparity", "hint_confidence")
OUTPUT_NAMES = ("disparity",)
INSTALL_HINT = "pip install evstereo[onnx]"
#: The ONNX metadata key holding the SHA-256 of the checkpoint a graph was exported from.
CHECKPOINT_SHA256_KEY = "evstereo_checkpoint_sha256"
#: The ONNX metadata key of a graph exported with ``--fast``: the internal scale it runs at
#: (:mod:`evstereo.inference.fast_mode`; H and W are then the internal grid's).
FAST_SCALE_KEY = "evstereo_fast_scale"


class OnnxModelError(EvstereoError, ValueError):
    """An ONNX file that is not the evstereo export asked for: another checkpoint's, or another contract."""


class MissingOnnxError(EvstereoError, ImportError):
    """onnx, onnxscript or onnxruntime is not installed (the message says how to install it)."""


def require(module: str) -> ModuleType:
    """Import ``module`` (``onnx``, ``onnxruntime``, ``onnxscript``), or raise :class:`MissingOnnxError`."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingOnnxError(
            f"ONNX export and the onnxruntime backend need {module}: {INSTALL_HINT}"
        ) from exc


class OnnxDisparityModel:
    """An exported model in an onnxruntime CPU session: ``model(batch)["disparity"]`` as the PyTorch model.

    Args:
        path: an ``.onnx`` file written by ``evstereo export``.
        threads: intra-op threads of the session (default: torch's thread count).
        checkpoint_sha256: the SHA-256 of the checkpoint the graph must come from (None: not checked).

    Attributes:
        fast_scale: the fast mode's internal scale of a graph exported with ``--fast``, else None.

    Calling it with a batch dict (``left_mes``, ``right_mes`` (1, L, H, W), ``left_motion``,
    ``right_motion`` (1, 1, H, W) and, for a graph with hint inputs (:attr:`takes_hints`),
    optionally ``hint_disparity``, ``hint_confidence`` (1, 1, H, W); zeros when absent) returns
    ``{"disparity": (1, 1, H, W) float32 CPU tensor}``.
    """

    def __init__(
        self, path: str | os.PathLike, threads: int | None = None, checkpoint_sha256: str | None = None
    ):
        ort = require("onnxruntime")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads or torch.get_num_threads()
        options.inter_op_num_threads = 1
        options.log_severity_level = 3  # errors only: no warnings about nodes it cannot constant-fold
        try:
            self.session = ort.InferenceSession(os.fspath(path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for unreadable graphs
            raise InvalidArgumentError(f"{path}: not an ONNX model onnxruntime can run ({exc})") from exc
        self.path = path
        names = tuple(i.name for i in self.session.get_inputs())
        if names not in (INPUT_NAMES, GUIDED_INPUT_NAMES):
            raise InvalidArgumentError(
                f"{path}: inputs are {list(names)}, an evstereo export has {list(INPUT_NAMES)} "
                f"(and with hints {list(GUIDED_INPUT_NAMES[len(INPUT_NAMES) :])})"
            )
        self.input_names = names
        self.takes_hints = names == GUIDED_INPUT_NAMES
        self.input_shapes = {i.name: tuple(i.shape) for i in self.session.get_inputs()}
        metadata = self.session.get_modelmeta().custom_metadata_map
        self.fast_scale = float(metadata[FAST_SCALE_KEY]) if FAST_SCALE_KEY in metadata else None
        exported_from = metadata.get(CHECKPOINT_SHA256_KEY)
        if checkpoint_sha256 is not None and exported_from != checkpoint_sha256:
            origin = (
                f"a checkpoint of SHA-256 {exported_from[:16]}..."
                if exported_from
                else "an unknown checkpoint"
            )
            raise OnnxModelError(
                f"{path}: exported from {origin}, not from the given checkpoint ({checkpoint_sha256[:16]}...); "
                "export it again from this checkpoint"
            )

    def expected_shape(self, name: str) -> tuple:
        """The graph's shape of input ``name``; a dimension is an int, or a name where it is dynamic."""
        return self.input_shapes[name]

    def __call__(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        hinted = [name for name in GUIDED_INPUT_NAMES[len(INPUT_NAMES) :] if name in batch]
        if hinted and not self.takes_hints:
            raise InvalidArgumentError(
                f"{self.path}: exported from a model without hint inputs; run it without hints"
            )
        feeds = {}
        for name in self.input_names:
            if name in batch:
                array = batch[name].detach().to("cpu", torch.float32).numpy()
            else:
                array = np.zeros_like(feeds["left_motion"])
            expected = self.expected_shape(name)
            if any(isinstance(e, int) and e != a for e, a in zip(expected, array.shape)):
                raise InvalidArgumentError(
                    f"{self.path}: exported for {name} of shape {_shape_text(expected)}, got "
                    f"{_shape_text(array.shape)} (export again with --height {array.shape[2]} "
                    f"--width {array.shape[3]})"
                )
            feeds[name] = np.ascontiguousarray(array)
        (disparity,) = self.session.run(list(OUTPUT_NAMES), feeds)
        size = feeds[INPUT_NAMES[0]].shape[2:]
        if disparity.ndim != 4 or disparity.shape[2:] != size:
            raise OnnxModelError(
                f"{self.path}: the graph's disparity is {_shape_text(disparity.shape)} for inputs of "
                f"{_shape_text(size)}; not an evstereo export"
            )
        return {"disparity": torch.from_numpy(disparity)}


def _shape_text(shape) -> str:
    return "x".join(str(d) for d in shape)
