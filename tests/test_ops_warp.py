"""crl.ops.warp: forward and backward against the slow reference and grid_sample, gradcheck,
opcheck, argument errors, empty batches, reduced precision, determinism."""


import pytest
import torch
import torch.nn.functional as F

from crl import ops
from crl.ops import reference

from isa_paths import ISA_PATHS, run_under_isa

# (N, C, H, W): odd sizes, N > 1, C > 1, widths around the kernel's 16-column blocks.
SHAPES = [(1, 1, 1, 1), (2, 3, 5, 7), (1, 4, 3, 16), (3, 2, 4, 33), (1, 3, 9, 50)]
TOLERANCE = {torch.float32: dict(rtol=1e-5, atol=1e-5), torch.float64: dict(rtol=1e-12, atol=1e-12)}


def random_disparity(n, h, w, dtype, low, high, generator=None):
    return torch.rand(n, 1, h, w, dtype=dtype, generator=generator) * (high - low) + low


def smooth_disparity(n, h, w, dtype):
    """Changes by well under a pixel per pixel, so most 16-column blocks are consecutive."""
    x = torch.arange(w, dtype=dtype)
    y = torch.arange(h, dtype=dtype)[:, None]
    return (3.3 + 0.05 * x + 0.1 * y).expand(n, 1, h, w).contiguous()


def grid_for(disparity):
    """The grid_sample grid (align_corners=True) that samples x - d on row y."""
    n, _, h, w = disparity.shape
    x = torch.arange(w, dtype=disparity.dtype)
    y = torch.arange(h, dtype=disparity.dtype)
    gx = (x - disparity[:, 0]) / max(w - 1, 1) * 2 - 1
    gy = (y / max(h - 1, 1) * 2 - 1)[:, None].expand(n, h, w)
    return torch.stack([gx, gy], dim=-1)


def test_hand_computed_row():
    image = torch.tensor([10.0, 20.0, 30.0]).view(1, 1, 1, 3)
    disparity = torch.tensor([0.5, 1.0, -0.25]).view(1, 1, 1, 3)
    # x=0 samples -0.5 (half the zero left of the row, half of 10); x=1 samples 0; x=2 samples
    # 2.25 (three quarters of 30, a quarter of the zero right of the row).
    torch.testing.assert_close(ops.warp(image, disparity).flatten(), torch.tensor([5.0, 10.0, 22.5]))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", SHAPES)
def test_forward_matches_reference(shape, dtype):
    n, c, h, w = shape
    gen = torch.Generator().manual_seed(sum(shape))
    image = torch.randn(shape, dtype=dtype, generator=gen)
    # Leaves the image on both sides: x - d ranges over [-w - 1, 2 w].
    for disparity in (random_disparity(n, h, w, dtype, -w, w + 1, gen),
                      smooth_disparity(n, h, w, dtype)):
        torch.testing.assert_close(ops.warp(image, disparity), reference.warp(image, disparity),
                                   **TOLERANCE[dtype])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_forward_matches_grid_sample(dtype):
    gen = torch.Generator().manual_seed(1)
    image = torch.randn(2, 3, 6, 41, dtype=dtype, generator=gen)
    disparity = random_disparity(2, 6, 41, dtype, -45, 45, gen)
    expected = F.grid_sample(image, grid_for(disparity), mode="bilinear", padding_mode="zeros",
                             align_corners=True)
    # grid_sample's round trip through [-1, 1] costs a few ulps of W.
    tol = dict(rtol=1e-4, atol=1e-4) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(ops.warp(image, disparity), expected, **tol)


def test_disparity_outside_the_row_reads_zero():
    image = torch.randn(1, 2, 3, 8)
    for value in (8.0, 9.5, 1e9, -8.0, -1e9, float("inf"), float("-inf"), float("nan")):
        disparity = torch.full((1, 1, 3, 8), value)
        out = ops.warp(image, disparity)
        expected = reference.warp(image, disparity) if abs(value) < 1e3 else torch.zeros_like(out)
        torch.testing.assert_close(out, expected)
    # Every column reads at least one tap outside for |d| >= W: all zero.
    assert ops.warp(image, torch.full((1, 1, 3, 8), 8.0)).abs().max() == 0


