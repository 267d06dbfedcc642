"""Caffe solver semantics: prototxt fields, lr policies, Adam / SGD steps, lr_mult / decay_mult."""

import math
from pathlib import Path

import pytest
import torch

from crl.net.caffe_net import ParamEntry, group_params
from crl.proto.text_format import parse_text
from crl.train.caffe_adam import CaffeAdam
from crl.train.caffe_sgd import CaffeSGD
from crl.train.lr_policy import apply_learning_rate, learning_rate
from crl.train.optim import make_optimizer
from crl.train.solver_config import SolverConfig, SolverConfigError, load_solver, solver_from_message

DISPNET_LIKE = """
net: "train.prototxt"
base_lr: 1e-4
lr_policy: "multistep"
gamma: 0.5
stepvalue: 100
stepvalue: 250
momentum: 0.9
momentum2: 0.999
delta: 1e-4
weight_decay: 0.0004
max_iter: 400
snapshot: 50
display: 10
solver_mode: GPU
type: "Adam"
"""


def solver(text, name="solver.prototxt"):
    return solver_from_message(parse_text(text, name), name)


def test_prototxt_fields_and_defaults():
    config = solver(DISPNET_LIKE)
    assert config.type == "ADAM"
    assert config.stepvalue == (100, 250)
    assert config.delta == 1e-4 and config.momentum2 == 0.999
    assert config.iter_size == 1 and config.regularization_type == "L2"  # Caffe defaults


def test_deprecated_solver_type_enum_is_accepted():
    config = solver("base_lr: 0.1 max_iter: 3 solver_type: ADAM")
    assert config.type == "ADAM"


def test_unknown_field_names_file_line_col():
    with pytest.raises(SolverConfigError, match=r"s\.prototxt:2:1: unknown solver field 'lr_polcy'"):
        solver("base_lr: 0.1\nlr_polcy: \"step\"\nmax_iter: 3", "s.prototxt")


def test_missing_and_invalid_fields_are_reported():
    with pytest.raises(SolverConfigError, match="needs max_iter"):
        solver("base_lr: 0.1")
    with pytest.raises(SolverConfigError, match="needs stepvalue"):
        solver('base_lr: 0.1 max_iter: 3 lr_policy: "multistep"')
    with pytest.raises(SolverConfigError, match="increasing"):
        solver('base_lr: 0.1 max_iter: 3 lr_policy: "multistep" stepvalue: 5 stepvalue: 2')
    with pytest.raises(SolverConfigError, match="max_iter expects type int"):
        solver('base_lr: 0.1 max_iter: "many"')


@pytest.mark.parametrize("iteration, expected", [
    (0, 1e-4), (99, 1e-4), (100, 5e-5), (249, 5e-5), (250, 2.5e-5), (399, 2.5e-5)])
def test_multistep_boundaries(iteration, expected):
    # Caffe: the decayed rate already applies at the update numbered `stepvalue`.
    assert learning_rate(solver(DISPNET_LIKE), iteration) == pytest.approx(expected, rel=1e-12)


def test_fixed_step_poly_policies():
    base = SolverConfig(base_lr=0.01, max_iter=100)
    assert learning_rate(base, 77) == 0.01
    step = base.with_overrides(lr_policy="step", gamma=0.1, stepsize=30)
    assert [learning_rate(step, i) for i in (0, 29, 30, 59, 60)] == pytest.approx(
        [0.01, 0.01, 0.001, 0.001, 0.0001])
    poly = base.with_overrides(lr_policy="poly", power=0.9)
    assert learning_rate(poly, 0) == 0.01
    assert learning_rate(poly, 50) == pytest.approx(0.01 * 0.5 ** 0.9)
    assert learning_rate(poly, 100) == 0.0


