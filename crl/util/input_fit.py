"""Bringing an arbitrary image pair to the net's input size, and the disparity back.

The nets need sides that are multiples of 64 (six stride-2 levels). The DispNet
protocol resizes both views to the next multiple of 64 and multiplies the
predicted disparity by the width ratio, since disparity is measured in pixels
of the image it belongs to. Padding (replicate the border, crop the
prediction) keeps the pixel grid untouched and is offered as the alternative.
"""

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

NET_MULTIPLE = 64
# Below one net multiple a side, the coarsest level sees less than one pixel of the image:
# the map would be meaningless, so such pairs are refused.
MIN_SIDE = NET_MULTIPLE


def next_multiple(value, multiple=NET_MULTIPLE):
    return int(math.ceil(value / multiple) * multiple)


@dataclass(frozen=True)
class InputFit:
    """How a H x W pair was brought to the net's net_h x net_w input."""

    height: int
    width: int
    net_height: int
    net_width: int
    mode: str  # "resize" or "pad"

    @classmethod
    def for_size(cls, height, width, mode="resize", multiple=NET_MULTIPLE, scale=1.0):
        """scale (resize only): the net sees the views resized by about `scale` (each side to
        the next multiple of 64 of its scaled length), so its disparities shrink by as much;
        `from_net` brings them back to the image's pixels."""
        if mode not in ("resize", "pad"):
            raise ValueError(f"fit mode must be 'resize' or 'pad', got {mode!r}")
        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height} x {width}")
        if not scale > 0:
            raise ValueError(f"scale must be positive, got {scale}")
        if scale != 1.0 and mode == "pad":
            raise ValueError("a scale other than 1 resizes the views; padding keeps their size")
        net_height = next_multiple(max(1, round(height * scale)), multiple)
        net_width = next_multiple(max(1, round(width * scale)), multiple)
        return cls(height, width, net_height, net_width, mode)

    def to_net(self, images):
        """images: N x C x H x W -> N x C x net_h x net_w."""
        if self.mode == "pad":
            pad = (0, self.net_width - self.width, 0, self.net_height - self.height)
            return F.pad(images, pad, mode="replicate")
        if (self.net_height, self.net_width) == (self.height, self.width):
            return images
        return F.interpolate(images, size=(self.net_height, self.net_width), mode="bilinear",
                             align_corners=False)

    def values_from_net(self, values):
        """A per-pixel map N x C x h x w at any scale of the net input (a confidence, an
        error: values that do not scale with the image) -> N x C x H x W on the image's grid."""
        if self.mode == "pad":
            if values.shape[-2:] != (self.net_height, self.net_width):
                values = F.interpolate(values, size=(self.net_height, self.net_width),
                                       mode="bilinear", align_corners=False)
            return values[..., : self.height, : self.width]
        return F.interpolate(values, size=(self.height, self.width), mode="bilinear",
                             align_corners=False)

    def from_net(self, disparity):
        """disparity: N x 1 x h x w at any scale of the net input, in net-input pixels
        -> N x 1 x H x W in pixels of the original image."""
        out = self.values_from_net(disparity)
        if self.mode == "pad":
            return out
        # Net-input pixels -> original pixels: scale by the width ratio (DispNet protocol).
        return out * (self.width / self.net_width)

    def disparity_to_net(self, disparity):
        """The inverse of `from_net` for a map with holes: disparity N x 1 x H x W in pixels
        of the original image (NaN or inf = unknown) -> (N x 1 x net_h x net_w in net-input
        pixels, the same shape of bools: known). Resizing averages only known pixels and
        calls a net pixel known where at least 99% of its bilinear weight is; padding leaves
        the added border unknown."""
        known = torch.isfinite(disparity)
        values = torch.where(known, disparity, torch.zeros_like(disparity)).float()
        if self.mode == "pad":
            pad = (0, self.net_width - self.width, 0, self.net_height - self.height)
            return F.pad(values, pad), F.pad(known.float(), pad) > 0.5
        size = (self.net_height, self.net_width)
        sums = F.interpolate(values, size=size, mode="bilinear", align_corners=False)
        shares = F.interpolate(known.float(), size=size, mode="bilinear", align_corners=False)
        net_known = shares > 0.99
        net_values = torch.where(net_known, sums / shares.clamp_min(1e-6), torch.zeros_like(sums))
        return net_values * (self.net_width / self.width), net_known


def check_min_size(height, width, what="image"):
    """Refuse an image under MIN_SIDE pixels a side; `what` names it in the message."""
    if height < MIN_SIDE or width < MIN_SIDE:
        raise ValueError(f"{what} is {width} x {height} (width x height): the net needs at least "
                         f"{MIN_SIDE} x {MIN_SIDE} pixels (it downsamples by {NET_MULTIPLE})")


def as_batch(image):
    """3 x H x W or N x 3 x H x W float tensor -> N x 3 x H x W."""
    if image.dim() == 3:
        return image.unsqueeze(0)
    if image.dim() == 4:
        return image
    raise ValueError(f"image must be 3 x H x W or N x 3 x H x W, got shape {tuple(image.shape)}")


def fit_pair(left, right, mode="resize", scale=1.0):
    """Check a pair and bring both views to net size (resized by about `scale`, see
    InputFit.for_size). Returns (left, right, InputFit)."""
    left, right = as_batch(left), as_batch(right)
    if left.shape != right.shape:
        raise ValueError(f"left and right images differ in shape: {tuple(left.shape)} vs "
                         f"{tuple(right.shape)}")
    fit = InputFit.for_size(left.shape[-2], left.shape[-1], mode, scale=scale)
    with torch.no_grad():
        return fit.to_net(left), fit.to_net(right), fit
