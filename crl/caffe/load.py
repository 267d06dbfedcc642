"""Caffe weights <-> CaffeNet: the released `.caffemodel` into a net built from its prototxt.

Blobs are matched by layer name, in Caffe's order (weight, then bias), as Caffe's
Net::CopyTrainedLayersFrom does. Caffe's (C_out, C_in/group, kH, kW) convolution and
(C_in, C_out/group, kH, kW) deconvolution layouts are torch's, so a blob only needs its
shape checked (legacy 4-D blobs of biases are reshaped). A layer that shares its weights
with another (`param { name }`) holds no tensors of its own here; Caffe stores a copy in
each user, and the owner's copy is the one loaded. The DataAugmentation layer's stored mean is
its one blob.
"""

from dataclasses import dataclass, field

import numpy as np
import torch

from crl.caffe.caffemodel import CaffeModelError, read_caffemodel, write_caffemodel

STORED_BUFFERS = ("mean",)  # buffers Caffe keeps as layer blobs (DataAugmentation's mean)


@dataclass
class LoadReport:
    loaded: list = field(default_factory=list)        # layer names whose blobs were copied
    shared: list = field(default_factory=list)        # layers whose weights belong to another
    not_in_net: list = field(default_factory=list)    # caffemodel layers the net does not have
    not_in_file: list = field(default_factory=list)   # net layers with tensors the file lacks


def layer_tensors(net):
    """{module name: [tensors in Caffe blob order]} for every layer that owns tensors."""
    tensors = {}
    for entry in net.param_entries:
        module, _, _ = entry.name.rpartition(".")
        tensors.setdefault(module, []).append(entry.param)
    for name, module in net.named_children():
        buffers = [getattr(module, b) for b in STORED_BUFFERS if hasattr(module, b)]
        if buffers and name not in tensors:
            tensors[name] = buffers
    return tensors


def _shared_layers(net):
    """Names of layers that use another layer's parameters (they own no entries)."""
    owners = {entry.name.rpartition(".")[0] for entry in net.param_entries}
    return {entry.name for entry in net.setup_log
            if entry.spec is not None and entry.spec.param_specs
            and any(spec.name for spec in entry.spec.param_specs)
            and entry.name.replace(".", "_") not in owners}


def load_caffemodel(net, path, strict=True):
    """Copy the blobs of `path` into `net` (a CaffeNet). strict: every layer of the net that
    owns tensors must be in the file and every file layer with blobs in the net.
    Returns a LoadReport; raises CaffeModelError naming the file and the layer."""
    model = read_caffemodel(path)
    targets, shared = layer_tensors(net), _shared_layers(net)
    report = LoadReport()
    for layer in model.layers:
        if not layer.blobs:
            continue
        name = layer.name.replace(".", "_")
        if name in shared:
            report.shared.append(layer.name)
            continue
        if name not in targets:
            report.not_in_net.append(layer.name)
            continue
        _copy_blobs(path, layer, targets[name])
        report.loaded.append(layer.name)
    in_file = {layer.name.replace(".", "_") for layer in model.layers if layer.blobs}
    report.not_in_file = sorted(set(targets) - in_file)
    if strict and (report.not_in_net or report.not_in_file):
        raise CaffeModelError(f"{path}: layers do not match the net: in the file but not the net "
                              f"{report.not_in_net}, in the net but not the file {report.not_in_file} "
                              f"(pass strict=False to load what matches)")
    return report


def _copy_blobs(path, layer, tensors):
    if len(layer.blobs) != len(tensors):
        raise CaffeModelError(f"{path}: layer {layer.name!r} has {len(layer.blobs)} blobs, the net's "
                              f"layer expects {len(tensors)}")
    for index, (blob, tensor) in enumerate(zip(layer.blobs, tensors)):
        if blob.size != tensor.numel() or (blob.ndim == tensor.dim() and blob.shape != tuple(tensor.shape)):
            raise CaffeModelError(f"{path}: layer {layer.name!r} blob {index} has shape {blob.shape}, "
                                  f"the net expects {tuple(tensor.shape)}")
        with torch.no_grad():
            tensor.copy_(torch.from_numpy(np.ascontiguousarray(blob)).reshape(tensor.shape))


def save_caffemodel(net, path):
    """Write `net`'s tensors as a caffemodel (V2 layers, Caffe blob order), atomically."""
    layers = [(name, _layer_type(net, name), [t.detach().float().cpu().numpy() for t in tensors])
              for name, tensors in layer_tensors(net).items()]
    write_caffemodel(path, layers, name=getattr(net, "name", "") or "")


def _layer_type(net, module_name):
    for entry in net.setup_log:
        if entry.name.replace(".", "_") == module_name:
            return entry.type
    return ""
