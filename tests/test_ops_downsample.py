"""crl.ops.downsample: Caffe DispNet Downsample against the slow reference (every pyramid
level, odd and non-integer factors, NaNs), the degenerate sizes, gradcheck, opcheck, argument
errors, empty batches, reduced precision, determinism."""

import math

import pytest
import torch
import torch.nn.functional as F

from crl import ops
from crl.ops import reference

from isa_paths import ISA_PATHS, run_under_isa

TOLERANCE = {torch.float32: dict(rtol=1e-5, atol=1e-6), torch.float64: dict(rtol=1e-12, atol=1e-13)}


def with_nans(x, fraction, generator):
    x = x.clone()
    x[torch.rand(x.shape, generator=generator) < fraction] = math.nan
    return x


def assert_matches_reference(x, size, dtype):
    out = ops.downsample(x, size)
    expected = reference.downsample(x, size)
    assert out.shape == expected.shape
    torch.testing.assert_close(out, expected, equal_nan=True, **TOLERANCE[dtype])


def test_hand_computed_row():
    # 5 -> 3: centres 0, 2, 4, tent half-width 2. Ends: (1 * 1 + 0.5 * 2) / 1.5 and
    # (1 * 5 + 0.5 * 4) / 1.5; middle: (0.5 * 2 + 3 + 0.5 * 4) / 2.
    x = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0], dtype=torch.float64).view(1, 1, 1, 5)
    expected = torch.tensor([4 / 3, 3.0, 14 / 3], dtype=torch.float64)
    torch.testing.assert_close(ops.downsample(x, (1, 3)).flatten(), expected)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("level", [1, 2, 3, 4, 5, 6])
