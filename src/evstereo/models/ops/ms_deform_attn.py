"""Multi-scale deformable attention (Deformable DETR): compiled CPU kernels and a plain-PyTorch path.

On the CPU (eager mode and ``torch.compile``) the work goes to the numba kernels of
:mod:`ms_deform_attn_cpu`: one loop over the samples of each (item, head) plane, forward and
backward, without temporaries; they are the operators ``evstereo::ms_deform_attn`` and
``evstereo::ms_deform_attn_backward`` (``torch.library``), so ``torch.compile`` calls them without
a graph break. While exporting (:mod:`~evstereo.models.ops.export`) it takes the gather formulation
of :mod:`ms_deform_attn_gather`. Elsewhere (CUDA, tracing) it takes the PyTorch path described
next; all three are tested against an explicit loop or against each other.

Each query, in each head, reads ``P`` points on each of ``L`` feature levels by bilinear interpolation
and sums them with its attention weights. The straightforward formulation (one ``grid_sample`` per
level, then a stack of all samples, weighted and summed) holds ``N * Lq * M * L * P * Dh`` values at
once. Here the forward pass folds the attention weights into the four bilinear corner weights and
every (query, head) gathers its ``L * P * 4`` weighted rows from a channel-last value table with one
``embedding_bag`` per chunk of queries. The table holds every level with a one-pixel border of
zeros, so a sample outside its level needs no mask: its coordinates are clamped into the border.

The backward pass goes level by level and chunk by chunk through PyTorch's native bilinear sampling
kernels: ``grid_sampler_2d_backward`` with the upstream gradient scaled by the attention weights
gives the gradients of the values and of the sampling locations, and the recomputed samples give
those of the attention weights. Nothing per-sample is kept between the two passes.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from evstereo.models.ops import ms_deform_attn_cpu
from evstereo.models.ops.compiled import kernels_apply
from evstereo.models.ops.export import exporting
from evstereo.models.ops.ms_deform_attn_gather import ms_deform_attn_gather

#: Queries handled at once on the CPU: keeps the per-chunk index and weight tensors
#: (``chunk * M * L * P * 4`` entries) within the CPU caches without too many calls.
DEFAULT_QUERIES_PER_CHUNK = 4096
#: Samples (query x head x level x point) per chunk on a GPU: about 200 MB of per-chunk index and
#: weight tensors, so that a chunk is a few large kernels instead of many small launches.
GPU_SAMPLES_PER_CHUNK = 2**22
IMPLEMENTATIONS = ("auto", "compiled", "pytorch", "gather")
_BILINEAR, _ZEROS = 0, 0  # grid_sampler_2d_backward's interpolation and padding codes


def queries_per_chunk_for(device: torch.device, heads: int, levels: int, points: int) -> int:
    """The PyTorch path's queries per chunk on ``device``: :data:`DEFAULT_QUERIES_PER_CHUNK` on the
    CPU (cache-sized), :data:`GPU_SAMPLES_PER_CHUNK` samples' worth (and at least as many) elsewhere.

    >>> queries_per_chunk_for(torch.device("cpu"), 8, 6, 4), queries_per_chunk_for(torch.device("cuda"), 8, 6, 4)
    (4096, 21845)
    """
    if device.type == "cpu":
        return DEFAULT_QUERIES_PER_CHUNK
    return max(DEFAULT_QUERIES_PER_CHUNK, GPU_SAMPLES_PER_CHUNK // (heads * levels * points))


def ms_deform_attn(
    value: torch.Tensor,
    spatial_shapes: Sequence[tuple[int, int]],
    sampling_locations: torch.Tensor,
    attention_weights: torch.Tensor,
    queries_per_chunk: int | None = None,
    implementation: str = "auto",
) -> torch.Tensor:
    """Sum, per query and head, of bilinear samples of ``value`` weighted by ``attention_weights``.

    Args:
        value: (N, S, M, Dh), the ``L`` levels flattened row-major one after the other,
            ``S = sum(H_l * W_l)``; ``M`` heads of ``Dh`` channels.
        spatial_shapes: ``L`` pairs ``(H_l, W_l)``, in the order the levels appear in ``value``.
        sampling_locations: (N, Lq, M, L, P, 2), ``(x, y)`` normalised to [0, 1] over each level:
            ``(0, 0)`` is the top-left corner of the top-left pixel, pixel centres lie at
            ``((i + 0.5) / W_l, (j + 0.5) / H_l)``. Points outside read zeros.
        attention_weights: (N, Lq, M, L, P).
        queries_per_chunk: queries per gather call of the PyTorch path (memory / speed trade-off
            only); ``None``: :func:`queries_per_chunk_for` the device.
        implementation: ``"compiled"`` (numba kernels, CPU only), ``"pytorch"`` (``embedding_bag``
            and ``grid_sample`` backward, any device, traceable), ``"gather"`` (plain gathers and
            autograd, what exports to ONNX) or ``"auto"``: gather while exporting, else compiled for
            eager CPU calls, PyTorch on other devices and while tracing, scripting or compiling.

    Returns:
        (N, Lq, M * Dh), heads concatenated, in ``value``'s dtype; differentiable in ``value``,
        ``sampling_locations`` and ``attention_weights``. Half-precision inputs are computed in
        float32: sampling coordinates need its precision.
    """
    n, s, heads, head_dim = value.shape
    _, num_queries, _, levels, points, _ = sampling_locations.shape
    spatial_shapes = tuple((int(h), int(w)) for h, w in spatial_shapes)
    if len(spatial_shapes) != levels:
        raise ValueError(f"{len(spatial_shapes)} spatial shapes for {levels} levels of sampling locations")
    if sum(h * w for h, w in spatial_shapes) != s:
        raise ValueError(f"spatial shapes {list(spatial_shapes)} do not add up to the {s} values")
    if attention_weights.shape != sampling_locations.shape[:-1]:
        raise ValueError(
            f"attention weights {tuple(attention_weights.shape)} do not match sampling locations "
            f"{tuple(sampling_locations.shape)}"
        )
    if queries_per_chunk is None:
        queries_per_chunk = queries_per_chunk_for(value.device, heads, levels, points)
    if queries_per_chunk < 1:
        raise ValueError(f"queries_per_chunk must be >= 1, got {queries_per_chunk}")
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(
            f"implementation must be one of {', '.join(IMPLEMENTATIONS)}, got {implementation!r}"
        )
    compute_dtype = torch.float32 if value.dtype in (torch.float16, torch.bfloat16) else value.dtype
    inputs = [t.to(compute_dtype) for t in (value, sampling_locations, attention_weights)]
    if implementation == "auto":
        if exporting():
            implementation = "gather"
        else:
            implementation = "compiled" if kernels_apply(*inputs) else "pytorch"
    elif implementation == "compiled" and not kernels_apply(*inputs):
        raise ValueError(f"the compiled implementation takes eager CPU tensors, not {value.device} ones")
    if implementation == "compiled":
        level_shapes = [int(size) for shape in spatial_shapes for size in shape]
        out = _compiled_attention(inputs[0], level_shapes, *inputs[1:])[0]
    elif implementation == "gather":
        out = ms_deform_attn_gather(inputs[0], spatial_shapes, *inputs[1:])
    else:
        layout = _Layout(
            spatial_shapes, heads, points, num_queries, queries_per_chunk, value.device, compute_dtype
        )
        out = _DeformableAttention.apply(*inputs, layout)
    return out.view(n, num_queries, heads * head_dim).to(value.dtype)


def fused_inference_applies(*tensors: torch.Tensor) -> bool:
    """Whether :func:`ms_deform_attn_from_logits` can take these tensors: eager CPU float32/64
    tensors that need no gradient."""
    needs_grad = torch.is_grad_enabled() and any(t.requires_grad for t in tensors)
    return not needs_grad and not torch.compiler.is_compiling() and kernels_apply(*tensors)


def ms_deform_attn_from_logits(
    value: torch.Tensor,
    spatial_shapes: Sequence[tuple[int, int]],
    references: torch.Tensor,
    offsets: torch.Tensor,
    inverse_sizes: torch.Tensor,
    logits: torch.Tensor,
) -> torch.Tensor:
    """:func:`ms_deform_attn` for inference (see :func:`fused_inference_applies`), from the network's
    raw outputs: the sampling location of each sample is ``references + offsets * inverse_sizes``
    and its weight the softmax of its head's logits, both made in the kernel's loop.

    Args:
        value: (N, S, M, Dh).
        spatial_shapes: ``L`` pairs ``(H_l, W_l)``.
        references: (Lq, 2), ``(x, y)`` in [0, 1].
        offsets: (N, Lq, 2 * M * L * P) in pixels, ordered (axis, head, level, point).
        inverse_sizes: (2, L): ``1 / W_l`` then ``1 / H_l``.
        logits: (N, Lq, M * L * P), ordered (head, level, point).

    Returns:
        (N, Lq, M * Dh), as :func:`ms_deform_attn` of the same locations and weights.
    """
    n, _, heads, head_dim = value.shape
    shapes, starts = _levels([int(size) for shape in spatial_shapes for size in shape])
    planes = value.detach().transpose(1, 2).contiguous()
    out = ms_deform_attn_cpu.forward_from_logits(
        planes, shapes, starts, references, offsets, inverse_sizes, logits
    )
    return out.view(n, logits.shape[1], heads * head_dim)


def _levels(level_shapes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat ``[H_0, W_0, H_1, W_1, ...]`` -> the kernels' level shapes (L, 2) and starts (L,), int64."""
    shapes = np.asarray(level_shapes, dtype=np.int64).reshape(-1, 2)
    return shapes, np.concatenate(([0], np.cumsum(shapes[:, 0] * shapes[:, 1])[:-1]))


