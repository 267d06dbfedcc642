"""Caffe SolverParameter -> a plain `SolverConfig`.

Field names, defaults and meanings follow Caffe's `caffe.proto` (SolverParameter), so a
DispNet / CRL solver prototxt reads here as it did in Caffe. Unknown fields fail loudly
with the list of known ones (Caffe's text-format parser rejects them too).
"""

from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from crl.train.loss_schedule import schedule_from_messages

SOLVER_TYPES = ("SGD", "ADAM")
LR_POLICIES = ("fixed", "step", "exp", "inv", "multistep", "poly", "sigmoid")
REGULARIZATION_TYPES = ("L2", "L1")

# Fields Caffe knows that have no meaning for us (device placement, Caffe's own test
# nets, debugging); accepted so that released solver files load unchanged.
IGNORED_FIELDS = frozenset({
    "solver_mode", "device_id", "test_iter", "test_interval", "test_initialization",
    "test_compute_loss", "debug_info", "snapshot_diff", "snapshot_format", "train_net",
    "test_net", "layer_wise_reduce", "weights",
})


class SolverConfigError(ValueError):
    """A solver prototxt field is missing, unknown or out of range."""


@dataclass(frozen=True)
class SolverConfig:
    """The solver fields training uses, with Caffe's defaults.

    `type` is "SGD" or "ADAM" (Caffe's `type: "Adam"` or the older `solver_type: ADAM`).
    For Adam, Caffe reuses `momentum` as beta1 and `momentum2` as beta2; `delta` is the
    epsilon added to the uncorrected sqrt(v) (docs/conventions.md §4).
    """

    base_lr: float
    max_iter: int
    lr_policy: str = "fixed"
    gamma: float = 1.0
    power: float = 1.0
    stepsize: int = 0
    stepvalue: tuple = ()
    type: str = "SGD"
    momentum: float = 0.0
    momentum2: float = 0.999
    delta: float = 1e-8
    weight_decay: float = 0.0
    regularization_type: str = "L2"
    clip_gradients: float = -1.0
    iter_size: int = 1
    display: int = 0
    average_loss: int = 1
    snapshot: int = 0
    snapshot_prefix: str = ""
    snapshot_after_train: bool = True
    random_seed: int = -1
    net: str = ""
    # crl's extension: ((iteration, ((loss top, weight), ...)), ...), crl.train.loss_schedule
    loss_weight_schedule: tuple = ()
    source: str = field(default="<solver>", compare=False)

    def with_overrides(self, **changes):
        """A copy with some fields replaced (e.g. max_iter from --iters), re-validated."""
        updated = replace(self, **{k: v for k, v in changes.items() if v is not None})
        updated.validate()
        return updated

    def validate(self):
        where = self.source
        if self.type not in SOLVER_TYPES:
            raise SolverConfigError(f"{where}: type must be one of {SOLVER_TYPES}, got {self.type!r}")
        if self.lr_policy not in LR_POLICIES:
            raise SolverConfigError(
                f"{where}: lr_policy must be one of {LR_POLICIES}, got {self.lr_policy!r}")
        if self.regularization_type not in REGULARIZATION_TYPES:
            raise SolverConfigError(f"{where}: regularization_type must be one of "
                                    f"{REGULARIZATION_TYPES}, got {self.regularization_type!r}")
        if self.base_lr < 0:
            raise SolverConfigError(f"{where}: base_lr must be >= 0, got {self.base_lr}")
        if self.max_iter < 0:
            raise SolverConfigError(f"{where}: max_iter must be >= 0, got {self.max_iter}")
        if self.iter_size < 1:
            raise SolverConfigError(f"{where}: iter_size must be >= 1, got {self.iter_size}")
        if self.lr_policy in ("step", "sigmoid") and self.stepsize <= 0:
            raise SolverConfigError(f"{where}: lr_policy {self.lr_policy!r} needs stepsize > 0")
        if self.lr_policy == "multistep":
            if not self.stepvalue:
                raise SolverConfigError(f"{where}: lr_policy 'multistep' needs stepvalue entries")
            if list(self.stepvalue) != sorted(self.stepvalue):
                # Caffe walks the stepvalues in order; unsorted ones would never all trigger.
                raise SolverConfigError(
                    f"{where}: stepvalue must be increasing, got {list(self.stepvalue)}")
        if self.lr_policy == "poly" and self.max_iter <= 0:
            raise SolverConfigError(f"{where}: lr_policy 'poly' needs max_iter > 0")
        for name in ("display", "snapshot", "average_loss"):
            if getattr(self, name) < 0:
                raise SolverConfigError(f"{where}: {name} must be >= 0, got {getattr(self, name)}")


_FIELD_TYPES = {f.name: f.type for f in fields(SolverConfig) if f.name != "source"}
_REQUIRED = ("base_lr", "max_iter")


def _coerce(name, value, where):
    """A parsed scalar -> the Python type of SolverConfig.<name>."""
    kind = _FIELD_TYPES[name]
    try:
        if kind is float:
            return float(value)
        if kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if kind is bool:
            if isinstance(value, str):
                if value.lower() not in ("true", "false"):
                    raise ValueError(value)
                return value.lower() == "true"
            return bool(value)
    except (TypeError, ValueError):
        raise SolverConfigError(
            f"{where}: {name} expects type {kind.__name__}, got {value!r}") from None
    return str(value)


def _location(message, name, filename):
    """'file:line:col' of the last occurrence of field `name`."""
    entry = message.field(name)
    return f"{filename}:{entry.line}:{entry.col}"


def solver_from_message(message, filename=None):
    """A parsed SolverParameter message (crl.proto Message) -> validated SolverConfig."""
    filename = filename or message.filename
    values = {}
    for name in message.names():
        if name in IGNORED_FIELDS:
            continue
        where = _location(message, name, filename)
        if name == "solver_type":
            # Caffe's deprecated enum spelling (SGD = 0, ADAM = 5) of `type`.
            values["type"] = str(message.get(name)).upper()
            continue
        if name not in _FIELD_TYPES:
            known = sorted(set(_FIELD_TYPES) | IGNORED_FIELDS | {"solver_type"})
            raise SolverConfigError(
                f"{where}: unknown solver field {name!r}; known: {', '.join(known)}")
        if name == "loss_weight_schedule":
            values[name] = schedule_from_messages(message.get_all(name), where)
        elif name == "stepvalue":
            values[name] = tuple(_coerce("stepsize", v, where) for v in message.get_all(name))
        elif name == "type":
            values[name] = str(message.get(name)).upper()
        else:
            values[name] = _coerce(name, message.get(name), where)
    missing = [name for name in _REQUIRED if name not in values]
    if missing:
        raise SolverConfigError(f"{filename}: solver needs {', '.join(missing)}")
    config = SolverConfig(source=filename, **values)
    config.validate()
    return config


def load_solver(path):
    """Parse a solver prototxt file into a SolverConfig."""
    from crl.proto import parse_file

    path = Path(path)
    return solver_from_message(parse_file(path), str(path))


def parse_solver_text(text, filename="<solver>"):
    """Parse solver prototxt text into a SolverConfig."""
    from crl.proto import parse_text

    return solver_from_message(parse_text(text, filename), filename)
