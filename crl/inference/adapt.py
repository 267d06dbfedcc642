"""Test-time adaptation: the net teaches itself on the pair it is asked about.

Starting from the loaded weights, a few Adam steps lower a self-supervised loss on the pair
(crl.inference.self_supervision), then the adapted net predicts:

- photometric: the right view warped by the predicted disparity against the left view
  (0.85 SSIM + 0.15 L1), at the net's input and `scales - 1` coarser octaves, over the
  pixels both views see: in view, and (`mask_occlusions`) consistent between the starting
  left and right maps, so occluded pixels, which no warp can explain, teach nothing;
- edge-aware smoothness of the map, weighted by the left view's gradients;
- L1 to a proxy map (SGBM's confident pixels where the image is textured,
  crl.inference.views.sgbm_proxy), which holds the weakly textured regions that the
  photometric term alone drives wrong;
- optionally left-right consistency with the right view's map (flip-and-swap), at twice
  the cost of a step.

`weights="stage2"` adapts the refinement stage only (as MAD adapts one block of MADNet): stage
1 runs once, and each step is stage 2's forward and backward. A guard compares the adapted
map's no-ground-truth figures with the starting map's (among them the disagreement with a
fifth of the proxy's pixels held out of the loss) and keeps the start when they got worse
(`AdaptResult.kept_start`). The model passed in is never changed: a copy is adapted.
"""

import copy
import time
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from crl.inference.self_supervision import (LEFT_RIGHT_TOLERANCE, PairFigures,
                                            edge_aware_smoothness, in_view,
                                            left_right_difference, pair_figures,
                                            photometric_error, right_view_disparity)
from crl.net.cascade import STAGE1_DISPARITY
from crl.ops.warp import warp

WEIGHT_CHOICES = ("stage2", "all", "decoders")
HELD_OUT_SHARE, HELD_OUT_BLOCK = 0.2, 16
# The share of left-right inconsistent pixels moves by a point or two between runs that
# change the map little; a rise beyond that is a sign the map got worse.
INCONSISTENCY_SLACK = 0.02
# On the validation families, adaptations that made the map worse (photometric loss alone)
# cut the out-of-view share by 49 to 98%; those that made it better, by at most 11%.
OUT_OF_VIEW_FLOOR = 0.75