@torch.library.custom_op("evstereo::ms_deform_attn", mutates_args=())
def _compiled_attention(
    value: torch.Tensor, level_shapes: list[int], locations: torch.Tensor, weights: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The numba forward kernel: value (N, S, M, Dh), flat level shapes, locations, weights ->
    the output (N, Lq, M, Dh) and the values by plane (N, M, S, Dh) that the backward reads."""
    planes = value.detach().transpose(1, 2).contiguous()
    out = ms_deform_attn_cpu.forward(planes, *_levels(level_shapes), locations, weights)
    return out, planes


@_compiled_attention.register_fake
def _(value, level_shapes, locations, weights):
    n, s, heads, head_dim = value.shape
    return weights.new_empty((n, weights.shape[1], heads, head_dim)), value.new_empty((n, heads, s, head_dim))


@torch.library.custom_op("evstereo::ms_deform_attn_backward", mutates_args=())
def _compiled_attention_backward(
    planes: torch.Tensor,
    level_shapes: list[int],
    locations: torch.Tensor,
    weights: torch.Tensor,
    grad_out: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The numba backward kernel: the gradients of the planes (N, M, S, Dh), locations and weights."""
    return ms_deform_attn_cpu.backward(
        planes, *_levels(level_shapes), locations, weights, grad_out.detach().contiguous()
    )


@_compiled_attention_backward.register_fake
def _(planes, level_shapes, locations, weights, grad_out):
    # contiguous, as the kernel's (whatever the strides of the inputs)
    return (
        planes.new_empty(planes.shape),
        locations.new_empty(locations.shape),
        weights.new_empty(weights.shape),
    )


def _attention_setup(ctx, inputs, output):
    _, ctx.level_shapes, locations, weights = inputs
    ctx.save_for_backward(output[1], locations, weights)
    ctx.mark_non_differentiable(output[1])


def _attention_grad(ctx, grad_out, _grad_planes):
    planes, locations, weights = ctx.saved_tensors
    grad_planes, grad_locations, grad_weights = _compiled_attention_backward(
        planes, ctx.level_shapes, locations, weights, grad_out
    )
    return grad_planes.transpose(1, 2), None, grad_locations, grad_weights


_compiled_attention.register_autograd(_attention_grad, setup_context=_attention_setup)


def _bordered_table(value: torch.Tensor, spatial_shapes: Sequence[tuple[int, int]]) -> torch.Tensor:
    """(N, S, M, Dh) -> (N * S' * M, Dh): each level with a zero border of one pixel, heads innermost.

    Row ``((n * S' + start'_l + (y + 1) * (W_l + 2) + x + 1) * M + m`` holds head ``m`` of pixel
    ``(x, y)`` of level ``l``, where ``S' = sum((H_l + 2) * (W_l + 2))`` and ``start'_l`` sums the
    bordered sizes before ``l``. The heads of one pixel are adjacent: the heads of a query read
    neighbouring rows.
    """
    n, _, heads, head_dim = value.shape
    levels = []
    for level, (h, w) in zip(value.split([h * w for h, w in spatial_shapes], dim=1), spatial_shapes):
        grid = level.view(n, h, w, heads * head_dim)
        levels.append(F.pad(grid, (0, 0, 1, 1, 1, 1)).reshape(n, (h + 2) * (w + 2), heads * head_dim))
    return torch.cat(levels, dim=1).reshape(-1, head_dim)


def _level_geometry(
    spatial_shapes: tuple[tuple[int, int], ...], heads: int, points: int, device: torch.device, dtype
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """Per-(level, point) width, height (``dtype``), table row step and first row (int64), each
    (L, P), and the table rows of one item."""
    starts = [0]
    for h, w in spatial_shapes:
        starts.append(starts[-1] + (h + 2) * (w + 2))
    rows_per_item = starts.pop() * heads
    widths = [w for _, w in spatial_shapes]
    heights = [h for h, _ in spatial_shapes]

    def per_sample(values, dtype):
        column = torch.tensor(values, dtype=dtype).view(len(values), 1)
        return column.expand(len(values), points).contiguous().to(device)

    return (
        per_sample(widths, dtype),
        per_sample(heights, dtype),
        per_sample([(w + 2) * heads for w in widths], torch.long),
        per_sample([start * heads for start in starts], torch.long),
        rows_per_item,
    )


@functools.lru_cache(maxsize=64)
def _kept_level_geometry(spatial_shapes, heads, points, device, dtype):
    """:func:`_level_geometry` built once per geometry and device (no host copy per eager call)."""
    with torch.inference_mode(False), torch.no_grad():
        return _level_geometry(spatial_shapes, heads, points, device, dtype)


class _Layout:
    """Level geometry and query chunking; where the samples of a chunk fall in the bordered table.

    The per-(level, point) constants are materialised at the full (L, P) shape, so that the
    elementwise work over (Q, M, L, P) runs on contiguous rows of ``L * P``.
    """

    def __init__(self, spatial_shapes, heads, points, queries_per_item, queries_per_chunk, device, dtype):
        self.spatial_shapes = spatial_shapes
        self.heads = heads
        self.queries_per_item = queries_per_item
        self.queries_per_chunk = queries_per_chunk
        eager = not (torch.compiler.is_compiling() or torch.jit.is_tracing() or exporting())
        geometry = _kept_level_geometry if eager else _level_geometry
        self.width, self.height, self.row_step, self.start, self.rows_per_item = geometry(
            tuple(spatial_shapes), heads, points, device, dtype
        )

    def chunks(self, total: int):
        for start in range(0, total, self.queries_per_chunk):
            yield start, min(start + self.queries_per_chunk, total)

    def corners(self, locations: torch.Tensor, first_query: int):
        """The four bilinear corners of every sample of a chunk of queries.

        Args:
            locations: (Q, M, L, P, 2) normalised ``(x, y)`` of the flattened queries
                ``first_query, first_query + 1, ...`` (item ``n`` owns ``n * Lq ... (n + 1) * Lq - 1``).

        Returns:
            The table rows (int64) of the corners (y0, x0), (y0, x1), (y1, x0), (y1, x1), each
            (Q, M, L, P), and ``fx, fy`` (Q, M, L, P), the position of the sample within its cell.
        """
        queries, heads = locations.shape[:2]
        x, fx = self._axis(locations[..., 0], self.width)
        y, fy = self._axis(locations[..., 1], self.height)
        item = (
            torch.arange(first_query, first_query + queries, device=locations.device) // self.queries_per_item
        )
        head = torch.arange(heads, device=locations.device)
        first_row = (item.view(queries, 1) * self.rows_per_item + head).view(queries, heads, 1, 1)
        top_left = y.mul_(self.row_step).add_(x.mul_(heads)).add_(self.start).add_(first_row)
        top_right = top_left + heads
        return (top_left, top_right, top_left + self.row_step, top_right + self.row_step), fx, fy

    @staticmethod
    def _axis(coordinate: torch.Tensor, size: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bordered cell index (int64) and position in the cell of one normalised coordinate (Q, M, L, P).

        In bordered coordinates the level spans [1, size] and the zero border sits at 0 and size + 1;
        a corner never leaves the border, and weight 1 lands on the border beyond it.
        """
        bordered = torch.addcmul(torch.full_like(size, 0.5), coordinate, size).clamp_(min=0)
        bordered = torch.minimum(bordered, size + 1, out=bordered)
        low = torch.minimum(bordered.floor(), size)
        return low.long(), bordered.sub_(low)


def _corner_weights(fx: torch.Tensor, fy: torch.Tensor, weight: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """The four bilinear corner weights (order of :meth:`_Layout.corners`) times ``weight``, each (Q, M, L, P)."""
    lower = weight * fy
    upper = weight - lower
    upper_right = upper * fx
    lower_right = lower * fx
    return upper.sub_(upper_right), upper_right, lower.sub_(lower_right), lower_right


def _per_head(x: torch.Tensor) -> torch.Tensor:
    """(N, Q, M, ...) -> (N * M, Q, ...): grid_sample's batch of (item, head) planes."""
    return x.transpose(1, 2).flatten(0, 1)


class _DeformableAttention(torch.autograd.Function):
    """(value (N, S, M, Dh), locations (N, Lq, M, L, P, 2), weights (N, Lq, M, L, P)) -> (N * Lq, M * Dh)."""

    @staticmethod
    def forward(ctx, value, locations, weights, layout):
        ctx.save_for_backward(value, locations, weights)
        ctx.layout = layout
        table = _bordered_table(value, layout.spatial_shapes)
        n, q, heads, levels, points = weights.shape
        locations = locations.reshape(n * q, heads, levels, points, 2)
        weights = weights.reshape(n * q, heads, levels, points)
        bag = levels * points
        out = table.new_empty(n * q, heads * table.shape[1])
        for start, stop in layout.chunks(n * q):
            corners, fx, fy = layout.corners(locations[start:stop], start)
            gathered = None
            for index, weight in zip(corners, _corner_weights(fx, fy, weights[start:stop])):
                part = F.embedding_bag(
                    index.view(-1, bag), table, per_sample_weights=weight.view(-1, bag), mode="sum"
                )
                gathered = part if gathered is None else gathered.add_(part)
            out[start:stop] = gathered.view(stop - start, -1)
        return out

    @staticmethod
    def backward(ctx, grad_out):
        value, locations, weights = ctx.saved_tensors
        layout = ctx.layout
        need_value, need_locations, need_weights = ctx.needs_input_grad[:3]
        n, q, heads, levels, points = weights.shape
        head_dim = value.shape[-1]
        grad_out = grad_out.view(n, q, heads, head_dim)
        grad_locations = torch.empty_like(locations) if need_locations else None
        grad_weights = torch.empty_like(weights) if need_weights else None
        grad_levels = []
        sizes = [h * w for h, w in layout.spatial_shapes]
        for level, ((h, w), part) in enumerate(zip(layout.spatial_shapes, value.split(sizes, dim=1))):
            planes = part.permute(0, 2, 3, 1).reshape(n * heads, head_dim, h, w)
            grad_planes = None
            for start, stop in layout.chunks(q):
                chunk = stop - start
                grid = _per_head(2 * locations[:, start:stop, :, level] - 1)
                grad = grad_out[:, start:stop].permute(0, 2, 3, 1).reshape(n * heads, head_dim, chunk, 1)
                if need_value or need_locations:
                    weight = _per_head(weights[:, start:stop, :, level]).unsqueeze(1)
                    grad_planes_chunk, grad_grid = torch.ops.aten.grid_sampler_2d_backward(
                        grad * weight, planes, grid, _BILINEAR, _ZEROS, False, [need_value, need_locations]
                    )
                    if need_value:
                        grad_planes = grad_planes_chunk if start == 0 else grad_planes.add_(grad_planes_chunk)
                    if need_locations:
                        grad_grid = 2 * grad_grid.view(n, heads, chunk, points, 2)
                        grad_locations[:, start:stop, :, level] = grad_grid.transpose(1, 2)
                if need_weights:
                    samples = F.grid_sample(
                        planes, grid, mode="bilinear", padding_mode="zeros", align_corners=False
                    )
                    grad_weight = (samples * grad).sum(1).view(n, heads, chunk, points)
                    grad_weights[:, start:stop, :, level] = grad_weight.transpose(1, 2)
            if need_value:
                grad_levels.append(grad_planes.view(n, heads, head_dim, h * w).permute(0, 3, 1, 2))
        grad_value = torch.cat(grad_levels, dim=1) if need_value else None
        return grad_value, grad_locations, grad_weights, None
