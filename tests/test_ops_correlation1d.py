"""crl.ops.correlation1d (docs/conventions.md §2 Correlation1D): reference equality, gradients, errors."""

import itertools

import pytest
import torch

from crl.ops import Correlation1D, correlation1d
from crl.ops import reference

from fresh_process import output_of
from isa_paths import ISA_PATHS, run_under_isa

# pad, kernel_size, max_displacement, stride_1, stride_2, single_direction.
GRID = list(itertools.product([0, 3], [1, 3], [0, 1, 4], [1, 2], [1, 2], [-1, 0, 1]))
NAMES = ("pad", "kernel_size", "max_displacement", "stride_1", "stride_2", "single_direction")


def _params(combo):
    return dict(zip(NAMES, combo))


def _pair(shape=(2, 3, 7, 19), dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(shape, generator=g, dtype=dtype),
            torch.randn(shape, generator=g, dtype=dtype))


@pytest.mark.parametrize("combo", GRID, ids=lambda c: "p{}k{}md{}s{}t{}sd{}".format(*c))
def test_forward_and_backward_match_reference(combo):
    params = _params(combo)
    left, right = _pair()
    expected = reference.correlation1d(left, right, **params)
    out = correlation1d(left, right, **params)
    assert out.shape == expected.shape
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-13)

    grad = torch.randn_like(expected)
    l_ref, r_ref = left.clone().requires_grad_(), right.clone().requires_grad_()
    reference.correlation1d(l_ref, r_ref, **params).backward(grad)
    grad_left, grad_right = torch.ops.crl.correlation1d_backward(grad, left, right, *combo)
    torch.testing.assert_close(grad_left, l_ref.grad, rtol=0, atol=1e-13)
    torch.testing.assert_close(grad_right, r_ref.grad, rtol=0, atol=1e-13)


@pytest.mark.parametrize("shape", [(1, 1, 1, 9), (3, 5, 4, 33), (1, 17, 2, 70)])
def test_float32_matches_reference_on_odd_sizes(shape):
    params = dict(pad=4, kernel_size=1, max_displacement=4)
    left, right = _pair(shape, torch.float32)
    expected = reference.correlation1d(left.double(), right.double(), **params)
    torch.testing.assert_close(correlation1d(left, right, **params), expected.float(),
                               rtol=1e-5, atol=1e-6)


# The unit-stride float32 paths of the CPU kernel (csrc/cpu/correlation1d_kernel.cpp): the
# rectangle products, the 8 x 8 AVX transposes and their ragged edges (D and W not multiples
# of 8), streaming stores into rows that are not 16-byte aligned (odd W), and the backward's
# store-first rows (pad >= max_displacement) beside rows that are zeroed first (pad <
# max_displacement, kernel_size 3, a one-sided band).
@pytest.mark.parametrize("params", [
    dict(pad=20, max_displacement=20),                      # CRL-like: 41 offsets
    dict(pad=6, max_displacement=6, single_direction=-1),
    dict(pad=2, max_displacement=9),
    dict(pad=3, kernel_size=3, max_displacement=5),
], ids=["pad=md", "one-sided", "pad<md", "kernel3"])
@pytest.mark.parametrize("width", [67, 96])
@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last],
                         ids=["nchw", "nhwc"])  # NHWC rows are copied in by transposes
