"""crl.ops.device.resolve_device: every way a device can be unusable is one clear line."""

import pytest
import torch

from crl.ops import device as devices


def test_cpu_and_torch_devices_pass():
    assert devices.resolve_device("cpu") == torch.device("cpu")
    assert devices.resolve_device(torch.device("cpu", 0)) == torch.device("cpu", 0)


@pytest.mark.parametrize("name, message", [
    ("gpu7", "--device gpu7: not a torch device name (e.g. cpu, cuda, cuda:1, mps)"),
    ("", "--device : not a torch device name"),
    ("meta", "--device meta: no meta device is available here"),
])
def test_names_that_cannot_run_the_model(name, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        devices.resolve_device(name, "--device")


def test_mps_without_metal(monkeypatch):
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    with pytest.raises(ValueError, match="--device mps: no mps device is available here"):
        devices.resolve_device("mps", "--device")


@pytest.mark.parametrize("built, count, kernels, name, message", [
    (False, 0, True, "cuda", r"this torch \(.*\) is a CPU-only build; use cpu, or install a CUDA build"),
    (True, 0, True, "cuda", "no CUDA GPU is visible"),
    (True, 1, True, "cuda:3", r"there are 1 CUDA device\(s\): cuda:0 .. cuda:0"),
    (True, 2, False, "cuda:1", "crl's C\\+\\+ extension was built without its CUDA kernels"),
])
def test_cuda_problems(monkeypatch, built, count, kernels, name, message):
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: built)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: count)
    monkeypatch.setattr(devices, "_has_cuda_kernels", lambda: kernels)
    with pytest.raises(ValueError, match=f"--device {name}: {message}"):
        devices.resolve_device(name, "--device")


def test_a_usable_cuda_device_passes(monkeypatch):
    monkeypatch.setattr(torch.backends.cuda, "is_built", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(devices, "_has_cuda_kernels", lambda: True)
    assert devices.resolve_device("cuda:1") == torch.device("cuda", 1)


@pytest.mark.skipif(torch.backends.cuda.is_built(), reason="a CUDA build of torch")
def test_a_cpu_build_has_no_cuda_kernels():
    assert not devices._has_cuda_kernels()


def test_bf16_on_a_cpu_without_bfloat16_instructions_is_warned_about(monkeypatch):
    from crl.ops.device import bf16_emulation_warning

    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: False)
    assert "emulated" in bf16_emulation_warning("cpu")
    assert bf16_emulation_warning("cuda") == ""
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True)
    assert bf16_emulation_warning(torch.device("cpu")) == ""
