#!/usr/bin/env bash
# Sets up .venv on a fresh machine: the CPU torch wheel first (so nothing pulls a
# CUDA build), then crl itself, built without isolation against that torch.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/pip install -q --disable-pip-version-check torch==2.13.0
.venv/bin/pip install -q --disable-pip-version-check setuptools wheel pybind11 ninja
.venv/bin/pip install -q --disable-pip-version-check --no-build-isolation -e ".[dev]"
