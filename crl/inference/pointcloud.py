"""Depth and coloured point clouds from a disparity map and a rectified calibration.

For a rectified pair, depth Z = f * B / (d + doffs), with f the focal length in
pixels, B the baseline and doffs the x-difference of the principal points
(Middlebury's calib.txt; zero for KITTI). X and Y follow from the pinhole model.
"""

import os

import numpy as np

# Defined beside the calib.txt reader in crl.data; re-exported for the callers of these functions.
from crl.data.calibration import StereoCalibration

__all__ = ["StereoCalibration", "depth_to_points", "disparity_to_depth", "write_ply"]


def disparity_to_depth(disparity, calib):
    """disparity: H x W array (NaN / <= -doffs invalid) -> depth H x W, NaN where invalid."""
    disparity = np.asarray(disparity, np.float64)
    denominator = disparity + calib.doffs
    depth = np.full(disparity.shape, np.nan)
    valid = np.isfinite(denominator) & (denominator > 0)
    depth[valid] = calib.focal * calib.baseline / denominator[valid]
    return depth.astype(np.float32)


def depth_to_points(depth, calib):
    """depth: H x W -> (points M x 3, valid mask H x W) in camera coordinates of the left view."""
    height, width = depth.shape
    cx = (width - 1) / 2 if calib.cx is None else calib.cx
    cy = (height - 1) / 2 if calib.cy is None else calib.cy
    ys, xs = np.mgrid[0:height, 0:width]
    valid = np.isfinite(depth)
    z = depth[valid]
    x = (xs[valid] - cx) * z / calib.focal
    y = (ys[valid] - cy) * z / calib.focal
    return np.stack([x, y, z], axis=1).astype(np.float32), valid


def write_ply(path, points, colors):
    """Binary little-endian PLY with float xyz and uchar rgb per vertex, written atomically."""
    points = np.ascontiguousarray(points, np.float32)
    colors = np.ascontiguousarray(colors, np.uint8)
    if points.ndim != 2 or points.shape[1] != 3 or colors.shape != points.shape:
        raise ValueError(f"points and colors must both be M x 3, got {points.shape} and {colors.shape}")
    vertex = np.empty(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                          ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    vertex["x"], vertex["y"], vertex["z"] = points.T
    vertex["red"], vertex["green"], vertex["blue"] = colors.T
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {len(points)}\n"
              "property float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    tmp = f"{os.fspath(path)}.tmp{os.getpid()}"
    with open(tmp, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(vertex.tobytes())
    os.replace(tmp, path)
