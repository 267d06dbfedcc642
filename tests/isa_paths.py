"""Running a check under each CPU vector path of the ops.

CRL_CPU_ISA picks the kernels' vector path when crl._C first runs one (csrc/cpu/isa.h), so
each path needs a fresh interpreter: the script runs in a subprocess, which first checks
with torch.ops.crl._cpu_isa() that the forced path is the one in use. A path the CPU lacks
(the kernels would fall back to the best one it has) skips the test and says so.
"""

import pytest

from fresh_process import run_python

ISA_PATHS = ("default", "avx2", "avx512")

# Exit status of the subprocess when the CPU lacks the forced path.
_LACKS_ISA = 77


def run_under_isa(script: str, isa: str, timeout: float = 120) -> None:
    """Runs `script` with CRL_CPU_ISA=isa in a fresh interpreter; fails on its failure."""
    prelude = (
        "import sys, torch, crl.ops\n"
        f"if torch.ops.crl._cpu_isa() != {isa!r}:\n"
        "    print(torch.ops.crl._cpu_isa())\n"
        f"    sys.exit({_LACKS_ISA})\n")
    done = run_python(prelude + script, {"CRL_CPU_ISA": isa}, timeout)
    if done.returncode == _LACKS_ISA:
        pytest.skip(f"this CPU lacks the {isa} path (the kernels run {done.stdout.strip()})")
    assert done.returncode == 0, f"CRL_CPU_ISA={isa}:\n{done.stderr}"
