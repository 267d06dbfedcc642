"""DispNet-style augmentation of stereo samples (Mayer et al., CVPR 2016, Sec. 5).

One spatial transform -- zoom, squeeze (horizontal/vertical aspect), and a
translation that doubles as the random crop -- is applied to both views and to
every per-pixel field, and the disparity is multiplied by the horizontal scale, so
left x still matches right x - d. No rotation, vertical shift between the views or
horizontal flip: each would break the epipolar geometry or the sign of d (DispNet
Sec. 5). Then one chromatic change (gamma, contrast, brightness, colour) is drawn
for the pair and applied to both views, the right view's with each parameter perturbed
slightly: independent changes per view would make the two views disagree where the
scene does not, which stage 2 would read as matching error. Sensor noise is drawn per
view. The strength of every change can ramp up linearly over the first iterations of a
run (`ramp_iterations`), as DispNet's augmentation did.

Every random draw comes from the torch.Generator passed in (or the augmenter's own,
seeded at construction), so a run is reproducible. Transforms take
`(sample, generator=None, iteration=None)`; only a ramp looks at the iteration.
"""

from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F

_VIEWS = ("left", "right")


def _pixel_fields(sample: dict):
    """(key, value) of the sample's per-pixel fields: the C x H x W tensors of the views' size."""
    height, width = sample["left"].shape[-2:]
    for key, value in sample.items():
        if torch.is_tensor(value) and value.dim() == 3 and value.shape[-2:] == (height, width):
            yield key, value


def _uniform(generator: torch.Generator, low: float, high: float, size=()) -> torch.Tensor:
    return low + (high - low) * torch.rand(size, generator=generator)


def _log_uniform(generator: torch.Generator, low: float, high: float) -> float:
    return math.exp(float(_uniform(generator, math.log(low), math.log(high))))


@dataclasses.dataclass(frozen=True)
class SpatialParams:
    """x_src = (u + 0.5 - tx) / sx - 0.5 (pixel centres), likewise y; output size (height, width)."""

    sx: float
    sy: float
    tx: float
    ty: float
    height: int
    width: int


def _sampling_grid(params: SpatialParams, in_height: int, in_width: int) -> torch.Tensor:
    """1 x H_out x W_out x 2 grid for grid_sample(align_corners=False)."""
    u = torch.arange(params.width, dtype=torch.float32)
    v = torch.arange(params.height, dtype=torch.float32)
    x = (u + 0.5 - params.tx) / params.sx  # in [0, W_in] pixel-edge units
    y = (v + 0.5 - params.ty) / params.sy
    grid_x = (2.0 * x / in_width - 1.0)[None, :].expand(params.height, params.width)
    grid_y = (2.0 * y / in_height - 1.0)[:, None].expand(params.height, params.width)
    return torch.stack((grid_x, grid_y), dim=-1)[None]


def apply_spatial(sample: dict, params: SpatialParams) -> dict:
    """Resamples every C x H x W tensor of `sample`; views bilinear, other fields nearest.

    Disparity values are multiplied by `sx` (the horizontal scale).
    """
    height, width = sample["left"].shape[-2:]
    grid = _sampling_grid(params, height, width)
    result = dict(sample)
    for key, value in _pixel_fields(sample):
        if key in _VIEWS:
            resampled = F.grid_sample(
                value[None].float(), grid, mode="bilinear", padding_mode="border", align_corners=False
            )
        else:
            resampled = F.grid_sample(
                value[None].float(), grid, mode="nearest", padding_mode="border", align_corners=False
            )
        resampled = resampled[0]
        if key == "disparity":
            resampled = resampled * params.sx
        result[key] = resampled.to(value.dtype) if value.dtype != torch.bool else resampled > 0.5
    return result


