"""Small real checkpoints for inference and CLI tests: the shipped specs at 1/16 width,
with random weights, saved the way crl.train saves them."""

from pathlib import Path

import torch

from crl.net import build_cascade, build_net
from crl.proto.narrow import narrow
from crl.train.checkpoint import save_checkpoint

SPECS = Path(__file__).resolve().parent.parent / "prototxt"


def narrow_spec(name, divide=16):
    return narrow((SPECS / f"{name}.prototxt").read_text(), divide, f"{name}.prototxt")


def write_checkpoint(path, stages=("dispfulnet", "dispresnet"), divide=16, seed=0):
    """A TRAIN-phase net (one stage or the cascade) with random weights -> checkpoint file."""
    torch.manual_seed(seed)
    texts = [narrow_spec(name, divide) for name in stages]
    if len(texts) == 1:
        network, prefixes = build_net(texts[0], phase="TRAIN"), [""]
        spec_text = {stages[0]: texts[0]}
    else:
        network, prefixes = build_cascade(texts, phase="TRAIN"), ["stages.0.", "stages.1."]
        spec_text = {f"stage{i + 1}:{name}": text for i, (name, text) in enumerate(zip(stages, texts))}
    save_checkpoint(path, model_state=network.state_dict(), stage_prefixes=prefixes,
                    optimizer_state={}, schedule={}, iteration=0, spec_text=spec_text)
    return Path(path)
