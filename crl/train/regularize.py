"""What both Caffe solvers share: the coupled weight decay (SGDSolver::Regularize) and
torch's closure contract.

Caffe adds the decay term to the gradient before the solver's update rule sees it, so
Adam's moments include it (coupled L2, not AdamW). Each group's `weight_decay` is
already the solver's weight_decay x the parameter's decay_mult.
"""

import torch


def regularized_grad(param, group):
    """param.grad plus the group's decay term; returns a new tensor, leaves .grad alone."""
    decay = group["weight_decay"]
    grad = param.grad
    if decay == 0:
        return grad
    kind = group.get("regularization_type", "L2")
    if kind == "L2":
        return grad.add(param, alpha=decay)
    if kind == "L1":
        return grad.add(torch.sign(param), alpha=decay)
    raise ValueError(f"regularization_type must be 'L2' or 'L1', got {kind!r}")


def closure_loss(closure):
    """The loss `closure()` returns, run with gradients on (torch.optim's step contract), or None."""
    if closure is None:
        return None
    with torch.enable_grad():
        return closure()
