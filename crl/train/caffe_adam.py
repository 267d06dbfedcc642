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

from crl.train.regularize import closure_loss, regularized_grad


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
        loss = closure_loss(closure)
        for group in self.param_groups:
            params = [param for param in group["params"] if param.grad is not None]
            for param in params:
                state = self.state[param]
                if not state:
                    state["step"] = 0
                    state["m"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                    state["v"] = torch.zeros_like(param, memory_format=torch.preserve_format)
                state["step"] += 1
            if self._fuses(group, params):
                self._fused_update(group, params)
            else:
                for param in params:
                    self._update(group, param)
        return loss

    def _update(self, group, param):
        """Caffe's update of one tensor, op by op."""
        beta1, beta2 = group["betas"]
        grad = regularized_grad(param, group)
        state = self.state[param]
        t, m, v = state["step"], state["m"], state["v"]
        m.mul_(beta1).add_(grad, alpha=1.0 - beta1)
        v.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        correction = (1.0 - beta2 ** t) ** 0.5 / (1.0 - beta1 ** t)
        denom = v.sqrt().add_(group["delta"])
        param.addcdiv_(m, denom, value=-group["lr"] * correction)

    def _fuses(self, group, params):
        """Whether the group's update can run as torch's fused Adam kernel: dense float32
        tensors on one device, L2 decay (torch's is coupled, as Caffe's), one step count."""
        if not params or group.get("regularization_type", "L2") != "L2":
            return False
        device = params[0].device
        return (all(p.dtype == torch.float32 and p.device == device and not p.grad.is_sparse
                    for p in params)
                and len({self.state[p]["step"] for p in params}) == 1)

    def _fused_update(self, group, params):
        """All tensors of the group in one fused kernel call (the op-by-op update spent 7x as
        long on a 10.8 M-weight net). Caffe's step is torch's with eps = delta /
        sqrt(1 - beta2^t): torch divides m by sqrt(v) / sqrt(1 - beta2^t) + eps, Caffe scales
        by sqrt(1 - beta2^t) and divides by sqrt(v) + delta. Equal to float32 rounding."""
        beta1, beta2 = group["betas"]
        t = self.state[params[0]]["step"]
        steps = [torch.tensor(float(t), device=params[0].device)] * len(params)
        torch._fused_adam_(params, [p.grad for p in params], [self.state[p]["m"] for p in params],
                           [self.state[p]["v"] for p in params], [], steps, lr=group["lr"],
                           beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"],
                           eps=group["delta"] / (1.0 - beta2 ** t) ** 0.5, amsgrad=False,
                           maximize=False)
