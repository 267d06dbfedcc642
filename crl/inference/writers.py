"""Writing a predicted disparity map in the formats users ask for.

    pfm    float32 PFM (the SceneFlow / Middlebury format), <stem>.pfm
    png16  KITTI 16-bit PNG (disparity x 256, 0 = invalid), <stem>.png
    npy    float32 numpy array H x W, <stem>.npy
    color  a colourised PNG for looking at, <stem>_color.png
With a calibration, also <stem>_depth.pfm (depth in the baseline's unit) and <stem>.ply
(a coloured point cloud of the left view). A confidence map goes to <stem>_confidence.png
(8-bit grey, 255 = 1) and <stem>_confidence.npy (float32 in [0, 1]).
"""

from pathlib import Path

import numpy as np
import torch

from crl.data.images import write_rgb
from crl.data.kitti_png import write_kitti_disparity
from crl.data.pfm import write_pfm
from crl.inference.pointcloud import depth_to_points, disparity_to_depth, write_ply
from crl.metrics.visualize import colourise_disparity

# format name -> (file name ending, writer(path, H x W float32 disparity))
WRITERS = {
    "pfm": (".pfm", write_pfm),
    "png16": (".png", write_kitti_disparity),
    "npy": (".npy", np.save),
    "color": ("_color.png", lambda path, values: write_rgb(path, colourise_disparity(
        torch.from_numpy(values)))),
}
FORMATS = tuple(WRITERS)


def parse_formats(text):
    """'pfm,color' -> ('pfm', 'color'); unknown names are an error listing the known ones."""
    formats = tuple(name.strip() for name in text.split(",") if name.strip())
    unknown = [name for name in formats if name not in WRITERS]
    if unknown or not formats:
        raise ValueError(f"--format: unknown {unknown or 'empty list'}; choose from {', '.join(FORMATS)}")
    return formats


def write_disparity(stem, disparity, formats, left_rgb=None, calib=None):
    """stem: output path without ending; disparity: 1 x H x W tensor; left_rgb: H x W x 3
    uint8 (the point cloud's colours); calib: a StereoCalibration or None.
    Returns the paths written."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    values = disparity.detach().float().cpu().reshape(disparity.shape[-2:]).numpy()
    written = []
    for name in formats:
        ending, writer = WRITERS[name]
        written.append(stem.with_name(stem.name + ending))
        writer(written[-1], values)
    if calib is not None:
        depth = disparity_to_depth(values, calib)
        written.append(stem.with_name(stem.name + "_depth.pfm"))
        write_pfm(written[-1], depth)
        points, valid = depth_to_points(depth, calib)
        colors = left_rgb[valid] if left_rgb is not None else np.full_like(points, 255, np.uint8)
        written.append(stem.with_name(stem.name + ".ply"))
        write_ply(written[-1], points, colors)
    return written


def write_confidence(stem, confidence):
    """confidence: 1 x H x W in [0, 1] -> <stem>_confidence.png and .npy; returns the paths."""
    import cv2

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    values = confidence.detach().float().cpu().reshape(confidence.shape[-2:]).numpy()
    image, array = (stem.with_name(stem.name + "_confidence" + ending) for ending in (".png", ".npy"))
    if not cv2.imwrite(str(image), np.round(values.clip(0, 1) * 255).astype(np.uint8)):
        raise OSError(f"{image}: could not be written")
    np.save(array, values.astype(np.float32))
    return [image, array]
