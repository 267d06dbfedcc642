"""Autocast rule shared by the three ops: they run in float32 inside an autocast region.

Under torch.autocast a conv hands its successor a bfloat16 / float16 tensor, so Warp would
meet a float32 image beside a half-precision disparity, and refuse the mismatch. Like
grid_sample, the ops are cheap beside the convolutions and precision-sensitive (sub-pixel
positions, a mean over 128 channels), so they cast their floating inputs to float32 there;
gradients flow back through the casts. Outside autocast, dtypes are checked as before.
"""

import torch


def run_in_float32_under_autocast(op_name: str) -> None:
    """Registers the float32 autocast rule of `op_name` for every autocast device type."""
    for device_type in ("cpu", "cuda"):
        if torch.amp.is_autocast_available(device_type):
            torch.library.register_autocast(op_name, device_type, torch.float32)
