"""The CPU a benchmark ran on, in one line: its model name, the instruction sets that decide
the kernels (AVX2, AVX-512, its BF16 extension, AMX) and the threads torch uses. Machines
differ from run to run, so every benchmark prints this beside its figures."""

import platform

import torch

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
