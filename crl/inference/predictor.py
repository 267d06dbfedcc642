"""Trained models for inference: a checkpoint -> a TEST-phase net -> disparity for a pair.

A model file (crl.io.model_file: a training checkpoint, or a slim model file) carries the
prototxt text of every stage it trained, so the net is rebuilt from the spec it was trained
with: no spec file has to travel beside the weights.
"""

from dataclasses import dataclass, field

import torch

from crl.inference.bands import run_in_bands, window_rows
from crl.inference.compiled import compile_forward, forward_blobs
from crl.inference.self_supervision import right_view_disparity
from crl.inference.views import describe_views
from crl.io.model_file import ModelFileError, read_model_file, write_model_file
from crl.net.cascade import STAGE1_DISPARITY  # the blob that joins the stages
from crl.net.fuse import fuse_activations
from crl.ops.device import resolve_device
from crl.ops.winograd import use_winograd
from crl.util.input_fit import MIN_SIDE, InputFit, check_min_size, fit_pair


@dataclass
class Prediction:
    """Disparities of one pair, 1 x H x W each, in pixels of the input images.

    `stages` maps each stage's final disparity blob ("pr_s1", "pr_s2", ...) to its map;
    `disparity` is the last stage's (the model's answer). `near_range_limit` is the share of
    the answer's pixels that read, at the net's input, within 10% of the largest disparity
    the model was trained on (None when the model file does not state that range): nearer
    surfaces than that read too far, and a smaller `scale` brings them into range.

    With both views (`Predictor.predict(both_views=True)` or `adapt`): `right_disparity`, the
    right view's map; `confidence`, 1 x H x W in [0, 1] (crl.inference.self_supervision);
    `report`, the no-ground-truth figures, and with `adapt` those before and after.
    """

    disparity: torch.Tensor
    stages: dict
    near_range_limit: float | None = None
    right_disparity: torch.Tensor | None = None
    confidence: torch.Tensor | None = None
    report: dict = field(default_factory=dict)


# A prediction this close to the trained range's top is where a net saturates.
RANGE_MARGIN = 0.9


def build_from_specs(spec_texts, phase="TEST"):
    """One spec text -> CaffeNet; two -> Cascade (stage 1 -> stage 2 by blob names)."""
    from crl.net import build_cascade, build_net

    if len(spec_texts) == 1:
        return build_net(spec_texts[0], phase=phase)
    if len(spec_texts) == 2:
        return build_cascade(list(spec_texts), phase=phase)
    raise ValueError(f"expected the specs of one or two stages, found {len(spec_texts)}")


