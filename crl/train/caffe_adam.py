"""Adam exactly as Caffe's AdamSolver::ComputeUpdateValue computes it.

With g the gradient plus coupled weight decay, t = iteration + 1 and lr = base rate x lr_mult:

    m <- beta1 m + (1 - beta1) g
    v <- beta2 v + (1 - beta2) g^2
    w <- w - lr * sqrt(1 - beta2^t) / (1 - beta1^t) * m / (sqrt(v) + delta)

The difference from torch.optim.Adam is where delta goes: Caffe adds it to the
*uncorrected* sqrt(v) and folds both bias corrections into the step size, while torch adds
eps to the corrected sqrt(v_hat). With DispNet's delta = 1e-4 the two differ noticeably
early in training (docs/conventions.md §4).
"""

import torch

from crl.train.regularize import regularized_grad


class CaffeAdam(torch.optim.Optimizer):
    """Caffe's Adam. Groups may carry lr_mult / decay_mult (informational: `lr` and
    `weight_decay` are expected to be already multiplied, see crl.net.caffe_net.group_params).

    Args:
        params: parameters or param-group dicts.
        lr: learning rate (Caffe's local_rate).
        betas: (momentum, momentum2) of the solver prototxt.
        delta: Caffe's `delta`, added to sqrt(v) before bias correction.
        weight_decay: coupled decay (Caffe's local_decay).
    """

    def __init__(self, params, lr=1e-4, betas=(0.9, 0.999), delta=1e-8, weight_decay=0.0,
                 regularization_type="L2"):
        if lr < 0:
            raise ValueError(f"lr must be >= 0, got {lr}")
        if not (0.0 <= betas[0] < 1.0 and 0.0 <= betas[1] < 1.0):
            raise ValueError(f"betas must be in [0, 1), got {betas}")
        if delta <= 0:
            raise ValueError(f"delta must be > 0, got {delta}")
        defaults = dict(lr=lr, betas=betas, delta=delta, weight_decay=weight_decay,
                        regularization_type=regularization_type)
        super().__init__(params, defaults)

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for param in group["params"]:
                if param.grad is None:
                    continue
                grad = regularized_grad(param, group)
                state = self.state[param]
                if not state:
                    state["step"] = 0
                    state["m"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                    state["v"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                state["step"] += 1
                t = state["step"]
                m, v = state["m"], state["v"]
                m.mul_(beta1).add_(grad, alpha=1.0 - beta1)
                v.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
                correction = (1.0 - beta2 ** t) ** 0.5 / (1.0 - beta1 ** t)
                denom = v.sqrt().add_(group["delta"])
                param.addcdiv_(m, denom, value=-group["lr"] * correction)
        return loss
