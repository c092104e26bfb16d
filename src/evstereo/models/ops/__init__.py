"""Plain-PyTorch deformable operators: modulated deformable convolution, multi-scale deformable attention."""

from evstereo.models.ops.deform_conv import ModulatedDeformConv2d, modulated_deform_conv2d
from evstereo.models.ops.export import export_mode
from evstereo.models.ops.ms_deform_attn import ms_deform_attn

__all__ = ["ModulatedDeformConv2d", "export_mode", "modulated_deform_conv2d", "ms_deform_attn"]
