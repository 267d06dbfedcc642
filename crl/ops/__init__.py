"""CRL's three custom layers as torch ops (`torch.ops.crl.*`) with Python wrappers.

Importing this package loads the C++ extension. Semantics: docs/conventions.md §2; docs: docs/ops.md.
"""

from crl.ops import _extension  # noqa: F401  (registers torch.ops.crl.*)
from crl.ops.correlation1d import Correlation1D, correlation1d  # noqa: F401
from crl.ops.downsample import Downsample, downsample  # noqa: F401
from crl.ops.warp import Warp, warp  # noqa: F401
