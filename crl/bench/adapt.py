"""The cost of test-time adaptation, `crl bench adapt` (its --help says what it measures): one
adaptation step against one forward pass of the same net at the same size, timed in the same
run on the bundled Motorcycle pair (741 x 500, 0.39 megapixels at the net's input)."""

import statistics
import time

import torch

from crl.bench.common import seconds_of
from crl.bench.machine import describe_cpu


def run(args) -> int:
    from crl.data.motorcycle import load_motorcycle
    from crl.inference import load_predictor
    from crl.inference.adapt import AdaptOptions, adapt_pair
    from crl.util.input_fit import fit_pair
    from crl.models import resolve_model

    if args.steps < 1:
        raise ValueError(f"--steps: expected >= 1, found {args.steps}")
    if args.threads:
        torch.set_num_threads(args.threads)
    checkpoint = resolve_model(args.checkpoint)
    predictor = load_predictor(checkpoint, autocast_dtype=torch.bfloat16 if args.bf16 else None)
    sample = load_motorcycle()
    left, right, _ = fit_pair(sample["left"], sample["right"])
    left, right = (view.contiguous(memory_format=torch.channels_last) for view in (left, right))
    print(f"CPU: {describe_cpu()}")
    print(f"model {checkpoint}, net input {left.shape[-1]} x {left.shape[-2]}, "
          f"{'bfloat16' if args.bf16 else 'float32'}")

    def forward():
        with torch.no_grad():
            predictor.stage_maps(left, right)

    forward()  # warm-up
    for weights in args.weights:
        options = AdaptOptions(steps=args.steps + 1, weights=weights, guard=False)
        # Forward passes just before and just after the steps: the machine's speed drifts by
        # tens of percent within a minute here, and passes between the steps would slow the
        # steps themselves (each evicts the adapted copy's weights and activations).
        before = [seconds_of(forward) for _ in range(3)]
        began = time.perf_counter()
        result = adapt_pair(predictor.network, left, right, options,
                            autocast_dtype=predictor.autocast_dtype)
        total = time.perf_counter() - began
        after = [seconds_of(forward) for _ in range(3)]
        step = statistics.median(result.step_seconds[1:])  # the first step warms up
        forward_pass = statistics.median(before + after)
        print(f"weights={weights:<8} one step {1e3 * step:8.1f} ms = {step / forward_pass:4.2f} x one "
              f"forward pass ({1e3 * forward_pass:.1f} ms; {1e3 * statistics.median(before):.1f} "
              f"before the steps, {1e3 * statistics.median(after):.1f} after); {options.steps} "
              f"steps with the start's and the end's passes {total:.1f} s")
    return 0
