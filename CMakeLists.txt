# Builds crl's ops into a shared library for C++ / libtorch users, loadable from Python with
# torch.ops.load_library("build/libcrl_ops.so"). The ops' tests are the pytest suite (tests/),
# which runs them through the Python extension built from the same sources.
#   cmake -S . -B build -DCMAKE_PREFIX_PATH="$(python -c 'import torch; print(torch.utils.cmake_prefix_path)')"
#   cmake --build build -j2
# The Python module stub csrc/module.cpp is left out: this library needs no Python.
cmake_minimum_required(VERSION 3.18)
project(crl_ops LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_CXX_FLAGS_RELEASE "-O3")
# FMA contraction (ISO -std turns it off in GCC) and no notes about the ABI of the vector
# helpers, which are always inlined (csrc/cpu/band_block.h).
add_compile_options("$<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=fast;-Wno-psabi>")

option(CRL_WITH_CUDA "Build the CUDA kernels in csrc/cuda" OFF)
if(CRL_WITH_CUDA)
  enable_language(CUDA)
endif()

find_package(Torch REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)

file(GLOB CRL_SOURCES CONFIGURE_DEPENDS csrc/*.cpp csrc/cpu/*.cpp)
list(FILTER CRL_SOURCES EXCLUDE REGEX ".*/csrc/module\\.cpp$")
if(CRL_WITH_CUDA)
  file(GLOB CRL_CUDA_SOURCES CONFIGURE_DEPENDS csrc/cuda/*.cu)
  list(APPEND CRL_SOURCES ${CRL_CUDA_SOURCES})
endif()

add_library(crl_ops SHARED ${CRL_SOURCES})
target_include_directories(crl_ops PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/csrc)
target_link_libraries(crl_ops PUBLIC ${TORCH_LIBRARIES} OpenMP::OpenMP_CXX)
if(CRL_WITH_CUDA)
  target_compile_definitions(crl_ops PUBLIC CRL_WITH_CUDA)
endif()