def test_integer_disparity_is_a_shift():
    image = torch.randn(2, 3, 4, 10, dtype=torch.float64)
    out = ops.warp(image, torch.full((2, 1, 4, 10), 3.0, dtype=torch.float64))
    assert torch.equal(out[..., 3:], image[..., :-3])
    assert torch.equal(out[..., :3], torch.zeros_like(out[..., :3]))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_non_contiguous_inputs(dtype):
    gen = torch.Generator().manual_seed(2)
    image = torch.randn(2, 9, 3, 5, dtype=dtype, generator=gen).transpose(1, 3)  # 2 x 5 x 3 x 9
    disparity = random_disparity(2, 9, 3, dtype, -4, 12, gen).transpose(2, 3)  # 2 x 1 x 3 x 9
    assert not image.is_contiguous() and not disparity.is_contiguous()
    torch.testing.assert_close(ops.warp(image, disparity), reference.warp(image, disparity),
                               **TOLERANCE[dtype])
    grad = torch.randn(2, 5, 9, 3, dtype=dtype, generator=gen).transpose(2, 3)  # 2 x 5 x 3 x 9
    assert not grad.is_contiguous()
    ours = torch.ops.crl.warp_backward(grad, image, disparity)
    expected = torch.ops.crl.warp_backward(grad.contiguous(), image.contiguous(),
                                           disparity.contiguous())
    for a, b in zip(ours, expected):
        torch.testing.assert_close(a, b)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", SHAPES[1:])
def test_backward_matches_reference(shape, dtype):
    n, c, h, w = shape
    gen = torch.Generator().manual_seed(10 + sum(shape))
    image = torch.randn(shape, dtype=dtype, generator=gen)
    for disparity in (random_disparity(n, h, w, dtype, -w, w + 1, gen),
                      smooth_disparity(n, h, w, dtype)):
        grad = torch.randn(shape, dtype=dtype, generator=gen)
        ours = [t.requires_grad_() for t in (image.clone(), disparity.clone())]
        ref = [t.requires_grad_() for t in (image.clone(), disparity.clone())]
        ops.warp(*ours).backward(grad)
        reference.warp(*ref).backward(grad)
        for a, b in zip(ours, ref):
            torch.testing.assert_close(a.grad, b.grad, **TOLERANCE[dtype])


def test_image_gradient_is_the_adjoint():
    # Warp is linear in the image, so sum(G * warp(I, d)) = sum(grad_image * I) for any d.
    gen = torch.Generator().manual_seed(11)
    image = torch.randn(2, 3, 4, 33, dtype=torch.float64, generator=gen)
    disparity = random_disparity(2, 4, 33, torch.float64, -5, 40, gen)
    grad = torch.randn(2, 3, 4, 33, dtype=torch.float64, generator=gen)
    grad_image, _ = torch.ops.crl.warp_backward(grad, image, disparity)
    lhs = (grad * ops.warp(image, disparity)).sum().item()
    assert lhs == pytest.approx((grad_image * image).sum().item(), rel=1e-12, abs=1e-12)


def away_from_kinks(disparity):
    """Moves every x - d off the integers (where the derivative in d jumps) by >= 0.2 px."""
    frac = disparity - disparity.floor()
    return disparity.floor() + 0.2 + 0.6 * frac


@pytest.mark.parametrize("shape", [(2, 3, 4, 7), (1, 2, 3, 20)])
def test_gradcheck(shape):
    n, c, h, w = shape
    gen = torch.Generator().manual_seed(3)
    image = torch.randn(shape, dtype=torch.float64, generator=gen, requires_grad=True)
    disparity = away_from_kinks(random_disparity(n, h, w, torch.float64, -3, w + 2, gen))
    disparity.requires_grad_()
    assert torch.autograd.gradcheck(ops.warp, (image, disparity))


def test_gradient_only_where_requested():
    image = torch.randn(1, 2, 3, 5, requires_grad=True)
    disparity = torch.rand(1, 1, 3, 5)
    ops.warp(image, disparity).sum().backward()
    assert image.grad is not None and disparity.grad is None


def test_opcheck():
    gen = torch.Generator().manual_seed(4)
    image = torch.randn(2, 3, 4, 9, dtype=torch.float64, generator=gen, requires_grad=True)
    disparity = away_from_kinks(random_disparity(2, 4, 9, torch.float64, -2, 10, gen))
    torch.library.opcheck(torch.ops.crl.warp.default, (image, disparity.requires_grad_()))
    grad = torch.randn(2, 3, 4, 9, dtype=torch.float64, generator=gen)
    torch.library.opcheck(torch.ops.crl.warp_backward.default,
                          (grad, image.detach(), disparity.detach()))


