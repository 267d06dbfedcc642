"""Widen a trained model to a wider spec of the same net, keeping what it computes.

A narrow net (`crl spec narrow --divide 4`) and a wider one (`--divide 2`) have the
same layers and blobs; only channel counts differ. Each channel of a wide blob is a copy of
one channel of the narrow blob (Net2Net's function-preserving widening, Chen et al., ICLR
2016): wide channel j copies narrow channel j mod C (C the narrow count), so a doubled
layer holds every channel exactly twice. A layer that reads a widened blob sees each
narrow channel k times; its input weights for those k copies are split so that they sum to
the narrow weight, and the wide net's outputs equal the narrow net's (up to float
rounding). The split is uneven on purpose: with equal halves the copies would get equal
gradients and stay copies forever, and the extra width would never learn anything. The
correlation averages its product over C channels, so copying every channel the same number
of times leaves it unchanged. A widening by a ratio that is not whole (1/2 -> 5/8 width)
copies some channels once and others twice; each copy of narrow channel k is then scaled by
sqrt(C_wide / (C_narrow * copies_k)) (its weights and bias: every layer between a
convolution and its readers, ReLU included, is positively homogeneous), which makes the
correlation's channel average what it was, and its readers' input weights are divided by
the same scale, which makes every other output what it was.
"""

from pathlib import Path

import torch

from crl.convert.relayout import KEEP
from crl.io.model_file import LAYOUT, atomic_torch_save, read_model_file

# The learnable layers, and which axis of their weight is the output channel axis.
OUTPUT_AXIS = {"Convolution": 0, "Deconvolution": 1}
# Layers that commute with a positive per-channel scale (f(s x) = s f(x)), or, the
# correlation, average over channels in a way the copies' scales are chosen to keep: the
# only ones allowed to read a blob whose copies are scaled.
TAKES_SCALED_COPIES = ("Concat", "ReLU", "NegReLU", "AbsVal", "Downsample", "Resample", "Warp",
                       "Correlation1D", "Silence")


class ChannelMap:
    """Where each channel of a wide blob comes from: `source[j]`, a narrow channel index,
    `copies[k]`, how many wide channels copy narrow channel k, and `scale[j]`, the factor
    wide channel j carries over its narrow source (1 where every channel has as many copies)."""

    def __init__(self, source, narrow_channels, scale=None):
        self.source = source
        self.copies = torch.bincount(source, minlength=narrow_channels)
        if scale is None:
            ratio = source.numel() / max(narrow_channels, 1)
            scale = torch.sqrt(ratio / self.copies[source].to(torch.float64))
        self.scale = scale

    @classmethod
    def widening(cls, narrow_channels, wide_channels):
        if wide_channels < narrow_channels:
            raise ValueError(f"{wide_channels} channels cannot copy {narrow_channels}: the spec "
                             f"is narrower, not wider")
        return cls(torch.arange(wide_channels) % narrow_channels, narrow_channels)

    @classmethod
    def concatenation(cls, maps):
        sources, offset = [], 0
        for channel_map in maps:
            sources.append(channel_map.source + offset)
            offset += channel_map.copies.numel()
        return cls(torch.cat(sources), offset, torch.cat([m.scale for m in maps]))

    def is_uniform(self):
        return bool((self.copies == self.copies[0]).all())


def _split_fractions(channel_map, shape, axis, noise, generator):
    """Per weight element, the share of the narrow weight that a copy carries: along `axis`
    the shares of one narrow channel's copies sum to 1, and differ by about `noise`."""
    source = channel_map.source
    draw = torch.randn(shape, generator=generator, dtype=torch.float64)
    moved = draw.movedim(axis, 0)
    group_sum = torch.zeros((channel_map.copies.numel(), *moved.shape[1:]), dtype=torch.float64)
    group_sum.index_add_(0, source, moved)
    counts = channel_map.copies.to(torch.float64).view(-1, *[1] * (moved.dim() - 1))
    centred = moved - (group_sum / counts)[source]
    fractions = (1.0 + noise * centred) / counts[source]
    return fractions.movedim(0, axis)


def _widen_layer(narrow_weight, narrow_bias, entry_type, in_map, out_map, noise, generator):
    out_axis = OUTPUT_AXIS[entry_type]
    in_axis = 1 - out_axis
    weight = narrow_weight.double().index_select(out_axis, out_map.source)
    weight = weight.index_select(in_axis, in_map.source)
    weight = weight * _split_fractions(in_map, weight.shape, in_axis, noise, generator)
    weight = weight * _along(out_map.scale, weight.dim(), out_axis) / _along(in_map.scale, weight.dim(), in_axis)
    bias = None if narrow_bias is None else narrow_bias.double().index_select(0, out_map.source) * out_map.scale
    return weight, bias


def _along(values, dims, axis):
    """A 1-D tensor shaped to broadcast along `axis` of a `dims`-dimensional weight."""
    shape = [1] * dims
    shape[axis] = values.numel()
    return values.view(shape)


def _channels(net, blob):
    shape = net.blob_shapes[blob]
    return shape[1] if len(shape) > 1 else 0


