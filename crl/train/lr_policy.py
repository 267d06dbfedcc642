"""Caffe's learning-rate policies (SGDSolver::GetLearningRate) as a pure function of the iteration.

`iteration` is Caffe's `iter_`: the number of updates already applied, so the first update
uses iteration 0. Every policy depends only on the iteration, which is why a resumed run
needs nothing but the iteration count to continue the schedule exactly.
"""

import math


def learning_rate(config, iteration):
    """The base rate for the update at `iteration` under `config` (a SolverConfig).

    Per-parameter rates are this times the parameter's lr_mult (see `apply_learning_rate`).
    """
    policy, base, gamma = config.lr_policy, config.base_lr, config.gamma
    if policy == "fixed":
        return base
    if policy == "step":
        return base * gamma ** (iteration // config.stepsize)
    if policy == "exp":
        return base * gamma ** iteration
    if policy == "inv":
        return base * (1.0 + gamma * iteration) ** (-config.power)
    if policy == "multistep":
        # Caffe advances its step counter when iter_ >= stepvalue, so the decayed rate
        # already applies at the update numbered `stepvalue`.
        passed = sum(1 for value in config.stepvalue if iteration >= value)
        return base * gamma ** passed
    if policy == "poly":
        return base * (1.0 - iteration / config.max_iter) ** config.power
    if policy == "sigmoid":
        return base / (1.0 + math.exp(-gamma * (iteration - config.stepsize)))
    raise ValueError(f"lr_policy {policy!r} is not one of Caffe's policies")


def apply_learning_rate(optimizer, rate):
    """Set each param group's lr to rate x its lr_mult (Caffe's local_rate)."""
    for group in optimizer.param_groups:
        group["lr"] = rate * group.get("lr_mult", 1.0)
