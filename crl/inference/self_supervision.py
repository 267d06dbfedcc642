"""What a stereo pair says about a disparity map without ground truth.

A correct left disparity d warps the right view onto the left one (crl.ops.warp: the left
pixel x reads the right pixel x - d), so the photometric error of that warp is a teacher on
every pair; the right view's own map (flip-and-swap: mirror both views and swap them, so the
right view becomes the left of a pair the same net reads) must agree with the left's where
both see the surface. These maps and figures drive test-time adaptation
(crl.inference.adapt) and the confidence map (`confidence`). All maps are N x 1 x H x W at
the net's input, disparities in its pixels.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from crl.ops.warp import warp

# SSIM's stabilisers for images in [0, 1] (Wang et al. 2004: (0.01 L)^2, (0.03 L)^2).
_SSIM_C1, _SSIM_C2 = 0.01 ** 2, 0.03 ** 2
# The usual mix of the self-supervised stereo literature (Godard et al., CVPR 2017).
SSIM_SHARE = 0.85
# A left pixel whose right-view disparity differs by more than this is not seen alike by
# both views: occluded, or wrong in one of them.
LEFT_RIGHT_TOLERANCE = 1.0


def ssim_error(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 over 3 x 3 windows, averaged over channels: N x 1 x H x W in [0, 1]."""
    pool = lambda image: F.avg_pool2d(F.pad(image, (1, 1, 1, 1), mode="reflect"), 3, 1)  # noqa: E731
    mean_x, mean_y = pool(x), pool(y)
    var_x = pool(x * x) - mean_x ** 2
    var_y = pool(y * y) - mean_y ** 2
    cov = pool(x * y) - mean_x * mean_y
    ssim = ((2 * mean_x * mean_y + _SSIM_C1) * (2 * cov + _SSIM_C2)) / \
           ((mean_x ** 2 + mean_y ** 2 + _SSIM_C1) * (var_x + var_y + _SSIM_C2))
    return ((1 - ssim) / 2).clamp(0, 1).mean(1, keepdim=True)


def photometric_error(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor,
                      ssim_share: float = SSIM_SHARE) -> torch.Tensor:
    """Per-pixel error of the right view warped by `disparity` against the left view:
    ssim_share x SSIM error + (1 - ssim_share) x mean absolute difference. N x 1 x H x W."""
    warped = warp(right, disparity)
    absolute = (warped - left).abs().mean(1, keepdim=True)
    if ssim_share == 0:
        return absolute
    return ssim_share * ssim_error(warped, left) + (1 - ssim_share) * absolute


def in_view(disparity: torch.Tensor) -> torch.Tensor:
    """Left pixels whose match x - d lies inside the right view (bool, N x 1 x H x W)."""
    columns = torch.arange(disparity.shape[-1], device=disparity.device, dtype=disparity.dtype)
    return (columns - disparity) >= 0


