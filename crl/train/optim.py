"""SolverConfig + a net's parameter groups -> the Caffe optimizer for them."""

from crl.train.caffe_adam import CaffeAdam
from crl.train.caffe_sgd import CaffeSGD
from crl.train.lr_policy import apply_learning_rate, learning_rate


def caffe_param_groups(groups, config):
    """Normalise param groups to Caffe's local rate and decay.

    `groups` are dicts with `params` and optionally `lr_mult` / `decay_mult` (as
    CaffeNet.param_groups returns them). Each result carries lr = base_lr x lr_mult and
    weight_decay = solver weight_decay x decay_mult (Caffe's local_rate / local_decay), so
    the rates are right whatever the caller put in `lr` / `weight_decay`. Groups with no
    parameter that requires grad (a frozen stage) are dropped.
    """
    result = []
    for group in groups:
        params = [p for p in group["params"] if p.requires_grad]
        if not params:
            continue
        lr_mult = float(group.get("lr_mult", 1.0))
        decay_mult = float(group.get("decay_mult", 1.0))
        result.append({
            "params": params,
            "lr_mult": lr_mult,
            "decay_mult": decay_mult,
            "lr": config.base_lr * lr_mult,
            "weight_decay": config.weight_decay * decay_mult,
            "regularization_type": config.regularization_type,
        })
    if not result:
        raise ValueError("no trainable parameters: every parameter group is frozen or empty")
    return result


def make_optimizer(config, groups):
    """The optimizer `config.type` names, over `groups` (see caffe_param_groups), with the
    learning rate of iteration 0 already applied."""
    groups = caffe_param_groups(groups, config)
    if config.type == "ADAM":
        optimizer = CaffeAdam(groups, lr=config.base_lr, betas=(config.momentum, config.momentum2),
                              delta=config.delta)
    elif config.type == "SGD":
        optimizer = CaffeSGD(groups, lr=config.base_lr, momentum=config.momentum)
    else:
        raise ValueError(f"{config.source}: solver type must be SGD or ADAM, got {config.type!r}")
    apply_learning_rate(optimizer, learning_rate(config, 0))
    return optimizer
