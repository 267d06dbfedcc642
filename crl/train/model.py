"""The networks one schedule segment runs, and which of them learn.

Segment `1D` trains a single stage-1 net. Segments `2D` and `0D` run the cascade
(stage 1 -> stage 2, wired by blob names); `2D` freezes stage 1: no gradients, its
parameters out of the optimizer, and kept in eval mode so its input-mean layer does not
re-estimate the mean. The loss is the Caffe net loss (sum of loss_weight x loss top) over
the stages that learn.
"""

from torch import nn

from crl.net.caffe_net import weighted_loss
from crl.net.cascade import STAGE1_DISPARITY
from crl.proto.text_format import prototxt_path

STAGE2_PREDICTION = "pr_s2"


def read_spec(spec):
    """A prototxt path or text (told apart by crl.proto's `prototxt_path`) -> (name, text,
    source), `source` being what to build from (the path when there is one, so that spec
    errors name the file)."""
    path = prototxt_path(spec)
    if path is None:
        return "net", spec, spec
    return path.stem, path.read_text(encoding="utf-8"), str(path)


class SegmentModel(nn.Module):
    """Wraps a stage-1 net or a cascade for training.

    Args:
        network: a CaffeNet (one stage) or a crl.net.Cascade (two stages, `.stages`).
        stages: the stage nets in order, submodules of `network`.
        frozen: indices into `stages` that do not learn (the Cascade's freeze_stage when
            the network has one: no grad, eval mode, run under no_grad).
        spec_text: {stage name: prototxt text}, stored in checkpoints.

    forward(left, right, disparity) -> the network's output dict plus the final prediction.
    left, right: N x 3 x H x W RGB in [0, 1]; disparity: N x 1 x H x W, positive, NaN invalid.
    """

    def __init__(self, network, stages, frozen=(), spec_text=None):
        super().__init__()
        self.network = network
        self._stages = list(stages)  # a plain list: the stages are registered under `network`
        self.frozen = frozenset(frozen)
        self.spec_text = dict(spec_text or {})
        for index in self.frozen:
            if hasattr(network, "freeze_stage"):
                network.freeze_stage(index)
            else:
                self._stages[index].requires_grad_(False)
        self.stage_prefixes = self._find_prefixes()
        self.prediction_blob = self._prediction_request()
        self.weight_overrides = {}  # {loss top: weight} from a loss-weight schedule

    @property
    def stages(self):
        return tuple(self._stages)

    def _find_prefixes(self):
        # Relative to `network`, whose state_dict is what checkpoints store.
        by_identity = {id(module): name for name, module in self.network.named_modules()}
        prefixes = []
        for stage in self._stages:
            name = by_identity[id(stage)]
            prefixes.append(f"{name}." if name else "")
        return prefixes

    def _prediction_request(self):
        """The blob to ask the network for: the last stage's finest one-channel output. In
        the TRAIN phase it feeds a loss layer, so it is not an output unless requested; a
        Cascade names a stage's blob as 'k:name'."""
        last = self._stages[-1]
        name = getattr(last, "disparity_blob", None) or (
            STAGE2_PREDICTION if len(self._stages) > 1 else STAGE1_DISPARITY)
        return f"{len(self._stages) - 1}:{name}" if len(self._stages) > 1 else name

    def train(self, mode=True):
        super().train(mode)
        for index in self.frozen:
            self._stages[index].eval()
        return self

    def forward(self, left, right, disparity):
        return self.network(blobs=[self.prediction_blob], left=left, right=right,
                            disp_gt=disparity)

    def learning_stages(self):
        return [s for i, s in enumerate(self._stages) if i not in self.frozen]

    def spec_loss_weights(self, stages=None):
        """{loss top: the spec's loss_weight} of `stages` (default: the stages that learn)."""
        weights = {}
        for stage in self.learning_stages() if stages is None else stages:
            weights.update(stage.loss_weights)
        return weights

    def all_loss_tops(self):
        """The loss tops of every stage, learning or frozen."""
        return set(self.spec_loss_weights(self._stages))

    def set_loss_weights(self, weights):
        """Replace the spec's weights of some loss tops (a loss-weight schedule's step)."""
        self.weight_overrides = dict(weights)

    def loss_weights(self):
        """{loss top: weight} of the stages that learn: the spec's, or the schedule's."""
        weights = self.spec_loss_weights()
        weights.update({k: v for k, v in self.weight_overrides.items() if k in weights})
        return weights

    def loss(self, outputs):
        """Scalar: sum of loss_weight x loss top over the learning stages (Caffe's net loss)."""
        return weighted_loss(self.loss_weights(), outputs)

    def loss_terms(self, outputs):
        """{loss top: float} for logging (unweighted), of the learning stages."""
        return {name: float(outputs[name].detach().sum()) for name in self.loss_weights()}

    def prediction(self, outputs):
        """The final disparity, N x 1 x h x w (full resolution, or 1/2 for DispNetC)."""
        if self.prediction_blob not in outputs:
            raise KeyError(f"the net gave no blob {self.prediction_blob!r} (outputs: {sorted(outputs)})")
        return outputs[self.prediction_blob]

    def predict(self, left, right):
        """Final disparity N x 1 x h x w for views N x 3 x H x W (sides multiples of 64).

        The TRAIN-phase nets want a ground truth for their loss layers; an all-NaN one
        (no valid pixel: L1Loss gives 0) leaves the predictions untouched.
        """
        unknown = left.new_full((left.shape[0], 1, *left.shape[-2:]), float("nan"))
        return self.prediction(self(left, right, unknown))

    def param_groups(self, base_lr, weight_decay):
        """Optimizer groups (crl.net.caffe_net.group_params: lr_mult / decay_mult applied) of
        the learning stages."""
        groups = []
        for stage in self.learning_stages():
            groups.extend(stage.param_groups(base_lr, weight_decay))
        return groups

    def load_stage_weights(self, stage_states):
        """Initialise stage i from stage_states[i] (plain state_dicts), for as many stages as
        both sides have. Returns the number of stages loaded."""
        count = min(len(stage_states), len(self._stages))
        for stage, state in zip(self._stages[:count], stage_states[:count]):
            stage.load_state_dict(state)
        return count