@dataclasses.dataclass
class ChromaticParams:
    """Per-view photometric change, m being the mean of in^gamma:

    out = clamp(colour * (contrast * (in^gamma - m) + m + brightness) + noise, 0, 1).
    """

    gamma: float
    contrast: float
    brightness: float
    colour: torch.Tensor  # 3
    noise_std: float

    def perturbed(self, generator: torch.Generator, amount: float) -> "ChromaticParams":
        """The right view's parameters: each multiplicative one times exp(U[-a, a]), the
        brightness plus U[-a, a]; the noise level is kept (its draw is per view anyway)."""

        def factor(size=()):
            return torch.exp(_uniform(generator, -amount, amount, size))

        return ChromaticParams(
            gamma=self.gamma * float(factor()),
            contrast=self.contrast * float(factor()),
            brightness=self.brightness + float(_uniform(generator, -amount, amount)),
            colour=self.colour * factor((3,)),
            noise_std=self.noise_std,
        )


def _scaled_range(low: float, high: float, strength: float, neutral: float, log: bool):
    """The range (low, high) shrunk towards `neutral` by `strength` in [0, 1] (in log space
    for multiplicative parameters)."""
    if log:
        return (math.exp(math.log(neutral) + strength * (math.log(low) - math.log(neutral))),
                math.exp(math.log(neutral) + strength * (math.log(high) - math.log(neutral))))
    return (neutral + strength * (low - neutral), neutral + strength * (high - neutral))


def apply_chromatic(image: torch.Tensor, params: ChromaticParams, generator: torch.Generator) -> torch.Tensor:
    """3 x H x W in [0, 1] -> the same, photometrically changed and clamped."""
    out = image.clamp(0, 1).pow(params.gamma)
    mean = out.mean()
    out = params.contrast * (out - mean) + mean + params.brightness
    out = out * params.colour[:, None, None]
    if params.noise_std > 0:
        out = out + params.noise_std * torch.randn(out.shape, generator=generator)
    return out.clamp(0, 1)


class DispNetAugment:
    """Callable `augment(sample, generator=None) -> sample` (new dict; input untouched).

    Args:
        crop_size: (height, width) of the output, or None to keep the input size.
        zoom: range of the common scale factor (log-uniform).
        squeeze: range of the aspect factor sx / sy (log-uniform).
        gamma, contrast, colour: multiplicative ranges (log-uniform) of the pair's change;
        brightness: its additive range; right_perturbation: the right view's parameters
        differ from the left's by up to this much (log for the multiplicative ones).
        noise_std: upper bound of the per-view Gaussian noise sigma.
        ramp_iterations: the ranges grow linearly from none to full over this many
            iterations (0: full from the start); needs the iteration passed in.
        seed: seeds the augmenter's own generator, used when none is passed in.

    The kinds of change are DispNet's; the ranges are ours, not the release's: its
    `augmentation_param` draws luminance, saturation and colour parameters of its own,
    noise from U[0, 0.06], and perturbs the right view's parameters by a Gaussian of 0.01,
    ramped in. The zoom is raised where needed so the transformed image always covers the
    output (no padding enters the sample).
    """

    def __init__(
        self,
        crop_size=None,
        zoom=(0.82, 1.8),
        squeeze=(0.74, 1.35),
        gamma=(0.7, 1.5),
        contrast=(0.6, 1.4),
        brightness=(-0.2, 0.2),
        colour=(0.7, 1.4),
        right_perturbation=0.02,
        noise_std=0.04,
        ramp_iterations=0,
        seed=0,
    ):
        self.crop_size = None if crop_size is None else (int(crop_size[0]), int(crop_size[1]))
        self.zoom, self.squeeze = zoom, squeeze
        self.gamma, self.contrast, self.brightness, self.colour = gamma, contrast, brightness, colour
        self.right_perturbation, self.noise_std = right_perturbation, noise_std
        self.ramp_iterations = int(ramp_iterations)
        self.generator = torch.Generator().manual_seed(seed)

    def strength(self, iteration: int | None) -> float:
        """How much of the ranges is in force at `iteration` (1 without a ramp)."""
        if self.ramp_iterations <= 0 or iteration is None:
            return 1.0
        return min(1.0, max(0.0, iteration / self.ramp_iterations))

    def draw_spatial(self, height: int, width: int, generator: torch.Generator,
                     strength: float = 1.0) -> SpatialParams:
        out_height, out_width = self.crop_size or (height, width)
        if out_height > height * 4 or out_width > width * 4:
            raise ValueError(
                f"DispNetAugment: crop {out_height} x {out_width} is far larger than the input "
                f"{height} x {width}"
            )
        zoom = _log_uniform(generator, *_scaled_range(*self.zoom, strength, 1.0, log=True))
        squeeze = _log_uniform(generator, *_scaled_range(*self.squeeze, strength, 1.0, log=True))
        sx, sy = zoom * math.sqrt(squeeze), zoom / math.sqrt(squeeze)
        cover = max(out_width / (width * sx), out_height / (height * sy), 1.0)
        sx, sy = sx * cover, sy * cover
        tx = float(_uniform(generator, out_width - width * sx, 0.0))
        ty = float(_uniform(generator, out_height - height * sy, 0.0))
        return SpatialParams(sx, sy, tx, ty, out_height, out_width)

    def draw_chromatic(self, generator: torch.Generator, strength: float = 1.0) -> ChromaticParams:
        """The pair's chromatic change (the left view's; the right's is `.perturbed`)."""
        low, high = _scaled_range(*self.colour, strength, 1.0, log=True)
        return ChromaticParams(
            gamma=_log_uniform(generator, *_scaled_range(*self.gamma, strength, 1.0, log=True)),
            contrast=_log_uniform(generator, *_scaled_range(*self.contrast, strength, 1.0, log=True)),
            brightness=float(_uniform(generator, *_scaled_range(*self.brightness, strength, 0.0,
                                                                log=False))),
            colour=torch.exp(_uniform(generator, math.log(low), math.log(high), size=(3,))),
            noise_std=float(_uniform(generator, 0.0, strength * self.noise_std)),
        )

    def __call__(self, sample: dict, generator: torch.Generator | None = None,
                 iteration: int | None = None) -> dict:
        generator = self.generator if generator is None else generator
        strength = self.strength(iteration)
        height, width = sample["left"].shape[-2:]
        result = apply_spatial(sample, self.draw_spatial(height, width, generator, strength))
        left = self.draw_chromatic(generator, strength)
        right = left.perturbed(generator, strength * self.right_perturbation)
        result["left"] = apply_chromatic(result["left"], left, generator)
        result["right"] = apply_chromatic(result["right"], right, generator)
        return result


