"""Z-buffered rendering of a layered scene into both views, with exact GT.

Each layer is rendered into each view from its own geometry (a per-layer forward
warp): a left pixel x shows the surface point at x; a right pixel x_r shows the point
whose left-view position x solves x - d(x) = x_r, which is closed-form for a plane and a
converging fixed-point iteration for a curved layer.
The nearest surface (largest disparity) wins per pixel. The left view's disparity is
the winning plane's exact value; a left pixel is occluded when its match x - d falls
outside the right image or onto a nearer surface there.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from crl.data.synthetic.scene import Layer

_DEPTH_EPS = 1e-3  # disparity margin for "nearer"; planes that touch do not occlude each other


@dataclasses.dataclass
class Rendering:
    """H x W x 3 float32 views in [0, 1], left/right disparity (float32 H x W), left occlusion (bool)."""

    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray
    right_disparity: np.ndarray
    occluded: np.ndarray


def _left_window(layer: Layer, width: int):
    return layer.y0, layer.y1, max(layer.x0, 0), min(layer.x1, width)


def _right_window(layer: Layer, width: int):
    xs = np.array([layer.x0, layer.x1, layer.x0, layer.x1], dtype=np.float64)
    ys = np.array([layer.y0, layer.y0, layer.y1, layer.y1], dtype=np.float64)
    # x - plane is affine, so its extremes are at the corners; a bulge takes up to `bulge` off.
    seen_at = xs - layer.plane(xs, ys)
    return (
        layer.y0,
        layer.y1,
        max(int(np.floor(seen_at.min() - layer.bulge)), 0),
        min(int(np.ceil(seen_at.max())) + 1, width),
    )


def _render_view(layers: list[Layer], height: int, width: int, view: str):
    colour = np.zeros((height, width, 3), np.float32)
    depth = np.full((height, width), -np.inf, np.float32)
    owner = np.full((height, width), -1, np.int16)
    for index, layer in enumerate(layers):
        top, bottom, start, stop = (_left_window if view == "left" else _right_window)(layer, width)
        if stop <= start or bottom <= top:
            continue
        ys = np.arange(top, bottom, dtype=np.float32)[:, None]
        xs = np.arange(start, stop, dtype=np.float32)[None, :]
        source = (
            np.broadcast_to(xs, (bottom - top, stop - start)) if view == "left" else layer.source_x(xs, ys)
        )
        disparity = layer.disparity(source, ys)
        covered = layer.contains(source, ys) & (source >= layer.x0) & (source < layer.x1)
        nearer = covered & (disparity > depth[top:bottom, start:stop])
        if not nearer.any():
            continue
        if view == "left":
            texels = layer.texture[top - layer.y0 : bottom - layer.y0, start - layer.x0 : stop - layer.x0]
        else:
            map_x = (source - layer.x0).astype(np.float32)
            map_y = np.broadcast_to(ys - layer.y0, source.shape).astype(np.float32)
            texels = cv2.remap(layer.texture, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        np.copyto(colour[top:bottom, start:stop], texels, where=nearer[:, :, None])
        np.copyto(depth[top:bottom, start:stop], disparity, where=nearer)
        owner[top:bottom, start:stop][nearer] = index
    return colour, depth, owner


def _occlusion(layers: list[Layer], disparity: np.ndarray, owner: np.ndarray) -> np.ndarray:
    height, width = disparity.shape
    xs = np.arange(width, dtype=np.float32)[None, :]
    matched_x = xs - disparity
    occluded = matched_x < 0.0
    for index, layer in enumerate(layers):
        top, bottom, seen_start, seen_stop = _right_window(layer, width)
        if seen_stop <= seen_start:
            continue
        # Left pixels whose match x - d can land in the layer's right-view columns.
        start = seen_start
        stop = min(width, seen_stop + int(np.ceil(disparity[top:bottom].max())) + 1)
        ys = np.arange(top, bottom, dtype=np.float32)[:, None]
        seen_x = matched_x[top:bottom, start:stop]
        source = layer.source_x(seen_x, ys)
        blocks = (
            (owner[top:bottom, start:stop] != index)
            & (source >= layer.x0)
            & (source < layer.x1)
            & layer.contains(source, ys)
            & (layer.disparity(source, ys) > disparity[top:bottom, start:stop] + _DEPTH_EPS)
        )
        occluded[top:bottom, start:stop] |= blocks
    return occluded


def render(layers: list[Layer], height: int, width: int) -> Rendering:
    """Renders both views of `layers` (layers[0] must cover the whole left view)."""
    left, disparity, owner = _render_view(layers, height, width, "left")
    if (owner < 0).any():
        raise ValueError("render: layers[0] must be a background covering the whole view")
    right, right_disparity, _ = _render_view(layers, height, width, "right")
    return Rendering(left, right, disparity, right_disparity, _occlusion(layers, disparity, owner))


# A lens's blur, px (Gaussian sigma): a real camera's optics and sensor spread every edge
# over a pixel or two, where the renderer's point samples give staircase edges that
# are crisp in the left view and interpolated (softer) in the right one.
LENS_SIGMA = (0.4, 1.0)


def blur_views(rendering: Rendering, sigma: float) -> Rendering:
    """Both views seen through the same Gaussian lens blur of `sigma` px; the disparities and
    the occlusion mask are the scene's, unchanged."""
    left = cv2.GaussianBlur(rendering.left, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)
    right = cv2.GaussianBlur(rendering.right, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)
    return dataclasses.replace(rendering, left=left, right=right)