class Predictor:
    """A TEST-phase net wrapped for users: any image size in, disparity in its pixels out.

    Args:
        network: a TEST-phase CaffeNet or Cascade.
        device: where to run ("cpu", "cuda", ...).
        fit_mode: "resize" (DispNet protocol: resize to multiples of 64 and rescale the
            disparity by the width ratio) or "pad".
        memory_format: layout of the weights and activations. channels_last (the default)
            is faster on CPUs (oneDNN's NHWC convolutions); torch.contiguous_format keeps the
            nets' NCHW tensors.
        autocast_dtype: None (float32 throughout) or torch.bfloat16 / torch.float16: the
            convolutions run under torch.autocast in that type (the custom ops stay float32).
            It pays off where the CPU has bfloat16 instructions and the net is wide
            (docs/benchmarks.md has the measurements).
        compile: run the net through torch.compile (TorchInductor, frozen weights;
            crl/inference/compiled.py). Each new net input size compiles on its first call
            (tens of seconds or more); the eager net stays the reference.
        winograd: run the 3 x 3 stride-1 convolutions with enough channels by Winograd
            F(4x4, 3x3) (crl.ops.winograd): 4x fewer multiplications, float32 on the CPU
            only (under autocast or on other devices the layers stay direct); outputs move
            by about 1e-5 of their size.
        fuse: apply each convolution's leaky ReLU inside the convolution's oneDNN kernel,
            with weights packed once (crl.net.fuse): CPU float32 only; the same outputs to
            float rounding. torch.compile fuses by itself, so not with `compile`.
        max_megapixels: None (the whole pair in one pass) or the most net-input pixels of
            one pass, in millions: a larger pair runs in overlapping full-width bands
            (crl/inference/bands.py), for pairs whose whole pass would not fit in memory.
        scale: the net sees the views resized by about this factor (resize mode only); 0.5
            halves the disparities the net must read, for pairs whose near surfaces exceed
            the trained range.
        disparity_range: the largest disparity (net-input pixels) the model was trained on,
            from its model file; None when unknown.

    Both views must be at least 64 pixels a side (crl.util.input_fit.MIN_SIDE). Disparities
    come out clamped to >= 0, as the Caffe releases clamp their final outputs.
    """

    def __init__(self, network, device="cpu", fit_mode="resize",
                 memory_format=torch.channels_last, autocast_dtype=None, compile=False,
                 max_megapixels=None, winograd=False, fuse=False, scale=1.0, disparity_range=None):
        if fuse and compile:
            raise ValueError("fuse and compile: the compiled graph fuses its activations by "
                             "itself; give one of them")
        self.device = resolve_device(device)
        self.memory_format = memory_format
        self.autocast_dtype = autocast_dtype
        self.network = network.to(self.device, memory_format=memory_format).eval()
        self.winograd_layers = use_winograd(self.network) if winograd else 0
        self.fused_layers = fuse_activations(self.network) if fuse else 0
        self.fit_mode = fit_mode
        InputFit.for_size(MIN_SIDE, MIN_SIDE, fit_mode, scale=scale)  # refuses a scale it cannot use
        self.scale, self.disparity_range = float(scale), disparity_range
        self.stage_blobs = self._stage_blobs()
        forward = forward_blobs(self.network, self.stage_blobs, self.device.type, autocast_dtype)
        self._forward = compile_forward(forward) if compile else forward
        self.compiled = compile
        # Test-time adaptation (predict(adapt=...)): the last adapted copy of the net, where
        # the next pair starts when adapt_across is set; adapt_progress(step, loss, seconds).
        self.adapted_network, self.adapt_across, self.adapt_progress = None, False, None
        self.model_file = None  # what from_checkpoint read, less the weights
        if max_megapixels is not None and not max_megapixels > 0:
            raise ValueError(f"max_megapixels: expected a positive number of megapixels, found "
                             f"{max_megapixels}")
        self.max_pixels = None if max_megapixels is None else max_megapixels * 1e6

    def _stage_blobs(self):
        stages = getattr(self.network, "stages", None)
        if stages is None:
            return [self.network.disparity_blob]
        return [STAGE1_DISPARITY, stages[-1].disparity_blob]

    @classmethod
    def from_checkpoint(cls, path, device="cpu", fit_mode="resize",
                        memory_format=torch.channels_last, autocast_dtype=None, compile=False,
                        max_megapixels=None, winograd=False, fuse=False, scale=1.0):
        payload = read_model_file(path)
        network = build_from_specs(list(payload["spec_text"].values()))
        state = {name: tensor.float() if tensor.is_floating_point() else tensor
                 for name, tensor in payload["model"].items()}
        try:
            network.load_state_dict(state)
        except RuntimeError as error:
            raise ModelFileError(f"{path}: weights do not fit the spec stored with them: {error}") \
                from error
        predictor = cls(network, device=device, fit_mode=fit_mode, memory_format=memory_format,
                        autocast_dtype=autocast_dtype, compile=compile,
                        max_megapixels=max_megapixels, winograd=winograd, fuse=fuse, scale=scale,
                        disparity_range=payload.get("disparity_range"))
        predictor.model_file = {key: value for key, value in payload.items() if key != "model"}
        predictor.model_file["path"] = str(path)
        return predictor

    def _net_pair(self, left, right):
        check_min_size(left.shape[-2], left.shape[-1], "image pair")
        net_left, net_right, fit = fit_pair(left.float(), right.float(), self.fit_mode, self.scale)
        net_left, net_right = (view.to(self.device, memory_format=self.memory_format)
                               for view in (net_left, net_right))
        return net_left, net_right, fit

    def stage_maps(self, net_left, net_right):
        """{stage blob: float map} for views already fitted to the net (multiples of 64, on the
        device): one pass, in bands when it is too large. Gradients are not switched off."""
        height, width = net_left.shape[-2:]
        if self.max_pixels is not None and height * width > self.max_pixels:
            outputs = run_in_bands(self._forward, net_left, net_right,
                                   window_rows(self.max_pixels, width))
        else:
            outputs = self._forward(net_left, net_right)
        return {blob: outputs[blob].float() for blob in self.stage_blobs}

    def predict(self, left, right, adapt=None, both_views=False):
        """left, right: 3 x H x W RGB in [0, 1] (or N x 3 x H x W) -> Prediction (N dims kept
        when given).

        adapt: an AdaptOptions to adapt the net on this pair first (crl.inference.adapt; one
        pair at a time); the loaded weights stay as they are, unless `adapt_across` is set,
        when the adapted weights are where the next pair's adaptation starts. both_views: also
        the right view's map (flip-and-swap), the confidence map and the no-ground-truth
        figures (one more pass); adaptation gives them anyway."""
        batched = left.dim() == 4
        net_left, net_right, fit = self._net_pair(left, right)
        if adapt is not None:
            return self._predict_adapted(left, right, net_left, net_right, fit, adapt, batched)
        with torch.no_grad():
            maps = self.stage_maps(net_left, net_right)
            right_map = None
            if both_views:
                right_map = right_view_disparity(
                    lambda a, b: self.stage_maps(a, b)[self.stage_blobs[-1]], net_left, net_right)
            prediction = self._prediction(maps, fit, batched)
            if right_map is not None:
                proxy = known = None
                if net_left.shape[0] == 1:  # SGBM runs on one pair
                    proxy, known = self._proxy(left, right, fit)
                describe_views(prediction, net_left, net_right, maps[self.stage_blobs[-1]],
                               right_map, fit, batched, proxy, known)
        return prediction

    def _proxy(self, left, right, fit):
        from crl.inference.views import sgbm_proxy

        return tuple(tensor.to(self.device) for tensor in sgbm_proxy(left, right, fit))

    def _check_adaptable(self, left):
        problems = [flag for flag, given in (("compile", self.compiled), ("fuse", self.fused_layers),
                                             ("max_megapixels", self.max_pixels is not None)) if given]
        if problems:
            raise ValueError(f"adapt: not with {', '.join(problems)} (adaptation trains an eager "
                             f"copy of the whole pass)")
        if left.dim() == 4 and left.shape[0] != 1:
            raise ValueError(f"adapt: one pair at a time, found a batch of {left.shape[0]}")

    def _predict_adapted(self, left, right, net_left, net_right, fit, options, batched):
        from crl.inference.adapt import adapt_pair

        self._check_adaptable(left)
        proxy = known = None
        if options.proxy > 0 or options.guard:  # the guard referees with held-out pixels
            proxy, known = self._proxy(left, right, fit)
        start = self.adapted_network if self.adapt_across and self.adapted_network is not None \
            else self.network
        result = adapt_pair(start, net_left, net_right, options, proxy, known,
                            autocast_dtype=self.autocast_dtype, report=self.adapt_progress)
        if not result.kept_start:
            self.adapted_network = result.network
        with torch.no_grad():
            prediction = self._prediction(result.stages, fit, batched)
            describe_views(prediction, net_left, net_right, result.disparity,
                           result.right_disparity, fit, batched, proxy, known)
        prediction.report["adapt"] = {
            "steps": options.steps, "seconds": round(sum(result.step_seconds), 3),
            "kept_start": result.kept_start, "guard": result.guard_reason or None,
            "before": result.start.as_dict(),
            "after": result.adapted.as_dict()}
        return prediction

    def _prediction(self, maps, fit, batched):
        stages = {}
        for blob in self.stage_blobs:
            # A net without a final clamp can predict slightly negative values; d >= 0 always.
            disparity = fit.from_net(maps[blob]).clamp_min(0).cpu().contiguous()
            stages[blob] = disparity if batched else disparity[0]
        near = None
        if self.disparity_range:
            final = maps[self.stage_blobs[-1]]
            near = float((final >= RANGE_MARGIN * self.disparity_range).float().mean())
        return Prediction(disparity=stages[self.stage_blobs[-1]], stages=stages, near_range_limit=near)

    def save_adapted(self, path, note=""):
        """Write the last adapted weights as a model file (crl.io.model_file)."""
        if self.adapted_network is None:
            raise ValueError("save_adapted: no pair was adapted (or the guard kept the start for "
                             "every pair)")
        if self.model_file is None:
            raise ValueError("save_adapted: this predictor was not loaded from a model file")
        state = {name: tensor.detach().cpu().contiguous()
                 for name, tensor in self.adapted_network.state_dict().items()}
        return write_model_file(self.model_file, state, path, note)

    def __call__(self, left, right):
        """The evaluation method contract: (left, right) 3 x H x W -> 1 x H x W disparity."""
        return self.predict(left, right).disparity


def load_predictor(path, device="cpu", fit_mode="resize", autocast_dtype=None, compile=False,
                   max_megapixels=None, winograd=False, fuse=False, scale=1.0):
    """A checkpoint file -> Predictor (used by crl evaluate, crl infer and crl demo)."""
    return Predictor.from_checkpoint(path, device=device, fit_mode=fit_mode,
                                     autocast_dtype=autocast_dtype, compile=compile,
                                     max_megapixels=max_megapixels, winograd=winograd, fuse=fuse,
                                     scale=scale)
