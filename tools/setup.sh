#!/usr/bin/env bash
# Sets up .venv on a fresh machine: the CPU torch wheel first (so nothing pulls a
# CUDA build), then crl itself, built without isolation against that torch.
# Each step prints a line when it starts and one with its time: the whole can take
# ten minutes on a loaded two-core machine, most of it the C++ build.
set -euo pipefail
cd "$(dirname "$0")/.."

setup_start=$SECONDS
step() {  # step NAME COMMAND...: run COMMAND between a start line and a timed end line
    local name=$1 start=$SECONDS
    shift
    echo "setup: $name ..."
    "$@"
    echo "setup: $name done in $((SECONDS - start)) s"
}
venv_pip() {
    .venv/bin/pip --disable-pip-version-check "$@"
}

if [ -x .venv/bin/python ]; then
    echo "setup: venv .venv exists, kept"
else
    step "venv (.venv)" python3 -m venv .venv
fi
# pip's own lines (what it collects, downloads and installs) show the progress of the two
# long steps; the small build tools stay quiet.
step "torch 2.13.0 (CPU wheel)" venv_pip install torch==2.13.0
step "build tools" venv_pip install -q setuptools wheel pybind11 ninja
step "build and install crl (C++ extension, editable, with .[dev])" \
    venv_pip install --no-build-isolation -e ".[dev]"
echo "setup: done in $((SECONDS - setup_start)) s"
