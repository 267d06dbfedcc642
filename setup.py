"""Builds the C++ extension `crl._C` (the ops in csrc/), with CUDA kernels when possible.

CPU sources: csrc/*.cpp and csrc/cpu/*.cpp. CUDA sources csrc/cuda/*.cu are added when torch
is a CUDA build and a toolkit is found (CUDA_HOME); set CRL_FORCE_CPU=1 to build CPU-only anyway.
Install:  pip install --no-build-isolation -e .
"""

import glob
import os

import torch
from setuptools import setup
from torch.utils.cpp_extension import CUDA_HOME, BuildExtension, CppExtension, CUDAExtension

ROOT = os.path.dirname(os.path.abspath(__file__))


def _sources(pattern):
    # Relative paths: setuptools rejects absolute source paths in editable builds.
    return sorted(os.path.relpath(p, ROOT) for p in glob.glob(os.path.join(ROOT, pattern)))


def _want_cuda():
    if os.environ.get("CRL_FORCE_CPU", "0") == "1":
        return False
    return torch.version.cuda is not None and CUDA_HOME is not None


def _extension():
    sources = _sources("csrc/*.cpp") + _sources("csrc/cpu/*.cpp")
    # -O3 plus OpenMP: at::parallel_for is header code that needs -fopenmp to go parallel,
    # and `#pragma omp simd` marks the inner loops for vectorisation. No -march=native: the
    # kernels pick AVX2/AVX-512 at run time (see csrc/cpu/isa.h). ISO -std disables FMA
    # contraction in GCC; the kernels want it.
    cxx_flags = ["-O3", "-fopenmp", "-ffp-contract=fast", "-Wno-psabi"]
    common = dict(
        name="crl._C",
        include_dirs=[os.path.join(ROOT, "csrc")],
        extra_link_args=["-fopenmp"],
        libraries=["gomp"],
    )
    if _want_cuda():
        return CUDAExtension(
            sources=sources + _sources("csrc/cuda/*.cu"),
            extra_compile_args={"cxx": cxx_flags + ["-DCRL_WITH_CUDA"], "nvcc": ["-O3"]},
            **common,
        )
    return CppExtension(sources=sources, extra_compile_args={"cxx": cxx_flags}, **common)


setup(
    ext_modules=[_extension()],
    cmdclass={"build_ext": BuildExtension.with_options(use_ninja=True)},
)
