"""Run the model on a real stereo pair with ground truth and compare it with SGBM.

The pair is Middlebury 2014 Motorcycle at quarter scale (741 x 500), which scikit-image
bundles, so the demo needs no download. It prints EPE, 3PE and D1 for CRL's stage 1
(pr_s1), the full cascade (pr_s2) and OpenCV's StereoSGBM over every pixel with ground
truth, and writes panel.png (every map at a glance, with colour keys) beside the single
colourised disparity and error maps.
"""

from crl.cli.model_argument import add_checkpoint_argument
from crl.util.text_table import format_table

HELP = "run the model on the bundled Middlebury Motorcycle pair, beside SGBM"
EPILOG = """examples:
  crl demo
  crl demo --adapt
  crl demo --checkpoint runs/crl/3_0F/model_final.pt --output demo_maps
"""

ADAPTED = "adapted"
NAMES = {"pr_s1": "CRL stage 1 (pr_s1)", "pr_s2": "CRL cascade (pr_s2)",
         ADAPTED: "CRL cascade, --adapt", "sgbm": "SGBM (OpenCV)"}
COLUMNS = (("epe", "EPE", "{:.3f}"), ("bad3", "3PE", "{:.2f}%"), ("d1", "D1-all", "{:.2f}%"))
WIDTHS = (26, 9, 9, 9, 9)  # method, the COLUMNS, time


def add_arguments(parser):
    add_checkpoint_argument(parser)
    parser.add_argument("--output", default="crl_demo", help="where the maps go (default: crl_demo)")
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    parser.add_argument("--adapt", nargs="?", type=int, const=-1, metavar="N",
                        help="also the cascade adapted on the pair, N steps (default: crl "
                             "infer's)")


def score(disparity, ground_truth):
    from crl.metrics import MetricAccumulator

    accumulator = MetricAccumulator(thresholds=(3.0,))
    accumulator.update(disparity, ground_truth)
    return accumulator.summary()["all"]


def format_rows(rows):
    """rows: [(method, figures, seconds)] -> the table as text."""
    header = ["method", *(title for _, title, _ in COLUMNS), "time"]
    cells = [[method, *(fmt.format(figures[key]) for key, _, fmt in COLUMNS), f"{seconds:.2f}s"]
             for method, figures, seconds in rows]
    return format_table(header, cells, WIDTHS, rule=True)


def timed(function, *args):
    import time

    start = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - start


def write_maps(output, left, ground_truth, maps, figures, trust=None):
    """The single maps and panel.png: left view, ground truth and (given) the confidence map,
    then a row of disparities and a row of error maps (one column per method), disparities
    on one shared scale."""
    import numpy as np

    from crl.data.images import tensor_to_rgb, write_rgb
    from crl.metrics.panel import compose_panel
    from crl.metrics.visualize import colourise_disparity, colourise_error

    top = float(ground_truth[ground_truth.isfinite()].max())
    left_rgb, truth_rgb = tensor_to_rgb(left), colourise_disparity(ground_truth, top)
    write_rgb(output / "left.png", left_rgb)
    write_rgb(output / "ground_truth.png", truth_rgb)
    disparities, errors = [], []
    for blob, disparity in maps.items():
        disparity_rgb = colourise_disparity(disparity, top)
        error_rgb = colourise_error(disparity, ground_truth)
        write_rgb(output / f"{blob}_disparity.png", disparity_rgb)
        write_rgb(output / f"{blob}_error.png", error_rgb)
        disparities.append((NAMES.get(blob, blob), disparity_rgb))
        errors.append((f"error: EPE {figures[blob]['epe']:.2f} px, 3PE {figures[blob]['bad3']:.1f}%",
                       error_rgb))
    height, width = left_rgb.shape[:2]
    scale = min(1.0, 400 / width)
    first = [("left view", left_rgb), ("ground truth", truth_rgb)]
    if trust is not None:
        grey = (trust.reshape(trust.shape[-2:]).clamp(0, 1) * 255).round().byte().numpy()
        trust_rgb = np.repeat(grey[..., None], 3, axis=2)
        write_rgb(output / "confidence.png", trust_rgb)
        first.append(("cascade confidence (white: trusted)", trust_rgb))
    rows = [first, disparities, errors]
    panel = compose_panel(rows, round(width * scale), round(height * scale), top)
    write_rgb(output / "panel.png", panel)
    return output / "panel.png"


def run(args):
    from crl.baselines import SGBM
    from crl.cli.outputs import prepare_output_folder
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.inference.adapt import AdaptOptions
    from crl.ops.device import resolve_device
    from crl.models import resolve_model

    if args.adapt is not None and args.adapt != -1 and args.adapt < 1:
        raise ValueError(f"--adapt: expected a number of steps >= 1, found {args.adapt}")
    device = resolve_device(args.device, "--device")
    output = prepare_output_folder(args.output)
    checkpoint = resolve_model(args.checkpoint)
    sample = load_motorcycle()
    left, right, ground_truth = sample["left"], sample["right"], sample["disparity"]
    predictor = load_predictor(checkpoint, device=device)
    predictor.predict(left, right)  # warm-up, so the timing below is the steady state
    prediction, model_seconds = timed(predictor.predict, left, right)
    sgbm, sgbm_seconds = timed(SGBM(), left, right)

    maps, seconds = dict(prediction.stages), {}
    trust = predictor.predict(left, right, both_views=True).confidence
    if args.adapt is not None:
        options = AdaptOptions() if args.adapt == -1 else AdaptOptions(steps=args.adapt)
        adapted, seconds[ADAPTED] = timed(predictor.predict, left, right, options)
        maps[ADAPTED] = adapted.disparity
    maps["sgbm"] = sgbm
    seconds["sgbm"] = sgbm_seconds
    figures = {blob: score(disparity, ground_truth) for blob, disparity in maps.items()}
    rows = [(NAMES.get(blob, blob), figures[blob], seconds.get(blob, model_seconds))
            for blob in maps]
    print(f"Middlebury 2014 Motorcycle, quarter scale ({left.shape[2]} x {left.shape[1]}), "
          f"all pixels with ground truth; model {checkpoint}")
    print(format_rows(rows))
    print("(CRL times are one forward pass of the whole cascade"
          + (", and for --adapt the adaptation with its SGBM proxy and final pass)"
             if args.adapt is not None else ")"))
    panel = write_maps(output, left, ground_truth, maps, figures, trust)
    print(f"maps written to {output}/, all of them in {panel}")
    return 0
