"""Loss-weight schedules: the multi-scale loss weights as a function of the iteration.

DispNet was trained with all weight on the coarsest loss first, the weight then moved
progressively to the finer scales and the coarsest loss switched off (Mayer et al., CVPR 2016,
Sec. 4); its released solver leaves the schedule out. Ours is written in the solver prototxt
as an extension of Caffe's SolverParameter:

    loss_weight_schedule {
      iteration: 0
      loss { top: "loss_s1_64" weight: 1.0 }
      loss { top: "loss_s1"    weight: 0.0 }
    }
    loss_weight_schedule { iteration: 2000  loss { top: "loss_s1" weight: 1.0 } }

A step sets the weights of the tops it names from its iteration on; a top no step has named
yet keeps the `loss_weight` of the net spec. The weights are a pure function of the
iteration, so a resumed run continues with exactly the weights the uninterrupted run had.
"""

from __future__ import annotations

# A schedule is plain data, stored as is in checkpoints: ((iteration, ((top, weight), ...)), ...)
# with increasing iterations.
Schedule = tuple


class LossScheduleError(ValueError):
    """A loss_weight_schedule is malformed or names a loss top the net does not have."""


def schedule_from_messages(messages, where: str) -> Schedule:
    """Parsed `loss_weight_schedule` Messages (crl.proto) -> a validated Schedule."""
    steps = []
    for message in messages:
        at = f"{message.filename}:{message.line}:{message.col}"
        iteration = message.get("iteration")
        if not isinstance(iteration, int) or isinstance(iteration, bool) or iteration < 0:
            raise LossScheduleError(f"{at}: loss_weight_schedule needs 'iteration: N' with N >= 0, "
                                    f"got {iteration!r}")
        unknown = [name for name in message.names() if name not in ("iteration", "loss")]
        if unknown:
            raise LossScheduleError(f"{at}: loss_weight_schedule has unknown field {unknown[0]!r}; "
                                    f"known: iteration, loss")
        weights = []
        for entry in message:
            if entry.name != "loss":
                continue
            loss, here = entry.value, f"{message.filename}:{entry.line}:{entry.col}"
            top, weight = (loss.get("top"), loss.get("weight")) if hasattr(loss, "get") else (None, None)
            if not isinstance(top, str) or isinstance(weight, bool) or \
                    not isinstance(weight, (int, float)) or weight < 0:
                raise LossScheduleError(f"{here}: each loss needs top: \"NAME\" and weight: W >= 0")
            weights.append((top, float(weight)))
        if not weights:
            raise LossScheduleError(f"{at}: loss_weight_schedule at iteration {iteration} sets no loss")
        steps.append((iteration, tuple(weights)))
    iterations = [step[0] for step in steps]
    if iterations != sorted(set(iterations)):
        raise LossScheduleError(f"{where}: loss_weight_schedule iterations must increase, got "
                                f"{iterations}")
    return tuple(steps)


def weights_at(schedule: Schedule, iteration: int, base: dict) -> dict:
    """The loss weights in force at `iteration`: `base` (the spec's) with every step at or
    before `iteration` applied in order. Tops not in `base` (of stages that do not learn in
    this segment) are left out."""
    weights = dict(base)
    for step_iteration, step in schedule:
        if step_iteration > iteration:
            break
        for top, weight in step:
            if top in weights:
                weights[top] = weight
    return weights


def check_tops(schedule: Schedule, known: set, source: str) -> None:
    """Every top a schedule names must be a loss top of the net (of any stage)."""
    for iteration, step in schedule:
        for top, _ in step:
            if top not in known:
                raise LossScheduleError(
                    f"{source}: loss_weight_schedule at iteration {iteration} names {top!r}, which "
                    f"is not a loss top of the net (its loss tops: {', '.join(sorted(known))})")


def describe(weights: dict) -> str:
    """'loss_s1_64 1, loss_s1 0.2' for log lines."""
    return ", ".join(f"{top} {weight:g}" for top, weight in weights.items())
