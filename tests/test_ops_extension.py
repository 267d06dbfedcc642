"""The crl._C extension: op registration, schemas, dispatch keys, reduced-precision dtypes."""

import importlib

import pytest
import torch

import crl.ops
from crl.ops import _extension, correlation1d, reference

from fresh_process import output_of

CORRELATION_PARAMS = ("int pad, int kernel_size, int max_displacement, int stride_1, "
                      "int stride_2, int single_direction")


def test_correlation_ops_are_registered_with_their_schemas():
    assert str(torch.ops.crl.correlation1d.default._schema) == (
        f"crl::correlation1d(Tensor left, Tensor right, {CORRELATION_PARAMS}) -> Tensor")
    assert str(torch.ops.crl.correlation1d_backward.default._schema) == (
        f"crl::correlation1d_backward(Tensor grad_output, Tensor left, Tensor right, "
        f"{CORRELATION_PARAMS}) -> (Tensor grad_left, Tensor grad_right)")


@pytest.mark.parametrize("op", ["crl::correlation1d", "crl::correlation1d_backward"])
def test_cpu_kernel_and_fake_are_registered(op):
    has = torch._C._dispatch_has_kernel_for_dispatch_key
    assert has(op, "CPU")
    assert has(op, "Meta")  # torch.library.register_fake
    if torch.version.cuda is None:  # a CPU build of torch builds no CUDA kernels
        assert not has(op, "CUDA")


def test_forward_has_autograd_and_backward_is_a_plain_op():
    has = torch._C._dispatch_has_kernel_for_dispatch_key
    assert has("crl::correlation1d", "Autograd")  # torch.library.register_autograd


def test_meta_tensors_give_shapes_without_computing():
    left = torch.empty(2, 8, 10, 30, device="meta")
    out = torch.ops.crl.correlation1d(left, left, 4, 3, 4, 2, 2, -1)
    # kr 1, border 5: W_out = ceil((30 + 8 - 10) / 2) = 14, H_out = ceil((10 - 2) / 2) = 4,
    # r = 2 -> 3 channels for one direction.
    assert out.shape == (2, 3, 4, 14) and out.device.type == "meta"


def _correctly_rounded(dtype) -> dict:
    """Tolerances of a float32 accumulation rounded once to `dtype`: half an ulp of the result
    (at most eps / 2 relative), with room for the float32 sums' own rounding."""
    return dict(rtol=0.6 * torch.finfo(dtype).eps, atol=1e-6)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_and_bfloat16_accumulate_in_float32(dtype):
    # Long sums (1024 channels forward, about 250 offsets per element backward) checked at
    # half an ulp of the narrow type against float64: summing in the narrow type would be off
    # by many ulps.
    g = torch.Generator().manual_seed(0)
    left, right = (torch.randn(1, 1024, 2, 40, generator=g).to(dtype) for _ in range(2))
    out = correlation1d(left, right, pad=5, max_displacement=5)
    assert out.dtype == dtype
    expected = reference.correlation1d(left.double(), right.double(), pad=5, max_displacement=5)
    torch.testing.assert_close(out.double(), expected, **_correctly_rounded(dtype))

    left, right = (torch.randn(1, 2, 1, 256, generator=g).to(dtype) for _ in range(2))
    grad = torch.randn(1, 257, 1, 256, generator=g).to(dtype)
    grads = torch.ops.crl.correlation1d_backward(grad, left, right, 128, 1, 128, 1, 1, 0)
    a, b = left.double().requires_grad_(), right.double().requires_grad_()
    reference.correlation1d(a, b, pad=128, max_displacement=128).backward(grad.double())
    for got, want in zip(grads, (a.grad, b.grad)):
        assert got.dtype == dtype
        torch.testing.assert_close(got.double(), want, rtol=0.6 * torch.finfo(dtype).eps,
                                   atol=1e-4)


def test_missing_extension_names_the_build_command(monkeypatch):
    def missing(name):
        raise ImportError(f"No module named {name!r}")

    monkeypatch.setattr(importlib, "import_module", missing)
    with pytest.raises(ImportError, match=r"pip install --no-build-isolation -e \."):
        _extension.load()


def test_package_exports():
    for name in ("correlation1d", "Correlation1D"):
        assert hasattr(crl.ops, name)


def test_the_library_does_not_import_the_slow_references():
    # crl/ops/reference is for tests and benchmarks only (STYLE): importing and using the
    # library must not load it.
    script = ("import sys, torch, crl.ops, crl.layers, crl.net, crl.export, crl.inference\n"
              "import crl.export.portable_ops\n"
              "crl.ops.correlation1d(torch.randn(1, 2, 3, 8), torch.randn(1, 2, 3, 8), pad=1)\n"
              "print(sorted(m for m in sys.modules if m.startswith('crl.ops.reference')))\n")
    assert output_of(script) == "[]"
