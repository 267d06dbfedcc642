"""SGD with momentum as Caffe's SGDSolver::ComputeUpdateValue computes it.

    h <- momentum h + lr * (g + decay term)
    w <- w - h

Caffe puts the learning rate inside the momentum history, torch.optim.SGD outside it;
the two agree only while lr is constant, so a step or multistep schedule needs this form.
"""

import torch

from crl.train.regularize import closure_loss, regularized_grad


class CaffeSGD(torch.optim.Optimizer):
    """Caffe's SGD with momentum; `lr` and `weight_decay` per group are already multiplied
    by lr_mult / decay_mult (see crl.net.caffe_net.group_params)."""

    def __init__(self, params, lr=0.01, momentum=0.0, weight_decay=0.0, regularization_type="L2"):
        if lr < 0:
            raise ValueError(f"lr must be >= 0, got {lr}")
        if not 0.0 <= momentum < 1.0:
            raise ValueError(f"momentum must be in [0, 1), got {momentum}")
        defaults = dict(lr=lr, momentum=momentum, weight_decay=weight_decay,
                        regularization_type=regularization_type)
        super().__init__(params, defaults)

    @torch.no_grad()
    def step(self, closure=None):
        loss = closure_loss(closure)
        for group in self.param_groups:
            for param in group["params"]:
                if param.grad is None:
                    continue
                grad = regularized_grad(param, group)
                state = self.state[param]
                if "history" not in state:
                    state["history"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                history = state["history"]
                history.mul_(group["momentum"]).add_(grad, alpha=group["lr"])
                param.sub_(history)
        return loss
