"""The whole-net benchmark, `crl bench net` (its --help says what it measures): the
prototxt graph (crl.net) and the hand-coded CRL (handcoded_crl) on one set of weights, timed
alternately, compared, profiled by kind of op (breakdown), and a probe of the graph walk's
own cost.
"""

import json
import statistics
from pathlib import Path

import torch

from crl.bench.common import measure_roofline, time_alternating
from crl.bench.machine import describe_cpu, measure_peaks
from crl.bench.network.breakdown import (format_shares, macs_by_category, profile_pass,
                                         shares_to_json)
from crl.bench.network.handcoded_crl import HandCRL, load_caffenet_weights
from crl.inference import compiled
from crl.util.input_fit import InputFit
from crl.net import build_cascade, build_net
from crl.proto.narrow import narrow

ROOT = Path(__file__).resolve().parents[3]  # the repository, which holds prototxt/

SPECS = (ROOT / "prototxt" / "dispfulnet.prototxt", ROOT / "prototxt" / "dispresnet.prototxt")


def build_graph(stage1: bool, divide: int, shape: tuple):
    """The TEST-phase CaffeNet (stage 1) or Cascade from the shipped specs, at `shape`."""
    paths = SPECS[:1] if stage1 else SPECS
    texts = [path.read_text() if divide == 1 else narrow(path.read_text(), divide, path.name)
             for path in paths]
    shapes = {"left": shape, "right": shape}
    if stage1:
        return build_net(texts[0], phase="TEST", input_shapes=shapes)
    return build_cascade(texts, phase="TEST", input_shapes=shapes)


def input_pair(image_size: tuple, seed: int = 0) -> tuple:
    """A random image pair of `image_size`, fitted to the net by the DispNet protocol."""
    generator = torch.Generator().manual_seed(seed)
    left, right = (torch.rand(1, 3, *image_size, generator=generator) for _ in range(2))
    fit = InputFit.for_size(*image_size, mode="resize")
    return fit.to_net(left), fit.to_net(right), fit


def graph_runner(graph, left, right, blobs):
    def run():
        outputs = graph(left=left, right=right)
        return tuple(outputs[name] for name in blobs)
    return run


def compiled_runners(graph, hand, left, right, blobs) -> dict:
    """Both implementations through compiled.compile_forward, as `crl infer --compile` runs."""
    def graph_forward(l, r):
        outputs = graph(left=l, right=r)
        return tuple(outputs[name] for name in blobs)

    forwards = {"graph": compiled.compile_forward(graph_forward),
                "hand": compiled.compile_forward(lambda l, r: hand(l, r))}
    return {impl: (lambda forward=forward: forward(left, right)) for impl, forward in forwards.items()}


def overhead_probe(stage1: bool, repeats: int) -> dict:
    """The graph walk's own cost: both implementations at 1/16 width on a 64 x 128 pair,
    where the arithmetic is small and what differs between them is Python. Returns
    {"graph": ms, "hand": ms} medians of `repeats` alternating passes."""
    left, right, _ = input_pair((64, 128), seed=1)
    graph = build_graph(stage1, 16, tuple(left.shape)).eval()
    hand = load_caffenet_weights(HandCRL(stage1, 16), graph).eval()
    blobs = ["pr_s1"] if stage1 else ["pr_s1", graph.disparity_blob]
    runners = {"graph": graph_runner(graph, left, right, blobs), "hand": lambda: hand(left, right)}
    time_alternating(runners, 3)
    samples = time_alternating(runners, repeats)
    return {impl: statistics.median(times) * 1e3 for impl, times in samples.items()}


def max_abs_diff(first, second) -> float:
    return max((a.double() - b.double()).abs().max().item() for a, b in zip(first, second))


