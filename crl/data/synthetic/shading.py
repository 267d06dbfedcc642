"""Lambertian shading of a curved synthetic surface, baked into its texture.

A matte surface's brightness depends on its normal and the light, not on the viewpoint, so
shading the texture (which is attached to the surface) shades both views alike and the
views still match exactly. The normal follows from the disparity: with Z = f B / d, the
depth slope is dZ/dX = -(f / d) dd/dx, so a surface's normal is along
(-(f / d) dd/dx, -(f / d) dd/dy, -1) with the camera looking down +Z.
"""

from __future__ import annotations

import numpy as np


def shade(layer, light: np.ndarray, focal: float) -> np.ndarray:
    """`layer`'s texture lit by `light` (lx, ly, lz, ambient; see `random_light`): each texel
    times ambient + (1 - ambient) max(0, n . l), for the surface normal n at it.

    `focal` (px) scales disparity slopes to depth slopes; the layer's own disparity gives
    the rest.
    """
    ys, xs = np.mgrid[layer.y0 : layer.y1, layer.x0 : layer.x1].astype(np.float64)
    disparity = layer.disparity(xs, ys)
    slope_y, slope_x = np.gradient(disparity)
    scale = -focal / np.maximum(disparity, 1e-3)
    normal = np.stack([scale * slope_x, scale * slope_y, -np.ones_like(disparity)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    ambient = float(light[3])
    brightness = ambient + (1.0 - ambient) * np.maximum(normal @ light[:3], 0.0)
    return (layer.texture * brightness[:, :, None].astype(np.float32)).astype(np.float32)
