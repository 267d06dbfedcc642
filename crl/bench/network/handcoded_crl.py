"""CRL (DispFulNet -> DispResNet, TEST phase) written out by hand as plain nn.Modules.

This is the yardstick for `crl bench net`: the same layers as prototxt/dispfulnet.prototxt
and prototxt/dispresnet.prototxt, called directly (nn.Conv2d, nn.ConvTranspose2d,
F.leaky_relu, torch.cat and the torch.ops.crl ops) instead of through CaffeNet's blob
dictionary. Submodules carry the layer names, so a CaffeNet's / Cascade's state_dict loads
unchanged (`load_caffenet_weights`) and both compute the same numbers. `divide` gives the
1/divide-width variant of the specs (crl.proto.narrow), for quick checks.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

import crl.ops

# Leaky ReLU slope after encoder convolutions and deconvolutions (DispNet, docs/conventions.md §3).
SLOPE = 0.1


def channels(divide):
    """Channel count of a layer in the 1/divide-width variant: what crl.proto.narrow does to
    the spec (every num_output > 1 divided; one-channel predictions and the 81 correlation
    channels stay)."""
    def count(full):
        if full % divide:
            raise ValueError(f"divide: expected a divisor of {full}, found {divide}")
        return full // divide
    return count


def conv(in_channels, out_channels, kernel, stride=1):
    """Caffe Convolution with `pad: kernel // 2`, as every conv of both specs has."""
    return nn.Conv2d(in_channels, out_channels, kernel, stride, kernel // 2)


def deconv(in_channels, out_channels):
    """Caffe Deconvolution k4 s2 p1: doubles both sides (the decoders' upsampling)."""
    return nn.ConvTranspose2d(in_channels, out_channels, 4, 2, 1)


def lrelu(x):
    return F.leaky_relu(x, SLOPE)


def merge(iconv, upconv, pr_up, x, skip, pr):
    """One decoder level: iconv(concat(skip, lrelu(upconv(x)), pr_up(pr)))."""
    return iconv(torch.cat((skip, lrelu(upconv(x)), pr_up(pr)), 1))


class MeanSubtraction(nn.Module):
    """The TEST-phase DataAugmentation layer: image N x 3 x H x W minus its stored (3,) mean."""

    def __init__(self):
        super().__init__()
        self.register_buffer("mean", torch.zeros(3))

    def forward(self, image):
        return image - self.mean.view(1, -1, 1, 1)


class HandDispFulNet(nn.Module):
    """Stage 1: left, right N x 3 x H x W -> pr_s1 N x 1 x H x W (H, W multiples of 64),
    clamped to >= 0 as the spec's clamp_pr_s1."""

    def __init__(self, divide=1):
        super().__init__()
        c = channels(divide)
        self.left_aug, self.right_aug = MeanSubtraction(), MeanSubtraction()
        self.conv1 = conv(3, c(64), 7, 2)
        self.conv2 = conv(c(64), c(128), 5, 2)
        self.conv_redir = conv(c(128), c(64), 1)
        self.conv3 = conv(c(64) + 81, c(256), 5, 2)
        self.conv3_1 = conv(c(256), c(256), 3)
        self.conv4 = conv(c(256), c(512), 3, 2)
        self.conv4_1 = conv(c(512), c(512), 3)
        self.conv5 = conv(c(512), c(512), 3, 2)
        self.conv5_1 = conv(c(512), c(512), 3)
        self.conv6 = conv(c(512), c(1024), 3, 2)
        self.conv6_1 = conv(c(1024), c(1024), 3)
        # Decoder levels 1/64 -> 1/2: prediction, feature deconv, prediction deconv, merge conv.
        self.pr_s1_64, self.deconv5 = conv(c(1024), 1, 3), deconv(c(1024), c(512))
        self.pr_s1_64_up = deconv(1, 1)
        self.iconv5 = conv(c(512) + c(512) + 1, c(512), 3)
        self.pr_s1_32, self.deconv4 = conv(c(512), 1, 3), deconv(c(512), c(256))
        self.pr_s1_32_up = deconv(1, 1)
        self.iconv4 = conv(c(256) + c(512) + 1, c(256), 3)
        self.pr_s1_16, self.deconv3 = conv(c(256), 1, 3), deconv(c(256), c(128))
        self.pr_s1_16_up = deconv(1, 1)
        self.iconv3 = conv(c(128) + c(256) + 1, c(128), 3)
        self.pr_s1_8, self.deconv2 = conv(c(128), 1, 3), deconv(c(128), c(64))
        self.pr_s1_8_up = deconv(1, 1)
        self.iconv2 = conv(c(64) + c(128) + 1, c(64), 3)
        self.pr_s1_4, self.deconv1 = conv(c(64), 1, 3), deconv(c(64), c(32))
        self.pr_s1_4_up = deconv(1, 1)
        self.iconv1 = conv(c(32) + c(64) + 1, c(32), 3)
        self.pr_s1_2, self.deconv0 = conv(c(32), 1, 3), deconv(c(32), c(16))
        self.pr_s1_2_up = deconv(1, 1)
        # DispFulNet's extra full-resolution level: left + deconv0 + upsampled 1/2 prediction.
        self.iconv0 = conv(c(16) + 1 + 3, c(32), 3)
        self.pr_s1 = conv(c(32), 1, 3)

    def forward(self, left, right):
        left, right = self.left_aug(left), self.right_aug(right)
        conv1a, conv1b = lrelu(self.conv1(left)), lrelu(self.conv1(right))
        conv2a, conv2b = lrelu(self.conv2(conv1a)), lrelu(self.conv2(conv1b))
        corr = crl.ops.correlation1d(conv2a, conv2b, pad=40, kernel_size=1, max_displacement=40)
        x = torch.cat((corr, lrelu(self.conv_redir(conv2a))), 1)
        conv3_1 = lrelu(self.conv3_1(lrelu(self.conv3(x))))
        conv4_1 = lrelu(self.conv4_1(lrelu(self.conv4(conv3_1))))
        conv5_1 = lrelu(self.conv5_1(lrelu(self.conv5(conv4_1))))
        conv6_1 = lrelu(self.conv6_1(lrelu(self.conv6(conv5_1))))
        pr_64 = self.pr_s1_64(conv6_1)
        iconv5 = merge(self.iconv5, self.deconv5, self.pr_s1_64_up, conv6_1, conv5_1, pr_64)
        pr_32 = self.pr_s1_32(iconv5)
        iconv4 = merge(self.iconv4, self.deconv4, self.pr_s1_32_up, iconv5, conv4_1, pr_32)
        pr_16 = self.pr_s1_16(iconv4)
        iconv3 = merge(self.iconv3, self.deconv3, self.pr_s1_16_up, iconv4, conv3_1, pr_16)
        pr_8 = self.pr_s1_8(iconv3)
        iconv2 = merge(self.iconv2, self.deconv2, self.pr_s1_8_up, iconv3, conv2a, pr_8)
        pr_4 = self.pr_s1_4(iconv2)
        iconv1 = merge(self.iconv1, self.deconv1, self.pr_s1_4_up, iconv2, conv1a, pr_4)
        pr_2 = self.pr_s1_2(iconv1)
        deconv0 = lrelu(self.deconv0(iconv1))
        iconv0 = self.iconv0(torch.cat((left, deconv0, self.pr_s1_2_up(pr_2)), 1))
        return F.relu(self.pr_s1(iconv0))  # clamp_pr_s1


class HandDispResNet(nn.Module):
    """Stage 2 (Table 1 of the CRL paper): left, right N x 3 x H x W and pr_s1 N x 1 x H x W
    -> pr_s2 N x 1 x H x W = pr_s1 + res_1; every pr_s2 sum clamped to >= 0 (clamp_pr_s2*)."""

    def __init__(self, divide=1):
        super().__init__()
        c = channels(divide)
        self.left_aug, self.right_aug = MeanSubtraction(), MeanSubtraction()
        self.conv1 = conv(13, c(64), 5)
        self.conv2 = conv(c(64), c(128), 5, 2)
        self.conv2_1 = conv(c(128), c(128), 3)
        self.conv3 = conv(c(128), c(256), 3, 2)
        self.conv3_1 = conv(c(256), c(256), 3)
        self.conv4 = conv(c(256), c(512), 3, 2)
        self.conv4_1 = conv(c(512), c(512), 3)
        self.conv5 = conv(c(512), c(1024), 3, 2)
        self.conv5_1 = conv(c(1024), c(1024), 3)
        self.res_16, self.upconv4 = conv(c(1024), 1, 3), deconv(c(1024), c(512))
        self.pr_s2_16_up = deconv(1, 1)
        self.iconv4 = conv(c(512) + c(512) + 1, c(512), 3)
        self.res_8, self.upconv3 = conv(c(512), 1, 3), deconv(c(512), c(256))
        self.pr_s2_8_up = deconv(1, 1)
        self.iconv3 = conv(c(256) + c(256) + 1, c(256), 3)
        self.res_4, self.upconv2 = conv(c(256), 1, 3), deconv(c(256), c(128))
        self.pr_s2_4_up = deconv(1, 1)
        self.iconv2 = conv(c(128) + c(128) + 1, c(128), 3)
        self.res_2, self.upconv1 = conv(c(128), 1, 3), deconv(c(128), c(64))
        self.pr_s2_2_up = deconv(1, 1)
        self.res_1 = conv(c(64) + c(64) + 1, 1, 5)

    def forward(self, left, right, pr_s1):
        left, right = self.left_aug(left), self.right_aug(right)
        left_s = crl.ops.warp(right, pr_s1)
        stack = torch.cat((pr_s1, left, right, left_s, (left - left_s).abs()), 1)
        conv1 = lrelu(self.conv1(stack))
        conv2_1 = lrelu(self.conv2_1(lrelu(self.conv2(conv1))))
        conv3_1 = lrelu(self.conv3_1(lrelu(self.conv3(conv2_1))))
        conv4_1 = lrelu(self.conv4_1(lrelu(self.conv4(conv3_1))))
        conv5_1 = lrelu(self.conv5_1(lrelu(self.conv5(conv4_1))))
        pr_16 = self._refine(pr_s1, self.res_16(conv5_1))
        iconv4 = merge(self.iconv4, self.upconv4, self.pr_s2_16_up, conv5_1, conv4_1, pr_16)
        pr_8 = self._refine(pr_s1, self.res_8(iconv4))
        iconv3 = merge(self.iconv3, self.upconv3, self.pr_s2_8_up, iconv4, conv3_1, pr_8)
        pr_4 = self._refine(pr_s1, self.res_4(iconv3))
        iconv2 = merge(self.iconv2, self.upconv2, self.pr_s2_4_up, iconv3, conv2_1, pr_4)
        pr_2 = self._refine(pr_s1, self.res_2(iconv2))
        res_1 = merge(self.res_1, self.upconv1, self.pr_s2_2_up, iconv2, conv1, pr_2)
        return F.relu(pr_s1 + res_1)  # clamp_pr_s2

    @staticmethod
    def _refine(pr_s1, residual):
        """pr_s2_N = Downsample(pr_s1) to the residual's size + res_N, clamped to >= 0."""
        return F.relu(crl.ops.downsample(pr_s1, residual.shape[-2:]) + residual)


class HandCRL(nn.Module):
    """The cascade: left, right N x 3 x H x W -> (pr_s1, pr_s2), each N x 1 x H x W.

    `stages` mirrors crl.net.Cascade, so state_dict keys read `stages.1.conv1.weight`.
    """

    def __init__(self, stage1_only=False, divide=1):
        super().__init__()
        stages = [HandDispFulNet(divide)]
        if not stage1_only:
            stages.append(HandDispResNet(divide))
        self.stages = nn.ModuleList(stages)

    def forward(self, left, right):
        pr_s1 = self.stages[0](left, right)
        if len(self.stages) == 1:
            return (pr_s1,)
        return pr_s1, self.stages[1](left, right, pr_s1)


def load_caffenet_weights(hand, network):
    """Copy the weights and input means of a CaffeNet (stage 1 alone) or Cascade into `hand`.

    DataAugmentation's `batches_seen` counter is training state and has no counterpart here;
    every other key must match exactly (load_state_dict strict). Returns `hand`.
    """
    prefix = "" if hasattr(network, "stages") else "stages.0."
    state = {prefix + name: tensor for name, tensor in network.state_dict().items()
             if not name.endswith(".batches_seen")}
    hand.load_state_dict(state)
    return hand
