"""The training loop's mechanics on tiny stand-in nets that honour the CaffeNet contract
(forward(left=, right=, disp_gt=) -> dict with loss tops, loss_weights, param_groups).

The real specs go through the same loop in test_train_schedule.py; these stand-ins keep
the mechanics (resume, freezing, NaN stop, checkpoints, iter_size) fast to test.
"""

import csv

import pytest
import torch
from torch import nn

from crl.data import RandomCrop, make_dataset
from crl.io.model_file import read_model_file
from crl.net.caffe_net import ParamEntry, group_params
from crl.train import checkpoint as ckpt
from crl.train.batches import training_batches
from crl.train.model import SegmentModel
from crl.train.run_log import RunLog
from crl.train.solver_config import SolverConfig
from crl.train.trainer import LoopSettings, NonFiniteLossError, Trainer


def masked_l1(prediction, target):
    valid = torch.isfinite(target)
    return (prediction - target).abs()[valid].mean()


class StandInStage(nn.Module):
    """A 3x3 conv over the concatenated inputs; `pr` its prediction, `loss` an L1 top."""

    def __init__(self, in_channels, pr, loss):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, 1, 3, padding=1)
        self.register_buffer("mean", torch.zeros(3))
        self.pr, self.loss_top = pr, loss
        self.loss_weights = {loss: 1.0}
        self.disparity_blob = pr

    def forward(self, inputs, disp_gt, base=0.0):
        out = base + 8.0 * self.conv(inputs)
        return {self.pr: out, self.loss_top: masked_l1(out, disp_gt)}

    def param_groups(self, base_lr, weight_decay):
        entries = [ParamEntry("conv.weight", self.conv.weight, 1.0, 1.0),
                   ParamEntry("conv.bias", self.conv.bias, 2.0, 0.0)]
        return group_params(entries, base_lr, weight_decay)


class StandInNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.stage = StandInStage(6, "pr_s1", "loss_s1")
        self.loss_weights = self.stage.loss_weights
        self.disparity_blob = "pr_s1"

    def forward(self, blobs=None, *, left, right, disp_gt):
        return self.stage(torch.cat([left, right], 1), disp_gt)

    def param_groups(self, base_lr, weight_decay):
        return self.stage.param_groups(base_lr, weight_decay)


class StandInCascade(nn.Module):
    def __init__(self):
        super().__init__()
        self.stages = nn.ModuleList([StandInNet(), StandInStage(7, "pr_s2", "loss_s2")])

    def forward(self, blobs=None, *, left, right, disp_gt):
        first = self.stages[0](left=left, right=right, disp_gt=disp_gt)
        pr_s1 = first["pr_s1"]
        second = self.stages[1](torch.cat([left, right, pr_s1], 1), disp_gt, base=pr_s1)
        return {**first, **second, "1:pr_s2": second["pr_s2"]}


def standin_model(stage):
    torch.manual_seed(0)
    if stage == 1:
        net = StandInNet()
        return SegmentModel(net, [net], spec_text={"standin": "name: 'standin'"})
    cascade = StandInCascade()
    return SegmentModel(cascade, list(cascade.stages), frozen=(0,) if stage == 2 else (),
                        spec_text={"stage1": "a", "stage2": "b"})


@pytest.fixture(scope="module")
def dataset():
    return make_dataset("synthetic", None, "train", length=6, height=48, width=96, max_disparity=16)


def make_trainer(out, model, dataset, solver, stop_after=0, resume=False, start=0,
                 memory_format=torch.contiguous_format, autocast_dtype=None):
    def batches(first):
        return training_batches(dataset, 2, transform=RandomCrop((32, 64)), seed=5, start_iteration=first)

    run_log = RunLog(out, total=solver.max_iter, start=start, tensorboard=False, progress=False,
                     resume=resume)
    return Trainer(model, solver, batches, run_log=run_log, run_info={"segment": "1S"},
                   settings=LoopSettings(out_dir=out, stop_after=stop_after),
                   memory_format=memory_format, autocast_dtype=autocast_dtype)


def read_losses(path):
    with open(path, newline="") as handle:
        return {int(row["iteration"]): float(row["loss"]) for row in csv.DictReader(handle)}


SOLVER = SolverConfig(base_lr=1e-2, max_iter=8, type="ADAM", momentum=0.9, delta=1e-4,
                      weight_decay=4e-4, lr_policy="multistep", gamma=0.5, stepvalue=(4,),
                      snapshot=3)


def test_resumed_run_reproduces_uninterrupted_losses(tmp_path, dataset):
    whole = make_trainer(tmp_path / "whole", standin_model(1), dataset, SOLVER)
    whole.train()
    whole.run_log.close()

    killed = make_trainer(tmp_path / "killed", standin_model(1), dataset, SOLVER, stop_after=5)
    killed.train()  # stops after update 5; the last snapshot is at iteration 3
    killed.run_log.close()
    latest = ckpt.latest_checkpoint(tmp_path / "killed")
    assert latest.name == ckpt.checkpoint_name(3)

    resumed = make_trainer(tmp_path / "killed", standin_model(1), dataset, SOLVER, resume=True, start=3)
    resumed.resume(latest)
    assert resumed.iteration == 3
    resumed.train()
    resumed.run_log.close()

    expected = read_losses(tmp_path / "whole" / "train_log.csv")
    got = read_losses(tmp_path / "killed" / "train_log.csv")
    assert sorted(got) == list(range(8))
    assert got == expected  # bit-for-bit: same batches, same optimizer state
    final_a = read_model_file(tmp_path / "whole" / ckpt.FINAL_NAME)["model"]
    final_b = read_model_file(tmp_path / "killed" / ckpt.FINAL_NAME)["model"]
    assert all(torch.equal(final_a[k], final_b[k]) for k in final_a)


