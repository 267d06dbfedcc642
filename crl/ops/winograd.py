"""Winograd F(4x4, 3x3) convolution on the CPU: a 3 x 3, stride-1 convolution with 4x fewer
multiplications than the direct one, as `crl::winograd_conv3x3` (csrc/winograd.h).

It pays where both channel counts are large (the contracting layers of the full-width nets):
the products become 36 matrix products of tiles x C by C x K, and the transforms around them
cost per channel, not per channel pair. The result differs from `F.conv2d` by about 1e-5 of
the output's magnitude in float32. The backward is the direct convolution's (the same
function), so a net trains the same with it. docs/inference.md says where crl uses it.
"""

import torch
import torch.nn.functional as F
from torch import nn

from crl.ops import _extension  # noqa: F401  (registers torch.ops.crl.winograd_conv3x3)

# G of F(4x4, 3x3) (interpolation points 0, 1, -1, 2, -2, infinity): U = G g G^T.
_G = (
    (1 / 4, 0.0, 0.0),
    (-1 / 6, -1 / 6, -1 / 6),
    (-1 / 6, 1 / 6, -1 / 6),
    (1 / 24, 1 / 12, 1 / 6),
    (1 / 24, -1 / 12, 1 / 6),
    (0.0, 0.0, 1.0),
)
# Below these channel counts the direct convolution is faster on the CPUs measured: the
# transforms cost per channel, the saving per channel pair. Per layer on 2 AVX2 cores
# (docs/benchmarks.md): 193 -> 64 gains 1.25-1.35x, 97 -> 32 breaks even
# (0.92-1.01x), 32 -> 32 loses about 10%; the whole nets are no slower with 97 -> 32 included.
MIN_IN_CHANNELS, MIN_OUT_CHANNELS = 64, 32


def winograd_weight(weight: torch.Tensor) -> torch.Tensor:
    """K x C x 3 x 3 convolution weights -> U, 36 x C x K (position-major, as the op reads it).

    Computed in float64 and cast back, so U carries no more rounding than the weights.
    """
    if weight.dim() != 4 or tuple(weight.shape[2:]) != (3, 3):
        raise ValueError(f"winograd_weight: expected K x C x 3 x 3 weights, got {tuple(weight.shape)}")
    g = torch.tensor(_G, dtype=torch.float64, device=weight.device)
    u = g @ weight.detach().double() @ g.T  # K x C x 6 x 6
    return u.reshape(weight.shape[0], weight.shape[1], 36).permute(2, 1, 0).contiguous().to(weight.dtype)


class _WinogradConv2d(torch.autograd.Function):
    @staticmethod
    def forward(ctx, input, weight, bias, padding, transformed):
        ctx.save_for_backward(input, weight)
        ctx.padding, ctx.has_bias = padding, bias is not None
        return torch.ops.crl.winograd_conv3x3(input, transformed, bias, padding[0], padding[1])

    @staticmethod
    def backward(ctx, grad_output):
        input, weight = ctx.saved_tensors
        wants = ctx.needs_input_grad
        grad_input, grad_weight, grad_bias = torch.ops.aten.convolution_backward(
            grad_output, input, weight, [weight.shape[0]] if ctx.has_bias else None, [1, 1],
            list(ctx.padding), [1, 1], False, [0, 0], 1, [wants[0], wants[1], ctx.has_bias and wants[2]],
        )
        return grad_input, grad_weight, grad_bias, None, None


def winograd_conv2d(input, weight, bias=None, padding=(1, 1), transformed=None,
                    negative_slope=None) -> torch.Tensor:
    """`F.conv2d(input, weight, bias, 1, padding)` for 3 x 3 weights, by Winograd F(4x4, 3x3).

    CPU, float32 or float64. `transformed` is `winograd_weight(weight)` when the caller keeps
    it (a module whose weights do not change between calls); the output is channels_last.
    `negative_slope` applies a leaky ReLU to the output, inside the op's output transform
    when no gradient is needed, else as a separate op.
    """
    if transformed is None:
        transformed = winograd_weight(weight)
    needs_grad = torch.is_grad_enabled() and any(
        t is not None and t.requires_grad for t in (input, weight, bias))
    if negative_slope is not None and not needs_grad:
        return torch.ops.crl.winograd_conv3x3(input, transformed, bias, padding[0], padding[1],
                                              negative_slope)
    output = _WinogradConv2d.apply(input, weight, bias, tuple(padding), transformed)
    return output if negative_slope is None else F.leaky_relu(output, negative_slope)


@torch.library.register_fake("crl::winograd_conv3x3")
def _winograd_conv3x3_fake(input, transformed_weight, bias, pad_h, pad_w, negative_slope=None):
    shape = (input.shape[0], transformed_weight.shape[2], input.shape[2] + 2 * pad_h - 2,
             input.shape[3] + 2 * pad_w - 2)
    return input.new_empty(shape).contiguous(memory_format=torch.channels_last)


def suits_winograd(module: nn.Module) -> bool:
    """Whether a crl Convolution layer is one that Winograd F(4x4, 3x3) makes faster here."""
    return (
        getattr(module, "transposed", True) is False
        and tuple(module.kernel) == (3, 3)
        and tuple(module.stride) == (1, 1)
        and tuple(module.dilation) == (1, 1)
        and module.group == 1
        and module.in_channels >= MIN_IN_CHANNELS
        and module.out_channels >= MIN_OUT_CHANNELS
    )


def use_winograd(network: nn.Module, enabled: bool = True) -> int:
    """Switches every suited Convolution layer of `network` to Winograd (or back); returns how many.

    Layers run it on CPU float32/float64 inputs outside autocast; elsewhere (CUDA, bfloat16
    autocast, where the direct convolution is faster) they stay direct.
    """
    count = 0
    for module in network.modules():
        if hasattr(module, "winograd") and suits_winograd(module):
            module.winograd = enabled
            count += 1
    return count
