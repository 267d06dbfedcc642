"""Where crl's ops can run: a device name checked before any work, so that a typo or a missing
GPU is one clear line instead of a traceback from deep inside torch, and whether bfloat16 is
native on this CPU's oneDNN.

It lives with the ops because whether a device can run the model is whether the C++
extension has kernels for it (importing this module loads the extension)."""

import torch

CUSTOM_OP = "crl::correlation1d"  # any of the three: setup.py builds their CUDA kernels together


def _has_cuda_kernels() -> bool:
    """Whether crl's C++ extension (registered by crl/ops/__init__.py) has its CUDA kernels."""
    # torch has no public query for "is this op implemented for a dispatch key"; this is the
    # one torch.library's own tests use.
    has_kernel = getattr(torch._C, "_dispatch_has_kernel_for_dispatch_key", None)
    return has_kernel is None or has_kernel(CUSTOM_OP, "CUDA")


def _cuda_problem(device: torch.device):
    if not torch.backends.cuda.is_built():
        return f"this torch ({torch.__version__}) is a CPU-only build; use cpu, or install a CUDA build"
    count = torch.cuda.device_count()
    if count == 0:
        return "no CUDA GPU is visible"
    if device.index is not None and device.index >= count:
        return f"there are {count} CUDA device(s): cuda:0 .. cuda:{count - 1}"
    if not _has_cuda_kernels():
        return "crl's C++ extension was built without its CUDA kernels (rebuild on a machine with nvcc)"
    return None


def _problem(device: torch.device):
    if device.type == "cpu":
        return None
    if device.type == "cuda":
        return _cuda_problem(device)
    if device.type == "mps":
        available = torch.backends.mps.is_available()
    else:  # xpu, ...: the backends that have a torch.<type>.is_available(); meta has none
        is_available = getattr(getattr(torch, device.type, None), "is_available", None)
        available = is_available is not None and is_available()
    return None if available else f"no {device.type} device is available here"


def resolve_device(name, argument: str = "device") -> torch.device:
    """'cpu', 'cuda', 'cuda:1', 'mps', ... (or a torch.device) -> torch.device that can run the
    model here; ValueError naming `argument` otherwise."""
    try:
        device = name if isinstance(name, torch.device) else torch.device(name)
    except (RuntimeError, TypeError):
        raise ValueError(f"{argument} {name}: not a torch device name (e.g. cpu, cuda, cuda:1, "
                         f"mps)") from None
    problem = _problem(device)
    if problem:
        raise ValueError(f"{argument} {name}: {problem}")
    return device


def cpu_has_native_bf16() -> bool:
    """Whether oneDNN runs bfloat16 natively on this CPU (AVX-512 BF16 or AMX)."""
    return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def bf16_emulation_warning(device) -> str:
    """A one-line warning when bfloat16 autocast would run on a CPU without bfloat16
    instructions (AVX-512 BF16 or AMX), where oneDNN emulates it: several times slower than
    float32 there, not faster. Empty where bfloat16 is native or the device is not a CPU."""
    device = device if isinstance(device, torch.device) else torch.device(device)
    if device.type != "cpu" or cpu_has_native_bf16():
        return ""
    return (f"warning: --bf16 on a CPU without bfloat16 instructions "
            f"({torch.backends.cpu.get_cpu_capability()}): it is emulated here and slower than "
            f"float32; leave --bf16 out")
