"""Cascades composed from the stage specs by blob names (docs/conventions.md §3): CRL and the other pairs."""

from pathlib import Path

import pytest
import torch

import crl.ops
from crl.net import build_cascade

PROTOTXT = Path(__file__).resolve().parents[1] / "prototxt"
HEIGHT, WIDTH = 64, 128
pytestmark = pytest.mark.skipif(not (hasattr(crl.ops, "warp") and hasattr(crl.ops, "downsample")),
                                reason="crl.ops.warp / crl.ops.downsample have not landed yet")


def spec(name):
    return PROTOTXT / f"{name}.prototxt"


def inputs(train):
    torch.manual_seed(0)
    blobs = {"left": torch.rand(1, 3, HEIGHT, WIDTH), "right": torch.rand(1, 3, HEIGHT, WIDTH)}
    if train:
        blobs["disp_gt"] = torch.rand(1, 1, HEIGHT, WIDTH) * 20 + 1
    return blobs


SIZES = {name: (1, c, HEIGHT, WIDTH) for name, c in (("left", 3), ("right", 3), ("disp_gt", 1))}


@pytest.fixture(scope="module")
def crl_train():
    return build_cascade([spec("dispfulnet"), spec("dispresnet")], "TRAIN", SIZES)


def test_crl_cascade_wires_stages_by_blob_name(crl_train):
    cascade = crl_train
    assert cascade.input_names == ["left", "right", "disp_gt"]
    assert cascade.upsample is None           # DispFulNet predicts pr_s1 at full resolution
    assert cascade.disparity_blob == "pr_s2"
    assert set(cascade.loss_weights) == {"loss_s1_64", "loss_s1_32", "loss_s1_16", "loss_s1_8",
                                         "loss_s1_4", "loss_s1_2", "loss_s1", "loss_s2_16",
                                         "loss_s2_8", "loss_s2_4", "loss_s2_2", "loss_s2"}
    out = cascade(blobs=["0:pr_s1", "1:pr_s2", "1:left_s"], **inputs(train=True))
    torch.testing.assert_close(out["pr_s1"], out["0:pr_s1"])
    assert out["1:pr_s2"].shape == (1, 1, HEIGHT, WIDTH)
    assert out["1:left_s"].shape == (1, 3, HEIGHT, WIDTH)
    total = cascade.total_loss(out)
    stage2_only = cascade.total_loss(out, stages=(1,))
    torch.testing.assert_close(total, cascade.stages[0].total_loss(out) + stage2_only)


def test_frozen_stage1_gets_no_gradient_and_keeps_eval(crl_train):
    cascade = crl_train.freeze_stage(0)
    cascade.train()
    assert not cascade.stages[0].training and cascade.stages[1].training
    names = sum((g["param_names"] for g in cascade.param_groups(1e-4, 4e-4)), [])
    assert names and all(name.startswith("stages.1.") for name in names)
    assert set(names) <= set(cascade.state_dict())
    assert not any(p.requires_grad for p in cascade.stages[0].parameters())
    out = cascade(**inputs(train=True))
    cascade.total_loss(out, stages=(1,)).backward()
    assert all(p.grad is None for p in cascade.stages[0].parameters())
    assert cascade.stages[1].conv1.weight.grad is not None
    cascade.freeze_stage(0, frozen=False)
    assert cascade.stages[0].training and cascade.stages[0].conv1.weight.requires_grad


@pytest.mark.parametrize("stage1, stage2, final, factor", [
    ("dispnetc", "dispnets", "pr_s2_2", 2),
    ("dispnetc", "dispresnet", "pr_s2", 1),
    ("dispfulnet", "dispnets", "pr_s2_2", 2),
])
def test_the_papers_other_pairs(stage1, stage2, final, factor):
    cascade = build_cascade([spec(stage1), spec(stage2)], "TEST", SIZES)
    assert (cascade.upsample is not None) == (stage1 == "dispnetc")   # pr_s1_2 -> full size
    cascade.eval()
    with torch.no_grad():
        out = cascade(**inputs(train=False))
    assert out["pr_s1"].shape == (1, 1, HEIGHT, WIDTH)
    assert list(out) == (["pr_s1_2"] if stage1 == "dispnetc" else []) + ["pr_s1", final]
    assert out[final].shape == (1, 1, HEIGHT // factor, WIDTH // factor)


def test_stage_names_must_be_distinct():
    with pytest.raises(ValueError, match="expected distinct output names per stage"):
        build_cascade([spec("dispnets"), spec("dispnets")], "TEST",
                      {**SIZES, "pr_s1": (1, 1, HEIGHT, WIDTH)})
