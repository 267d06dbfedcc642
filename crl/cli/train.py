"""Train one schedule segment (e.g. `1F`); tools/train.sh runs one per segment of a schedule.

A segment is ND: N = 1 stage 1 alone, 2 stage 2 with stage 1 frozen, 0 the whole cascade;
D = F FlyingThings3D, K KITTI 2015, M Middlebury 2005/2006, S synthetic (on the fly). The
solver prototxt holds the rates and lengths; --weights only initialises, --resume continues a
run exactly. Ctrl-C or SIGTERM writes a checkpoint and stops with exit status 130, naming the
command that resumes it. Several processes (DDP; gloo on CPU, NCCL on GPU, rank 0 writes the
logs and checkpoints): the same flags under torchrun (examples). docs/training.md has the rest.
"""
# Building the parser does not load torch: the types below import what they need when they
# parse, and the flags' defaults that live in crl.train are spelled out (tests check they agree).

import argparse
import os
import signal
import sys

from crl.cli.precision import add_bf16_argument
from crl.cli.subcommands import CommandError, CommandStopped

HELP = "train one schedule segment (tools/train.sh runs a whole schedule)"
EPILOG = """examples:
  crl train --segment 1S --net1 prototxt/narrow/dispfulnet_w8.prototxt --solver prototxt/solver_synthetic.prototxt --crop 64x128 --iters 5 --out runs/smoke
  crl train --segment 1F --net1 prototxt/dispfulnet.prototxt --solver prototxt/solver_dispnet.prototxt --data-root /data/FlyingThings3D --out runs/1F
  crl train --segment 1F --net1 prototxt/dispfulnet.prototxt --solver prototxt/solver_dispnet.prototxt --data-root /data/FlyingThings3D --resume runs/1F
  crl train --segment 2K --net1 prototxt/dispfulnet.prototxt --net2 prototxt/dispresnet.prototxt --solver prototxt/solver_kitti.prototxt --data-root /data/kitti2015 --weights runs/1F/model_final.pt --out runs/2K
  torchrun --standalone --nproc_per_node 4 -m crl.cli train --segment 1F ...
"""
# SegmentOptions.augment_noise and .augment_zoom (crl.train.segment), for the help text.
AUGMENT_NOISE = 0.04
AUGMENT_ZOOM = (0.82, 1.8)


def crop_size(text):
    """argparse type: `HxW`, both multiples of the net's 64."""
    from crl.util.input_fit import NET_MULTIPLE
    from crl.util.size_text import size_type

    return size_type(NET_MULTIPLE, example="320x768")(text)


crop_size.__name__ = "size"  # how argparse names the type in its own messages


def non_negative(what):
    """argparse type: a number >= 0, refused in words that say `what` it is."""
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not value >= 0:
            raise argparse.ArgumentTypeError(f"expected {what} >= 0, got {text}")
        return value
    return parse


def parse_probability(text):
    try:
        probability = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability, got {text!r}") from None
    if not 0 <= probability <= 1:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text}")
    return probability


def parse_share(text):
    share = parse_probability(text)
    if not 0 < share < 1:
        raise argparse.ArgumentTypeError(f"expected a share strictly between 0 and 1, got {text}")
    return share


def parse_mix(text):
    if not text:  # argparse passes the default through the type too
        return text
    from crl.train.segment import parse_dataset_root

    try:
        parse_dataset_root(text, flag="--mix")
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix(f"--mix {text!r}: ")) from None
    return text


def parse_key_values(items):
    """['length=8', 'height=128'] -> {'length': 8, 'height': 128} (crl.util.key_values)."""
    from crl.util.key_values import parse_key_values as parse

    try:
        return parse(items)
    except ValueError as error:
        raise CommandError(str(error)) from None


