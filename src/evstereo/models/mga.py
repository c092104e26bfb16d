"""Motion-guided attention (MGA, paper Eq. 10-15): a deformable-attention encoder over six levels.

The three FPN levels ``F^f_l`` and their motion-weighted copies ``F^m_l = F^f_l * M_l`` (Eq. 10; the
motion confidence map area-averaged to each level's size) form six levels of tokens, each with a
sine position embedding and a learned level embedding. Deformable encoder layers (Eq. 11-15,
Deformable DETR): post-norm, multi-scale deformable self-attention with ``P`` points per level and
head, then a two-layer FFN with a residual connection. The outputs of the last three levels (the
``F^m`` ones) replace the features; the first three are dropped. Because they are dropped, the last
layer computes only the queries of the kept levels (every level is still read as a value).

The constants of a level geometry (position embeddings, reference points, inverse level sizes) are
built once per (sizes, device, dtype) and kept (:func:`level_constants`): a forward pass copies
nothing from the host, so on a GPU it queues its kernels without waiting.
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.utils.checkpoint import checkpoint

from evstereo.models.ops import ms_deform_attn
from evstereo.models.ops.export import exporting
from evstereo.models.ops.ms_deform_attn import fused_inference_applies, ms_deform_attn_from_logits

POSITION_TEMPERATURE = 10000.0


def sine_position_embedding(height: int, width: int, channels: int, device=None, dtype=None) -> torch.Tensor:
    """DETR's normalised sine embedding of a ``height x width`` grid: (H * W, channels).

    The first half of the channels encodes y, the second x; within each half, sines and cosines of
    the normalised coordinate ``2 pi (i + 0.5) / size`` alternate over geometric frequencies.
    """
    half = channels // 2
    frequencies = POSITION_TEMPERATURE ** (
        2 * (torch.arange(half, device=device, dtype=torch.float64) // 2) / half
    )

    def encode(size: int) -> torch.Tensor:
        coordinate = (torch.arange(size, device=device, dtype=torch.float64) + 0.5) / size * 2 * math.pi
        phase = coordinate[:, None] / frequencies
        return torch.where(torch.arange(half, device=device) % 2 == 0, phase.sin(), phase.cos())

    y = encode(height)[:, None, :].expand(height, width, half)
    x = encode(width)[None, :, :].expand(height, width, half)
    return torch.cat((y, x), dim=-1).reshape(height * width, channels).to(dtype or torch.get_default_dtype())


def softmax_last_dim(x: torch.Tensor) -> torch.Tensor:
    """``x.softmax(-1)`` written out (exp, sum, multiply): 3x faster forward and backward on the CPU
    over the few (12-32) weights of a head, where PyTorch's kernel is slow for short rows.

    The maximum is subtracted for range only; it carries no gradient (a softmax does not depend
    on a shift of its inputs).
    """
    e = (x - x.detach().amax(-1, keepdim=True)).exp()
    return e * e.sum(-1, keepdim=True).reciprocal()


def reference_points(height: int, width: int, device=None, dtype=None) -> torch.Tensor:
    """Pixel centres of a ``height x width`` grid, normalised ``(x, y)`` in [0, 1]: (H * W, 2)."""
    y = (torch.arange(height, device=device, dtype=dtype) + 0.5) / height
    x = (torch.arange(width, device=device, dtype=dtype) + 0.5) / width
    return torch.stack(torch.meshgrid(x, y, indexing="xy"), dim=-1).reshape(height * width, 2)


def build_level_constants(
    shapes: tuple[tuple[int, int], ...], channels: int, device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The sine position embeddings (S, channels), reference points (S, 2) and inverse sizes
    (2, L) (``1 / W_l`` then ``1 / H_l``) of levels of ``shapes``, on ``device``."""
    positions = torch.cat([sine_position_embedding(h, w, channels, device, dtype) for h, w in shapes])
    references = torch.cat([reference_points(h, w, device, dtype) for h, w in shapes])
    inverse = torch.tensor([[1 / w for _, w in shapes], [1 / h for h, _ in shapes]], dtype=dtype)
    return positions, references, inverse.to(device)


