"""Training CRL's networks with Caffe's solver semantics and the paper's staged schedules.

Public API:
    load_solver(path) / parse_solver_text(text) -> SolverConfig
    learning_rate(config, iteration), apply_learning_rate(optimizer, rate)
    CaffeAdam, CaffeSGD, make_optimizer(config, model)
    parse_schedule("1F-2F-0F") -> [Segment, ...]
    crl.train.segment.train_segment(options) -> the result of one segment (crl train)
"""

from crl.train.caffe_adam import CaffeAdam
from crl.train.caffe_sgd import CaffeSGD
from crl.train.lr_policy import apply_learning_rate, learning_rate
from crl.train.optim import make_optimizer
from crl.train.schedule import Segment, parse_schedule
from crl.train.solver_config import SolverConfig, load_solver, parse_solver_text

__all__ = [
    "CaffeAdam", "CaffeSGD", "SolverConfig", "Segment", "apply_learning_rate", "learning_rate",
    "load_solver", "make_optimizer", "parse_schedule", "parse_solver_text",
]
