"""The machine a benchmark ran on: the CPU in one line (its model name, the instruction sets
that decide the kernels: AVX2, AVX-512, its BF16 extension, AMX; the threads torch uses) and
its measured GEMM peaks. Machines differ from run to run, so every benchmark prints these
beside its figures and states its rates as a share of the peak of the precision it used."""

import platform
from dataclasses import dataclass
from typing import Optional

import torch

from crl.bench.common import median_ms

# /proc/cpuinfo flag -> the name printed, in the order printed.
INSTRUCTION_SETS = {"avx2": "AVX2", "avx512f": "AVX-512", "avx512_bf16": "AVX-512 BF16",
                    "amx_bf16": "AMX-BF16"}


def cpu_model_and_flags():
    """(model name, set of flags) from /proc/cpuinfo; the platform's processor string and no
    flags where that file does not exist."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            text = handle.read()
    except OSError:
        return platform.processor() or "unknown CPU", set()
    model, flags = "unknown CPU", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and model == "unknown CPU":
            model = value.strip()
        elif key.strip() == "flags" and not flags:
            flags = set(value.split())
    return model, flags


def describe_cpu() -> str:
    """'AMD EPYC (AVX2, AVX-512, AVX-512 BF16), 2 threads'."""
    model, flags = cpu_model_and_flags()
    sets = [name for flag, name in INSTRUCTION_SETS.items() if flag in flags] or ["no AVX2"]
    return f"{model} ({', '.join(sets)}), {torch.get_num_threads()} threads"


def has_native_bf16(flags) -> bool:
    """Whether the CPU multiplies bfloat16 in hardware (AVX-512 BF16 or AMX). Elsewhere torch
    emulates it and bfloat16 runs slower than float32."""
    return bool({"avx512_bf16", "amx_bf16"} & set(flags))


@dataclass
class Peaks:
    """The machine's multiply-accumulate peaks, measured: a large float32 GEMM, and a large
    bfloat16 one where the CPU has native bfloat16 (None elsewhere)."""

    fp32_gmacs: float
    bf16_gmacs: Optional[float]

    def of(self, bf16: bool) -> Optional[float]:
        """The peak of the precision a benchmark ran in."""
        return self.bf16_gmacs if bf16 else self.fp32_gmacs

    def percent(self, gmac_per_s: float, bf16: bool) -> Optional[float]:
        """`gmac_per_s` as a share (%) of the peak of its precision; None without a peak."""
        peak = self.of(bf16)
        return None if peak is None else 100 * gmac_per_s / peak

    def share(self, gmac_per_s: float, bf16: bool) -> str:
        """'64% of the bf16 peak', or 'no bf16 peak (emulated)'."""
        percent = self.percent(gmac_per_s, bf16)
        if percent is None:
            return "no bf16 peak (emulated)"
        return f"{percent:.0f}% of the {'bf16' if bf16 else 'fp32'} peak"

    def describe(self) -> str:
        bf16 = (f"bf16 GEMM {self.bf16_gmacs:.0f} GMAC/s" if self.bf16_gmacs is not None
                else "bf16 emulated (no peak)")
        return f"peak: fp32 sgemm {self.fp32_gmacs:.0f} GMAC/s, {bf16}"


def measure_peaks(size: int = 2048, fp32_gmacs: Optional[float] = None) -> Peaks:
    """Peaks from the median of repeated size x size GEMMs (size^3 MACs each); `fp32_gmacs`
    when the sgemm was already measured (crl.bench.common.measure_roofline's, halved)."""
    def gemm_gmacs(dtype):
        a, b = torch.randn(size, size).to(dtype), torch.randn(size, size).to(dtype)
        out = torch.empty(size, size, dtype=dtype)
        return size ** 3 / (median_ms(lambda: torch.mm(a, b, out=out), repeats=7) * 1e-3) / 1e9

    _, flags = cpu_model_and_flags()
    bf16 = gemm_gmacs(torch.bfloat16) if has_native_bf16(flags) else None
    return Peaks(fp32_gmacs=fp32_gmacs or gemm_gmacs(torch.float32), bf16_gmacs=bf16)
