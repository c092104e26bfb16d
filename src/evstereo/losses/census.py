"""Left-right consistency census loss on the aggregated event frames (paper Eq. 19-21).

The census transform of Eq. 21 sums ``sgn(I(x + i, y + j) - I(x, y)) * 2^(|i| + |j|)`` over a
``(2k + 1) x (2k + 1)`` window. The sign's gradient is zero almost everywhere, which would make the
loss a constant for the optimiser; it is replaced by the smooth sign ``d / sqrt(d^2 + c)``. The
right frame is warped into the left view by the ground-truth disparity (Eq. 20) and the two census
images are compared with the Charbonnier penalty ``sqrt(diff^2 + eps^2)``, averaged over the pixels
whose whole window has valid ground truth and a source inside the right image.

On the CPU the census transform comes from compiled kernels (:mod:`census_cpu`), tested equal to
the shifted-copies formulation that serves every other case; they are the operators
``evstereo::census`` and ``evstereo::census_backward`` (``torch.library``), which ``torch.compile``
calls as they are.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from evstereo.losses import census_cpu
from evstereo.models.ops.compiled import kernels_apply
from evstereo.models.warp import warp_right_to_left


def smooth_sign(x: torch.Tensor, constant: float) -> torch.Tensor:
    """``x / sqrt(x^2 + c)``: -1 .. 1, differentiable, the sign as ``c -> 0``."""
    return x / torch.sqrt(x * x + constant)


def census_transform(image: torch.Tensor, radius: int, sign_constant: float) -> torch.Tensor:
    """Eq. 21 with a smooth sign: (B, 1, H, W) -> (B, 1, H, W); the border is replicated.

    Args:
        radius: ``k``, the window is ``(2k + 1) x (2k + 1)``.
        sign_constant: ``c`` of :func:`smooth_sign`.
    """
    if kernels_apply(image) and image.dim() == 4 and image.shape[1] == 1:
        return _census(image.contiguous(), radius, sign_constant)
    return shifted_census_transform(image, radius, sign_constant)


def shifted_census_transform(image: torch.Tensor, radius: int, sign_constant: float) -> torch.Tensor:
    """:func:`census_transform` in plain PyTorch, one shifted copy of the image per offset."""
    height, width = image.shape[-2:]
    padded = F.pad(image, (radius, radius, radius, radius), mode="replicate")
    code = torch.zeros_like(image)
    for i in range(-radius, radius + 1):
        for j in range(-radius, radius + 1):
            if i == 0 and j == 0:
                continue
            neighbour = padded[..., radius + j : radius + j + height, radius + i : radius + i + width]
            code = code + smooth_sign(neighbour - image, sign_constant) * 2.0 ** (abs(i) + abs(j))
    return code


def census_loss(
    left: torch.Tensor,
    right: torch.Tensor,
    disparity: torch.Tensor,
    valid: torch.Tensor,
    radius: int,
    sign_constant: float,
    eps: float,
) -> torch.Tensor:
    """Eq. 19-20: Charbonnier distance of the census codes of ``left`` and of ``right`` warped by ``disparity``.

    Args:
        left, right: (B, 1, H, W) frames (E_EAA).
        disparity: (B, 1, H, W) ground-truth disparity of the left view, pixels.
        valid: (B, 1, H, W) bool, where ``disparity`` may be used.
        radius, sign_constant: of :func:`census_transform`.
        eps: Charbonnier constant.

    Returns:
        0-dim mean over the usable pixels (zero when there is none).
    """
    warped, in_bounds = warp_right_to_left(right, torch.where(valid, disparity, 0), padding="zeros")
    usable = valid & in_bounds
    size = 2 * radius + 1
    # A pixel is usable only if its whole census window is (outside the image counts as unusable).
    unusable = F.pad((~usable).to(left.dtype), (radius, radius, radius, radius), value=1.0)
    usable = F.max_pool2d(unusable, size, stride=1) == 0
    difference = census_transform(left, radius, sign_constant) - census_transform(
        warped, radius, sign_constant
    )
    penalty = torch.sqrt(difference * difference + eps * eps)
    return torch.where(usable, penalty, 0).sum() / usable.sum().clamp(min=1)


@torch.library.custom_op("evstereo::census", mutates_args=())
def _census(image: torch.Tensor, radius: int, sign_constant: float) -> torch.Tensor:
    """(B, 1, H, W) contiguous -> (B, 1, H, W) census codes by the numba kernel of :mod:`census_cpu`."""
    return census_cpu.forward(image, radius, sign_constant)


@_census.register_fake
def _(image, radius, sign_constant):
    return torch.empty_like(image)


@torch.library.custom_op("evstereo::census_backward", mutates_args=())
def _census_backward(
    image: torch.Tensor, grad: torch.Tensor, radius: int, sign_constant: float
) -> torch.Tensor:
    """The gradient of :func:`_census` for ``grad`` (B, 1, H, W): (B, 1, H, W)."""
    return census_cpu.backward(image, grad.detach().contiguous(), radius, sign_constant)


@_census_backward.register_fake
def _(image, grad, radius, sign_constant):
    return torch.empty_like(image)


def _census_setup(ctx, inputs, output):
    ctx.save_for_backward(inputs[0])
    ctx.window = inputs[1:]


def _census_grad(ctx, grad):
    (image,) = ctx.saved_tensors
    return _census_backward(image, grad, *ctx.window), None, None


_census.register_autograd(_census_grad, setup_context=_census_setup)
