"""Make a model file from a training checkpoint: weights, specs and input mean only; from
several snapshots of one run, their weights averaged."""

HELP = "strip a training checkpoint down to a model file (or average several)"
EPILOG = """examples:
  crl slim runs/crl/3_0S/model_final.pt crl_model.pt --half
  crl slim runs/crl/1_1F/checkpoint_iter_00001600.pt runs/crl/1_1F/checkpoint_iter_00001800.pt \
      runs/crl/1_1F/model_final.pt averaged.pt
  crl infer --left im0.png --right im1.png --checkpoint crl_model.pt
"""


def add_arguments(parser):
    parser.add_argument("checkpoint", nargs="+",
                        help="a checkpoint written by tools/train.sh; several snapshots of one net are averaged")
    parser.add_argument("output", help="the model file to write")
    parser.add_argument("--half", action="store_true", help="store weight tensors as float16")
    parser.add_argument("--note", default="", help="provenance text kept in the file")
    parser.add_argument("--disparity-range", type=float, metavar="PX",
                        help="the largest disparity (net-input pixels) the model was trained on: "
                             "crl infer warns when a map saturates near it")


def run(args):
    import os

    from crl.cli.outputs import check_output_file
    from crl.io.model_file import slim_model_file

    check_output_file(args.output)
    if args.disparity_range is not None and not args.disparity_range > 0:
        raise ValueError(f"--disparity-range: expected a positive number of pixels, got {args.disparity_range:g}")
    path = slim_model_file(args.checkpoint, args.output, half=args.half, note=args.note,
                           disparity_range=args.disparity_range)
    print(f"wrote {path} ({os.path.getsize(path) / 1e6:.1f} MB)")
    return 0
