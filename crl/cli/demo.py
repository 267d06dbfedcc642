"""Run the model on a real stereo pair with ground truth and compare it with SGBM.

The pair is Middlebury 2014 Motorcycle at quarter scale (741 x 500), which scikit-image
bundles, so the demo needs no download. It prints EPE, 3PE and D1 for CRL's stage 1
(pr_s1), the full cascade (pr_s2) and OpenCV's StereoSGBM over every pixel with ground
truth, and writes colourised disparity and error maps.
"""

HELP = "run the model on the bundled Middlebury Motorcycle pair, beside SGBM"

COLUMNS = (("epe", "EPE", "{:>8.3f}"), ("bad3", "3PE", "{:>8.2f}%"), ("d1", "D1-all", "{:>8.2f}%"))


def add_arguments(parser):
    parser.add_argument("--checkpoint", help="model file (default: the shipped model)")
    parser.add_argument("--output", default="crl_demo", help="where the maps go (default: crl_demo)")
    parser.add_argument("--device", default="cpu", help="torch device (default: cpu)")


def score(disparity, ground_truth):
    from crl.metrics import MetricAccumulator

    accumulator = MetricAccumulator(thresholds=(3.0,))
    accumulator.update(disparity, ground_truth)
    return accumulator.summary()["all"]


def format_rows(rows):
    """rows: [(method, figures, seconds)] -> the table as text."""
    header = f"{'method':<26}" + "".join(f"{title:>9}" for _, title, _ in COLUMNS) + f"{'time':>9}"
    lines = [header, "-" * len(header)]
    for method, figures, seconds in rows:
        cells = "".join(fmt.format(figures[key]) for key, _, fmt in COLUMNS)
        lines.append(f"{method:<26}{cells}{seconds:>8.2f}s")
    return "\n".join(lines)


def timed(function, *args):
    import time

    start = time.perf_counter()
    result = function(*args)
    return result, time.perf_counter() - start


def run(args):
    from pathlib import Path

    from crl.baselines import SGBM
    from crl.data.images import tensor_to_rgb, write_rgb
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.metrics.visualize import colourise_disparity, colourise_error
    from crl.models import default_model_path

    checkpoint = args.checkpoint or default_model_path()
    sample = load_motorcycle()
    left, right, ground_truth = sample["left"], sample["right"], sample["disparity"]
    predictor = load_predictor(checkpoint, device=args.device)
    predictor.predict(left, right)  # warm-up, so the timing below is the steady state
    prediction, model_seconds = timed(predictor.predict, left, right)
    sgbm, sgbm_seconds = timed(SGBM(), left, right)

    maps = {"sgbm": sgbm, **prediction.stages}
    names = {"pr_s1": "CRL stage 1 (pr_s1)", "pr_s2": "CRL cascade (pr_s2)", "sgbm": "SGBM (OpenCV)"}
    rows = [(names.get(blob, blob), score(disparity, ground_truth),
             sgbm_seconds if blob == "sgbm" else model_seconds)
            for blob, disparity in [*prediction.stages.items(), ("sgbm", sgbm)]]
    print(f"Middlebury 2014 Motorcycle, quarter scale ({left.shape[2]} x {left.shape[1]}), "
          f"all pixels with ground truth; model {checkpoint}")
    print(format_rows(rows))
    print("(CRL times are one forward pass of the whole cascade)")

    output = Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    finite = ground_truth[ground_truth.isfinite()]
    top = float(finite.max())
    write_rgb(output / "left.png", tensor_to_rgb(left))
    write_rgb(output / "ground_truth.png", colourise_disparity(ground_truth, top))
    for blob, disparity in maps.items():
        write_rgb(output / f"{blob}_disparity.png", colourise_disparity(disparity, top))
        write_rgb(output / f"{blob}_error.png", colourise_error(disparity, ground_truth))
    print(f"maps written to {output}/")
    return 0