class RandomCrop:
    """Callable `crop(sample, generator=None)`: the same random window of every per-pixel field."""

    def __init__(self, size, seed=0):
        self.size = (int(size[0]), int(size[1]))
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, sample: dict, generator: torch.Generator | None = None,
                 iteration: int | None = None) -> dict:
        generator = self.generator if generator is None else generator
        height, width = sample["left"].shape[-2:]
        crop_height, crop_width = self.size
        if crop_height > height or crop_width > width:
            raise ValueError(
                f"RandomCrop: crop {crop_height} x {crop_width} exceeds the sample's {height} x {width}"
            )
        top = int(torch.randint(height - crop_height + 1, (), generator=generator))
        left = int(torch.randint(width - crop_width + 1, (), generator=generator))
        result = dict(sample)
        for key, value in _pixel_fields(sample):
            result[key] = value[:, top : top + crop_height, left : left + crop_width].clone()
        return result


class VerticalFlip:
    """Callable `flip(sample, generator=None)`: with probability p, every per-pixel field
    turned upside down. A rectified pair stays rectified when both views are flipped in y,
    and each pixel keeps its disparity, so this breaks no geometry; it takes away the
    cue that the picture's bottom is the nearest surface, which synthetic scenes with
    ground planes teach and real pairs need not follow."""

    def __init__(self, probability: float, seed=0):
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"VerticalFlip: expected a probability in [0, 1], got {probability:g}")
        self.probability = float(probability)
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, sample: dict, generator: torch.Generator | None = None,
                 iteration: int | None = None) -> dict:
        generator = self.generator if generator is None else generator
        if float(torch.rand((), generator=generator)) >= self.probability:
            return sample
        result = dict(sample)
        for key, value in _pixel_fields(sample):
            result[key] = value.flip(-2)
        return result


class Compose:
    """Chains sample transforms that take (sample, generator=None)."""

    def __init__(self, transforms):
        self.transforms = list(transforms)

    def __call__(self, sample: dict, generator: torch.Generator | None = None,
                 iteration: int | None = None) -> dict:
        for transform in self.transforms:
            sample = transform(sample, generator, iteration)
        return sample