def caffe_adam_by_hand(w, grads, lr, beta1, beta2, delta, decay):
    """Scalar re-derivation of AdamSolver::ComputeUpdateValue (t = iter + 1)."""
    m = v = 0.0
    for t, g in enumerate(grads, start=1):
        g = g + decay * w
        m = beta1 * m + (1 - beta1) * g
        v = beta2 * v + (1 - beta2) * g * g
        w = w - lr * math.sqrt(1 - beta2 ** t) / (1 - beta1 ** t) * m / (math.sqrt(v) + delta)
    return w


def test_caffe_adam_equals_hand_computed_steps():
    w0, grads = 0.7, [0.3, -0.05, 0.002]
    param = torch.nn.Parameter(torch.tensor([w0], dtype=torch.float64))
    opt = CaffeAdam([param], lr=0.01, betas=(0.9, 0.999), delta=1e-4, weight_decay=4e-4)
    for g in grads:
        param.grad = torch.tensor([g], dtype=torch.float64)
        opt.step()
    expected = caffe_adam_by_hand(w0, grads, 0.01, 0.9, 0.999, 1e-4, 4e-4)
    assert param.item() == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_caffe_adam_fused_float32_update_follows_the_op_by_op_one(monkeypatch):
    """float32 groups run torch's fused kernel with eps = delta / sqrt(1 - beta2^t): the
    same steps as Caffe's formula, to float32 rounding, over two groups with decay."""
    generator = torch.Generator().manual_seed(0)
    start = [torch.randn(16, 8, 3, 3, generator=generator), torch.randn(16, generator=generator)]
    grads = [[torch.randn(t.shape, generator=generator) for t in start] for _ in range(20)]

    def run(fused):
        monkeypatch.setattr(CaffeAdam, "_fuses", lambda self, group, params: fused)
        params = [torch.nn.Parameter(t.clone()) for t in start]
        opt = CaffeAdam([{"params": [params[0]], "lr": 1e-3, "weight_decay": 4e-4},
                         {"params": [params[1]], "lr": 2e-3, "weight_decay": 0.0}], delta=1e-4)
        for step in grads:
            for param, grad in zip(params, step):
                param.grad = grad.clone()
            opt.step()
        return params, opt

    (fused_params, fused_opt), (plain_params, _) = run(True), run(False)
    for fused, plain, first in zip(fused_params, plain_params, start):
        moved = (plain - first).abs().max()
        assert (fused - plain).abs().max() <= 1e-4 * moved
    assert fused_opt.state[fused_params[0]]["step"] == 20


def test_caffe_adam_fuses_only_what_the_kernel_computes_alike():
    param32 = torch.nn.Parameter(torch.ones(3))
    param32.grad = torch.ones(3)
    opt = CaffeAdam([param32], lr=0.1, weight_decay=1e-3)
    opt.step()
    assert opt._fuses(opt.param_groups[0], [param32])
    l1 = CaffeAdam([param32], lr=0.1, weight_decay=1e-3, regularization_type="L1")
    assert not l1._fuses(l1.param_groups[0], [param32])
    param64 = torch.nn.Parameter(torch.ones(3, dtype=torch.float64))
    assert not opt._fuses(opt.param_groups[0], [param64])


def test_caffe_adam_differs_from_torch_adam_by_delta_placement():
    # With a small gradient, eps inside vs outside the bias correction matters.
    results = []
    for make in (lambda p: CaffeAdam([p], lr=0.1, delta=1e-4),
                 lambda p: torch.optim.Adam([p], lr=0.1, eps=1e-4)):
        param = torch.nn.Parameter(torch.tensor([1.0], dtype=torch.float64))
        opt = make(param)
        param.grad = torch.tensor([1e-4], dtype=torch.float64)
        opt.step()
        results.append(param.item())
    first_step_caffe = 1.0 - 0.1 * math.sqrt(0.001) / 0.1 * 1e-5 / (math.sqrt(1e-11) + 1e-4)
    assert results[0] == pytest.approx(first_step_caffe, rel=1e-12)
    assert abs(results[0] - results[1]) > 1e-3


