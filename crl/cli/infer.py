"""Disparity maps for stereo pairs: one pair, or folders / globs of pairs.

Images are resized to the next multiple of 64 and the disparity rescaled by the width ratio
(the DispNet protocol), or padded with --pad. Without --checkpoint the shipped model is used.
Outputs are named so that crl evaluate --method OUTPUT_FOLDER finds them: after the left
image, or after its folder when every left image has the same name (Middlebury's
Scene/im0.png -> Scene.pfm). --adapt adapts a copy of the model on each pair first
(crl.inference.adapt); --confidence, --right-disparity and --report say where the map is
unsure (crl.inference.views).
"""

from crl.cli.model_argument import add_checkpoint_argument
from crl.cli.pairs import find_pairs
from crl.cli.precision import add_bf16_argument

# The share of a map near the trained range's top that earns a warning: a few near pixels are
# noise, one in a hundred is a surface.
NEAR_RANGE_WARNING = 0.01
DEFAULT_ADAPT_STEPS = 20

HELP = "predict disparity for stereo pairs"
EPILOG = """examples:
  crl infer --left im0.png --right im1.png --output out/
  crl infer --left 'kitti/training/image_2/*_10.png' --right 'kitti/training/image_3/*_10.png' --format png16
  crl infer --left 'MiddEval3/trainingQ/*/im0.png' --right 'MiddEval3/trainingQ/*/im1.png'
  crl infer --left im0.png --right im1.png --calib calib.txt --calib-scale 0.25   # + depth, PLY
  crl infer --left 'kitti/image_2/*_10.png' --right 'kitti/image_3/*_10.png' --compile --bf16
  crl infer --left im0.png --right im1.png --winograd
  crl infer --left im0.png --right im1.png --adapt --confidence --report report.json
  crl infer --left 'drive/left/*.png' --right 'drive/right/*.png' --adapt 5 --adapt-across
  crl infer --left im0.png --right im1.png --prototxt deploy.prototxt --caffemodel crl.caffemodel
"""


