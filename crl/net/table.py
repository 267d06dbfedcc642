"""The layer table of a built net, in the form of Table 1 of the CRL paper.

Columns: name, type, kernel, stride, channels in/out, input and output resolution as a
downsampling factor of the net input (1 = full resolution, 2 = half, ...), what feeds the
layer, parameters and multiply-accumulates. As in Table 1, a bottom made by a Concat layer
is shown as the blobs it joins ("left+right+left_s+err+pr_s1"), and a size-reference bottom
(the second bottom of Downsample / Resample) is not listed.
"""

from dataclasses import dataclass
from fractions import Fraction


# Layers whose second bottom only gives the output size (not data): Table 1 lists pr_s1 alone
# as the input of pr_s1_16.
_SIZE_REFERENCE_TYPES = ("Downsample", "Resample")


@dataclass(frozen=True)
class TableRow:
    """One layer. kernel / stride are None for layers without them; in_res / out_res are
    downsampling factors (Fraction, e.g. 16 or 1/2), None for shapeless tops (losses)."""

    name: str
    type: str
    kernel: object
    stride: object
    channels_in: int
    channels_out: int
    in_res: object
    out_res: object
    input: str
    params: int
    macs: int


def _geometry(entry):
    if entry.type not in ("Convolution", "Deconvolution"):
        return None, None
    block = entry.spec.block("convolution_param")
    kernel = block.kernel_size or [block.kernel_h, block.kernel_w]
    stride = block.stride or ([block.stride_h, block.stride_w] if block.has("stride_h") else [1])
    square = lambda values: values[0] if len(set(values)) == 1 else "x".join(map(str, values))
    return square(kernel), square(stride)


def _factor(reference_height, shape):
    if shape is None or len(shape) != 4:
        return None
    factor = Fraction(reference_height, shape[2])
    return int(factor) if factor.denominator == 1 else factor


def _reference_height(net) -> int:
    """Height of the tallest 4-D input blob (for a cascade, of stage 1)."""
    stage = net.stages[0] if hasattr(net, "stages") else net
    heights = [stage.blob_shapes[name][2] for name in stage.input_names
               if len(stage.blob_shapes[name]) == 4]
    return max(heights, default=1)


def layer_table(net) -> list:
    """Rows for every layer of `net` (a CaffeNet or Cascade), in forward order."""
    reference = _reference_height(net)
    rows, joined = [], {}
    for entry in net.setup_log:
        data_bottoms = entry.bottoms[:1] if entry.type in _SIZE_REFERENCE_TYPES else entry.bottoms
        feeds = "+".join(joined.get(b, b) for b in data_bottoms)
        if entry.type == "Concat":
            for top in entry.tops:
                joined[top] = feeds
        else:
            for top in entry.tops:
                joined.pop(top, None)
        bottom = entry.bottom_shapes[0] if entry.bottom_shapes else None
        top = entry.top_shapes[0] if entry.top_shapes else None
        channels_in = (sum(s[1] for s in entry.bottom_shapes) if entry.type == "Concat"
                       else (bottom[1] if bottom is not None and len(bottom) > 1 else 0))
        kernel, stride = _geometry(entry)
        rows.append(TableRow(
            entry.name, entry.type, kernel, stride, channels_in,
            top[1] if top is not None and len(top) > 1 else 0,
            _factor(reference, bottom), _factor(reference, top), feeds, entry.params, entry.macs))
    return rows


def _cell(value) -> str:
    return "-" if value is None else str(value)


def format_table(rows) -> str:
    """A plain-text table with a totals line."""
    header = ("name", "type", "kernel", "str.", "ch I/O", "in res", "out res", "input",
              "params", "MACs")
    lines = [header]
    for row in rows:
        lines.append((row.name, row.type, _cell(row.kernel), _cell(row.stride),
                      f"{row.channels_in}/{row.channels_out}", _cell(row.in_res),
                      _cell(row.out_res), row.input, f"{row.params:,}", f"{row.macs:,}"))
    total_params = sum(row.params for row in rows)
    total_macs = sum(row.macs for row in rows)
    lines.append(("total", "", "", "", "", "", "", "", f"{total_params:,}", f"{total_macs:,}"))
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    numeric = {8, 9}
    text = []
    for line in lines:
        cells = [cell.rjust(w) if i in numeric else cell.ljust(w)
                 for i, (cell, w) in enumerate(zip(line, widths))]
        text.append("  ".join(cells).rstrip())
    return "\n".join(text)
