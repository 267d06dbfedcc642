#!/usr/bin/env python
"""Build a net (or a two-stage cascade) from prototxt specs and print its layer table.

The table has the columns of Table 1 of the CRL paper (kernel, stride, channels in/out, input
and output downsampling factor, what feeds the layer) plus parameters and multiply-accumulates
per layer and in total. Two prototxts build the cascade stage 1 -> stage 2 (e.g. DispFulNet ->
DispResNet = CRL). --forward runs the net on random inputs of the build shapes and prints the
time per forward pass and each output's shape.
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from crl.net import build_cascade, build_net, format_table, layer_table  # noqa: E402
from crl.proto import ProtoTextError  # noqa: E402

EPILOG = """examples:
  tools/build_net.py prototxt/dispresnet.prototxt --brief
  tools/build_net.py prototxt/dispfulnet.prototxt prototxt/dispresnet.prototxt --forward
  tools/build_net.py prototxt/dispnetc.prototxt --input img0=1x3x384x1280 --input img1=1x3x384x1280
"""
# Layers Table 1 does not list (no parameters, no MACs, so the totals stay whole).
_BRIEF_HIDDEN = ("ReLU", "NegReLU", "DataAugmentation")


def parse_shape(text: str) -> tuple:
    """`NAME=NxCxHxW` -> (NAME, (N, C, H, W))."""
    name, sep, dims = text.partition("=")
    try:
        shape = tuple(int(d) for d in dims.lower().split("x"))
    except ValueError:
        shape = ()
    if not sep or not name or not shape:
        raise argparse.ArgumentTypeError(f"--input: expected NAME=NxCxHxW, found {text!r}")
    return name, shape


def random_inputs(net) -> dict:
    """Random input blobs: images uniform in [0, 1], disparities uniform in [0, 64)."""
    stage = net.stages[0] if hasattr(net, "stages") else net
    shapes = {}
    for candidate in getattr(net, "stages", [net]):
        shapes.update({name: candidate.blob_shapes[name] for name in candidate.input_names})
    inputs = {}
    for name in net.input_names:
        shape = shapes.get(name, stage.blob_shapes.get(name))
        scale = 1.0 if shape[1] == 3 else 64.0
        inputs[name] = torch.rand(shape) * scale
    return inputs


def run_forward(net, repeat: int) -> None:
    inputs = random_inputs(net)
    net.eval()
    with torch.no_grad():
        outputs = net(**inputs)
        start = time.perf_counter()
        for _ in range(repeat):
            outputs = net(**inputs)
        seconds = (time.perf_counter() - start) / repeat
    shapes = ", ".join(f"{k} {'x'.join(map(str, v.shape)) or 'scalar'}" for k, v in outputs.items())
    print(f"forward: {seconds * 1000:.1f} ms per pass (mean of {repeat}, after one warm-up, "
          f"{torch.get_num_threads()} threads)")
    print(f"outputs: {shapes}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("prototxt", nargs="+", help="one net spec, or two for a cascade")
    parser.add_argument("--phase", default="TEST", choices=("TRAIN", "TEST"))
    parser.add_argument("--input", action="append", type=parse_shape, default=[],
                        metavar="NAME=NxCxHxW", help="override an input blob's shape")
    parser.add_argument("--forward", action="store_true", help="time a forward pass")
    parser.add_argument("--repeat", type=int, default=1, help="forward passes to time")
    parser.add_argument("--brief", action="store_true",
                        help=f"hide {', '.join(_BRIEF_HIDDEN)} rows, as Table 1 does")
    args = parser.parse_args(argv)
    if len(args.prototxt) > 2:
        parser.error(f"expected one or two prototxt files, found {len(args.prototxt)}")
    shapes = dict(args.input)
    try:
        if len(args.prototxt) == 2:
            net = build_cascade(args.prototxt, args.phase, shapes)
        else:
            net = build_net(args.prototxt[0], args.phase, shapes)
    except (ProtoTextError, ValueError, FileNotFoundError) as error:
        print(f"build_net.py: error: {error}", file=sys.stderr)
        return 1
    rows = layer_table(net)
    shown = [row for row in rows if not (args.brief and row.type in _BRIEF_HIDDEN)]
    print(format_table(shown))
    print(f"inputs: {', '.join(net.input_names)}; disparity blob: {net.disparity_blob}")
    if net.loss_weights:
        print("loss weights: " + ", ".join(f"{k} {v:g}" for k, v in net.loss_weights.items()))
    if args.forward:
        run_forward(net, max(1, args.repeat))
    return 0


if __name__ == "__main__":
    sys.exit(main())
