"""The machine lines every benchmark prints: the CPU model and its instruction sets, the\nmeasured GEMM peaks, and the MACs a rate is counted from."""

from pathlib import Path

import pytest
import torch

from crl.bench import machine

ROOT = Path(__file__).resolve().parents[1]


def test_describe_cpu_names_the_model_the_instruction_sets_and_the_threads(monkeypatch):
    monkeypatch.setattr(machine, "cpu_model_and_flags",
                        lambda: ("Test CPU 9000", {"fpu", "avx2", "avx512f", "avx512_bf16"}))
    line = machine.describe_cpu()
    assert line == f"Test CPU 9000 (AVX2, AVX-512, AVX-512 BF16), {torch.get_num_threads()} threads"
    monkeypatch.setattr(machine, "cpu_model_and_flags", lambda: ("Old CPU", {"sse2"}))
    assert machine.describe_cpu().startswith("Old CPU (no AVX2), ")


def test_the_real_cpuinfo_is_read():
    model, flags = machine.cpu_model_and_flags()
    assert model and isinstance(flags, set)


def test_peaks_state_a_share_in_the_precision_used():
    peaks = machine.Peaks(fp32_gmacs=80.0, bf16_gmacs=320.0)
    assert peaks.share(40.0, bf16=False) == "50% of the fp32 peak"
    assert peaks.share(80.0, bf16=True) == "25% of the bf16 peak"
    emulated = machine.Peaks(fp32_gmacs=80.0, bf16_gmacs=None)
    assert emulated.of(True) is None and emulated.share(10.0, bf16=True) == "no bf16 peak (emulated)"
    assert "bf16 emulated" in emulated.describe() and "fp32 sgemm 80 GMAC/s" in emulated.describe()


def test_native_bf16_is_avx512_bf16_or_amx():
    assert machine.has_native_bf16({"avx2", "avx512_bf16"})
    assert machine.has_native_bf16({"amx_bf16"})
    assert not machine.has_native_bf16({"avx2", "avx512f"})


def test_measured_peaks_skip_bf16_where_it_is_emulated(monkeypatch):
    monkeypatch.setattr(machine, "cpu_model_and_flags", lambda: ("Old CPU", {"avx2"}))
    peaks = machine.measure_peaks(size=128)
    assert peaks.bf16_gmacs is None and peaks.fp32_gmacs > 0


def test_stage_macs_scale_to_the_shape_asked_for():
    from crl.bench.common import stage_macs
    from crl.net import build_net

    spec = ROOT / "prototxt" / "narrow" / "dispfulnet_w8.prototxt"
    built_small = build_net(spec, "TRAIN")  # 1 x 3 x 384 x 768
    built_here = build_net(spec, "TRAIN", {"left": (2, 3, 128, 256), "right": (2, 3, 128, 256),
                                           "disp_gt": (2, 1, 128, 256)})
    expected = sum(entry.macs for entry in built_here.setup_log)
    assert stage_macs(built_small, 2, 128, 256) == [pytest.approx(expected, rel=1e-9)]
