"""SolverConfig + a net -> the Caffe optimizer over the net's parameter groups."""

from crl.train.caffe_adam import CaffeAdam
from crl.train.caffe_sgd import CaffeSGD
from crl.train.lr_policy import apply_learning_rate, learning_rate


def make_optimizer(config, model):
    """The optimizer `config.type` names, with the learning rate of iteration 0 applied.

    `model.param_groups(base_lr, weight_decay)` (CaffeNet, Cascade, SegmentModel; all of them
    crl.net.caffe_net.group_params) owns Caffe's multipliers: each group carries `lr_mult` and
    `decay_mult`, lr = base_lr x lr_mult and weight_decay = solver weight_decay x decay_mult
    (Caffe's local_rate / local_decay), and leaves out what does not learn (lr_mult 0, a
    frozen stage).
    """
    groups = model.param_groups(config.base_lr, config.weight_decay)
    if not groups:
        raise ValueError("no trainable parameters: every parameter group is frozen or empty")
    # group_params gave every group its lr and weight_decay; only the regularisation is solver-wide.
    common = dict(lr=config.base_lr, regularization_type=config.regularization_type)
    if config.type == "ADAM":
        optimizer = CaffeAdam(groups, betas=(config.momentum, config.momentum2),
                              delta=config.delta, **common)
    elif config.type == "SGD":
        optimizer = CaffeSGD(groups, momentum=config.momentum, **common)
    else:
        raise ValueError(f"{config.source}: solver type must be SGD or ADAM, got {config.type!r}")
    apply_learning_rate(optimizer, learning_rate(config, 0))
    return optimizer
