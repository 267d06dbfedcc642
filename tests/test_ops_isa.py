"""torch.ops.crl._cpu_isa(): the CPU vector path the kernels run (csrc/cpu/isa.h)."""

import torch

import crl.ops  # noqa: F401  (registers torch.ops.crl.*)

from fresh_process import output_of
from isa_paths import ISA_PATHS


def _isa_under(forced: str) -> str:
    return output_of("import torch, crl.ops; print(torch.ops.crl._cpu_isa())",
                     {"CRL_CPU_ISA": forced})


def test_cpu_isa_is_one_of_the_paths():
    assert torch.ops.crl._cpu_isa() in ISA_PATHS


def test_crl_cpu_isa_forces_the_baseline_path():
    assert _isa_under("default") == "default"


def test_an_unknown_choice_keeps_the_best_path():
    best = _isa_under("")
    assert best in ISA_PATHS and _isa_under("sse9") == best