def test_float32_unit_stride_paths_match_reference(params, width, layout):
    left, right = (t.contiguous(memory_format=layout)
                   for t in _pair((2, 37, 3, width), torch.float32, seed=3))
    expected = reference.correlation1d(left.double(), right.double(), **params)
    out = correlation1d(left, right, **params)
    torch.testing.assert_close(out, expected.float(), rtol=1e-5, atol=1e-5)

    grad = torch.randn(expected.shape, generator=torch.Generator().manual_seed(4))
    l_ref, r_ref = left.double().requires_grad_(), right.double().requires_grad_()
    reference.correlation1d(l_ref, r_ref, **params).backward(grad.double())
    combo = [params.get(name, default) for name, default in zip(NAMES, (0, 1, 1, 1, 1, 0))]
    grad_left, grad_right = torch.ops.crl.correlation1d_backward(grad, left, right, *combo)
    torch.testing.assert_close(grad_left, l_ref.grad.float(), rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(grad_right, r_ref.grad.float(), rtol=1e-5, atol=1e-5)


def test_wide_rows_match_reference():
    # W = 4096 at CRL's 81 offsets: the backward's skewed layouts (RowPlan) over many blocks.
    params = dict(pad=40, max_displacement=40)
    left, right = _pair((1, 3, 2, 4096), seed=5)
    expected = reference.correlation1d(left, right, **params)
    torch.testing.assert_close(correlation1d(left, right, **params), expected, rtol=0, atol=1e-13)
    grad = torch.randn(expected.shape, dtype=torch.float64,
                       generator=torch.Generator().manual_seed(6))
    l_ref, r_ref = left.clone().requires_grad_(), right.clone().requires_grad_()
    reference.correlation1d(l_ref, r_ref, **params).backward(grad)
    grad_left, grad_right = torch.ops.crl.correlation1d_backward(grad, left, right,
                                                                 40, 1, 40, 1, 1, 0)
    torch.testing.assert_close(grad_left, l_ref.grad, rtol=0, atol=1e-13)
    torch.testing.assert_close(grad_right, r_ref.grad, rtol=0, atol=1e-13)


def test_backward_scratch_grows_linearly_with_width():
    # The backward's per-thread scratch is O(W (D + block)): about 18 MiB at W = 8192, D = 81
    # (a dense W x W layout of grad_output would take 270 MiB). Peak RSS of a fresh process.
    script = (
        "import resource, torch; from crl.ops import correlation1d\n"
        "torch.set_num_threads(1)\n"
        "def peak_mib(): return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
        "def backward(width):\n"
        "    left, right = torch.randn(2, 1, 4, 1, width).unbind(0)\n"
        "    grad = torch.randn(1, 81, 1, width)\n"
        "    torch.ops.crl.correlation1d_backward(grad, left, right, 40, 1, 40, 1, 1, 0)\n"
        "backward(64)\n"
        "before = peak_mib()\n"
        "backward(8192)\n"
        "print(peak_mib() - before)\n")
    growth_mib = float(output_of(script))
    assert growth_mib < 48, f"one W = 8192 backward grew the peak RSS by {growth_mib:.0f} MiB"


def test_output_shape_and_zero_offset_channel_at_crl_settings():
    # CRL: pad 40, kernel 1, max_displacement 40 -> 81 channels at the input's H x W.
    left, right = _pair((1, 4, 3, 90), torch.float32)
    out = correlation1d(left, right, pad=40, kernel_size=1, max_displacement=40)
    assert out.shape == (1, 81, 3, 90)
    torch.testing.assert_close(out[:, 40], (left * right).mean(1))


def test_channel_r_minus_d_matches_disparity_d():
    # left(x) = right(x - d): the best-matching channel at every interior x is r - d (docs/conventions.md §1).
    d, radius = 3, 6
    right = torch.randn(1, 32, 2, 40)
    left = torch.zeros_like(right)
    left[..., d:] = right[..., :-d]
    out = correlation1d(left, right, pad=radius, max_displacement=radius)
    interior = out[..., radius + d:-radius]
    assert (interior.argmax(1) == radius - d).all()


def test_non_contiguous_inputs():
    params = dict(pad=2, kernel_size=3, max_displacement=3, stride_2=2)
    left, right = _pair((2, 4, 9, 42))
    expected = reference.correlation1d(left[..., ::2], right[..., 1::2], **params)
    out = correlation1d(left[..., ::2], right[..., 1::2], **params)
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-13)
    cl_left = left.contiguous(memory_format=torch.channels_last)
    cl_right = right.contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(correlation1d(cl_left, cl_right, **params),
                               reference.correlation1d(left, right, **params), rtol=0, atol=1e-13)
    grad = torch.randn_like(expected)
    grads = torch.ops.crl.correlation1d_backward(grad.transpose(2, 3).contiguous().transpose(2, 3),
                                                 left[..., ::2], right[..., 1::2], 2, 3, 3, 1, 2, 0)
    expected_grads = torch.ops.crl.correlation1d_backward(
        grad, left[..., ::2].contiguous(), right[..., 1::2].contiguous(), 2, 3, 3, 1, 2, 0)
    for got, want in zip(grads, expected_grads):
        torch.testing.assert_close(got, want, rtol=0, atol=0)


@pytest.mark.parametrize("combo", [(0, 1, 1, 1, 1, 0), (40, 1, 40, 1, 1, 0), (2, 3, 2, 1, 2, -1),
                                   (4, 3, 4, 2, 1, 1)])