def test_every_pyramid_level_with_nans(level, dtype):
    """The nets' 2^s factors of a 384 x 768 input, with 30 % NaN (sparse ground truth)."""
    gen = torch.Generator().manual_seed(level)
    x = with_nans(torch.randn(1, 1, 384, 768, dtype=dtype, generator=gen), 0.3, gen)
    assert_matches_reference(x, (384 >> level, 768 >> level), dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("in_size, out_size", [
    ((97, 131), (48, 65)),    # odd sizes, about 1/2
    ((97, 131), (12, 16)),    # about 1/8
    ((50, 70), (17, 23)),     # non-integer factors
    ((31, 40), (7, 40)),      # one axis unchanged
    ((13, 11), (5, 11)),
    ((9, 12), (20, 31)),      # upsampling
    ((33, 45), (1, 9)),       # a single output row
    ((33, 45), (1, 1)),
    ((1, 7), (4, 3)),         # a single input row, broadcast
])
def test_sizes_match_reference(in_size, out_size, dtype):
    gen = torch.Generator().manual_seed(sum(in_size) + sum(out_size))
    x = torch.randn(2, 3, *in_size, dtype=dtype, generator=gen)
    assert_matches_reference(x, out_size, dtype)
    assert_matches_reference(with_nans(x, 0.4, gen), out_size, dtype)


def test_identity_at_equal_size():
    gen = torch.Generator().manual_seed(7)
    x = with_nans(torch.randn(2, 3, 17, 29, generator=gen), 0.3, gen)
    out = ops.downsample(x, (17, 29))
    assert torch.equal(out.isnan(), x.isnan())
    assert torch.equal(out[~x.isnan()], x[~x.isnan()])


def test_upsampling_is_bilinear_with_corners_aligned():
    gen = torch.Generator().manual_seed(8)
    x = torch.randn(2, 2, 6, 9, dtype=torch.float64, generator=gen)
    expected = F.interpolate(x, size=(16, 25), mode="bilinear", align_corners=True)
    torch.testing.assert_close(ops.downsample(x, (16, 25)), expected)


def test_values_are_not_rescaled():
    x = torch.full((1, 1, 384, 768), 42.0)
    for level in range(1, 7):
        out = ops.downsample(x, (384 >> level, 768 >> level))
        torch.testing.assert_close(out, torch.full_like(out, 42.0))


def test_nan_rule():
    # 5 -> 3, first output: taps 0 (weight 1), 1 (weight 0.5), 2 (weight 0).
    def first(values):
        x = torch.tensor(values, dtype=torch.float64).view(1, 1, 1, 5)
        return ops.downsample(x, (1, 3))[0, 0, 0, 0].item()

    nan = math.nan
    assert first([7.0, nan, 1.0, 1.0, 1.0]) == 7.0      # NaN weight 0.5 = half of 1: a tie, kept
    assert math.isnan(first([nan, 7.0, 1.0, 1.0, 1.0]))  # NaN weight 1 > half of 0.5
    assert first([7.0, 9.0, nan, 1.0, 1.0]) == pytest.approx((7 + 4.5) / 1.5)  # weight-0 NaN
    assert math.isnan(first([nan, nan, 1.0, 1.0, 1.0]))


def test_taps_of_zero_weight_are_not_read():
    # 5 -> 3: output 0 spans taps 0..2, and tap 2 has weight 0 (|2 - c| = s = 2), so an inf
    # there stays out of it (0 * inf would make it NaN); output 1 reads tap 2 with weight 1.
    x = torch.tensor([7.0, 9.0, math.inf, 1.0, 1.0], dtype=torch.float64).view(1, 1, 1, 5)
    out = ops.downsample(x, (1, 3)).flatten()
    assert out[0].item() == pytest.approx((7 + 0.5 * 9) / 1.5) and out[1].item() == math.inf
    # The transpose: input 2 is read by output 1 only, so an inf gradient at output 0 does
    # not reach it.
    grad = torch.tensor([math.inf, 1.0, 1.0], dtype=torch.float64).view(1, 1, 1, 3)
    grad_input = torch.ops.crl.downsample_backward(grad, x).flatten()
    assert grad_input[2].item() == pytest.approx(1 / 2)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_non_contiguous_input(dtype):
    gen = torch.Generator().manual_seed(9)
    x = with_nans(torch.randn(2, 40, 3, 30, dtype=dtype, generator=gen), 0.2, gen).transpose(1, 3)
    assert not x.is_contiguous()  # 2 x 30 x 3 x 40
    assert_matches_reference(x, (2, 13), dtype)
    grad = torch.randn(2, 30, 13, 2, dtype=dtype, generator=gen).transpose(2, 3)
    torch.testing.assert_close(torch.ops.crl.downsample_backward(grad, x),
                               torch.ops.crl.downsample_backward(grad.contiguous(), x.contiguous()))


def test_integer_centres_are_exact():
    # 767 -> 384: step 766 / 383 = 2 exactly, so output t is centred on input 2 t with weights
    # 1/2, 1, 1/2, and a ramp comes out as exactly 2 t inside (the ends are clipped windows);
    # 7 -> 1 centres one tent on input 3.
    ramp = torch.arange(767, dtype=torch.float64).view(1, 1, 1, 767)
    assert torch.equal(ops.downsample(ramp, (1, 384)).flatten()[1:-1],
                       2 * torch.arange(1, 383, dtype=torch.float64))
    assert ops.downsample(ramp[..., :7], (1, 1)).item() == 3.0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("in_size, out_size", [
    ((384, 768), (96, 192)), ((97, 131), (12, 16)), ((50, 70), (17, 23)), ((9, 12), (20, 31)),
    ((33, 45), (1, 1)), ((384, 384), (6, 192)), ((1, 33), (4, 1)),
])
def test_backward_matches_reference_with_nans(in_size, out_size, dtype):
    gen = torch.Generator().manual_seed(11)
    x = with_nans(torch.randn(1, 2, *in_size, dtype=dtype, generator=gen), 0.3, gen)
    grad = torch.randn(1, 2, *out_size, dtype=dtype, generator=gen)
    ours = x.clone().requires_grad_()
    ref = x.clone().requires_grad_()
    ops.downsample(ours, out_size).backward(grad)
    reference.downsample(ref, out_size).backward(grad)
    torch.testing.assert_close(ours.grad, ref.grad, **TOLERANCE[dtype])
    assert torch.equal(ours.grad[x.isnan()], torch.zeros_like(ours.grad[x.isnan()]))


@pytest.mark.parametrize("in_size, out_size", [
    ((48, 64), (24, 32)), ((48, 64), (3, 4)), ((37, 53), (11, 20)), ((9, 12), (20, 31)),
])
def test_backward_is_the_adjoint(in_size, out_size):
    # Downsample is linear in its NaN-free input, so sum(G * D(x)) = sum(D^T(G) * x).
    gen = torch.Generator().manual_seed(17)
    x = torch.randn(1, 3, *in_size, dtype=torch.float64, generator=gen)
    grad = torch.randn(1, 3, *out_size, dtype=torch.float64, generator=gen)
    lhs = (grad * ops.downsample(x, out_size)).sum().item()
    rhs = (torch.ops.crl.downsample_backward(grad, x) * x).sum().item()
    assert lhs == pytest.approx(rhs, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("in_size, out_size", [
    ((8, 12), (4, 6)), ((13, 11), (5, 4)), ((5, 6), (9, 13)), ((7, 9), (1, 1)), ((6, 7), (6, 3)),
])
def test_gradcheck(in_size, out_size):
    gen = torch.Generator().manual_seed(12)
    x = torch.randn(2, 2, *in_size, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: ops.downsample(t, out_size), (x,))


def test_opcheck():
    gen = torch.Generator().manual_seed(13)
    x = torch.randn(2, 3, 11, 14, dtype=torch.float64, generator=gen, requires_grad=True)
    # NaN-free for the forward: opcheck compares outputs without equal_nan.
    torch.library.opcheck(torch.ops.crl.downsample.default, (x, 4, 5))
    grad = torch.randn(2, 3, 4, 5, dtype=torch.float64, generator=gen)
    torch.library.opcheck(torch.ops.crl.downsample_backward.default,
                          (grad, with_nans(x.detach(), 0.2, gen)))


def test_empty_batch():
    x = torch.randn(0, 3, 8, 9, requires_grad=True)
    out = ops.downsample(x, (4, 5))
    assert out.shape == (0, 3, 4, 5)
    out.sum().backward()
    assert x.grad.shape == x.shape


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_reduced_precision_accumulates_in_float(dtype):
    # Long sums checked at half an ulp of the narrow type against float64 (rtol 0.6 eps):
    # 256 x 384 -> 2 x 3 reads some 10^4 taps per output (30% NaN), and the backward of
    # 8 x 8 -> 256 x 256 gathers some 5000 outputs per input. Sums in the narrow type would
    # be off by many ulps.
    gen = torch.Generator().manual_seed(14)
    tolerance = dict(rtol=0.6 * torch.finfo(dtype).eps, atol=1e-6)
    x = with_nans(torch.randn(1, 2, 256, 384, generator=gen), 0.3, gen).to(dtype)
    out = ops.downsample(x, (2, 3))
    assert out.dtype == dtype
    torch.testing.assert_close(out.double(), reference.downsample(x.double(), (2, 3)),
                               equal_nan=True, **tolerance)
    x = torch.randn(1, 2, 8, 8, generator=gen).to(dtype)
    grad = torch.randn(1, 2, 256, 256, generator=gen).to(dtype)
    exact = x.double().requires_grad_()
    reference.downsample(exact, (256, 256)).backward(grad.double())
    grad_input = torch.ops.crl.downsample_backward(grad, x)
    assert grad_input.dtype == dtype
    torch.testing.assert_close(grad_input.double(), exact.grad,
                               rtol=0.6 * torch.finfo(dtype).eps, atol=1e-4)


def test_bitwise_deterministic_across_thread_counts():
    gen = torch.Generator().manual_seed(15)
    x = with_nans(torch.randn(1, 2, 96, 160, generator=gen), 0.2, gen)
    grad = torch.randn(1, 2, 24, 40, generator=gen)
    threads = torch.get_num_threads()
    try:
        results = []
        for n in (1, 2, 3):
            torch.set_num_threads(n)
            results.append((ops.downsample(x, (24, 40)),
                            torch.ops.crl.downsample_backward(grad, x)))
    finally:
        torch.set_num_threads(threads)
    for out, grad_input in results[1:]:
        assert torch.equal(out.isnan(), results[0][0].isnan())
        assert torch.equal(out.nan_to_num(), results[0][0].nan_to_num())
        assert torch.equal(grad_input, results[0][1])


def test_module_takes_size_from_reference_or_parameters():
    x = torch.randn(1, 1, 16, 24)
    expected = ops.downsample(x, (4, 6))
    assert torch.equal(ops.Downsample()(x, torch.empty(1, 1, 4, 6)), expected)
    assert torch.equal(ops.Downsample(top_height=4, top_width=6)(x), expected)
    with pytest.raises(ValueError, match="give a reference tensor, or top_height and top_width"):
        ops.Downsample()(x)


@pytest.mark.parametrize("call, error, message", [
    (lambda: ops.downsample(torch.randn(3, 8, 8), (4, 4)), RuntimeError,
     "argument 'input' must be a 4-D tensor"),
    (lambda: ops.downsample(torch.randn(1, 1, 8, 8), (0, 4)), RuntimeError,
     "argument 'height' must be > 0, got 0"),
    (lambda: ops.downsample(torch.randn(1, 1, 8, 8), (4, -2)), RuntimeError,
     "argument 'width' must be > 0, got -2"),
    (lambda: ops.downsample(torch.randn(1, 1, 0, 8), (4, 4)), RuntimeError,
     "argument 'input' must have H > 0 and W > 0"),
    (lambda: ops.downsample(torch.ones(1, 1, 8, 8, dtype=torch.int64), (4, 4)), RuntimeError,
     "argument 'input' must be a float32, float64"),
    (lambda: ops.downsample(torch.randn(1, 1, 8, 8), 4), ValueError,
     "argument 'size' must be a pair"),
    (lambda: torch.ops.crl.downsample_backward(torch.randn(2, 1, 4, 4), torch.randn(1, 1, 8, 8)),
     RuntimeError, "argument 'grad_output' must have the same N as 'input'"),
])
def test_errors(call, error, message):
    with pytest.raises(error, match=message):
        call()


@pytest.mark.parametrize("isa", ISA_PATHS)
def test_every_cpu_instruction_set_path_matches_reference(isa):
    # Each vector path of the kernels (csrc/cpu/isa.h), in a fresh process.
    script = (
        "import math; from crl.ops import downsample, reference\n"
        "g = torch.Generator().manual_seed(1)\n"
        "for dt in (torch.float32, torch.float64):\n"
        "    x = torch.randn(2, 2, 37, 53, generator=g, dtype=dt)\n"
        "    x[torch.rand(x.shape, generator=g) < 0.3] = math.nan\n"
        "    for size in ((11, 20), (4, 6), (40, 60)):\n"
        "        grad = torch.randn(2, 2, *size, generator=g, dtype=dt)\n"
        "        a, b = x.clone().requires_grad_(), x.clone().requires_grad_()\n"
        "        out = downsample(a, size); ref = reference.downsample(b, size)\n"
        "        torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-6, equal_nan=True)\n"
        "        out.backward(grad); ref.backward(grad)\n"
        "        torch.testing.assert_close(a.grad, b.grad, rtol=1e-5, atol=1e-6)\n")
    run_under_isa(script, isa)


def test_traces_with_fake_tensors():
    x, reference_size = torch.randn(1, 2, 16, 24), torch.empty(1, 1, 4, 6)
    layer = ops.Downsample()
    exported = torch.export.export(layer, (x, reference_size))
    torch.testing.assert_close(exported.module()(x, reference_size), layer(x, reference_size))
    compiled = torch.compile(layer, backend="eager", fullgraph=True)
    torch.testing.assert_close(compiled(x, reference_size), layer(x, reference_size))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA build of torch and a GPU")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_cuda_matches_cpu(dtype):
    gen = torch.Generator().manual_seed(16)
    cases = [((384, 768), (96, 192)), ((97, 131), (12, 16)), ((50, 70), (17, 23)),
             ((9, 12), (20, 31)), ((33, 45), (1, 1)), ((1, 7), (4, 3))]
    for in_size, out_size in cases:
        x = with_nans(torch.randn(2, 3, *in_size, dtype=dtype, generator=gen), 0.3, gen)
        x[..., -1] = math.inf  # the last column: weight 0 for some outputs, 1 for others
        out = ops.downsample(x.cuda(), out_size)
        torch.testing.assert_close(out.cpu(), ops.downsample(x, out_size), equal_nan=True)
        grad = torch.randn(2, 3, *out_size, dtype=dtype, generator=gen)
        torch.testing.assert_close(torch.ops.crl.downsample_backward(grad.cuda(), x.cuda()).cpu(),
                                   torch.ops.crl.downsample_backward(grad, x))
