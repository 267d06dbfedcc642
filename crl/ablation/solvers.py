"""The stage-1 solver for DispNetC when the given one has a loss-weight schedule for DispFulNet.

A loss-weight schedule names loss tops, and a step naming a top the net lacks is refused
(crl.train.loss_schedule.check_tops). DispNetC has DispFulNet's tops except `loss_s1`, the
full-resolution loss: its finest prediction is at 1/2. So that both stage-1 nets see the
same coarse-to-fine progression with the same timing, DispNetC gets the same solver with
the schedule mapped onto its tops: at every step the weights in force for DispFulNet, less
`loss_s1`, whose weight goes to DispNetC's finest loss `loss_s1_2` when larger than its own
(DispNetC's finest loss is at full weight from the step where DispFulNet's finest two are).
"""

from dataclasses import fields, replace

from crl.train.loss_schedule import LossScheduleError, check_tops, weights_at
from crl.train.solver_config import SolverConfig

# A top DispNetC lacks -> the DispNetC top that takes its weight.
FOLDED_TOPS = {"loss_s1": "loss_s1_2"}
# Caffe's spelling of the solver types (SolverConfig keeps them upper-case).
CAFFE_TYPE_NAMES = {"ADAM": "Adam", "SGD": "SGD"}
REQUIRED_FIELDS = ("base_lr", "max_iter")


def spec_loss_weights(spec_path):
    """{loss top: weight} of a net spec, as the trainer sees them (TRAIN phase)."""
    from crl.net import build_net

    return dict(build_net(str(spec_path), phase="TRAIN").loss_weights)


def mapped_schedule(schedule, source_weights, target_weights):
    """A loss-weight schedule written for a net with `source_weights` ({top: spec weight}),
    restated for a net with `target_weights`: each step sets every target top."""
    steps = []
    for iteration, _ in schedule:
        weights = weights_at(schedule, iteration, source_weights)
        step = {top: weights[top] for top in target_weights if top in weights}
        for top, into in FOLDED_TOPS.items():
            if top in weights and top not in target_weights and into in step:
                step[into] = max(step[into], weights[top])
        steps.append((iteration, tuple(step.items())))
    return tuple(steps)


def _value_text(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def solver_text(config: SolverConfig, header=""):
    """A SolverConfig as solver prototxt text (fields at their default left out)."""
    lines = [header.rstrip("\n")] if header else []
    for spec in fields(SolverConfig):
        if spec.name in ("source", "loss_weight_schedule"):
            continue
        value = getattr(config, spec.name)
        if value == spec.default and spec.name not in REQUIRED_FIELDS:
            continue
        if spec.name == "type":
            value = CAFFE_TYPE_NAMES.get(value, value)
        for item in value if isinstance(value, tuple) else (value,):
            lines.append(f"{spec.name}: {_value_text(item)}")
    for iteration, step in config.loss_weight_schedule:
        lines.append("loss_weight_schedule {")
        lines.append(f"  iteration: {iteration}")
        lines.extend(f'  loss {{ top: "{top}" weight: {weight:g} }}' for top, weight in step)
        lines.append("}")
    return "\n".join(lines) + "\n"


def solver_for_net(config, source_weights, target_weights):
    """`config` (written for the net with `source_weights`) for the net with `target_weights`;
    None when it serves that net unchanged. Raises LossScheduleError when its schedule names
    a top neither net has."""
    schedule = config.loss_weight_schedule
    check_tops(schedule, set(source_weights), config.source)
    named = {top for _, step in schedule for top, _ in step}
    if named <= set(target_weights):
        return None
    lost = sorted(named - set(target_weights) - set(FOLDED_TOPS))
    if lost:
        raise LossScheduleError(f"{config.source}: its loss_weight_schedule names {', '.join(lost)}, "
                                f"which the net has no counterpart for (its loss tops: "
                                f"{', '.join(target_weights)})")
    adapted = replace(config, loss_weight_schedule=mapped_schedule(schedule, source_weights,
                                                                   target_weights))
    check_tops(adapted.loss_weight_schedule, set(target_weights), config.source)
    return adapted
