"""Disparity maps for stereo pairs: one pair, or folders / globs of pairs.

    crl infer --left im0.png --right im1.png --output out/
    crl infer --left 'kitti/image_2/*_10.png' --right 'kitti/image_3/*_10.png' --format png16
    crl infer --left im0.png --right im1.png --calib calib.txt    # + depth and a PLY cloud

Images are resized to the next multiple of 64 and the disparity rescaled by the width ratio
(the DispNet protocol), or padded with --pad. Without --checkpoint the shipped default model
is used.
"""

from crl.cli.pairs import find_pairs

HELP = "predict disparity for stereo pairs"


def add_arguments(parser):
    parser.add_argument("--left", required=True, help="left image, folder of left images, or glob")
    parser.add_argument("--right", required=True, help="right image(s), matched in sorted order")
    parser.add_argument("--checkpoint", help="model file (default: the shipped model)")
    parser.add_argument("--output", default="crl_output", help="output folder (default: crl_output)")
    parser.add_argument("--format", default="pfm,color",
                        help="comma list of pfm, png16, npy, color (default: pfm,color)")
    parser.add_argument("--pad", action="store_true",
                        help="pad to multiples of 64 instead of resizing")
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    parser.add_argument("--bf16", action="store_true",
                        help="convolutions in bfloat16 (autocast): 4x faster here (AVX-512 BF16); "
                             "0.2 px mean difference from float32 on the demo pair")
    calib = parser.add_argument_group("calibration (writes depth and a PLY point cloud)")
    calib.add_argument("--calib", help="Middlebury calib.txt")
    calib.add_argument("--calib-scale", type=float, default=1.0,
                       help="image scale relative to the calibration (e.g. 0.25)")
    calib.add_argument("--focal", type=float, help="focal length in pixels")
    calib.add_argument("--baseline", type=float, help="baseline (depth comes out in its unit)")
    calib.add_argument("--doffs", type=float, default=0.0, help="x-difference of principal points")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def read_calibration(args):
    """--calib or --focal/--baseline -> StereoCalibration, or None."""
    from crl.data.middlebury_calib import read_middlebury_calib
    from crl.inference.pointcloud import StereoCalibration

    if args.calib:
        calib = read_middlebury_calib(args.calib)
        stereo = StereoCalibration(calib.focal_length, calib.baseline, calib.doffs,
                                   float(calib.cam0[0, 2]), float(calib.cam0[1, 2]))
        return stereo.scaled(args.calib_scale)
    if args.focal is None and args.baseline is None:
        return None
    if args.focal is None or args.baseline is None:
        raise ValueError("--focal and --baseline go together")
    return StereoCalibration(args.focal, args.baseline, args.doffs).scaled(args.calib_scale)


def read_pair(left_path, right_path):
    """-> (left, right) 3 x H x W tensors in [0, 1], and the left view as H x W x 3 uint8."""
    from crl.data.images import read_rgb, rgb_to_tensor

    left, right = read_rgb(left_path), read_rgb(right_path)
    if left.shape != right.shape:
        raise ValueError(f"stereo pair sizes differ: {left_path} is {left.shape[1]} x {left.shape[0]}, "
                         f"{right_path} is {right.shape[1]} x {right.shape[0]} (width x height)")
    return rgb_to_tensor(left), rgb_to_tensor(right), left


def run(args):
    from pathlib import Path

    import torch
    from tqdm import tqdm

    from crl.inference import load_predictor
    from crl.inference.writers import parse_formats, write_disparity
    from crl.models import default_model_path

    formats = parse_formats(args.format)
    pairs = find_pairs(args.left, args.right)
    calib = read_calibration(args)
    checkpoint = args.checkpoint or default_model_path()
    predictor = load_predictor(checkpoint, device=args.device, fit_mode="pad" if args.pad else "resize",
                               autocast_dtype=torch.bfloat16 if args.bf16 else None)
    output = Path(args.output)
    progress = tqdm(pairs, unit="pair", disable=args.no_progress or len(pairs) == 1)
    for left_path, right_path in progress:
        left, right, left_rgb = read_pair(left_path, right_path)
        disparity = predictor(left, right)
        written = write_disparity(output / left_path.stem, disparity, formats, left_rgb, calib)
        progress.write(f"{left_path} -> " + ", ".join(str(p) for p in written))
    return 0
