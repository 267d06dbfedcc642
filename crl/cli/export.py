"""Export a model file for deployment: TorchScript, torch.export (.pt2) or ONNX.

The exported net takes left, right N x 3 x H x W (RGB in [0, 1], at the net's input size:
multiples of 64) and returns the final disparity N x 1 x H x W in pixels of that input.
TorchScript and ONNX are fixed to --size; the .pt2 program takes any batch and any sides
that are multiples of 64 from 128 to 4096 unless --static. Loading .pt / .pt2 files needs
`import crl.ops` first (crl.export.load does it). docs/export_and_speed.md has the details.
"""

from crl.cli.model_argument import add_checkpoint_argument

HELP = "export a model to TorchScript, torch.export or ONNX"
EPILOG = """examples:
  crl export crl.pt2 --size 384x1280                       # the shipped model
  crl export crl.pt --checkpoint model_final.pt --size 384x1280
  crl export crl.onnx --size 384x1280
"""
# The keys of crl.export.FORMATS, spelled out so that building the parser does not load torch.
FORMAT_NAMES = ("export", "onnx", "torchscript")


def add_arguments(parser):
    parser.add_argument("output", help="the file to write (.pt, .pt2 or .onnx)")
    add_checkpoint_argument(parser, "model file or training checkpoint")
    parser.add_argument("--format", choices=FORMAT_NAMES,
                        help="default: from the output's suffix (.pt torchscript, .pt2 export, "
                             ".onnx onnx)")
    parser.add_argument("--size", default="384x1280",
                        help="net input HxW, multiples of 64 (default 384x1280: KITTI by the "
                             "DispNet protocol)")
    parser.add_argument("--batch", type=int, default=1, help="batch size to trace with (default 1)")
    parser.add_argument("--static", action="store_true",
                        help="export format: fix the batch and size instead of allowing any")


def parse_size(text):
    """`HxW` -> (H, W), positive multiples of 64."""
    from crl.util.input_fit import NET_MULTIPLE
    from crl.util.size_text import parse_size_text

    return parse_size_text(text, "--size", NET_MULTIPLE)


def run(args):
    import os

    from crl.cli.outputs import check_output_file
    from crl.export import export_model_file, format_for
    from crl.models import resolve_model

    size = parse_size(args.size)
    if args.batch < 1:
        raise ValueError(f"--batch: expected at least 1, found {args.batch}")
    file_format = format_for(args.output, args.format)
    check_output_file(args.output)
    checkpoint = resolve_model(args.checkpoint)
    try:
        path = export_model_file(checkpoint, args.output, size, file_format, batch=args.batch,
                                 dynamic=not args.static)
    except ImportError as error:  # a missing optional package (onnx): say which, no traceback
        raise ValueError(str(error)) from error
    dynamic = file_format == "export" and not args.static
    shapes = ("any batch, sides multiples of 64 from 128 to 4096" if dynamic
              else f"{args.batch} x 3 x {size[0]} x {size[1]}")
    print(f"wrote {path} ({file_format}, {os.path.getsize(path) / 1e6:.1f} MB; inputs {shapes})")
    return 0