def add_arguments(parser):
    parser.add_argument("--left", required=True, help="left image, folder of left images, or glob")
    parser.add_argument("--right", required=True, help="right image(s), matched in sorted order")
    add_checkpoint_argument(parser)
    parser.add_argument("--prototxt", help="run an authors' Caffe release instead: its deploy "
                                           "prototxt (or deploy.tpl.prototxt), with --caffemodel")
    parser.add_argument("--caffemodel", help="the release's weights (with --prototxt)")
    parser.add_argument("--output", default="crl_output", help="output folder (default: crl_output)")
    parser.add_argument("--format", default="pfm,color",
                        help="comma list of pfm, png16, npy, color (default: pfm,color)")
    parser.add_argument("--pad", action="store_true",
                        help="pad to multiples of 64 instead of resizing")
    parser.add_argument("--scale", type=float, default=1.0, metavar="S",
                        help="run the net on the views resized by S (default 1), the disparities "
                             "brought back to the input's size: S < 1 for pairs whose disparities "
                             "exceed the range the model was trained on (the shipped model: up to "
                             "about 144 px at the net's input; a warning says when a map nears it)")
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    add_bf16_argument(parser)
    parser.add_argument("--winograd", action="store_true",
                        help="3 x 3 convolutions by Winograd F(4x4, 3x3): 4x fewer "
                             "multiplications, faster float32 on the CPU for wide nets "
                             "(docs/inference.md)")
    parser.add_argument("--fuse", action="store_true",
                        help="each convolution's leaky ReLU inside its oneDNN kernel, weights "
                             "packed once: faster float32 on the CPU, the same output to float "
                             "rounding (docs/inference.md)")
    parser.add_argument("--compile", action="store_true",
                        help="run the net through torch.compile (inductor, frozen weights): "
                             "faster passes after a first one that compiles, which takes a "
                             "minute or more per net input size (docs/inference.md)")
    parser.add_argument("--max-megapixels", type=float, metavar="MP",
                        help="run pairs larger than MP net-input megapixels in overlapping "
                             "full-width bands, to bound the memory of a pass (docs/inference.md)")
    calib = parser.add_argument_group("calibration (writes depth and a PLY point cloud)")
    calib.add_argument("--calib", help="Middlebury calib.txt")
    calib.add_argument("--calib-scale", type=float, default=1.0,
                       help="image scale relative to the calibration (e.g. 0.25)")
    calib.add_argument("--focal", type=float, help="focal length in pixels")
    calib.add_argument("--baseline", type=float, help="baseline (depth comes out in its unit)")
    calib.add_argument("--doffs", type=float, default=0.0, help="x-difference of principal points")
    views = parser.add_argument_group("test-time adaptation and confidence (docs/inference.md)")
    views.add_argument("--adapt", nargs="?", type=int, const=DEFAULT_ADAPT_STEPS, metavar="N",
                       help=f"adapt the model on each pair before predicting it: N steps "
                            f"(default {DEFAULT_ADAPT_STEPS}) of a self-supervised loss (the right "
                            f"view warped onto the left, smoothness, SGBM's confident pixels); "
                            f"the model file is not changed")
    views.add_argument("--adapt-across", action="store_true",
                       help="with --adapt: each pair starts from the weights the previous pair "
                            "adapted (pairs from one camera, in order)")
    views.add_argument("--save-adapted", metavar="FILE",
                       help="with --adapt: write the last adapted weights as a model file")
    views.add_argument("--seed", type=int, default=0, help="with --adapt: its seed (default 0)")
    views.add_argument("--right-disparity", action="store_true",
                       help="also write the right view's map, <name>_right.* (one more pass)")
    views.add_argument("--confidence", action="store_true",
                       help="also write <name>_confidence.png and .npy: per-pixel confidence in "
                            "[0, 1] from the left-right check and the warp's error")
    views.add_argument("--report", metavar="FILE.json",
                       help="write, per pair, the figures that need no ground truth (warp error, "
                            "left-right inconsistent and out-of-view shares; with --adapt, before "
                            "and after)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def read_calibration(args):
    """--calib or --focal/--baseline -> StereoCalibration, or None."""
    from crl.inference.pointcloud import StereoCalibration

    if args.calib:
        return StereoCalibration.from_middlebury(args.calib).scaled(args.calib_scale)
    if args.focal is None and args.baseline is None:
        return None
    if args.focal is None or args.baseline is None:
        raise ValueError("--focal and --baseline go together")
    return StereoCalibration(args.focal, args.baseline, args.doffs).scaled(args.calib_scale)


def _is_grey(rgb):
    return bool((rgb[..., 0] == rgb[..., 1]).all() and (rgb[..., 1] == rgb[..., 2]).all())


def _as_grey(rgb):
    import cv2

    return cv2.cvtColor(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)


def _warn(text):
    import sys

    print(text, file=sys.stderr)


def read_views(left_path, right_path):
    """-> (left, right) H x W x 3 uint8 RGB: both readable, the same size, at least 64 x 64."""
    from crl.data.images import read_rgb
    from crl.util.input_fit import check_min_size

    left, right = read_rgb(left_path), read_rgb(right_path)
    if left.shape != right.shape:
        raise ValueError(f"stereo pair sizes differ: {left_path} is {left.shape[1]} x {left.shape[0]}, "
                         f"{right_path} is {right.shape[1]} x {right.shape[0]} (width x height)")
    check_min_size(left.shape[0], left.shape[1], f"the pair {left_path}, {right_path}")
    return left, right


def read_pair(left_path, right_path, warn=_warn):
    """-> (left, right) 3 x H x W tensors in [0, 1], and the left view as H x W x 3 uint8.

    The views must be the same size, at least 64 x 64. A grey view beside a colour one is
    matched by making both grey (a warning says so)."""
    from crl.data.images import rgb_to_tensor

    left, right = read_views(left_path, right_path)
    left_grey, right_grey = _is_grey(left), _is_grey(right)
    if left_grey != right_grey:
        grey_path, colour_path = (left_path, right_path) if left_grey else (right_path, left_path)
        warn(f"warning: {grey_path} is greyscale but {colour_path} is colour; using both as grey")
        left, right = _as_grey(left), _as_grey(right)
    return rgb_to_tensor(left), rgb_to_tensor(right), left


def release_predictor(args, device):
    """--prototxt / --caffemodel: the release net itself, at the pair's size brought to
    multiples of 64 as for --checkpoint (a template at the pair's own size), fed BGR 0-255, its
    Remap's grid and zero plane filled, its d <= 0 turned positive (crl.convert.release_net)."""
    from crl.convert.release_net import ReleaseRunner

    if not (args.prototxt and args.caffemodel):
        raise ValueError("--prototxt and --caffemodel go together")
    options = {"--checkpoint": args.checkpoint, "--pad": args.pad, "--bf16": args.bf16,
               "--scale": args.scale != 1.0, "--right-disparity": args.right_disparity,
               "--confidence": args.confidence, "--report": args.report,
               "--compile": args.compile, "--max-megapixels": args.max_megapixels,
               "--winograd": args.winograd, "--fuse": args.fuse}
    given = [flag for flag, value in options.items() if value]
    if given:
        raise ValueError(f"--prototxt / --caffemodel run the release as it is: without "
                         f"{', '.join(given)} (convert it with crl convert to use those)")
    return ReleaseRunner(args.prototxt, args.caffemodel, device=device)


def check_flags(args):
    """The flags' values, before anything is read."""
    if not args.scale > 0 or (args.scale != 1.0 and args.pad):
        raise ValueError(f"--scale: expected a positive factor, without --pad (it resizes the views), "
                         f"found {args.scale:g}{' with --pad' if args.pad else ''}")
    if args.max_megapixels is not None and not args.max_megapixels > 0:
        raise ValueError(f"--max-megapixels: expected a positive number of megapixels, found "
                         f"{args.max_megapixels:g}")
    check_adapt_flags(args)


def check_adapt_flags(args):
    """--adapt and the flags that need it or exclude it."""
    if args.adapt is None:
        needs = [flag for flag, given in (("--adapt-across", args.adapt_across),
                                          ("--save-adapted", args.save_adapted)) if given]
        if needs:
            raise ValueError(f"{', '.join(needs)}: only with --adapt")
        return
    if args.adapt < 1:
        raise ValueError(f"--adapt: expected a number of steps >= 1, found {args.adapt}")
    excluded = [flag for flag, given in (("--compile", args.compile), ("--fuse", args.fuse),
                                         ("--max-megapixels", args.max_megapixels is not None),
                                         ("--prototxt", args.prototxt),
                                         ("--caffemodel", args.caffemodel)) if given]
    if excluded:
        raise ValueError(f"--adapt: not with {', '.join(excluded)} (adaptation trains an eager "
                         f"copy of the model's whole pass)")


def check_band_budget(args, height, width, pair):
    """--max-megapixels leaves room for a band of the net input an H x W pair gets."""
    from crl.inference.bands import window_rows
    from crl.util.input_fit import InputFit

    fit = InputFit.for_size(height, width, "pad" if args.pad else "resize", scale=args.scale)
    max_pixels = args.max_megapixels * 1e6
    if fit.net_height * fit.net_width <= max_pixels:
        return
    try:
        window_rows(max_pixels, fit.net_width)
    except ValueError as error:
        reason = str(error).removeprefix("max_megapixels: ")
        raise ValueError(f"--max-megapixels {args.max_megapixels:g}: for the pair {pair}, "
                         f"{reason}") from None


def check_pairs(pairs, args, quiet=False):
    """Read every pair once, as the run will, so that a missing, unreadable or mismatched
    image is refused before any output is made; and check --max-megapixels against each
    size (a Caffe release runs whole). `quiet`: no progress bar."""
    from tqdm import tqdm

    sizes = set()
    banded = args.max_megapixels is not None and not (args.prototxt or args.caffemodel)
    for _, left_path, right_path in tqdm(pairs, desc="checking", unit="pair", disable=quiet):
        left, _ = read_views(left_path, right_path)
        size = left.shape[:2]
        if banded and size not in sizes:
            check_band_budget(args, *size, f"{left_path}, {right_path}")
        sizes.add(size)


def predict_checking_range(predictor, left, right, left_path, warn=_warn, adapt=None,
                           both_views=False):
    """The predictor's Prediction for the pair (adapted first with `adapt`, an AdaptOptions);
    a warning when more of the map than NEAR_RANGE_WARNING reads near the top of the range
    the model was trained on. A Caffe release run as it is gives its disparity alone."""
    from crl.inference import Predictor

    if not isinstance(predictor, Predictor):
        return predictor(left, right)
    prediction = predictor.predict(left, right, adapt=adapt, both_views=both_views)
    near = prediction.near_range_limit
    if near is not None and near > NEAR_RANGE_WARNING:
        top = predictor.disparity_range / predictor.scale
        warn(f"warning: {left_path}: {100 * near:.1f}% of the map reads near the largest disparity "
             f"the model was trained on ({predictor.disparity_range:g} px at the net's input, about "
             f"{top:.0f} px in this image at --scale {predictor.scale:g}); nearer surfaces read too "
             f"far: try --scale {predictor.scale / 2:g}")
    return prediction


def adapt_line(name, report):
    """One line on how a pair's adaptation went."""
    adapt = report["adapt"]
    steps, seconds = adapt["steps"], adapt["seconds"]
    before, after = adapt["before"], adapt["after"]
    figures = (f"warp error {before['photometric']:.4f} -> {after['photometric']:.4f}, "
               f"left-right inconsistent {100 * before['left_right_inconsistent']:.1f}% -> "
               f"{100 * after['left_right_inconsistent']:.1f}%")
    verdict = f"kept the starting map: {adapt['guard']}" if adapt["kept_start"] else "adapted"
    return f"{name}: {steps} steps in {seconds:.1f} s ({seconds / steps:.2f} s/step), {figures}; {verdict}"


def adapt_progress_bar(name, steps, disable):
    """A tqdm bar over a pair's adaptation steps and the callback that advances it."""
    from tqdm import tqdm

    bar = tqdm(total=steps, desc=f"adapting {name}", unit="step", leave=False, disable=disable)

    def advance(step, loss, seconds):
        bar.set_postfix_str(f"loss {loss:.4f}, {seconds:.2f} s/step")
        bar.update(1)

    return bar, advance


def run(args):
    import json
    import sys

    import torch
    from tqdm import tqdm

    from crl.cli.outputs import check_output_file, check_output_folder, prepare_output_folder
    from crl.inference import load_predictor
    from crl.inference.adapt import AdaptOptions
    from crl.inference.writers import parse_formats, write_confidence, write_disparity
    from crl.io.model_file import atomic_write_text
    from crl.models import resolve_model
    from crl.ops.device import bf16_emulation_warning, resolve_device

    # Everything is checked before the output folder is made: the flags, the output's place,
    # every pair, then the model.
    formats = parse_formats(args.format)
    check_flags(args)
    pairs = find_pairs(args.left, args.right)
    calib = read_calibration(args)
    device = resolve_device(args.device, "--device")
    check_output_folder(args.output)
    for flag, path in (("--save-adapted", args.save_adapted), ("--report", args.report)):
        if path:
            check_output_file(path, flag)
    quiet = args.no_progress or len(pairs) == 1
    check_pairs(pairs, args, quiet)
    if args.prototxt or args.caffemodel:
        predictor = release_predictor(args, device)
    else:
        checkpoint = resolve_model(args.checkpoint)
        warning = bf16_emulation_warning(device) if args.bf16 else ""
        if warning:
            print(warning, file=sys.stderr)
        predictor = load_predictor(checkpoint, device=device, fit_mode="pad" if args.pad else "resize",
                                   autocast_dtype=torch.bfloat16 if args.bf16 else None,
                                   compile=args.compile, max_megapixels=args.max_megapixels,
                                   winograd=args.winograd, fuse=args.fuse, scale=args.scale)
        predictor.adapt_across = args.adapt_across
    adapt = AdaptOptions(steps=args.adapt, seed=args.seed) if args.adapt else None
    both_views = bool(args.right_disparity or args.confidence or args.report)
    output = prepare_output_folder(args.output)
    progress = tqdm(pairs, unit="pair", disable=quiet)
    reports = {}

    def say(text):
        progress.write(text, file=sys.stderr)

    for name, left_path, right_path in progress:
        left, right, left_rgb = read_pair(left_path, right_path, warn=say)
        bar = None
        if adapt is not None:
            bar, predictor.adapt_progress = adapt_progress_bar(name, adapt.steps, args.no_progress)
        prediction = predict_checking_range(predictor, left, right, left_path, warn=say,
                                            adapt=adapt, both_views=both_views)
        if bar is not None:
            bar.close()
        disparity = getattr(prediction, "disparity", prediction)
        written = write_disparity(output / name, disparity, formats, left_rgb, calib)
        if args.right_disparity:
            written += write_disparity(output / f"{name}_right", prediction.right_disparity, formats)
        if args.confidence:
            written += write_confidence(output / name, prediction.confidence)
        if adapt is not None:
            say(adapt_line(name, prediction.report))
        if args.report:
            reports[name] = prediction.report
            # Rewritten after every pair, so an interrupted run keeps what it finished.
            atomic_write_text(json.dumps(reports, indent=1) + "\n", args.report)
        progress.write(f"{left_path} -> " + ", ".join(str(p) for p in written))
    if args.save_adapted:
        if predictor.adapted_network is None:
            say(f"warning: --save-adapted {args.save_adapted}: not written, the starting weights "
                f"were kept on every pair")
        else:
            predictor.save_adapted(args.save_adapted, note=f"crl infer --adapt {args.adapt} on "
                                   f"{len(pairs)} pair(s), last {pairs[-1][1]}")
            say(f"adapted weights -> {args.save_adapted}")
    return 0
