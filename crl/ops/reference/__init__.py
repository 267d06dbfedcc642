"""Slow, obviously correct pure-PyTorch versions of the custom ops (tests and benchmarks only)."""

from .downsample import downsample
from .warp import warp