@functools.lru_cache(maxsize=32)
def _kept_level_constants(shapes, channels, device, dtype):
    # Outside inference mode even when first asked for inside it, so that training can use them later.
    with torch.inference_mode(False), torch.no_grad():
        return build_level_constants(shapes, channels, device, dtype)


def eager() -> bool:
    """Whether this call runs eagerly: neither a tracer, an exporter nor ``torch.compile`` records it
    (they record how constants are built; only eager calls keep them)."""
    return not (torch.compiler.is_compiling() or torch.jit.is_tracing() or exporting())


def level_constants(
    shapes: tuple[tuple[int, int], ...], channels: int, device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`build_level_constants`, built once per (sizes, device, dtype) and kept in eager mode.
    Do not modify them in place: they are shared."""
    if eager():
        return _kept_level_constants(shapes, channels, device, dtype)
    return build_level_constants(shapes, channels, device, dtype)


class MultiScaleDeformableAttention(nn.Module):
    """Deformable DETR's attention: queries (B, Q, C), their reference points (Q, 2), values (B, S, C).

    Sampling offsets and attention weights are linear in the query (Eq. 13); offsets are in pixels of
    each level (divided by its width and height); weights are a softmax over the ``L * P`` samples of
    a head. Initialisation as Deformable DETR: zero weights, offset biases on a ring per head. The
    offset channels are ordered (axis, head, level, point), so that the x and the y offsets of all
    samples are contiguous (cheaper to turn into locations and to sample).
    """

    def __init__(self, channels: int, levels: int, heads: int, points: int):
        super().__init__()
        self.levels, self.heads, self.points = levels, heads, points
        self.sampling_offsets = nn.Linear(channels, heads * levels * points * 2)
        self.attention_weights = nn.Linear(channels, heads * levels * points)
        self.value_proj = nn.Linear(channels, channels)
        self.output_proj = nn.Linear(channels, channels)
        nn.init.zeros_(self.sampling_offsets.weight)
        angles = torch.arange(heads, dtype=torch.float32) * (2 * math.pi / heads)
        ring = torch.stack((angles.cos(), angles.sin()), dim=-1)
        ring = ring / ring.abs().max(dim=-1, keepdim=True).values
        distances = torch.arange(1, points + 1, dtype=torch.float32).view(1, 1, points, 1)
        bias = (ring.view(heads, 1, 1, 2) * distances).expand(-1, levels, -1, -1)
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(bias.permute(3, 0, 1, 2).flatten())
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        for linear in (self.value_proj, self.output_proj):
            nn.init.xavier_uniform_(linear.weight)
            nn.init.zeros_(linear.bias)

    def forward(
        self,
        queries: torch.Tensor,
        references: torch.Tensor,
        values: torch.Tensor,
        spatial_shapes: list[tuple[int, int]],
    ) -> torch.Tensor:
        b, q, c = queries.shape
        heads, levels, points = self.heads, self.levels, self.points
        value = self.value_proj(values).view(b, values.shape[1], heads, c // heads)
        offsets = self.sampling_offsets(queries)
        inverse_size = level_constants(tuple(spatial_shapes), c, queries.device, offsets.dtype)[2]
        logits = self.attention_weights(queries)
        if fused_inference_applies(value, offsets, logits, references):
            sampled = ms_deform_attn_from_logits(
                value, spatial_shapes, references, offsets, inverse_size, logits
            )
            return self.output_proj(sampled)
        offsets = offsets.view(b, q, 2, heads * levels * points)
        inverse_size = inverse_size.view(2, 1, levels, 1).expand(2, heads, levels, points)
        locations = torch.addcmul(references.view(1, q, 2, 1), offsets, inverse_size.reshape(2, -1))
        locations = locations.view(b, q, 2, heads, levels, points).permute(0, 1, 3, 4, 5, 2)
        weights = logits.view(b, q, heads, levels * points)
        weights = softmax_last_dim(weights).view(b, q, heads, levels, points)
        return self.output_proj(ms_deform_attn(value, spatial_shapes, locations, weights))


class DeformableEncoderLayer(nn.Module):
    """Eq. 11-12, post-norm: x = LN(x + Attn(x + pos)); x = LN(x + FFN(x)). (B, Q, C) -> (B, Q, C)."""

    def __init__(
        self, channels: int, ffn_channels: int, levels: int, heads: int, points: int, dropout: float
    ):
        super().__init__()
        self.attention = MultiScaleDeformableAttention(channels, levels, heads, points)
        self.norm1 = nn.LayerNorm(channels)
        self.ffn = nn.Sequential(
            nn.Linear(channels, ffn_channels),
            nn.ReLU(inplace=True),
            nn.Dropout(dropout),
            nn.Linear(ffn_channels, channels),
        )
        for linear in (self.ffn[0], self.ffn[3]):
            nn.init.xavier_uniform_(linear.weight)
            nn.init.zeros_(linear.bias)
        self.norm2 = nn.LayerNorm(channels)
        self.dropout = nn.Dropout(dropout)

    def forward(self, queries, positions, references, values, spatial_shapes):
        """Queries (B, Q, C) with positions (1, Q, C) and references (Q, 2) attend to values (B, S, C)."""
        x = self.norm1(
            queries + self.dropout(self.attention(queries + positions, references, values, spatial_shapes))
        )
        return self.norm2(x + self.dropout(self.ffn(x)))


class MotionGuidedAttention(nn.Module):
    """Three feature levels (B, C, H_l, W_l) and the motion map (B, 1, H, W) -> three levels, same shapes.

    ``checkpoint_layers``: in training, each encoder layer keeps only its inputs for backward and
    runs again there (``torch.utils.checkpoint``, non-reentrant, dropout masks replayed).
    """

    NUM_SCALES = 3

    def __init__(
        self,
        channels: int,
        layers: int,
        heads: int,
        points: int,
        ffn_channels: int,
        dropout: float,
        checkpoint_layers: bool = False,
    ):
        super().__init__()
        self.checkpoint_layers = checkpoint_layers
        levels = 2 * self.NUM_SCALES
        self.level_embedding = nn.Parameter(torch.empty(levels, channels))
        nn.init.normal_(self.level_embedding)
        self.layers = nn.ModuleList(
            DeformableEncoderLayer(channels, ffn_channels, levels, heads, points, dropout)
            for _ in range(layers)
        )

    def forward(self, features: list[torch.Tensor], motion: torch.Tensor) -> list[torch.Tensor]:
        b, c = features[0].shape[:2]
        masked = [f * F.adaptive_avg_pool2d(motion, f.shape[-2:]) for f in features]
        levels = features + masked
        shapes = [tuple(x.shape[-2:]) for x in levels]
        tokens = torch.cat([x.flatten(2).transpose(1, 2) for x in levels], dim=1)
        sines, references, _ = level_constants(tuple(shapes), c, tokens.device, tokens.dtype)
        sizes = [h * w for h, w in shapes]
        positions = torch.cat(
            [part + self.level_embedding[i] for i, part in enumerate(sines.split(sizes))]
        ).unsqueeze(0)

        for layer in self.layers[:-1]:
            tokens = self._run(layer, tokens, positions, references, tokens, shapes)
        kept = slice(sum(sizes[: self.NUM_SCALES]), tokens.shape[1])
        kept_tokens = self._run(
            self.layers[-1], tokens[:, kept], positions[:, kept], references[kept], tokens, shapes
        )

        kept_shapes = shapes[self.NUM_SCALES :]
        parts = kept_tokens.split([h * w for h, w in kept_shapes], dim=1)
        return [part.transpose(1, 2).reshape(b, c, h, w) for part, (h, w) in zip(parts, kept_shapes)]

    def _run(self, layer, queries, positions, references, values, shapes) -> torch.Tensor:
        if self.checkpoint_layers and self.training and torch.is_grad_enabled():
            return checkpoint(layer, queries, positions, references, values, shapes, use_reentrant=False)
        return layer(queries, positions, references, values, shapes)
