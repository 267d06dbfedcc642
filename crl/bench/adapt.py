"""The cost of test-time adaptation, `crl bench adapt` (its --help says what it measures): one
adaptation step against one forward pass of the same net at the same size, timed in the same
run on the bundled Motorcycle pair (741 x 500, 0.39 megapixels at the net's input)."""

import statistics
import time

import torch

from crl.bench.common import median_ms
from crl.bench.machine import describe_cpu


def run(args) -> int:
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.inference.adapt import AdaptOptions, adapt_pair
    from crl.inference.fit import fit_pair
    from crl.models import default_model_path

    if args.steps < 1 or args.repeats < 1:
        raise ValueError(f"--steps and --repeats: expected >= 1, found {args.steps} and {args.repeats}")
    if args.threads:
        torch.set_num_threads(args.threads)
    checkpoint = args.checkpoint or default_model_path()
    predictor = load_predictor(checkpoint, autocast_dtype=torch.bfloat16 if args.bf16 else None)
    sample = load_motorcycle()
    left, right, _ = fit_pair(sample["left"], sample["right"])
    left, right = (view.contiguous(memory_format=torch.channels_last) for view in (left, right))
    print(f"CPU: {describe_cpu()}")
    print(f"model {checkpoint}, net input {left.shape[-1]} x {left.shape[-2]}, "
          f"{'bfloat16' if args.bf16 else 'float32'}")

    def forward():
        with torch.no_grad():
            predictor._run(left, right)

    forward_ms = median_ms(forward, warmup=1, repeats=args.repeats)
    for weights in args.weights:
        options = AdaptOptions(steps=args.steps + 1, weights=weights, guard=False)
        began = time.perf_counter()
        result = adapt_pair(predictor.network, left, right, options,
                            autocast_dtype=predictor.autocast_dtype)
        total = time.perf_counter() - began
        step_ms = 1e3 * statistics.median(result.step_seconds[1:])  # the first step warms up
        print(f"weights={weights:<7} one step {step_ms:8.1f} ms = {step_ms / forward_ms:4.2f} x one "
              f"forward pass ({forward_ms:.1f} ms); {options.steps} steps with the start's and "
              f"the end's passes {total:.1f} s")
    return 0