def right_view_disparity(forward, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """The right view's disparity by flip-and-swap: `forward(left, right)` -> left disparity
    run on the mirrored, swapped pair, its answer mirrored back (a right pixel x matches the
    left pixel x + d)."""
    mirrored = forward(right.flip(-1), left.flip(-1))
    return mirrored.flip(-1)


def left_right_difference(left_disparity: torch.Tensor,
                          right_disparity: torch.Tensor) -> torch.Tensor:
    """|d_left(x) - d_right(x - d_left(x))| at every left pixel (inf out of view)."""
    difference = (left_disparity - warp(right_disparity, left_disparity)).abs()
    return torch.where(in_view(left_disparity), difference, torch.full_like(difference, float("inf")))


def edge_aware_smoothness(disparity: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Mean first-difference of disparity / its mean, each weighted by exp(-|image
    gradient|), so the map may change at the image's edges and nowhere else (scale-free:
    the map's mean divides it)."""
    normalised = disparity / (disparity.mean((2, 3), keepdim=True) + 1e-3)
    grad_x = (normalised[..., :, 1:] - normalised[..., :, :-1]).abs()
    grad_y = (normalised[..., 1:, :] - normalised[..., :-1, :]).abs()
    image_x = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    image_y = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    return (grad_x * torch.exp(-image_x)).mean() + (grad_y * torch.exp(-image_y)).mean()


@dataclass(frozen=True)
class PairFigures:
    """A left map's no-ground-truth figures on its pair.

    photometric: mean photometric error over the pixels both views see alike;
    inconsistent: share of in-view pixels whose left-right difference exceeds
    LEFT_RIGHT_TOLERANCE; out_of_view: share of pixels whose match leaves the right view;
    proxy_disagreement: mean |d - proxy| over the proxy's pixels (None without a proxy).
    """

    photometric: float
    inconsistent: float
    out_of_view: float
    proxy_disagreement: float | None = None

    def as_dict(self) -> dict:
        return {"photometric": self.photometric, "left_right_inconsistent": self.inconsistent,
                "out_of_view": self.out_of_view, "proxy_disagreement": self.proxy_disagreement}


def pair_figures(left, right, left_disparity, right_disparity, proxy=None, proxy_known=None,
                 consistent=None) -> PairFigures:
    """The figures of `left_disparity` (with the right view's map beside it). `consistent`:
    the pixels to average the photometric error over (default: this map's own consistent
    ones); give the same mask to compare two maps on equal terms."""
    seen = in_view(left_disparity)
    agree = left_right_difference(left_disparity, right_disparity) <= LEFT_RIGHT_TOLERANCE
    mask = agree if consistent is None else consistent
    error = photometric_error(left, right, left_disparity)
    photometric = float(error[mask].mean()) if mask.any() else float("nan")
    inconsistent = float((~agree & seen).sum() / seen.sum().clamp_min(1))
    disagreement = None
    if proxy is not None and proxy_known is not None and proxy_known.any():
        disagreement = float((left_disparity - proxy).abs()[proxy_known].mean())
    return PairFigures(photometric, inconsistent, float((~seen).float().mean()), disagreement)


# Texture: the grey level's standard deviation over a TEXTURE_WINDOW square (of 1 = white).
TEXTURE_WINDOW = 9
# The confidence's scales, chosen on the validation families of middlebury0506 (of the
# variants measured there, this one's 20% least trusted pixels held the most of the errors
# over 3 px: 52%, against 46% for the left-right check and the warp error alone, and 49% with
# the pixels whose match leaves the right view set to 0).
CONFIDENCE_LEFT_RIGHT_SCALE = 10.0  # px: the check's difference saturates there
CONFIDENCE_TEXTURE = 4.0 / 255  # a deviation this large or larger is fully textured
CONFIDENCE_PROXY_SCALE = 3.0  # px of disagreement with the proxy's pixels


def texture_deviation(image: torch.Tensor) -> torch.Tensor:
    """N x 3 x H x W in [0, 1] -> N x 1 x H x W: the grey level's standard deviation over a
    TEXTURE_WINDOW square around each pixel."""
    grey = image.float().mean(1, keepdim=True)
    pad = TEXTURE_WINDOW // 2
    pool = lambda x: F.avg_pool2d(F.pad(x, (pad,) * 4, mode="reflect"), TEXTURE_WINDOW, 1)  # noqa: E731
    return (pool(grey * grey) - pool(grey) ** 2).clamp_min(0).sqrt()


def confidence(left, right, left_disparity, right_disparity, proxy=None,
               proxy_known=None) -> torch.Tensor:
    """Per-pixel confidence in [0, 1] (N x 1 x H x W). The product of what can vouch for a
    pixel: the views agree on its disparity (exp(-difference / 10 px); a match outside the
    right view counts as a 10 px difference), the warp reproduces it (1 - photometric error), it has
    texture to match (deviation / (4/255), at most 1), and it agrees with the proxy where
    the proxy holds (exp(-|d - proxy| / 3 px)). A blank wall whose views agree still reads
    low: nothing there could have told a wrong disparity from a right one."""
    difference = left_right_difference(left_disparity, right_disparity)
    trust = torch.exp(-difference.clamp(max=CONFIDENCE_LEFT_RIGHT_SCALE)
                      / CONFIDENCE_LEFT_RIGHT_SCALE)
    trust = trust * (1 - photometric_error(left, right, left_disparity).clamp(0, 1))
    trust = trust * (texture_deviation(left) / CONFIDENCE_TEXTURE).clamp(max=1)
    if proxy is not None and proxy_known is not None:
        disagreement = torch.where(proxy_known, (left_disparity - proxy).abs(),
                                   torch.zeros_like(left_disparity))
        trust = trust * torch.exp(-disagreement / CONFIDENCE_PROXY_SCALE)
    return trust