def add_arguments(p):
    p.add_argument("--segment", required=True, help="one schedule segment ND, e.g. 1F, 2K, 0S")
    p.add_argument("--schedule", default="", help="the whole schedule this segment belongs to (recorded)")
    p.add_argument("--net1", required=True, help="stage-1 prototxt (DispNetC / DispFulNet)")
    p.add_argument("--net2", default="", help="stage-2 prototxt (DispResNet / DispNetS), for 2 and 0")
    p.add_argument("--solver", required=True, help="solver prototxt")
    p.add_argument("--out", default="", help="output folder (checkpoints, logs)")
    p.add_argument("--data-root", default="", help="dataset folder (not needed for synthetic)")
    p.add_argument("--data-option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra make_dataset option, repeatable (e.g. length=64 for synthetic)")
    p.add_argument("--mix", type=parse_mix, default="", metavar="L=DIR",
                   help="mix samples of another dataset into the training batches: a schedule "
                        "letter (or dataset name) and its folder, e.g. F=runs/synthetic")
    p.add_argument("--mix-share", type=parse_share, default=0.5, metavar="P",
                   help="with --mix: the share of training samples drawn from it (default 0.5)")
    p.add_argument("--iters", type=int, default=0, help="override the solver's max_iter")
    p.add_argument("--batch", type=int, default=0, help="batch per process (default 4, cascade 2)")
    p.add_argument("--crop", type=crop_size, default=(320, 768), help="training crop HxW")
    p.add_argument("--augment", choices=("crop", "dispnet"), default="dispnet",
                   help="dispnet (default): DispNet's spatial + chromatic augmentation; crop: random "
                        "crop only")
    p.add_argument("--augment-ramp", type=int, default=0, metavar="N",
                   help="DispNet augmentation grows from none to full strength over N iterations")
    (zoom_low, zoom_high) = AUGMENT_ZOOM
    p.add_argument("--augment-noise", type=float, default=AUGMENT_NOISE, metavar="SIGMA",
                   help="DispNet augmentation: each view's Gaussian noise has a sigma drawn from "
                        f"[0, SIGMA] (default {AUGMENT_NOISE:g}, of the [0, 1] range)")
    p.add_argument("--augment-zoom", type=float, nargs=2, default=AUGMENT_ZOOM, metavar=("LOW", "HIGH"),
                   help=f"DispNet augmentation: the zoom's range, log-uniform (default {zoom_low:g} {zoom_high:g})")
    p.add_argument("--augment-vflip", type=parse_probability, default=0.0, metavar="P",
                   help="turn a share P of the samples upside down, both views and the truth "
                        "(default 0; a rectified pair stays rectified; docs/training.md)")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--weights", action="append", default=[], metavar="FILE",
                       help="initialise from this checkpoint's weights only, 'default' the "
                            "shipped model's (repeatable: each stage from the first file that "
                            "holds it)")
    start.add_argument("--resume", default="", help="continue the run in this folder exactly")
    p.add_argument("--seed", type=int, default=1, help="used when the solver's random_seed is -1")
    p.add_argument("--workers", type=int, default=0, help="data loader worker processes")
    p.add_argument("--prefetch", type=int, default=2,
                   help="with --workers 0: batches made ahead in a thread (0: between steps)")
    p.add_argument("--val-every", type=int, default=0, help="validate every N iterations (0: at end)")
    p.add_argument("--val-samples", type=int, default=0, help="cap on validation samples (0: all)")
    p.add_argument("--val-split", default="", help="held-out split (default per dataset)")
    p.add_argument("--val-real", action="append", default=[], metavar="DATASET[=DIR]",
                   help="also validate on this dataset whenever validating (repeatable; e.g. "
                        "motorcycle, the real pair scikit-image bundles, or "
                        "middlebury0506=DIR, its validation families)")
    p.add_argument("--no-validation", action="store_true")
    p.add_argument("--no-tensorboard", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--image-every", type=int, default=0, help="TensorBoard images every N its")
    p.add_argument("--snapshot", type=int, default=-1, help="override the solver's snapshot")
    p.add_argument("--snapshot-minutes", type=non_negative("minutes"), default=30.0, metavar="M",
                   help="also write a checkpoint whenever M minutes have passed since the last one "
                        "(default 30; 0: the solver's snapshots only), so that a kill -9 loses at "
                        "most M minutes")
    p.add_argument("--keep-checkpoints", type=int, default=3, metavar="K",
                   help="keep the K newest checkpoint_iter_*.pt besides model_final.pt (0: all)")
    p.add_argument("--display", type=int, default=-1, help="override the solver's display")
    p.add_argument("--device", default="", help="cpu or cuda (default: cuda when available)")
    p.add_argument("--no-channels-last", action="store_true",
                   help="keep weights and batches NCHW (default: channels_last, faster here)")
    precision = p.add_mutually_exclusive_group()
    add_bf16_argument(precision, "The default where the CPU has bfloat16 instructions; the "
                                 "optimizer stays float32")
    precision.add_argument("--fp32", action="store_true",
                           help="float32 throughout, also where --bf16 is the default")
    p.add_argument("--winograd", action="store_true",
                   help="the forward's wide 3 x 3 convolutions by Winograd F(4x4, 3x3) on the CPU "
                        "(float32; the backward stays direct; docs/inference.md)")
    p.add_argument("--edge-weight", type=non_negative("a weight"), default=0.0, metavar="W",
                   help="weigh the loss's errors within 2 px of a depth edge of the ground truth "
                        "by 1 + W (default 0: the paper's plain L1; docs/training.md)")
    p.add_argument("--stage2-truth-mix", type=parse_probability, default=0.0, metavar="P",
                   help="cascade segments: with probability P a sample's stage-1 map is moved a "
                        "uniform share of the way to the truth before stage 2 sees it (default 0: "
                        "stage 1's own, the paper's way; docs/training.md)")


def use_bf16(args) -> bool:
    """--bf16, --fp32, or by the CPU: bfloat16 where the training device is a CPU with
    native bfloat16 (where CUDA trains, float32 unless --bf16)."""
    if args.bf16 or args.fp32:
        return args.bf16
    import torch

    from crl.ops import device as devices

    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    return device.startswith("cpu") and devices.cpu_has_native_bf16()


def describe_precision(args, bf16: bool) -> str:
    chosen = "bfloat16 autocast" if bf16 else "float32"
    if args.bf16 or args.fp32:
        return f"precision: {chosen} (--{'bf16' if args.bf16 else 'fp32'})"
    why = "this CPU has native bfloat16" if bf16 else "no native bfloat16 here"
    return f"precision: {chosen} (the default: {why}; --bf16 / --fp32 choose)"


def options_from_args(args):
    """The parsed flags -> crl.train.segment.SegmentOptions."""
    from crl.models import resolve_model
    from crl.train.segment import SegmentOptions

    if not args.out and not args.resume:
        raise CommandError("give --out DIR (or --resume DIR)")
    return SegmentOptions(
        segment=args.segment, schedule=args.schedule, net1=args.net1, net2=args.net2,
        solver=args.solver, out=args.out or args.resume, data_root=args.data_root,
        dataset_options=parse_key_values(args.data_option), mix=args.mix, mix_share=args.mix_share,
        iters=args.iters, batch=args.batch,
        crop=args.crop, augment=args.augment, augment_ramp=args.augment_ramp,
        augment_noise=args.augment_noise, augment_zoom=tuple(args.augment_zoom),
        augment_vflip=args.augment_vflip,
        weights=tuple(str(resolve_model(path, "--weights")) for path in args.weights),
        resume=args.resume, seed=args.seed,
        workers=args.workers, prefetch=args.prefetch, val_every=args.val_every, val_samples=args.val_samples,
        val_split=args.val_split, val_real=tuple(args.val_real), no_validation=args.no_validation,
        tensorboard=not args.no_tensorboard, progress=not args.no_progress,
        image_every=args.image_every, snapshot=args.snapshot,
        keep_checkpoints=args.keep_checkpoints, snapshot_minutes=args.snapshot_minutes,
        display=args.display,
        device=args.device, channels_last=not args.no_channels_last, bf16=use_bf16(args),
        winograd=args.winograd, edge_weight=args.edge_weight,
        stage2_truth_mix=args.stage2_truth_mix)


def stop_like_ctrl_c(signum, frame):
    """SIGTERM (kill, a parent that died) ends the run as Ctrl-C does."""
    raise KeyboardInterrupt


def die_with_parent():
    """Under tools/train.sh (CRL_DIE_WITH_PARENT=1): get SIGTERM when the script dies, even
    by kill -9, instead of training on as an orphan (Linux prctl PR_SET_PDEATHSIG)."""
    if os.environ.get("CRL_DIE_WITH_PARENT") != "1" or not sys.platform.startswith("linux"):
        return
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() == 1:  # the parent died before the call
        raise CommandError("the launching script is gone; not starting")


def run(args):
    from crl.train.run_lock import RunLockedError
    from crl.train.segment import train_segment
    from crl.train.trainer import NonFiniteLossError, TrainingInterrupted

    options = options_from_args(args)
    print(describe_precision(args, options.bf16), flush=True)
    handlers = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGTERM, stop_like_ctrl_c)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even when started with it ignored
    try:
        die_with_parent()
        final = train_segment(options)
    except (NonFiniteLossError, RunLockedError) as error:
        raise CommandError(str(error)) from None
    except TrainingInterrupted as error:
        raise CommandStopped(str(error)) from None
    finally:  # a caller in the same process (tests, crl.cli.main) gets its handlers back
        signal.signal(signal.SIGTERM, handlers[0])
        signal.signal(signal.SIGINT, handlers[1])
    if final is not None:
        print(f"segment {options.segment}: final weights {final}")
    return 0
