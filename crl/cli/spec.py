"""Net specs (prototxt): the layer table of a net or cascade (show), or a reduced-width copy
of a spec (narrow).

show builds a net (or a two-stage cascade) and prints the columns of Table 1 of the CRL
paper (kernel, stride, channels in/out, input and output downsampling factor, what feeds the
layer) plus parameters and multiply-accumulates per layer and in total. Two prototxts build
the cascade stage 1 -> stage 2 (e.g. DispFulNet -> DispResNet = CRL). --forward runs the net
on random inputs of the build shapes and prints the time per forward pass and each output's
shape.

narrow writes a copy of a spec with every num_output > 1 divided by --divide: the same
layers, blobs and one-channel predictions, thinner feature maps (crl.proto.narrow). It makes
the specs of the model trained on 2 CPU cores and shipped; the full-width specs stay the
reference. --signed-error also drops DispResNet's AbsVal (the CRL release's signed error,
crl.proto.variants); --divide 1 keeps the width. --width 5/8 keeps that fraction of every
width instead (each must come out whole).
"""

import argparse
import time
from fractions import Fraction
from pathlib import Path

HELP = "print a net spec's layer table, or write a reduced-width copy of one"
EPILOG = """examples:
  crl spec show prototxt/dispresnet.prototxt --brief
  crl spec narrow prototxt/dispfulnet.prototxt --divide 4 -o prototxt/narrow/dispfulnet_w4.prototxt
  crl spec show --help
"""
SHOW_EPILOG = """examples:
  crl spec show prototxt/dispresnet.prototxt --brief
  crl spec show prototxt/dispfulnet.prototxt prototxt/dispresnet.prototxt --forward
  crl spec show prototxt/dispnetc.prototxt --input img0=1x3x384x1280 --input img1=1x3x384x1280
"""
NARROW_EPILOG = """examples:
  crl spec narrow prototxt/dispfulnet.prototxt --divide 4 -o prototxt/narrow/dispfulnet_w4.prototxt
  crl spec narrow prototxt/dispfulnet.prototxt --width 5/8 --min-channels 16 \\
      -o prototxt/narrow/dispfulnet_w5_8.prototxt
  crl spec narrow prototxt/dispresnet.prototxt --divide 1 --signed-error \\
      -o prototxt/dispresnet_signed_err.prototxt
"""
# Layers Table 1 does not list (no parameters, no MACs, so the totals stay whole).
_BRIEF_HIDDEN = ("ReLU", "NegReLU", "DataAugmentation")


def add_arguments(parser):
    from crl.cli.subcommands import add_subcommand

    actions = parser.add_subparsers(dest="subcommand", required=True, metavar="ACTION")
    paragraphs = __doc__.split("\n\n")
    add_show_arguments(add_subcommand(actions, "show", "build a net (or cascade) and print its "
                                      "layer table", paragraphs[1], SHOW_EPILOG))
    add_narrow_arguments(add_subcommand(actions, "narrow", "write a reduced-width copy of a net "
                                        "spec", paragraphs[2], NARROW_EPILOG))


def add_show_arguments(parser):
    parser.add_argument("prototxt", nargs="+", help="one net spec, or two for a cascade")
    parser.add_argument("--phase", default="TEST", choices=("TRAIN", "TEST"))
    parser.add_argument("--input", action="append", type=parse_shape, default=[],
                        metavar="NAME=NxCxHxW", help="override an input blob's shape")
    parser.add_argument("--forward", action="store_true", help="time a forward pass")
    parser.add_argument("--repeat", type=int, default=1, help="forward passes to time")
    parser.add_argument("--brief", action="store_true",
                        help=f"hide {', '.join(_BRIEF_HIDDEN)} rows, as Table 1 does")


def add_narrow_arguments(parser):
    parser.add_argument("spec", type=Path)
    width_flags = parser.add_mutually_exclusive_group(required=True)
    width_flags.add_argument("--divide", type=int, help="width divisor, e.g. 4")
    width_flags.add_argument("--width", type=fraction, help="fraction of the width kept, e.g. 5/8")
    parser.add_argument("--min-channels", type=int, default=1,
                        help="no layer narrower than this (nor than at full width); default 1")
    parser.add_argument("--signed-error", action="store_true",
                        help="err = left - left_s without AbsVal (the CRL release's DispResNet input)")
    parser.add_argument("-o", "--output", type=Path, required=True)


def run(args):
    return {"show": show, "narrow": narrow}[args.subcommand](args)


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


def fraction(text):
    """'5/8' or '0.625' -> Fraction; argparse turns the ValueError into a usage error."""
    return Fraction(text)


def show(args) -> int:
    from crl.net import build_cascade, build_net, format_table, layer_table

    if len(args.prototxt) > 2:
        raise ValueError(f"expected one or two prototxt files, found {len(args.prototxt)}")
    shapes = dict(args.input)
    if len(args.prototxt) == 2:
        net = build_cascade(args.prototxt, args.phase, shapes)
    else:
        net = build_net(args.prototxt[0], args.phase, shapes)
    rows = layer_table(net)
    shown = [row for row in rows if not (args.brief and row.type in _BRIEF_HIDDEN)]
    print(format_table(shown))
    print(f"inputs: {', '.join(net.input_names)}; disparity blob: {net.disparity_blob}")
    if net.loss_weights:
        print("loss weights: " + ", ".join(f"{k} {v:g}" for k, v in net.loss_weights.items()))
    if args.forward:
        run_forward(net, max(1, args.repeat))
    return 0


def random_inputs(net) -> dict:
    """Random input blobs: images uniform in [0, 1], disparities uniform in [0, 64)."""
    import torch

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
    import torch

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


def narrow(args) -> int:
    from crl.cli.outputs import check_output_file
    from crl.proto.narrow import narrow as narrowed
    from crl.proto.variants import signed_error

    if args.divide is not None and args.divide < 1:
        raise ValueError("--divide must be a positive integer")
    if args.width is not None and not 0 < args.width <= 1:
        raise ValueError(f"--width must be a fraction in (0, 1], got {args.width}")
    if not args.spec.is_file():
        raise ValueError(f"{args.spec}: no such spec")
    check_output_file(args.output, "--output")
    floor = f" --min-channels {args.min_channels}" if args.min_channels > 1 else ""
    signed = " --signed-error" if args.signed_error else ""
    divide = args.divide if args.width is None else 1 / args.width
    scale = f"--divide {args.divide}" if args.width is None else f"--width {args.width}"
    what = [f"at {1 / Fraction(divide)} width"] if divide > 1 else []
    what += [f"at least {args.min_channels} channels a layer"] if floor else []
    what += ["with the signed error left - left_s (the CRL release's)"] if signed else []
    header = (f"# GENERATED by `crl spec narrow {args.spec} {scale}{floor}{signed}`: "
              f"{args.spec.name} {', '.join(what) or 'as it is'}.\n"
              "# Edit the source spec, not this file.\n")
    text = narrowed(args.spec.read_text(), divide, str(args.spec), args.min_channels)
    if args.signed_error:
        text = signed_error(text, str(args.spec))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(header + text)
    print(f"wrote {args.output}")
    return 0