@dataclass(frozen=True)
class AdaptOptions:
    """How to adapt. steps: Adam steps on the pair; learning_rate: Adam's; weights: "all",
    "stage2" or "decoders" (every layer after each stage's encoder: a cheaper step, a worse
    map on the validation families); smoothness, proxy, left_right: the terms' weights beside the photometric
    term's 1; scales: octaves of the photometric term; mask_occlusions: leave the pixels
    the starting left and right maps disagree on out of the photometric term; guard: keep
    the starting map when the figures got worse; seed: fixes what the run draws.

    The defaults were chosen on the validation families of middlebury0506 (docs/inference.md
    has the measurements): adapting every weight beat adapting stage 2 alone (4.13 against
    4.46 px mean EPE without a proxy), the proxy took the mean from 4.13 to 3.59 px, a
    learning rate of 1e-4 broke the textureless scenes, and a left-right term or three times
    the smoothness were worse."""

    steps: int = 20
    learning_rate: float = 3e-5
    weights: str = "all"
    smoothness: float = 0.1
    proxy: float = 0.02
    left_right: float = 0.0
    scales: int = 3
    mask_occlusions: bool = True
    guard: bool = True
    seed: int = 0

    def __post_init__(self):
        if not (isinstance(self.steps, int) and self.steps >= 1):
            raise ValueError(f"adapt steps: expected a whole number >= 1, found {self.steps!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"adapt learning rate: expected > 0, found {self.learning_rate!r}")
        if self.weights not in WEIGHT_CHOICES:
            raise ValueError(f"adapt weights: expected one of {', '.join(WEIGHT_CHOICES)}, found "
                             f"{self.weights!r}")
        for name in ("smoothness", "proxy", "left_right"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"adapt {name}: expected a weight >= 0, found {getattr(self, name)!r}")
        if not (isinstance(self.scales, int) and self.scales >= 1):
            raise ValueError(f"adapt scales: expected a whole number >= 1, found {self.scales!r}")


@dataclass
class AdaptResult:
    """The starting and the adapted maps of both views (N x 1 x h x w at the net's input),
    their figures, whether the guard kept the start, the loss of each step and the seconds
    each step took. `disparity` / `right_disparity` are the maps chosen."""

    start_left: torch.Tensor
    start_right: torch.Tensor
    adapted_left: torch.Tensor
    adapted_right: torch.Tensor
    start: PairFigures
    adapted: PairFigures
    kept_start: bool
    losses: list = field(default_factory=list)
    step_seconds: list = field(default_factory=list)
    start_stages: dict = field(default_factory=dict)
    adapted_stages: dict = field(default_factory=dict)
    network: object = None  # the adapted copy
    guard_reason: str = ""  # why the figures say the adapted map is worse ("" if they do not)

    @property
    def stages(self) -> dict:
        return self.start_stages if self.kept_start else self.adapted_stages

    @property
    def disparity(self) -> torch.Tensor:
        return self.start_left if self.kept_start else self.adapted_left

    @property
    def right_disparity(self) -> torch.Tensor:
        return self.start_right if self.kept_start else self.adapted_right


def _pool(tensor, octave):
    return tensor if octave == 0 else F.avg_pool2d(tensor, 2 ** octave)


class PhotometricTerm:
    """The photometric loss of one pair: the views and the mask pooled to each octave once,
    so that each step pools only the map."""

    def __init__(self, left, right, mask, scales):
        self.levels = [(_pool(left, octave), _pool(right, octave),
                        _pool(mask.float(), octave) > 0.5) for octave in range(scales)]

    def __call__(self, disparity):
        """Mean photometric error over the mask at each octave (the map halved with the
        views: disparities are in pixels of the level they belong to), averaged."""
        total = 0.0
        for octave, (left, right, mask) in enumerate(self.levels):
            level_disparity = _pool(disparity, octave) / 2 ** octave
            seen = mask & in_view(level_disparity.detach())
            error = photometric_error(left, right, level_disparity)
            total = total + (error * seen).sum() / seen.sum().clamp_min(1)
        return total / len(self.levels)


def photometric_loss(left, right, disparity, mask, scales):
    """Mean photometric error over `mask` at `scales` octaves (PhotometricTerm, once)."""
    return PhotometricTerm(left, right, mask, scales)(disparity)


def encoder_parameters(stage):
    """The weights of a stage's encoder: its layers before the first deconvolution, in the
    spec's order (the contracting half of DispFulNet, DispNetC, DispResNet and DispNetS)."""
    for step in stage.steps:
        if getattr(step.module, "transposed", False):
            return
        yield from step.module.parameters()


class _Runner:
    """The copy of the net being adapted, with stage 1's answers kept when it is frozen."""

    def __init__(self, network, options, autocast_dtype, device_type):
        self.network = copy.deepcopy(network)
        self.network.requires_grad_(False)
        self.autocast_dtype, self.device_type = autocast_dtype, device_type
        stages = getattr(self.network, "stages", None)
        self.stage2_only = options.weights == "stage2" and stages is not None
        trained = stages[-1] if self.stage2_only else self.network
        frozen = set()
        if options.weights == "decoders":
            for stage in stages if stages is not None else [self.network]:
                frozen.update(id(p) for p in encoder_parameters(stage))
        self.parameters = [p for p in trained.parameters()
                           if p.is_floating_point() and id(p) not in frozen]
        for parameter in self.parameters:
            parameter.requires_grad_(True)
        self.stage1_cache = {}

    def _autocast(self):
        return torch.autocast(self.device_type, dtype=self.autocast_dtype,
                              enabled=self.autocast_dtype is not None)

    def stage1(self, left, right, key):
        if key not in self.stage1_cache:
            with torch.no_grad(), self._autocast():
                stage = self.network.stages[0]
                outputs = stage(left=left, right=right)
                disparity = outputs[stage.disparity_blob]
                if self.network.upsample is not None:
                    disparity = self.network.upsample(disparity, left)
            self.stage1_cache[key] = disparity.float()
        return self.stage1_cache[key]

    def stage_maps(self, left, right, key="left"):
        """{blob: map} of the stages' final disparities for (left, right); `key` names the
        pair for stage 1's cache."""
        with self._autocast():
            if self.stage2_only:
                first = self.stage1(left, right, key)
                outputs = self.network.refine(first, left=left, right=right)
                outputs[STAGE1_DISPARITY] = first
            else:
                outputs = self.network(left=left, right=right)
        blobs = [self.network.disparity_blob]
        if getattr(self.network, "stages", None) is not None:
            blobs.insert(0, STAGE1_DISPARITY)
        return {blob: outputs[blob].float() for blob in blobs}

    def disparity(self, left, right, key="left"):
        """The final map of (left, right)."""
        return self.stage_maps(left, right, key)[self.network.disparity_blob]

    def both_views(self, left, right):
        """(left map, right map) with gradients."""
        left_map = self.disparity(left, right, "left")
        return left_map, self.right_map(left, right)

    def right_map(self, left, right):
        return right_view_disparity(lambda a, b: self.disparity(a, b, "right"), left, right)


def adapt_pair(network, left, right, options: AdaptOptions, proxy=None, proxy_known=None,
               autocast_dtype=None, report=None) -> AdaptResult:
    """Adapt a copy of `network` (TEST phase) on one pair at the net's input size.

    left, right: N x 3 x h x w in [0, 1]. proxy / proxy_known: a map in net-input pixels and
    where it holds (both N x 1 x h x w), or None. report(step, loss, seconds) is called after
    each step. Deterministic for a given `options.seed` on one machine.
    """
    torch.manual_seed(options.seed)
    runner = _Runner(network, options, autocast_dtype, left.device.type)
    with torch.no_grad():
        start_stages = runner.stage_maps(left, right)
        start_left = start_stages[runner.network.disparity_blob]
        start_right = runner.right_map(left, right)
        start_difference = left_right_difference(start_left, start_right)
    consistent = start_difference <= LEFT_RIGHT_TOLERANCE
    mask = consistent if options.mask_occlusions else torch.ones_like(consistent)
    fitted = held_out = None
    if proxy is not None and proxy_known is not None:
        fitted, held_out = split_proxy(proxy_known, options.seed)
    start = pair_figures(left, right, start_left, start_right, proxy, held_out, consistent)
    use_proxy = options.proxy > 0 and fitted is not None
    photometric = PhotometricTerm(left, right, mask, options.scales)
    if use_proxy:
        fitted_weight = fitted.float() / fitted.sum().clamp_min(1)
    mask_weight = mask.float() / mask.sum().clamp_min(1)

    # One kernel per tensor for Adam's update instead of a handful: the same update.
    optimizer = torch.optim.Adam(runner.parameters, lr=options.learning_rate, fused=True)
    result = AdaptResult(start_left, start_right, start_left, start_right, start, start, True,
                         start_stages=start_stages, adapted_stages=start_stages)
    for step in range(options.steps):
        began = time.perf_counter()
        optimizer.zero_grad(set_to_none=True)
        if options.left_right > 0:
            left_map, right_map = runner.both_views(left, right)
        else:
            left_map, right_map = runner.disparity(left, right), None
        loss = photometric(left_map)
        if options.smoothness > 0:
            loss = loss + options.smoothness * edge_aware_smoothness(left_map, left)
        if use_proxy:
            loss = loss + options.proxy * ((left_map - proxy).abs() * fitted_weight).sum()
        if right_map is not None:
            difference = (left_map - warp(right_map, left_map)).abs()
            loss = loss + options.left_right * (difference * mask_weight).sum()
        loss.backward()
        optimizer.step()
        result.losses.append(float(loss.detach()))
        result.step_seconds.append(time.perf_counter() - began)
        if report is not None:
            report(step, result.losses[-1], result.step_seconds[-1])

    with torch.no_grad():
        stages = runner.stage_maps(left, right)
        end_left = stages[runner.network.disparity_blob]
        end_right = runner.right_map(left, right)
    result.adapted_stages = stages
    adapted = pair_figures(left, right, end_left, end_right, proxy, held_out, consistent)
    result.adapted_left, result.adapted_right, result.adapted = end_left, end_right, adapted
    result.guard_reason = guard_reason(start, adapted)
    result.kept_start = options.guard and bool(result.guard_reason)
    result.network = runner.network
    return result


def split_proxy(known, seed):
    """The proxy's pixels -> (fitted, held out): HELD_OUT_SHARE of them, in square blocks of
    HELD_OUT_BLOCK pixels drawn with `seed`, are left out of the loss, so that the guard can
    ask whether the adapted map agrees better with pixels it was not fitted to."""
    generator = torch.Generator().manual_seed(seed)
    count, _, height, width = known.shape
    rows, columns = -(-height // HELD_OUT_BLOCK), -(-width // HELD_OUT_BLOCK)
    blocks = torch.rand(count, 1, rows, columns, generator=generator) < HELD_OUT_SHARE
    held = blocks.repeat_interleave(HELD_OUT_BLOCK, 2).repeat_interleave(HELD_OUT_BLOCK, 3)
    held = held[..., :height, :width].to(known.device)
    return known & ~held, known & held


def guard_reason(start: PairFigures, adapted: PairFigures) -> str:
    """Why the adapted map's figures say it is worse than the start ("" when they do not):
    a larger warp error on the pixels the start's views agreed on, INCONSISTENCY_SLACK more
    left-right inconsistent pixels, a larger disagreement with the held-out proxy pixels, or
    a share of pixels matched outside the right view fallen below OUT_OF_VIEW_FLOOR of the
    start's. That share is set by the cameras and the scene (the strip at the left edge the
    right view does not see); a map that shrinks it has escaped the photometric term by
    reading those pixels nearer than they are."""
    if adapted.photometric > start.photometric:
        return "the warp error rose"
    if adapted.inconsistent > start.inconsistent + INCONSISTENCY_SLACK:
        return "more pixels failed the left-right check"
    if start.proxy_disagreement is not None and adapted.proxy_disagreement is not None \
            and adapted.proxy_disagreement > start.proxy_disagreement:
        return "it agreed less with SGBM's held-out pixels"
    if adapted.out_of_view < OUT_OF_VIEW_FLOOR * start.out_of_view:
        return "the share of pixels matched outside the right view shrank"
    return ""
