"""Random scene descriptions for the synthetic generator: textured layers.

A scene is a background plane, optionally a ground plane, plus objects. Each layer is a
surface seen in the left view: a shape (analytic, so membership can be evaluated at any real
coordinate), a disparity plane d(x, y) = d0 + gx (x - cx) + gy (y - cy) in left-view
pixels, optionally bulging toward the camera (a dome; a ring, a torus; a rectangle, a tube
along its long axis), and a texture attached to the surface. Because everything is analytic, the
right view and the exact ground truth follow from geometry alone (see
render.py), not from warping the left image.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from crl.data.synthetic.options import SceneOptions
from crl.data.synthetic.shading import shade
from crl.data.synthetic.textures import random_texture

SHAPES = ("ellipse", "rectangle", "blob", "ring")
_ANGLE_BINS = 2048  # blob outlines are tabulated per angle: the same table serves both views
_MAX_SLOPE = 0.15  # |gx| < 1 keeps x -> x - d(x) invertible; FlyingThings3D slants are mild
# A thin object's half width, px: a spoke, a pole, a frame tube, a shelf's edge. Real scenes
# are full of them and of the depth edges on both their sides; the net blurs them away.
_THIN_HALF_WIDTH = (0.75, 4.0)
# A curved object's focal length in view widths (a 53 degree field of view): a dome of
# radius r px at disparity d rises by up to d r / focal, as a sphere of that size would.
_FOCAL_WIDTHS = 1.0
# The largest |d disparity / dx| of a curved surface, slant and bulge together: below 1,
# x -> x - d(x) stays invertible (no surface hides part of itself), and at 0.5 the
# fixed-point solve of `Layer.source_x` halves its error every step.
_MAX_CURVED_SLOPE = 0.5
_SOURCE_STEPS = 40
# A ring's band, in units of its outer radius: from sqrt(0.3) (the hole) to 1. A curved
# ring is a torus (a tyre), highest along the band's middle.
_RING_INNER = float(np.sqrt(0.3))
_RING_MIDDLE, _RING_HALF_BAND = (1.0 + _RING_INNER) / 2, (1.0 - _RING_INNER) / 2


@dataclasses.dataclass
class Layer:
    """One planar surface. Coordinates are left-view pixels; `x0, y0` is the texture origin.

    `texture` is float32 (y1 - y0) x (x1 - x0) x 3 covering the layer's bounding box.
    """

    shape: str  # "plane" (background) or one of SHAPES
    d0: float
    gx: float
    gy: float
    x0: int
    y0: int
    x1: int
    y1: int
    texture: np.ndarray
    cx: float = 0.0
    cy: float = 0.0
    radius: float = 1.0  # half extent along the shape's own u axis
    aspect: float = 1.0  # half extent along v = aspect * radius
    angle: float = 0.0
    wobble: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(0)
    )  # blob: a_k of cos(k theta + p_k)
    phases: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    # Extra disparity toward the camera at the shape's centre (a rectangle: along its long
    # axis; a ring: along its band's middle), falling as 1 - t^2 to 0 at the outline, t the
    # distance from there in units of the half extent; 0 keeps the layer planar.
    bulge: float = 0.0

    def plane(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """The layer's plane d0 + gx (x - cx) + gy (y - cy) at left-view coordinates."""
        return self.d0 + self.gx * (xs - self.cx) + self.gy * (ys - self.cy)

    def disparity(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """The surface's disparity at left-view coordinates: the plane, plus the bulge."""
        if self.bulge == 0.0:
            return self.plane(xs, ys)
        return self.plane(xs, ys) + self.bulge * self._bulge_profile(xs, ys)

    def source_x(self, right_xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Left-view x of the surface point seen at right-view x: solves x - d(x, y) = x_r."""
        planar = (right_xs + self.d0 - self.gx * self.cx + self.gy * (ys - self.cy)) / (1.0 - self.gx)
        if self.bulge == 0.0:
            return planar
        if self.bulge_slope() + abs(self.gx) > _MAX_CURVED_SLOPE + 1e-9:
            raise ValueError(
                f"Layer.source_x: slant {self.gx:g} and bulge slope {self.bulge_slope():g} exceed "
                f"{_MAX_CURVED_SLOPE:g} px a px, where the right view's solve is not held to converge"
            )
        # x = x_r + d(x) is a contraction (|dd/dx| <= _MAX_CURVED_SLOPE), so iterating it from
        # the plane's solution converges to the one solution.
        xs = planar
        for _ in range(_SOURCE_STEPS):
            xs = right_xs + self.disparity(xs, ys)
        return xs

    def _shape_coordinates(self, xs: np.ndarray, ys: np.ndarray):
        """(u, v): left-view points in the shape's own axes, its half extents 1 along each."""
        cos, sin = np.cos(self.angle), np.sin(self.angle)
        u = ((xs - self.cx) * cos + (ys - self.cy) * sin) / self.radius
        v = (-(xs - self.cx) * sin + (ys - self.cy) * cos) / (self.radius * self.aspect)
        return u, v

    def _bulge_profile(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """1 - t^2 inside, 0 from the outline out (see `bulge`)."""
        u, v = self._shape_coordinates(xs, ys)
        if self.shape == "rectangle":
            t2 = v * v
        elif self.shape == "ring":
            t2 = ((np.sqrt(u * u + v * v) - _RING_MIDDLE) / _RING_HALF_BAND) ** 2
        else:
            t2 = u * u + v * v
        return np.maximum(1.0 - t2, 0.0)

    def bulge_extent(self) -> float:
        """The half extent, px, over which the bulge falls to 0: a sphere or a tube that size."""
        smaller = self.radius * min(1.0, self.aspect)
        return smaller * _RING_HALF_BAND if self.shape == "ring" else smaller

    def bulge_slope(self) -> float:
        """The bulge's largest |d disparity / dx| (or dy), px a px: 2 bulge / `bulge_extent`."""
        return 2.0 * self.bulge / self.bulge_extent()

    def contains(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Membership of left-view points in the shape (background: everything)."""
        if self.shape == "plane":
            return np.ones(np.broadcast(xs, ys).shape, dtype=bool)
        u, v = self._shape_coordinates(xs, ys)
        if self.shape == "rectangle":
            return (np.abs(u) <= 1.0) & (np.abs(v) <= 1.0)
        rho2 = u * u + v * v
        if self.shape == "ellipse":
            return rho2 <= 1.0
        if self.shape == "ring":
            return (rho2 <= 1.0) & (rho2 >= 0.3)
        bound = self._blob_bounds()[_angle_bin(u, v)]
        return rho2 <= bound

    def _blob_bounds(self) -> np.ndarray:
        """Squared radius of the blob outline, 1 + sum_k a_k cos(k theta + phase_k), per angle bin."""
        theta = np.linspace(-np.pi, np.pi, _ANGLE_BINS, dtype=np.float64)
        radius = 1.0 + sum(
            a * np.cos((k + 2) * theta + p)
            for k, (a, p) in enumerate(zip(self.wobble, self.phases, strict=True))
        )
        return (radius * radius).astype(np.float32)

    def extent(self) -> float:
        """A radius that bounds the shape around (cx, cy)."""
        return shape_extent(self.radius, self.aspect, self.wobble)


def shape_extent(radius: float, aspect: float, wobble: np.ndarray) -> float:
    """A radius that bounds a shape of the given half extents and blob wobble."""
    return radius * max(1.0, aspect) * (1.0 + float(np.sum(np.abs(wobble))))


def _angle_bin(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Index of the angle bin of (u, v), matching the table of `Layer._blob_bounds`."""
    scale = np.float32((_ANGLE_BINS - 1) / (2 * np.pi))
    return np.rint((np.arctan2(v, u) + np.float32(np.pi)) * scale).astype(np.intp)


def _plane_gradients(rng, box, d0, cx, cy, low, high):
    """Random slants, halved until d stays in [low, high] over the box corners."""
    gx, gy = rng.uniform(-_MAX_SLOPE, _MAX_SLOPE, size=2) * rng.uniform(0.0, 1.0)
    x0, y0, x1, y1 = box
    corners_x, corners_y = np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1])
    for _ in range(8):
        values = d0 + gx * (corners_x - cx) + gy * (corners_y - cy)
        if values.min() >= low and values.max() <= high:
            return float(gx), float(gy)
        gx, gy = gx / 2, gy / 2
    return 0.0, 0.0


def _right_margin(max_disparity: float) -> int:
    """Columns past the left view's right edge that the right view can see (up to max_disparity)."""
    return int(np.ceil(max_disparity)) + 2


def _background(rng, height, width, max_disparity, far: bool, texture_of) -> Layer:
    margin = _right_margin(max_disparity)
    box = (0, 0, width + margin, height)
    if far:
        # Sky, distant hills, a far wall: real scenes have whole regions at (nearly) zero
        # disparity, which a net that never saw them reads as a few pixels.
        d0 = rng.uniform(0.0, 1.0)
        gx, gy = _plane_gradients(rng, box, d0, width / 2, height / 2, 0.0, 2.0)
    else:
        d0 = rng.uniform(1.0, 0.35 * max_disparity)
        gx, gy = _plane_gradients(rng, box, d0, width / 2, height / 2, 0.5, 0.5 * max_disparity)
    texture = texture_of(rng, height, width + margin)
    return Layer("plane", d0, gx, gy, *box, texture=texture, cx=width / 2, cy=height / 2)


def _ground(rng, height, width, max_disparity, background: Layer, texture_of) -> Layer:
    """A floor or road: a plane from a horizon row to the bottom edge, nearer row by row.

    Real scenes stand on one (Middlebury's floors, KITTI's road): a surface whose disparity
    grows steeply downwards, which slanted objects of at most `_MAX_SLOPE` never show.
    """
    margin = _right_margin(max_disparity)
    horizon = int(rng.uniform(0.25, 0.75) * height)
    cx = width / 2
    at_horizon = float(background.disparity(np.array([cx]), np.array([float(horizon)]))[0])
    d0 = at_horizon + float(rng.uniform(0.0, 0.1)) * max_disparity
    bottom = float(rng.uniform(d0 + 0.1 * max_disparity, max_disparity))
    gy = (bottom - d0) / (height - horizon)  # the horizon is at most 3/4 of the way down
    # A slight roll of the camera tilts the horizon; none where it would leave [0, max].
    gx = float(rng.uniform(-0.02, 0.02))
    corners = d0 + gx * (np.array([0.0, width + margin]) - cx)
    if corners.min() < 0.0 or corners.max() + bottom - d0 > max_disparity:
        gx = 0.0
    texture = texture_of(rng, height - horizon, width + margin)
    return Layer("plane", d0, gx, gy, 0, horizon, width + margin, height, texture=texture, cx=cx, cy=horizon)


def _object(
    rng, height, width, max_disparity, floor, texture_of, bar: bool = False, curved: float = 0.0, light=None,
) -> Layer | None:
    """A random object; with `bar`, a thin bar (a rectangle `_THIN_HALF_WIDTH` px wide). With
    probability `curved` it bulges toward the camera and its texture is shaded by `light`."""
    shape = "rectangle" if bar else SHAPES[int(rng.integers(len(SHAPES)))]
    radius = float(np.exp(rng.uniform(np.log(0.03), np.log(0.3))) * width)
    if bar:
        aspect = min(float(rng.uniform(*_THIN_HALF_WIDTH)) / radius, 1.0)
    elif shape == "rectangle" and rng.random() < 0.3:
        aspect = float(rng.uniform(0.02, 0.2))
    else:
        aspect = float(rng.uniform(0.3, 1.0))
    wobble = rng.uniform(0.0, 0.12, size=4) if shape == "blob" else np.zeros(0)
    phases = rng.uniform(0.0, 2 * np.pi, size=wobble.size)
    d0 = float(rng.uniform(floor, max_disparity))
    cx = float(rng.uniform(-0.1 * width, 1.1 * width + d0))  # some objects stick out of the left view
    cy = float(rng.uniform(-0.1 * height, 1.1 * height))
    angle = float(rng.uniform(0, np.pi))
    reach = shape_extent(radius, aspect, wobble)
    x0, x1 = (
        max(int(np.floor(cx - reach)), 0),
        min(int(np.ceil(cx + reach)) + 1, width + _right_margin(max_disparity)),
    )
    y0, y1 = max(int(np.floor(cy - reach)), 0), min(int(np.ceil(cy + reach)) + 1, height)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    gx, gy = _plane_gradients(rng, (x0, y0, x1, y1), d0, cx, cy, 0.5, max_disparity)
    texture = texture_of(rng, y1 - y0, x1 - x0)
    layer = Layer(
        shape,
        d0,
        gx,
        gy,
        x0,
        y0,
        x1,
        y1,
        texture,
        cx=cx,
        cy=cy,
        radius=radius,
        aspect=aspect,
        angle=angle,
        wobble=wobble,
        phases=phases,
    )
    if curved > 0 and rng.random() < curved:  # no draw at 0: the scenes without curved objects
        _bulge(rng, layer, width, max_disparity)
        layer.texture = shade(layer, light, _FOCAL_WIDTHS * width)
    return layer


def _bulge(rng, layer: Layer, width: int, max_disparity: float) -> None:
    """Gives `layer` a random bulge: up to what a sphere of its size would show, held to
    `_MAX_CURVED_SLOPE` with the slant and to `max_disparity` at the peak."""
    extent = layer.bulge_extent()
    sphere = layer.d0 * extent / (_FOCAL_WIDTHS * width)
    invertible = (_MAX_CURVED_SLOPE - abs(layer.gx)) * extent / 2.0
    xs = np.array([layer.x0, layer.x1, layer.x0, layer.x1], dtype=np.float64)
    ys = np.array([layer.y0, layer.y0, layer.y1, layer.y1], dtype=np.float64)
    in_range = max_disparity - float(layer.plane(xs, ys).max())
    layer.bulge = float(max(min(rng.uniform(0.3, 1.0) * sphere, invertible, in_range), 0.0))


def random_light(rng: np.random.Generator) -> np.ndarray:
    """A light on the camera's side, up to 55 degrees off its axis, and an ambient share:
    (lx, ly, lz, ambient) with (lx, ly, lz) a unit vector toward the light."""
    direction = np.array([*rng.uniform(-1.0, 1.0, size=2), -1.0])
    return np.array([*(direction / np.linalg.norm(direction)), rng.uniform(0.3, 0.7)])


def random_scene(rng: np.random.Generator, options: SceneOptions) -> list[Layer]:
    """A background plane and a random number (within `options.num_objects`, inclusive) of
    objects, in `options.height` x `options.width` views.

    With probability `far_background` the background is far: disparity within [0, 2] px.
    Each surface's texture gets fine grain with probability `grain`. With probability
    `ground` a ground plane covers the view from a horizon row down. Each object brings a thin
    bar (1.5 to 8 px wide, drawn after all the objects, so the objects stay those of `thin=0`)
    with probability `thin`. Each surface is textured with a photo patch with probability
    `photos` (None: the texture mixture's own share, 30%). Each object (bars too) bulges toward
    the camera with probability `curved` (a dome; a rectangle, a tube), its texture shaded by
    one light for the whole scene.
    """
    height, width, max_disparity = options.height, options.width, options.max_disparity
    # No draw at all for a knob at 0: those scenes stay the ones without it.
    far = options.far_background > 0 and rng.random() < options.far_background
    texture_of = functools.partial(random_texture, grain=options.grain, photos=options.photos)
    background = _background(rng, height, width, max_disparity, far, texture_of)
    floor = float(background.disparity(np.array([0.0, width]), np.array([0.0, height])).min())
    surfaces = [background]
    if options.ground > 0 and rng.random() < options.ground:
        surfaces.append(_ground(rng, height, width, max_disparity, background, texture_of))
    low, high = options.num_objects
    count = int(rng.integers(low, high + 1))
    light = random_light(rng) if options.curved > 0 else None
    shape_of = functools.partial(_object, rng, height, width, max_disparity, floor, texture_of,
                                 curved=options.curved, light=light)
    objects = [shape_of() for _ in range(count)]
    bars = int(rng.binomial(count, options.thin)) if options.thin > 0 else 0
    objects += [shape_of(bar=True) for _ in range(bars)]
    return surfaces + [layer for layer in objects if layer is not None]