def test_empty_batch_and_channels():
    for shape in [(0, 3, 4, 5), (2, 0, 4, 5)]:
        image = torch.randn(shape, requires_grad=True)
        disparity = torch.rand(shape[0], 1, 4, 5, requires_grad=True)
        out = ops.warp(image, disparity)
        assert out.shape == shape
        out.sum().backward()
        assert image.grad.shape == shape
        assert torch.equal(disparity.grad, torch.zeros_like(disparity))


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_reduced_precision_accumulates_in_float(dtype):
    # Checked at half an ulp of the narrow type against float64 (rtol 0.6 eps): the
    # interpolation, and two long sums of the backward: the odd columns all sample near
    # x - d = 5.25 (d = x - 5.25 rounded to the narrow type), so a few image columns gather
    # about a thousand shares each, and the disparity gradient sums 256 channels. Arithmetic
    # in the narrow type would be off by many ulps. Disparities are multiples of 1/16, so that
    # x - d is exact in float32 (at W = 2048 a finer fraction would be rounded there).
    gen = torch.Generator().manual_seed(5)
    width = 2048
    image = torch.randn(1, 256, 1, width, generator=gen).to(dtype)
    disparity = (torch.arange(width, dtype=torch.float32) - 5.25).view(1, 1, 1, width).to(dtype)
    random = (torch.rand(1, 1, 1, width // 2, generator=gen) * 40 - 5).mul(16).round().div(16)
    disparity[..., ::2] = random.to(dtype)
    grad = torch.randn(1, 256, 1, width, generator=gen).to(dtype)
    out = ops.warp(image, disparity)
    assert out.dtype == dtype
    tolerance = dict(rtol=0.6 * torch.finfo(dtype).eps, atol=1e-4)
    exact = [t.double().requires_grad_() for t in (image, disparity)]
    expected = reference.warp(*exact)
    torch.testing.assert_close(out.double(), expected.detach(), **tolerance)
    expected.backward(grad.double())
    for got, want in zip(torch.ops.crl.warp_backward(grad, image, disparity),
                         (exact[0].grad, exact[1].grad)):
        assert got.dtype == dtype
        torch.testing.assert_close(got.double(), want, **tolerance)


def test_bitwise_deterministic_across_thread_counts():
    gen = torch.Generator().manual_seed(6)
    image = torch.randn(1, 3, 64, 130, generator=gen)
    disparity = random_disparity(1, 64, 130, torch.float32, -10, 140, gen)
    grad = torch.randn(1, 3, 64, 130, generator=gen)
    threads = torch.get_num_threads()
    try:
        results = []
        for n in (1, 2, 3):
            torch.set_num_threads(n)
            results.append(torch.ops.crl.warp_backward(grad, image, disparity))
    finally:
        torch.set_num_threads(threads)
    for other in results[1:]:
        assert all(torch.equal(a, b) for a, b in zip(results[0], other))


def test_module():
    image, disparity = torch.randn(1, 3, 4, 6), torch.rand(1, 1, 4, 6) * 3
    assert torch.equal(ops.Warp()(image, disparity), ops.warp(image, disparity))


@pytest.mark.parametrize("image_shape, disparity_shape, message", [
    ((3, 4, 5), (1, 1, 4, 5), "argument 'image' must be a 4-D tensor"),
    ((1, 3, 4, 5), (1, 4, 5), "argument 'disparity' must be a 4-D tensor"),
    ((1, 3, 4, 5), (1, 2, 4, 5), "argument 'disparity' must have 1 channel"),
    ((2, 3, 4, 5), (1, 1, 4, 5), "argument 'disparity' must have the same N as 'image'"),
    ((1, 3, 4, 5), (1, 1, 3, 5), "argument 'disparity' must have the same H as 'image'"),
    ((1, 3, 4, 5), (1, 1, 4, 6), "argument 'disparity' must have the same W as 'image'"),
])
def test_shape_errors(image_shape, disparity_shape, message):
    with pytest.raises(RuntimeError, match=message):
        ops.warp(torch.randn(image_shape), torch.randn(disparity_shape))


def test_dtype_errors():
    with pytest.raises(RuntimeError, match="arguments 'image' and 'disparity' must have the same dtype"):
        ops.warp(torch.randn(1, 3, 4, 5), torch.randn(1, 1, 4, 5, dtype=torch.float64))
    with pytest.raises(RuntimeError, match="argument 'image' must be a float32, float64"):
        ops.warp(torch.ones(1, 3, 4, 5, dtype=torch.int32), torch.ones(1, 1, 4, 5, dtype=torch.int32))


def test_backward_grad_shape_error():
    with pytest.raises(RuntimeError, match="argument 'grad_output' must have shape"):
        torch.ops.crl.warp_backward(torch.randn(1, 3, 4, 6), torch.randn(1, 3, 4, 5),
                                    torch.randn(1, 1, 4, 5))


# The start of the ISA subprocess scripts: check(img, d, grad) compares our forward and both
# gradients with the reference.
_CHECK_AGAINST_REFERENCE = (
    "from crl.ops import warp, reference\n"
    "def check(img, d, grad):\n"
    "    a = [t.clone().requires_grad_() for t in (img, d)]\n"
    "    b = [t.clone().requires_grad_() for t in (img, d)]\n"
    "    warp(*a).backward(grad); reference.warp(*b).backward(grad)\n"
    "    for u, v in zip(a, b):\n"
    "        torch.testing.assert_close(u.grad, v.grad, rtol=1e-5, atol=1e-5)\n"
    "    torch.testing.assert_close(warp(img, d), reference.warp(img, d), rtol=1e-5,"
    " atol=1e-5)\n")


@pytest.mark.parametrize("isa", ISA_PATHS)
def test_every_cpu_instruction_set_path_matches_reference(isa):
    # Each vector path of the kernel (csrc/cpu/isa.h), in a fresh process. W = 37: gathered,
    # consecutive and tail columns; a smooth and a random disparity.
    script = _CHECK_AGAINST_REFERENCE + (
        "g = torch.Generator().manual_seed(1)\n"
        "for dt in (torch.float32, torch.float64):\n"
        "    img = torch.randn(2, 3, 4, 37, generator=g, dtype=dt)\n"
        "    x = torch.arange(37, dtype=dt)\n"
        "    for d in (torch.rand(2, 1, 4, 37, generator=g, dtype=dt) * 50 - 5,"
        " (2.3 + 0.01 * x).expand(2, 1, 4, 37).contiguous()):\n"
        "        check(img, d, torch.randn(2, 3, 4, 37, generator=g, dtype=dt))\n")
    run_under_isa(script, isa)


@pytest.mark.parametrize("isa", ISA_PATHS)
def test_every_block_kind_matches_reference_under_every_instruction_set(isa):
    # One row per kind of 16-column block of the CPU kernel (csrc/cpu/warp_kernel.cpp), plus
    # a 7-column tail: consecutive (constant d), window (d changing by 0.3 px per pixel: taps
    # repeat or skip, within 32 of the block's first), gather (an occlusion-like jump back,
    # and noise). Each is checked against the reference on every vector path.
    script = _CHECK_AGAINST_REFERENCE + (
        "g = torch.Generator().manual_seed(2)\n"
        "w = 16 * 5 + 7\n"
        "x = torch.arange(w, dtype=torch.float64)\n"
        "rows = [torch.full((w,), 7.25, dtype=torch.float64), 9.5 + 8 * torch.sin(x / 9),"
        " 4.0 + 0.3 * x, 20.0 - 0.3 * x, 10.0 + 12.0 * (x % 16 >= 8),"
        " torch.rand(w, generator=g, dtype=torch.float64) * 60 - 10]\n"
        "for dt in (torch.float32, torch.float64):\n"
        "    d = torch.stack(rows).to(dt).view(1, 1, len(rows), w).expand(2, 1, -1, -1)"
        ".contiguous()\n"
        "    img = torch.randn(2, 3, len(rows), w, generator=g, dtype=torch.float64).to(dt)\n"
        "    check(img, d, torch.randn(2, 3, len(rows), w, generator=g,"
        " dtype=torch.float64).to(dt))\n")
    run_under_isa(script, isa)


def test_traces_with_fake_tensors():
    image, disparity = torch.randn(1, 3, 4, 11), torch.rand(1, 1, 4, 11) * 5
    exported = torch.export.export(ops.Warp(), (image, disparity))
    torch.testing.assert_close(exported.module()(image, disparity), ops.warp(image, disparity))
    compiled = torch.compile(ops.Warp(), backend="eager", fullgraph=True)
    torch.testing.assert_close(compiled(image, disparity), ops.warp(image, disparity))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA build of torch and a GPU")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_cuda_matches_cpu(dtype):
    gen = torch.Generator().manual_seed(7)
    for shape in SHAPES + [(2, 3, 5, 700)]:
        n, c, h, w = shape
        image = torch.randn(shape, dtype=dtype, generator=gen)
        grad = torch.randn(shape, dtype=dtype, generator=gen)
        for disparity in (random_disparity(n, h, w, dtype, -w, w + 1, gen),
                          smooth_disparity(n, h, w, dtype)):
            out = ops.warp(image.cuda(), disparity.cuda())
            torch.testing.assert_close(out.cpu(), ops.warp(image, disparity), **TOLERANCE[dtype])
            cuda_grads = torch.ops.crl.warp_backward(grad.cuda(), image.cuda(), disparity.cuda())
            cpu_grads = torch.ops.crl.warp_backward(grad, image, disparity)
            for got, want in zip(cuda_grads, cpu_grads):
                torch.testing.assert_close(got.cpu(), want, **TOLERANCE[dtype])