def test_channels_last_training_matches_nchw(tmp_path, dataset):
    # crl train trains channels_last by default (faster oneDNN convolutions): the batches
    # must reach the net in that layout and the run must follow the NCHW one to rounding.
    layouts = []
    model = standin_model(1)
    model.network.register_forward_pre_hook(
        lambda module, args, kwargs: layouts.append(
            kwargs["left"].is_contiguous(memory_format=torch.channels_last)), with_kwargs=True)
    model.to(memory_format=torch.channels_last)
    fast = make_trainer(tmp_path / "cl", model, dataset, SOLVER,
                        memory_format=torch.channels_last)
    fast.train()
    fast.run_log.close()
    plain = make_trainer(tmp_path / "nchw", standin_model(1), dataset, SOLVER)
    plain.train()
    plain.run_log.close()
    assert layouts and all(layouts)
    got = read_losses(tmp_path / "cl" / "train_log.csv")
    expected = read_losses(tmp_path / "nchw" / "train_log.csv")
    assert sorted(got) == sorted(expected) == list(range(8))
    for iteration in got:
        assert got[iteration] == pytest.approx(expected[iteration], rel=1e-4)


def test_bfloat16_autocast_training_follows_float32(tmp_path, dataset):
    dtypes = []
    model = standin_model(1)
    model.network.stage.conv.register_forward_hook(
        lambda module, args, output: dtypes.append(output.dtype))
    fast = make_trainer(tmp_path / "bf16", model, dataset, SOLVER, autocast_dtype=torch.bfloat16)
    fast.train()
    fast.run_log.close()
    plain = make_trainer(tmp_path / "fp32", standin_model(1), dataset, SOLVER)
    plain.train()
    plain.run_log.close()
    assert dtypes and set(dtypes) == {torch.bfloat16}  # the convolution ran in bfloat16
    got = read_losses(tmp_path / "bf16" / "train_log.csv")
    expected = read_losses(tmp_path / "fp32" / "train_log.csv")
    for iteration in expected:
        assert got[iteration] == pytest.approx(expected[iteration], rel=0.05)
    final = read_model_file(tmp_path / "bf16" / ckpt.FINAL_NAME)["model"]
    assert all(t.dtype == torch.float32 for t in final.values() if t.is_floating_point())


def test_checkpoint_contents_and_atomic_write(tmp_path, dataset):
    trainer = make_trainer(tmp_path, standin_model(1), dataset,
                           SOLVER.with_overrides(max_iter=3, snapshot=3))
    trainer.train()
    trainer.run_log.close()
    payload = read_model_file(tmp_path / ckpt.checkpoint_name(3))
    assert set(payload) >= {"model", "optimizer", "schedule", "iteration", "rng", "spec_text",
                            "input_mean", "stage_prefixes"}
    assert payload["iteration"] == 3 and payload["schedule"]["segment"] == "1S"
    assert "stage.conv.weight" in payload["model"]  # plain state_dict keys
    assert set(payload["input_mean"]) == {"stage.mean"}
    assert payload["schedule"]["solver"]["base_lr"] == 1e-2
    assert not list(tmp_path.glob(".*.tmp.*"))  # no temp file left behind
    assert (tmp_path / ckpt.LAST_POINTER).read_text().strip() == ckpt.FINAL_NAME


def test_stage_one_unchanged_after_stage_two_segment(tmp_path, dataset):
    model = standin_model(2)
    before = {k: v.clone() for k, v in model.stages[0].state_dict().items()}
    stage2_before = model.stages[1].conv.weight.detach().clone()
    trainer = make_trainer(tmp_path, model, dataset, SOLVER.with_overrides(max_iter=4, snapshot=0))
    trainer.train()
    trainer.run_log.close()
    after = model.stages[0].state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not torch.equal(stage2_before, model.stages[1].conv.weight)
    assert not model.stages[0].training  # frozen stage kept in eval mode
    trained = {id(p) for g in trainer.optimizer.param_groups for p in g["params"]}
    assert not any(id(p) in trained for p in model.stages[0].parameters())
    assert set(model.loss_weights()) == {"loss_s2"}


def test_nan_loss_stops_naming_iteration_and_checkpoint(tmp_path, dataset):
    model = standin_model(1)
    trainer = make_trainer(tmp_path, model, dataset, SOLVER.with_overrides(max_iter=6, snapshot=2))
    original = model.loss

    def poisoned(outputs):
        loss = original(outputs)
        return loss * float("nan") if trainer.iteration == 3 else loss

    model.loss = poisoned
    with pytest.raises(NonFiniteLossError, match=r"iteration 3: the loss is nan.*checkpoint_iter_00000002"):
        trainer.train()
    trainer.run_log.close()


def test_iter_size_update_is_the_mean_of_micro_batch_gradients(tmp_path, dataset):
    """Caffe's iter_size: gradients of iter_size batches are summed, then divided by
    iter_size (Solver::Normalize) before the update."""
    solver = SolverConfig(base_lr=0.1, max_iter=1, type="SGD", iter_size=2)
    reference = standin_model(1)
    stream = training_batches(dataset, 2, transform=RandomCrop((32, 64)), seed=5)
    for _ in range(2):
        batch = next(stream)
        reference.loss(reference(batch["left"], batch["right"], batch["disparity"])).backward()
    weight = reference.network.stage.conv.weight
    expected = weight.detach() - 0.1 * weight.grad / 2

    model = standin_model(1)
    trainer = make_trainer(tmp_path, model, dataset, solver)
    trainer.train()
    trainer.run_log.close()
    assert torch.allclose(model.network.stage.conv.weight, expected, rtol=1e-5, atol=1e-7)
    assert len(read_losses(tmp_path / "train_log.csv")) == 1
