"""Layout-1 model files -> layout 2: the same nets with their concats in the releases' order.

A Concat's channel order is a free choice the weights of the layer that reads it depend on
(crl.io.model_file.LAYOUT). Moving a Concat's bottoms moves the input channels of its
readers: a Convolution's weight (C_out, C_in, kH, kW) is permuted along C_in, a
Deconvolution's (C_in, C_out, kH, kW) along its first axis, and the outputs stay the same.

Which order is layout 2 is read off the shipped source specs: a Concat of the file's spec with
the name and the bottoms of one of theirs takes its order. A spec the file carries is rewritten
in that order (a shipped spec that then equals it but for comments replaces it, so that the
stored spec's comments describe the new order).
"""

from pathlib import Path

import torch

from crl.io.model_file import LAYOUT, atomic_torch_save, layout_of, read_model_file
from crl.proto.variants import concat_bottoms, reorder_concats

PROTOTXT = Path(__file__).resolve().parents[2] / "prototxt"
SOURCE_SPECS = ("dispnetc", "dispfulnet", "dispnets", "dispresnet")
# What a converted file keeps: the model, not the optimizer (its moments are per parameter
# position, not name) nor the RNG, so it starts a segment (--weights) but does not resume one.
KEEP = ("model", "stage_prefixes", "spec_text", "input_mean", "schedule", "iteration", "provenance")


def layout2_orders(prototxt_dir=PROTOTXT):
    """{(Concat name, its bottoms as a frozenset): bottoms in layout-2 order} of the shipped
    source specs."""
    orders = {}
    for name in SOURCE_SPECS:
        for concat, bottoms in concat_bottoms((Path(prototxt_dir) / f"{name}.prototxt").read_text(),
                                              f"{name}.prototxt").items():
            orders[(concat, frozenset(bottoms))] = bottoms
    return orders


def changed_concats(text, filename="<string>", orders=None):
    """{Concat name: layout-2 bottom order} for the Concats of `text` whose order changes."""
    orders = layout2_orders() if orders is None else orders
    changes = {}
    for concat, bottoms in concat_bottoms(text, filename).items():
        target = orders.get((concat, frozenset(bottoms)))
        if target is not None and target != bottoms:
            changes[concat] = target
    return changes


def input_permutations(text, changes, filename="<string>"):
    """{layer name: (axis, index)} for every learnable reader of a changed Concat, with
    new_weight = old_weight.index_select(axis, index). Shapes come from building the net."""
    from crl.net import build_net

    net = build_net(text, phase="TEST")
    old = concat_bottoms(text, filename)
    permutations = {}
    for entry in net.setup_log:
        if entry.type != "Concat" or entry.name not in changes:
            continue
        index = _channel_index(old[entry.name], changes[entry.name], net.blob_shapes)
        for reader in net.setup_log:
            if entry.tops[0] not in reader.bottoms:
                continue
            if reader.type not in ("Convolution", "Deconvolution"):
                raise ValueError(f"{filename}: Concat '{entry.name}' feeds '{reader.name}' "
                                 f"({reader.type}); only Convolution and Deconvolution readers "
                                 f"can be converted")
            if reader.spec.block("convolution_param").group != 1:
                raise ValueError(f"{filename}: '{reader.name}' reads Concat '{entry.name}' with "
                                 f"group > 1, which a channel permutation cannot follow")
            permutations[reader.name] = (1 if reader.type == "Convolution" else 0, index)
    return permutations


def _channel_index(old_bottoms, new_bottoms, shapes):
    offsets, start = {}, 0
    for bottom in old_bottoms:
        offsets[bottom] = (start, shapes[bottom][1])
        start += shapes[bottom][1]
    return torch.cat([torch.arange(first, first + count)
                      for first, count in (offsets[b] for b in new_bottoms)])


def current_spec_text(text, prototxt_dir=PROTOTXT):
    """The shipped spec equal to `text` but for comment lines, else `text` itself."""
    def code(spec):
        return [line for line in spec.splitlines() if not line.lstrip().startswith("#")]

    wanted = code(text)
    for path in sorted(Path(prototxt_dir).rglob("*.prototxt")):
        candidate = path.read_text()
        if code(candidate) == wanted:
            return candidate
    return text


def relayout_payload(payload, source="<payload>"):
    """A layout-1 checkpoint or model file (dict) -> a layout-2 one (new dict; the tensors
    that change are new, the others shared). Raises ValueError for a file already in layout 2."""
    found = layout_of(payload)
    if found == LAYOUT:
        raise ValueError(f"{source}: already in concat layout {LAYOUT}; nothing to convert")
    if found != 1:
        raise ValueError(f"{source}: unknown concat layout {found!r}")
    state = dict(payload["model"])
    spec_text = {}
    for (stage, text), prefix in zip(payload["spec_text"].items(), payload["stage_prefixes"]):
        changes = changed_concats(text, stage)
        for layer, (axis, index) in input_permutations(text, changes, stage).items():
            key = f"{prefix}{layer.replace('.', '_')}.weight"
            if key not in state:
                raise ValueError(f"{source}: no weight {key!r} for layer '{layer}' of {stage}")
            state[key] = state[key].index_select(axis, index)
        spec_text[stage] = current_spec_text(reorder_concats(text, changes, stage))
    converted = {key: payload[key] for key in KEEP if key in payload}
    converted.update(model=state, spec_text=spec_text, layout=LAYOUT)
    converted["provenance"] = {**payload.get("provenance", {}),
                               "relayout": f"concat layout {found} -> {LAYOUT} from {Path(source).name}"}
    return converted


def relayout_file(source, destination):
    """`crl convert --relayout SOURCE DESTINATION`; returns the destination path."""
    if Path(source).resolve() == Path(destination).resolve():
        raise ValueError(f"{destination}: write the converted model to another file than {source}")
    payload = read_model_file(source, any_layout=True)
    atomic_torch_save(relayout_payload(payload, str(source)), destination)
    return Path(destination)
