"""The CPU line every benchmark prints: the model name and the instruction sets it has."""

import torch

from crl.bench import machine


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
