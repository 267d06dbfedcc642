"""Running a check under every CPU vector path of the ops.

CRL_CPU_ISA picks a kernel's vector path when crl._C loads (csrc/cpu/isa.h), so each path
needs a fresh interpreter: the script runs once per path in a subprocess.
"""

import os
import subprocess
import sys

ISA_PATHS = ("default", "avx2", "avx512")


def run_under_every_isa(script, isas=ISA_PATHS, timeout=120):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for isa in isas:
        env = dict(os.environ, CRL_CPU_ISA=isa, PYTHONPATH=root)
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                              text=True, timeout=timeout)
        assert done.returncode == 0, f"CRL_CPU_ISA={isa}:\n{done.stderr}"