def test_backward_satisfies_the_adjoint_identities(combo):
    # Correlation1D is linear in each input: sum(G * F(L, R)) = sum(grad_left * L)
    # = sum(grad_right * R).
    left, right = _pair((2, 4, 7, 43), seed=7)
    out = correlation1d(left, right, **_params(combo))
    grad = torch.randn(out.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(8))
    grad_left, grad_right = torch.ops.crl.correlation1d_backward(grad, left, right, *combo)
    value = (grad * out).sum().item()
    assert (grad_left * left).sum().item() == pytest.approx(value, rel=1e-12, abs=1e-12)
    assert (grad_right * right).sum().item() == pytest.approx(value, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("combo", [(2, 1, 2, 1, 1, 0), (1, 3, 2, 2, 1, -1), (0, 3, 3, 1, 2, 1)])
def test_gradcheck_float64(combo):
    params = _params(combo)
    left, right = _pair((2, 2, 5, 9))
    left.requires_grad_()
    right.requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: correlation1d(a, b, **params), (left, right))


@pytest.mark.parametrize("combo", [(2, 1, 2, 1, 1, 0), (1, 3, 3, 2, 2, -1)])
def test_opcheck(combo):
    left, right = _pair((2, 3, 6, 13))
    left.requires_grad_()
    right.requires_grad_()
    torch.library.opcheck(torch.ops.crl.correlation1d.default, (left, right, *combo))
    out = correlation1d(left.detach(), right.detach(), **_params(combo))
    torch.library.opcheck(torch.ops.crl.correlation1d_backward.default,
                          (torch.randn_like(out), left.detach(), right.detach(), *combo))


def test_empty_batch():
    left, right = _pair((0, 3, 5, 12))
    out = correlation1d(left, right, pad=2, max_displacement=2)
    assert out.shape == (0, 5, 5, 12)
    grads = torch.ops.crl.correlation1d_backward(out, left, right, 2, 1, 2, 1, 1, 0)
    assert all(g.shape == left.shape for g in grads)


def test_results_are_bitwise_deterministic_across_thread_counts():
    left, right = _pair((1, 8, 12, 50), torch.float32)
    grad = torch.randn(1, 9, 12, 50)
    threads = torch.get_num_threads()
    try:
        results = []
        for n in (1, 2):
            torch.set_num_threads(n)
            results.append((correlation1d(left, right, pad=4, max_displacement=4),
                            *torch.ops.crl.correlation1d_backward(grad, left, right,
                                                                  4, 1, 4, 1, 1, 0)))
    finally:
        torch.set_num_threads(threads)
    for a, b in zip(*results):
        assert torch.equal(a, b)


@pytest.mark.parametrize("isa", ISA_PATHS)
def test_every_cpu_instruction_set_path_matches_reference(isa):
    # Each vector path (csrc/cpu/isa.h) in a fresh process: the unit-stride products (forward
    # and backward, NCHW and NHWC) and the offset-blocked kernels, in float64 and float32.
    script = (
        "from crl.ops import correlation1d, reference\n"
        "g = torch.Generator().manual_seed(1)\n"
        "l, r = (torch.randn(2, 13, 4, 37, generator=g, dtype=torch.float64) for _ in range(2))\n"
        "for p in [dict(pad=3, max_displacement=3), dict(pad=1, kernel_size=3,"
        " max_displacement=2, stride_1=2, single_direction=-1)]:\n"
        "    want = reference.correlation1d(l, r, **p)\n"
        "    grad = torch.randn(want.shape, generator=g, dtype=torch.float64)\n"
        "    a, b = l.clone().requires_grad_(), r.clone().requires_grad_()\n"
        "    reference.correlation1d(a, b, **p).backward(grad)\n"
        "    for dt, tol in ((torch.float64, 1e-13), (torch.float32, 1e-5)):\n"
        "        for fmt in (torch.contiguous_format, torch.channels_last):\n"
        "            x, y = (t.to(dt).contiguous(memory_format=fmt).detach().requires_grad_()"
        " for t in (l, r))\n"
        "            out = correlation1d(x, y, **p)\n"
        "            torch.testing.assert_close(out, want.to(dt), rtol=tol, atol=tol)\n"
        "            out.backward(grad.to(dt))\n"
        "            torch.testing.assert_close(x.grad, a.grad.to(dt), rtol=tol, atol=tol)\n"
        "            torch.testing.assert_close(y.grad, b.grad.to(dt), rtol=tol, atol=tol)\n")
    run_under_isa(script, isa)


def test_module_uses_caffe_parameter_names():
    layer = Correlation1D(pad=3, kernel_size=1, max_displacement=3, stride_1=1, stride_2=1,
                          single_direction=1)
    assert "max_displacement=3" in repr(layer) and "single_direction=1" in repr(layer)
    left, right = _pair((1, 2, 3, 10))
    torch.testing.assert_close(layer(left, right),
                               reference.correlation1d(left, right, pad=3, max_displacement=3,
                                                       single_direction=1))


