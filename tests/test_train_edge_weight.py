"""Training's --edge-weight: errors near the ground truth's depth edges weigh more in every
L1Loss of the stages that learn; 0 leaves the paper's loss exactly as it was."""

import subprocess
import sys

import pytest
import torch

from crl.io.model_file import read_model_file
from crl.layers.loss import L1Loss, depth_edge_mask
from crl.train import checkpoint as ckpt
from crl.train.schedule import parse_schedule
from crl.train.segment import build_segment_model, train_segment, weigh_depth_edges

from test_train_schedule import ROOT, rows, segment_options, specs  # noqa: F401 (fixture)


def step_target():
    """1 x 1 x 6 x 12: 2 px left of column 6, 6 px from it on; one pixel without ground truth."""
    target = torch.full((1, 1, 6, 12), 2.0)
    target[..., 6:] = 6.0
    target[0, 0, 0, 0] = float("nan")
    return target


def test_the_mask_is_the_pixels_within_two_of_a_step_over_one_px():
    mask = depth_edge_mask(step_target())[0, 0]
    assert mask[:, 3:9].all() and not mask[:, :3].any() and not mask[:, 9:].any()
    slope = torch.arange(12.0).mul(0.5).expand(1, 1, 6, 12)  # 0.5 px a column: no edge
    assert not depth_edge_mask(slope).any()
    lone_nan = torch.full((1, 1, 6, 12), 3.0)
    lone_nan[0, 0, 2, 5] = float("nan")  # no ground truth is not an edge
    assert not depth_edge_mask(lone_nan).any()


def test_edge_pixels_weigh_one_plus_the_weight_and_the_normaliser_stays():
    target, prediction = step_target(), torch.zeros(1, 1, 6, 12)
    loss = L1Loss(normalize_by_num_entries=True)
    plain = loss(prediction, target)
    loss.edge_weight = 3.0
    valid = ~torch.isnan(target)
    near = depth_edge_mask(target) & valid
    expected = (target[valid].sum() + 3.0 * target[near].sum()) / valid.sum()
    assert loss(prediction, target).item() == pytest.approx(expected.item())
    assert plain.item() == pytest.approx((target[valid].sum() / valid.sum()).item())
    prediction.requires_grad_(True)
    loss(prediction, target).backward()
    gradient = prediction.grad[0, 0]
    assert gradient[1, 4].item() == pytest.approx(4 * gradient[1, 0].item())


def test_only_the_stages_that_learn_get_the_weight(specs):  # noqa: F811
    model = build_segment_model(parse_schedule("2S")[0], *specs)
    assert weigh_depth_edges(model, 2.0) > 0
    stage1, stage2 = model.stages
    weights = lambda net: {m.edge_weight for m in net.modules() if isinstance(m, L1Loss)}  # noqa: E731
    assert weights(stage1) == {0.0} and weights(stage2) == {2.0}
    with pytest.raises(ValueError, match="must be >= 0"):
        weigh_depth_edges(model, -1.0)


def test_weight_zero_trains_exactly_as_without_it(specs, tmp_path):  # noqa: F811
    train_segment(segment_options(specs, tmp_path / "plain", iters=3))
    train_segment(segment_options(specs, tmp_path / "zero", iters=3, edge_weight=0.0))
    train_segment(segment_options(specs, tmp_path / "edges", iters=3, edge_weight=4.0))
    losses = {name: [float(r["loss"]) for r in rows(tmp_path / name / "train_log.csv")]
              for name in ("plain", "zero", "edges")}
    assert losses["zero"] == losses["plain"]
    assert losses["edges"] != losses["plain"]
    final = read_model_file(tmp_path / "edges" / ckpt.FINAL_NAME)
    assert final["iteration"] == 3


@pytest.mark.parametrize("value, message", [("-1", "expected a weight >= 0, got -1"),
                                            ("lots", "expected a weight, got 'lots'")])
def test_train_py_refuses_a_bad_edge_weight(specs, tmp_path, value, message):  # noqa: F811
    command = [sys.executable, str(ROOT / "tools/train.py"), "--segment", "1S", "--net1", specs[0],
               "--solver", str(ROOT / "prototxt/solver_synthetic.prototxt"), "--out", str(tmp_path),
               "--edge-weight", value]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
