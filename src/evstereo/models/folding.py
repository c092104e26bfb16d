"""BatchNorm folded into the convolution before it, for inference.

In eval mode a BatchNorm is an affine map per channel, so a convolution followed by one equals a
convolution with scaled weights and a bias: folding removes one pass over every feature map it
follows. Only pairs inside one ``nn.Sequential`` are folded (every ``conv -> BatchNorm`` of the
network is built that way); the BatchNorm becomes an ``nn.Identity``.
"""

from __future__ import annotations

import torch
import torch.nn as nn
from torch.nn.utils.fusion import fuse_conv_bn_eval


def fold_batchnorm(model: nn.Module) -> int:
    """Fold, in place, every ``nn.Conv2d -> nn.BatchNorm2d`` pair of ``model`` (in eval mode).

    The folded convolutions keep the memory format of the weights they replace. Returns how many
    pairs were folded.

    Raises:
        ValueError: ``model`` or one of its modules is in training mode (BatchNorms use batch
            statistics there).
    """
    if any(module.training for module in model.modules()):
        raise ValueError(
            "fold_batchnorm needs a model in eval mode: in training BatchNorm uses batch statistics"
        )
    folded = 0
    for container in model.modules():
        if type(container) is not nn.Sequential:  # a subclass may have its own forward
            continue
        names = list(container._modules)
        for first, second in zip(names, names[1:]):
            conv, norm = container._modules[first], container._modules[second]
            if type(conv) is nn.Conv2d and type(norm) is nn.BatchNorm2d and norm.track_running_stats:
                channels_last = conv.weight.is_contiguous(memory_format=torch.channels_last)
                fused = fuse_conv_bn_eval(conv, norm)
                if channels_last:
                    fused = fused.to(memory_format=torch.channels_last)
                container._modules[first] = fused
                container._modules[second] = nn.Identity()
                folded += 1
    return folded
