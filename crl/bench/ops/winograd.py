"""Winograd benchmark: crl::winograd_conv3x3 against the direct 3 x 3 convolution (oneDNN).

Cases: 3 x 3 stride-1 layers of the full-width DispFulNet at KITTI size (1 x C x H x W at
384 x 1280 input): the contracting conv3_1 ... conv6_1 and the decoder's iconv layers, whose
channel counts fall from 385 to 97. Baselines: F.conv2d on channels_last input (how crl
infer runs it) and on NCHW. The Winograd weights are transformed outside the timing, as a
layer keeps them. GFLOP/s count the direct convolution's 2 C K 9 flops per output pixel for
every row, so a Winograd row can pass the sgemm roofline: it does a quarter of those products.
"""

import torch
import torch.nn.functional as F

from crl.bench.common import Report
from crl.ops.winograd import winograd_weight

# (name, C in, K out, H, W) at a 384 x 1280 input.
LAYERS = (
    ("conv3_1", 256, 256, 48, 160),
    ("conv4_1", 512, 512, 24, 80),
    ("conv6_1", 1024, 1024, 6, 20),
    ("iconv3", 385, 128, 48, 160),
    ("iconv2", 193, 64, 96, 320),
    ("iconv1", 97, 32, 192, 640),
)


def run(report: Report) -> None:
    for name, channels, out_channels, height, width in LAYERS:
        x = torch.randn(1, channels, height, width)
        x_last = x.contiguous(memory_format=torch.channels_last)
        weight = torch.randn(out_channels, channels, 3, 3) * (2 / (9 * channels)) ** 0.5
        weight_last = weight.contiguous(memory_format=torch.channels_last)
        bias = torch.randn(out_channels)
        transformed = winograd_weight(weight)
        flops = 2 * 9 * channels * out_channels * height * width
        nbytes = 4 * (x.numel() + out_channels * height * width + weight.numel())
        with torch.no_grad():
            report.compare(
                f"{name}: 3x3 conv {channels}->{out_channels} at {height}x{width}, forward",
                lambda: torch.ops.crl.winograd_conv3x3(x_last, transformed, bias, 1, 1),
                {"F.conv2d channels_last": lambda: F.conv2d(x_last, weight_last, bias, padding=1),
                 "F.conv2d NCHW": lambda: F.conv2d(x, weight, bias, padding=1)},
                flops=flops, nbytes=nbytes, ours_name="crl winograd")