def run(args) -> int:
    """`crl bench net`: the flags of crl.cli.bench.add_net_arguments."""
    if args.repeats < 1:
        raise ValueError(f"--repeats: expected at least 1, found {args.repeats}")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    left, right, fit = input_pair(args.size)
    shape = tuple(left.shape)
    graph = build_graph(args.stage1, args.divide, shape).eval()
    hand = load_caffenet_weights(HandCRL(args.stage1, args.divide), graph).eval()
    if args.channels_last:
        graph, hand = (net.to(memory_format=torch.channels_last) for net in (graph, hand))
        left, right = (t.contiguous(memory_format=torch.channels_last) for t in (left, right))
    blobs = ["pr_s1"] if args.stage1 else ["pr_s1", graph.disparity_blob]
    runners = {"graph": graph_runner(graph, left, right, blobs), "hand": lambda: hand(left, right)}
    if args.compile:
        runners = compiled_runners(graph, hand, left, right, blobs)
    macs = macs_by_category(graph.setup_log)
    total_gmacs = sum(macs.values()) / 1e9
    name = "DispFulNet" if args.stage1 else "CRL (DispFulNet -> DispResNet)"
    width = "" if args.divide == 1 else f", 1/{args.divide} width"
    print(f"{name}{width}, TEST phase, input {' x '.join(map(str, shape))} (image "
          f"{fit.height} x {fit.width} resized by the DispNet protocol)")
    layout = "channels_last" if args.channels_last else "NCHW"
    print(f"torch {torch.__version__}, {describe_cpu()}, {layout}"
          f"{', bfloat16 autocast' if args.bf16 else ''}{', compiled' if args.compile else ''}")
    roofline = measure_roofline()
    peaks = measure_peaks(fp32_gmacs=roofline.gflops / 2)
    print(f"machine: {peaks.describe()}, copy {roofline.gbps:.1f} GB/s")
    print(f"MACs per pass: {total_gmacs:.2f} G (" + ", ".join(
        f"{category} {value / 1e9:.2f} G" for category, value in macs.items()) + ")")

    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16):
        reference, candidate = runners["graph"](), runners["hand"]()
        diff = max_abs_diff(reference, candidate)
        print(f"max |graph - hand| over {', '.join(blobs)}: {diff:.3g}")
        time_alternating(runners, max(args.warmup - 1, 0))
        samples = time_alternating(runners, args.repeats)
        # A compiled pass runs as one call of the compiled graph, which the profiler cannot
        # split by kind of op.
        profiles = {} if args.compile else {
            impl: profile_pass(runner, macs) for impl, runner in runners.items()}
        probe = overhead_probe(args.stage1, args.probe_repeats) if args.probe_repeats else None

    medians = {impl: statistics.median(times) * 1e3 for impl, times in samples.items()}
    print(f"\nforward pass, median of {args.repeats} (alternating):")
    for impl, label in (("graph", "prototxt graph (CaffeNet)"), ("hand", "hand-coded nn.Module")):
        rate = total_gmacs / (medians[impl] * 1e-3)
        print(f"  {label:<28}{medians[impl]:>10.1f} ms{rate:>9.1f} GMAC/s "
              f"({peaks.share(rate, args.bf16)})   samples "
              + " ".join(f"{t * 1e3:.0f}" for t in samples[impl]))
    ratio = medians["graph"] / medians["hand"]
    # Each round's two passes ran next to each other, so their ratio sees the same machine
    # state; the median of those ratios resists a busy neighbour better than the ratio of
    # medians.
    paired = statistics.median(g / h for g, h in zip(samples["graph"], samples["hand"]))
    print(f"  graph / hand: {ratio:.3f} (ratio of medians), {paired:.3f} (median of the "
          f"rounds' ratios)")
    if args.compile:
        print("\n(compiled: no split by kind of op; the profiler sees one call of the compiled graph)")
    for impl in profiles:
        print(f"\nwhere the time goes ({impl}, one profiled pass):")
        print(format_shares(*profiles[impl]))
    if probe:
        extra = probe["graph"] - probe["hand"]
        print(f"\ngraph walk overhead probe (1/16 width, 1 x 3 x 64 x 128, median of "
              f"{args.probe_repeats}): graph {probe['graph']:.2f} ms, hand {probe['hand']:.2f} ms, "
              f"difference {extra:+.2f} ms per pass = {100 * extra / medians['hand']:+.3f}% of "
              f"the timed pass above")

    if args.json:
        result = {"net": name, "divide": args.divide, "compiled": args.compile, "input_shape": shape,
                  "image_size": [fit.height, fit.width], "torch": torch.__version__,
                  "threads": torch.get_num_threads(), "roofline": vars(roofline),
                  "peaks": vars(peaks),
                  "macs": macs, "total_gmacs": total_gmacs, "max_abs_diff": diff,
                  "samples_ms": {impl: [t * 1e3 for t in times] for impl, times in samples.items()},
                  "median_ms": medians, "graph_over_hand": ratio,
                  "graph_over_hand_paired": paired,
                  "profile": {impl: shares_to_json(*profiles[impl]) for impl in profiles},
                  "overhead_probe_ms": probe}
        Path(args.json).write_text(json.dumps(result, indent=1))
        print(f"\nwrote {args.json}")
    return 0