def test_traces_with_fake_tensors():
    layer = Correlation1D(pad=2, max_displacement=2)
    left, right = _pair((1, 3, 4, 11), torch.float32)
    exported = torch.export.export(layer, (left, right))
    torch.testing.assert_close(exported.module()(left, right), layer(left, right))
    compiled = torch.compile(layer, backend="eager", fullgraph=True)
    torch.testing.assert_close(compiled(left, right), layer(left, right))


BAD_INPUTS = [
    (lambda l, r: (l[0], r[0]), {}, "must be a 4-D tensor"),
    (lambda l, r: (l, r[:1]), {}, "same N"),
    (lambda l, r: (l, r[:, :2]), {}, "same C"),
    (lambda l, r: (l, r[:, :, :4]), {}, "same H"),
    (lambda l, r: (l, r[..., :10]), {}, "same W"),
    (lambda l, r: (l, r.float()), {}, "same dtype"),
    (lambda l, r: (l.long(), r.long()), {}, "float32, float64, float16 or bfloat16"),
    (lambda l, r: (l, r), {"kernel_size": 2}, "'kernel_size' must be odd"),
    (lambda l, r: (l, r), {"kernel_size": 0}, "'kernel_size' must be > 0"),
    (lambda l, r: (l, r), {"max_displacement": -1}, "'max_displacement' must be >= 0"),
    (lambda l, r: (l, r), {"stride_1": 0}, "'stride_1' must be > 0"),
    (lambda l, r: (l, r), {"stride_2": -2}, "'stride_2' must be > 0"),
    (lambda l, r: (l, r), {"pad": -1}, "'pad' must be >= 0"),
    (lambda l, r: (l, r), {"single_direction": 2}, "'single_direction' must be -1, 0 or 1"),
    (lambda l, r: (l, r), {"max_displacement": 20}, "too small"),
]


@pytest.mark.parametrize("make, params, message", BAD_INPUTS)
def test_bad_input_raises_a_clear_error(make, params, message):
    left, right = _pair((2, 3, 5, 12))
    with pytest.raises(RuntimeError, match=message):
        correlation1d(*make(left, right), **params)


def test_mismatched_device_is_refused():
    left, right = _pair((1, 2, 3, 8))
    with pytest.raises(RuntimeError, match="share device"):
        correlation1d(left, right.to("meta"), pad=1)


def test_backward_checks_grad_output_shape():
    left, right = _pair((1, 2, 3, 8))
    with pytest.raises(RuntimeError, match="'grad_output' must have shape"):
        torch.ops.crl.correlation1d_backward(torch.zeros(1, 3, 3, 7, dtype=torch.float64),
                                             left, right, 1, 1, 1, 1, 1, 0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA build of torch and a GPU")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_cuda_matches_cpu(dtype):
    for combo in GRID[::7] + [(40, 1, 40, 1, 1, 0)]:
        params = _params(combo)
        left, right = _pair((2, 5, 7, 90), dtype)
        out = correlation1d(left.cuda(), right.cuda(), **params)
        torch.testing.assert_close(out.cpu(), correlation1d(left, right, **params))
        grad = torch.randn_like(out)
        cuda_grads = torch.ops.crl.correlation1d_backward(grad, left.cuda(), right.cuda(), *combo)
        cpu_grads = torch.ops.crl.correlation1d_backward(grad.cpu(), left, right, *combo)
        for got, want in zip(cuda_grads, cpu_grads):
            torch.testing.assert_close(got.cpu(), want)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA build of torch and a GPU")
def test_cuda_runs_sizes_beyond_the_grid_limits():
    # CUDA grids hold at most 65535 blocks along y and z: H_out = 70000 rows, and N = 70000
    # images (N x offset blocks), both past that, through the kernels' grid-stride loops.
    params = dict(pad=2, max_displacement=2)
    for shape in [(1, 2, 70000, 6), (70000, 2, 1, 6)]:
        left, right = _pair(shape, torch.float32)
        out = correlation1d(left.cuda(), right.cuda(), **params)
        torch.testing.assert_close(out.cpu(), correlation1d(left, right, **params))
        grad = torch.randn_like(out)
        cuda_grads = torch.ops.crl.correlation1d_backward(grad, left.cuda(), right.cuda(),
                                                          2, 1, 2, 1, 1, 0)
        cpu_grads = torch.ops.crl.correlation1d_backward(grad.cpu(), left, right, 2, 1, 2, 1, 1, 0)
        for got, want in zip(cuda_grads, cpu_grads):
            torch.testing.assert_close(got.cpu(), want)
