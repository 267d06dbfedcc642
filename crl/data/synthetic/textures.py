"""Random surface textures for the synthetic FlyingThings3D-like generator.

FlyingThings3D textures its objects with photos and procedural patterns (Mayer et al.
2016, Sec. 3); here each surface gets one of: multi-scale (fractal) noise, stripes or
checkers (repetitive -> ambiguous matches), a patch of a natural photo bundled with
scikit-image, a flat colour (textureless -> ill-posed), or a mixture. All are
vectorised numpy / OpenCV; every draw comes from the numpy Generator passed in.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

# Photos scikit-image ships inside the wheel (no download), colour ones first.
_PHOTO_NAMES = (
    "astronaut",
    "chelsea",
    "coffee",
    "rocket",
    "hubble_deep_field",
    "retina",
    "camera",
    "brick",
    "grass",
    "gravel",
    "coins",
    "moon",
    "page",
    "text",
)


@functools.lru_cache(maxsize=1)
def natural_photos() -> tuple[np.ndarray, ...]:
    """The bundled photos as float32 H x W x 3 arrays in [0, 1] (loaded once per process)."""
    import skimage.data

    photos = []
    for name in _PHOTO_NAMES:
        image = np.asarray(getattr(skimage.data, name)(), dtype=np.float32) / 255.0
        if image.ndim == 2:
            image = np.repeat(image[:, :, None], 3, axis=2)
        photos.append(np.ascontiguousarray(image[:, :, :3]))
    return tuple(photos)


def _random_colour(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.0, 1.0, size=3).astype(np.float32)


def fractal_noise(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Octaves of Gaussian noise, each twice as fine and `persistence` as strong as the last,
    colour-mixed, H x W x 3 in [0, 1].

    Built as a pyramid -- upsample the running sum 2x, add the next octave -- so only the
    last step works at full resolution.
    """
    coarsest = rng.uniform(2.0, 64.0)  # pixels per grid cell of the coarsest octave
    octaves = int(rng.integers(2, 6))
    persistence = np.float32(rng.uniform(0.35, 0.8))
    finest = max(coarsest / 2 ** (octaves - 1), 2.0)  # finer than 2 px would only alias
    total = None
    for octave in range(octaves):
        cell = finest * 2 ** (octaves - 1 - octave)
        size = (int(height / cell) + 2, int(width / cell) + 2)
        noise = rng.standard_normal((*size, 3), dtype=np.float32) * persistence**octave
        total = (
            noise if total is None else cv2.resize(total, size[::-1], interpolation=cv2.INTER_LINEAR) + noise
        )
    total = cv2.resize(total, (width, height), interpolation=cv2.INTER_CUBIC)
    colour_mix = rng.uniform(-1.0, 1.0, size=(3, 3)).astype(np.float32)
    mixed = cv2.transform(total, colour_mix)
    return _normalise_channels(mixed)


def _normalise_channels(image: np.ndarray) -> np.ndarray:
    """Stretches each channel to [0, 1] (cv2.minMaxLoc: numpy's strided min/max is slow here)."""
    extremes = [cv2.minMaxLoc(channel)[:2] for channel in cv2.split(image)]
    low = np.array([e[0] for e in extremes], np.float32)
    span = np.array([max(e[1] - e[0], 1e-6) for e in extremes], np.float32)
    return (image - low) / span


