"""Stage 2 trained on stage-1 maps part of the way to the truth (`--stage2-truth-mix P`).

Trained on stage 1's answers alone, stage 2 learns the shape of stage 1's errors (maps
smoothed across depth edges) and corrects that shape wherever the views show an edge, even
where the map in front of it is right: handed the truth, the shipped stage 2 moves it by
about 1 px (measured by feeding it the truth as its stage-1 map). With probability P a training
sample's stage-1 map is replaced by `d + a (truth - d)`, `a` uniform in [0, 1], where the
truth is known: the same error shapes at every strength from none to all, so that how much
stage 2 corrects has to follow what the views show (the warp's error) rather than where
the edges are. Inference and validation never mix: the cascade mixes only in training mode.
The draws are seeded by a hash of the batch's truth: batches are a pure function of (seed,
iteration, rank) (crl.train.batches), so a resumed run draws what the uninterrupted one would,
and nothing else's random numbers move.
"""

import hashlib

import torch


def _batch_generator(truth: torch.Tensor) -> torch.Generator:
    digest = hashlib.blake2b(truth.detach().float().cpu().numpy().tobytes(), digest_size=8).digest()
    return torch.Generator().manual_seed(int.from_bytes(digest, "little") >> 1)


class TruthMix:
    """(stage-1 disparity N x 1 x H x W, truth N x 1 x H x W, NaN = unknown) -> the map stage
    2 is given."""

    def __init__(self, probability: float):
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"--stage2-truth-mix: expected a probability in [0, 1], found {probability:g}")
        self.probability = float(probability)

    def __call__(self, disparity: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
        if truth.shape != disparity.shape:
            raise ValueError(f"--stage2-truth-mix: the truth is {tuple(truth.shape)}, stage 1's map "
                             f"{tuple(disparity.shape)}; they must be the same size")
        count = disparity.shape[0]
        generator = _batch_generator(truth)
        mixed = torch.rand(count, generator=generator) < self.probability
        share = torch.rand(count, generator=generator) * mixed
        share = share.view(count, 1, 1, 1).to(disparity.device, disparity.dtype)
        known = torch.isfinite(truth)
        toward_truth = disparity + share * (torch.nan_to_num(truth, nan=0.0, posinf=0.0) - disparity)
        return torch.where(known, toward_truth, disparity)


def mix_truth_into_stage2(model, probability: float) -> TruthMix:
    """Give the cascade of a SegmentModel a TruthMix for the stage-1 map stage 2 sees."""
    network = model.network
    if getattr(network, "stages", None) is None:
        raise ValueError("--stage2-truth-mix: the segment trains one net; it needs a cascade "
                         "segment (2 or 0) whose stage 2 learns")
    network.stage1_transform = TruthMix(probability)
    return network.stage1_transform
