"""When the operators take their export formulation: inside :func:`export_mode` or an exporter.

Exporters (``torch.onnx.export``, ``torch.export``) record the ops a forward pass runs; the
deformable attention then takes its gather formulation
(:mod:`~evstereo.models.ops.ms_deform_attn_gather`), which lowers to a few ONNX nodes, instead of the
eager paths (numba kernels, ``embedding_bag`` with a custom backward) that export slowly or not at
all.
"""

from __future__ import annotations

import contextlib

import torch

_export_mode = False


@contextlib.contextmanager
def export_mode():
    """Within this block every operator takes its export formulation, eager calls included."""
    global _export_mode
    saved, _export_mode = _export_mode, True
    try:
        yield
    finally:
        _export_mode = saved


def exporting() -> bool:
    """True inside :func:`export_mode` and while ``torch.onnx.export`` or ``torch.export`` traces."""
    return _export_mode or torch.onnx.is_in_onnx_export() or torch.compiler.is_exporting()
