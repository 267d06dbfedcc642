"""Slow, obviously correct pure-PyTorch versions of the custom ops (tests and benchmarks only)."""

from .correlation1d import correlation1d
from .downsample import downsample
from .warp import warp