def test_caffe_sgd_keeps_lr_inside_momentum():
    param = torch.nn.Parameter(torch.tensor([1.0], dtype=torch.float64))
    opt = CaffeSGD([param], lr=0.1, momentum=0.9, weight_decay=0.5)
    param.grad = torch.tensor([2.0], dtype=torch.float64)
    opt.step()  # h = 0.1 * (2 + 0.5 * 1) = 0.25
    assert param.item() == pytest.approx(0.75)
    apply_learning_rate(opt, 0.01)  # lr change: Caffe's history keeps the old scale
    param.grad = torch.tensor([2.0], dtype=torch.float64)
    opt.step()  # h = 0.9 * 0.25 + 0.01 * (2 + 0.5 * 0.75) = 0.24875
    assert param.item() == pytest.approx(0.75 - 0.248750)


class Multiplied:
    """A net's parameters with their Caffe multipliers, grouped as every net groups them."""

    def __init__(self, **entries):  # name=(param, lr_mult, decay_mult)
        self.entries = [ParamEntry(name, *value) for name, value in entries.items()]

    def param_groups(self, base_lr, weight_decay):
        return group_params(self.entries, base_lr, weight_decay)


def test_lr_mult_and_decay_mult_groups():
    config = solver(DISPNET_LIKE)
    weight = torch.nn.Parameter(torch.ones(2))
    bias = torch.nn.Parameter(torch.ones(2))
    frozen = torch.nn.Parameter(torch.ones(2), requires_grad=False)
    optimizer = make_optimizer(config, Multiplied(weight=(weight, 1.0, 1.0), bias=(bias, 2.0, 0.0),
                                                  frozen=(frozen, 1.0, 1.0)))
    groups = optimizer.param_groups
    assert [g["param_names"] for g in groups] == [["weight"], ["bias"]]  # the frozen one is left out
    # Caffe's local rate and decay, from DISPNET_LIKE's base_lr 1e-4 and weight_decay 4e-4.
    assert groups[0]["lr"] == pytest.approx(1e-4) and groups[0]["weight_decay"] == pytest.approx(4e-4)
    assert groups[1]["lr"] == pytest.approx(2e-4) and groups[1]["weight_decay"] == 0.0
    assert all(g["regularization_type"] == "L2" for g in groups)
    apply_learning_rate(optimizer, learning_rate(config, 100))
    assert [g["lr"] for g in optimizer.param_groups] == pytest.approx([5e-5, 1e-4])


def test_decay_mult_zero_means_no_decay_and_lr_mult_zero_means_no_update():
    config = SolverConfig(base_lr=0.1, max_iter=1, type="SGD", weight_decay=0.5)
    decayed = torch.nn.Parameter(torch.ones(1))
    undecayed = torch.nn.Parameter(torch.ones(1))
    still = torch.nn.Parameter(torch.ones(1))
    optimizer = make_optimizer(config, Multiplied(decayed=(decayed, 1.0, 1.0),
                                                  undecayed=(undecayed, 1.0, 0.0),
                                                  still=(still, 0.0, 1.0)))
    for p in (decayed, undecayed, still):
        p.grad = torch.zeros(1)
    optimizer.step()
    assert decayed.item() == pytest.approx(1 - 0.1 * 0.5)
    assert undecayed.item() == 1.0
    assert still.item() == 1.0


def test_a_net_with_nothing_to_learn_is_refused():
    frozen = torch.nn.Parameter(torch.ones(1), requires_grad=False)
    with pytest.raises(ValueError, match="no trainable parameters"):
        make_optimizer(solver(DISPNET_LIKE), Multiplied(frozen=(frozen, 1.0, 1.0)))


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).resolve().parents[1] / "prototxt").glob("solver_*.prototxt")), ids=lambda p: p.name
)
def test_every_shipped_solver_loads_and_validates(path):
    config = load_solver(str(path))
    config.validate()
    assert config.max_iter > 0 and config.base_lr > 0
    assert list(config.stepvalue) == sorted(config.stepvalue)
    assert all(step < config.max_iter for step in config.stepvalue)