def stripes(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Oriented sinusoidal or square-wave stripes between two colours (a repeated pattern)."""
    angle = rng.uniform(0.0, np.pi)
    period = rng.uniform(3.0, 40.0)
    along_x = np.arange(width, dtype=np.float32) * np.float32(2 * np.pi * np.cos(angle) / period)
    along_y = np.arange(height, dtype=np.float32) * np.float32(2 * np.pi * np.sin(angle) / period)
    wave = 0.5 + 0.5 * np.sin(along_y[:, None] + along_x[None, :])
    if rng.random() < 0.5:
        wave = (wave > 0.5).astype(np.float32)
    first, second = _random_colour(rng), _random_colour(rng)
    return first + wave[:, :, None] * (second - first)


def checkers(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A checkerboard of random cell size and two colours."""
    cell = int(rng.integers(4, 40))
    board = ((np.arange(height)[:, None] // cell + np.arange(width)[None, :] // cell) % 2).astype(np.float32)
    first, second = _random_colour(rng), _random_colour(rng)
    return first + board[:, :, None] * (second - first)


def photo_patch(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A random crop of a bundled photo at a random zoom, with shuffled, rescaled channels."""
    photos = natural_photos()
    photo = photos[int(rng.integers(len(photos)))]
    zoom = np.exp(rng.uniform(np.log(0.5), np.log(2.0)))
    crop_h = int(min(photo.shape[0], max(8, height / zoom)))
    crop_w = int(min(photo.shape[1], max(8, width / zoom)))
    top = int(rng.integers(photo.shape[0] - crop_h + 1))
    left = int(rng.integers(photo.shape[1] - crop_w + 1))
    patch = cv2.resize(
        photo[top : top + crop_h, left : left + crop_w], (width, height), interpolation=cv2.INTER_LINEAR
    )
    patch = patch[:, :, rng.permutation(3)]
    gain = rng.uniform(0.6, 1.2, size=3).astype(np.float32)
    return np.clip(patch * gain, 0.0, 1.0)


def flat(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """A uniform colour with a faint noise floor: a textureless surface."""
    noise = np.float32(0.004) * rng.standard_normal((height, width, 1), dtype=np.float32)
    return np.clip(_random_colour(rng) + noise, 0.0, 1.0)


def mixture(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Noise modulated by a pattern: structured texture with local variation."""
    pattern = (stripes if rng.random() < 0.5 else checkers)(rng, height, width)
    alpha = rng.uniform(0.3, 0.7)
    return alpha * fractal_noise(rng, height, width) + (1 - alpha) * pattern


_KINDS = (fractal_noise, photo_patch, stripes, checkers, flat, mixture)
_WEIGHTS = np.array([0.3, 0.3, 0.12, 0.05, 0.1, 0.13])


def surface_grain(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """Fine grey grain of a random strength (0.02 to 0.10), zero-mean, H x W x 1.

    Real surfaces carry detail down to the pixel (paper, fabric, rough paint) where the
    generator's smooth noise and zoomed photos leave gradients under 2 grey levels; added
    to a texture, it moves with the surface, so it is something to match on. White noise
    blurred to about 1.5 px: the right view samples the texture between texels, and
    per-texel noise would come out smoothed there and crisp in the left view.
    """
    strength = np.float32(rng.uniform(0.02, 0.10))
    noise = rng.standard_normal((height, width), dtype=np.float32)
    noise = cv2.GaussianBlur(noise, (0, 0), sigmaX=0.75)
    return (strength / max(float(noise.std()), 1e-6)) * noise[:, :, None]


_NOT_PHOTOS = tuple(kind for kind in _KINDS if kind is not photo_patch)
_NOT_PHOTO_WEIGHTS = np.array([w for kind, w in zip(_KINDS, _WEIGHTS) if kind is not photo_patch])


def _texture_kind(rng: np.random.Generator, photos: float | None):
    if photos is None:
        return _KINDS[int(rng.choice(len(_KINDS), p=_WEIGHTS / _WEIGHTS.sum()))]
    if rng.random() < photos:
        return photo_patch
    return _NOT_PHOTOS[int(rng.choice(len(_NOT_PHOTOS), p=_NOT_PHOTO_WEIGHTS / _NOT_PHOTO_WEIGHTS.sum()))]


def random_texture(
    rng: np.random.Generator, height: int, width: int, grain: float = 0.0, photos: float | None = None
) -> np.ndarray:
    """One texture of a randomly chosen kind, float32 H x W x 3 in [0, 1]; with probability
    `grain`, with surface grain on top.

    `photos`: the chance that the texture is a photo patch, the other kinds keeping their
    relative weights; None draws from the mixture's own weights (30% photos).
    """
    kind = _texture_kind(rng, photos)
    texture = kind(rng, height, width)
    # No draw at all without grain: those textures stay the ones without it.
    if grain > 0 and rng.random() < grain:
        texture = np.clip(texture + surface_grain(rng, height, width), 0.0, 1.0)
    return np.ascontiguousarray(texture, dtype=np.float32)