def _widen_learnable(entry, narrow_net, wide_net, state, prefix, map_of, maps, noise, generator,
                     stage_name):
    """The wide weight and bias of a Convolution or Deconvolution; binds its tops' maps.
    A layer with several bottoms (the Siamese towers) applies the same weights to each."""
    if entry.spec.block("convolution_param").group != 1:
        raise ValueError(f"{stage_name}: '{entry.name}' has group > 1; only group 1 layers "
                         f"can be widened")
    in_map = map_of(entry.bottoms[0])
    if any(not torch.equal(map_of(b).source, in_map.source) for b in entry.bottoms[1:]):
        raise ValueError(f"{stage_name}: the bottoms of '{entry.name}' are widened differently")
    out_map = ChannelMap.widening(_channels(narrow_net, entry.tops[0]),
                                  _channels(wide_net, entry.tops[0]))
    for top in entry.tops:
        maps[top] = out_map
    key = f"{prefix}{entry.name.replace('.', '_')}"
    weight, bias = _widen_layer(state[f"{key}.weight"], state.get(f"{key}.bias"), entry.type,
                                in_map, out_map, noise, generator)
    widened = {f"{key}.weight": weight.float()}
    if bias is not None:
        widened[f"{key}.bias"] = bias.float()
    return widened


def widen_stage(narrow_net, wide_net, state, prefix, noise, generator, stage_name):
    """Wide-net tensors {state key: tensor} for one stage, from the narrow stage's `state`."""
    narrow_log = [(e.name, e.type) for e in narrow_net.setup_log]
    wide_log = [(e.name, e.type) for e in wide_net.setup_log]
    if narrow_log != wide_log:
        raise ValueError(f"{stage_name}: the wide spec's layers are not the narrow spec's "
                         f"(same names and types in the same order are needed)")
    maps, widened = {}, {}

    def map_of(blob):
        if blob not in maps:  # a net input: the same channels in both nets
            maps[blob] = ChannelMap.widening(narrow_net.blob_shapes[blob][1],
                                             narrow_net.blob_shapes[blob][1])
        return maps[blob]

    for wide_entry in wide_net.setup_log:
        kind, tops, bottoms = wide_entry.type, wide_entry.tops, wide_entry.bottoms
        scaled = [b for b in bottoms if not bool((map_of(b).scale == 1).all())]
        if scaled and kind not in OUTPUT_AXIS and kind not in TAKES_SCALED_COPIES:
            raise ValueError(f"{stage_name}: '{wide_entry.name}' ({kind}) reads '{scaled[0]}', whose "
                             f"channels this widening copies unevenly; widen by a whole ratio")
        if kind == "Concat":
            maps[tops[0]] = ChannelMap.concatenation([map_of(b) for b in bottoms])
            continue
        if kind in OUTPUT_AXIS:
            widened.update(_widen_learnable(wide_entry, narrow_net, wide_net, state, prefix,
                                            map_of, maps, noise, generator, stage_name))
            continue
        for index, top in enumerate(tops):  # one top per bottom, or one top from all bottoms
            narrow_channels, wide_channels = (_channels(net, top) for net in (narrow_net, wide_net))
            first = map_of(bottoms[min(index, len(bottoms) - 1)]) if bottoms else None
            if first is not None and wide_channels == first.source.numel():
                maps[top] = first  # elementwise: ReLU, AbsVal, Eltwise, Warp, Downsample
            elif narrow_channels == wide_channels:
                maps[top] = ChannelMap.widening(narrow_channels, wide_channels)
            else:
                raise ValueError(f"{stage_name}: cannot follow the channels of "
                                 f"'{wide_entry.name}' ({kind}): {narrow_channels} -> {wide_channels}")
    return widened


def widen_payload(payload, wide_specs, noise=0.2, seed=0, source="<payload>"):
    """A model file (dict) -> one for `wide_specs` ({stage key: spec text}, one per stage,
    in the payload's stage order; None keeps a stage's own spec and weights)."""
    from crl.net import build_net

    if payload.get("layout") != LAYOUT:
        raise ValueError(f"{source}: convert it to concat layout {LAYOUT} first "
                         f"(crl convert --relayout)")
    stages = list(payload["spec_text"].items())
    if len(wide_specs) != len(stages):
        raise ValueError(f"{source}: has {len(stages)} stage(s); give a wide spec (or None) for each")
    generator = torch.Generator().manual_seed(seed)
    state = {key: value.float() if value.is_floating_point() else value
             for key, value in payload["model"].items()}
    spec_text = {}
    for (stage, narrow_text), prefix, (wide_key, wide_text) in zip(
            stages, payload["stage_prefixes"], wide_specs):
        if wide_text is None:
            spec_text[stage] = narrow_text
            continue
        narrow_net = build_net(narrow_text, phase="TEST")
        wide_net = build_net(wide_text, phase="TEST")
        state.update(widen_stage(narrow_net, wide_net, state, prefix, noise, generator, stage))
        spec_text[wide_key] = wide_text
    widened = {key: payload[key] for key in KEEP if key in payload}
    widened.update(model=state, spec_text=spec_text, layout=LAYOUT)
    widened["provenance"] = {**payload.get("provenance", {}),
                             "widened": f"{Path(source).name} -> {', '.join(spec_text)}"}
    return widened


def widen_file(source, destination, wide_spec_paths, noise=0.2, seed=0):
    """`crl convert --widen SOURCE DESTINATION --net1 W1 [--net2 W2]`."""
    payload = read_model_file(source)
    prefixes = [key.split(":", 1)[0] for key in payload["spec_text"]]
    wide_specs = []
    for prefix, path in zip(prefixes, wide_spec_paths):
        if path is None:
            wide_specs.append((None, None))
            continue
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"{path}: no such prototxt")
        wide_specs.append((f"{prefix}:{path.stem}", path.read_text()))
    wide_specs += [(None, None)] * (len(prefixes) - len(wide_specs))
    atomic_torch_save(widen_payload(payload, wide_specs, noise, seed, str(source)), destination)
    return Path(destination)
