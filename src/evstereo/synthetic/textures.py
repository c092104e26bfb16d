"""Procedural textures: edges and fine structure at several scales, with weakly textured patches.

A texture is float32 (h, w) in [0, 1] on a grid of texels; the scene maps it to log intensity. Every
texture is one base pattern (smooth multi-scale noise, stripes, checkers, blobs or thin lines) plus
finer noise, so that no surface is exactly periodic, with its contrast lowered in random patches.
"""

from __future__ import annotations

import cv2
import numpy as np

from evstereo.synthetic import natural
from evstereo.synthetic.sections import TEXTURE_MODELS

PATTERNS = ("noise", "stripes", "checkers", "blobs", "lines")
# Periodic patterns are rarer: a surface that repeats is a hard case for matching, not the usual one.
PATTERN_PROBABILITIES = (0.3, 0.15, 0.15, 0.25, 0.15)
# Stripes and checkers are drawn on coordinates displaced by smooth noise of this many feature sizes,
# so that they are only locally periodic.
WARP_AMPLITUDE = 0.6
DETAIL_WEIGHT = 0.2
WEAK_REGION_CONTRAST = 0.15
# Blobs and lines are drawn at this many times the texel resolution, then area-averaged (anti-aliasing).
SUPERSAMPLING = 2


def make_texture(
    rng: np.random.Generator,
    height: int,
    width: int,
    scale_px: float,
    weak_region_fraction: float,
    pattern: str | None = None,
) -> np.ndarray:
    """A random texture of ``height`` x ``width`` texels whose features are about ``scale_px`` texels.

    Args:
        rng: the random source.
        scale_px: feature size: stripe width, checker cell, blob radius, noise correlation length.
        weak_region_fraction: fraction of the area whose contrast is reduced to 15 %.
        pattern: one of :data:`PATTERNS`; drawn with :data:`PATTERN_PROBABILITIES` when None.

    Returns:
        float32 (height, width) in [0, 1].
    """
    if pattern is None:
        pattern = PATTERNS[int(rng.choice(len(PATTERNS), p=PATTERN_PROBABILITIES))]
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    if height < 1 or width < 1 or not scale_px > 0:
        raise ValueError(f"texture size {height}x{width} and scale {scale_px} must be positive")
    base = _PATTERN_FUNCTIONS[pattern](rng, height, width, float(scale_px))
    detail = _to_unit_range(_fractal_noise(rng, height, width, max(1.0, scale_px / 2), octaves=2))
    texture = (1 - DETAIL_WEIGHT) * base + DETAIL_WEIGHT * detail
    if weak_region_fraction > 0:
        texture = _weaken_patches(rng, texture, scale_px, weak_region_fraction)
    return np.clip(texture, 0.0, 1.0).astype(np.float32)


def smooth_noise(rng: np.random.Generator, height: int, width: int, cell_px: float) -> np.ndarray:
    """Zero-mean, unit-variance noise correlated over about ``cell_px`` texels: float32 (height, width).

    Bicubic upsampling of a coarse grid of Gaussian values, cropped at a random offset.
    """
    cell = max(float(cell_px), 1.0)
    grid_h = int(np.ceil(height / cell)) + 4
    grid_w = int(np.ceil(width / cell)) + 4
    coarse = rng.standard_normal((grid_h, grid_w)).astype(np.float32)
    fine = cv2.resize(
        coarse, (int(round(grid_w * cell)), int(round(grid_h * cell))), interpolation=cv2.INTER_CUBIC
    )
    y0 = int(rng.integers(0, fine.shape[0] - height + 1))
    x0 = int(rng.integers(0, fine.shape[1] - width + 1))
    crop = fine[y0 : y0 + height, x0 : x0 + width]
    return (crop - crop.mean()) / max(float(crop.std()), 1e-6)


def _fractal_noise(rng, height, width, scale, octaves=4):
    total = np.zeros((height, width), np.float32)
    for octave in range(octaves):
        total += smooth_noise(rng, height, width, scale * 2**octave) / (octave + 1)
    return total


def _to_unit_range(values: np.ndarray) -> np.ndarray:
    low, high = np.percentile(values, [1, 99])
    return np.clip((values - low) / max(float(high - low), 1e-6), 0, 1).astype(np.float32)


def _warped_coordinates(rng, height, width, scale):
    """Texel coordinates rotated by a random angle and displaced by smooth noise: two float32 (h, w)."""
    angle = rng.uniform(0, np.pi)
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    u = xs * np.cos(angle) + ys * np.sin(angle)
    v = -xs * np.sin(angle) + ys * np.cos(angle)
    warp = WARP_AMPLITUDE * scale
    return (
        u + warp * smooth_noise(rng, height, width, 4 * scale),
        v + warp * smooth_noise(rng, height, width, 4 * scale),
    )


def _noise_pattern(rng, height, width, scale):
    return _to_unit_range(_fractal_noise(rng, height, width, scale))


def _stripes_pattern(rng, height, width, scale):
    u, _ = _warped_coordinates(rng, height, width, scale)
    sharpness = rng.uniform(1.0, 6.0)
    wave = np.sin(np.pi * u / scale + rng.uniform(0, 2 * np.pi))
    return 0.5 + 0.5 * np.tanh(sharpness * wave)


def _checkers_pattern(rng, height, width, scale):
    u, v = _warped_coordinates(rng, height, width, scale)
    sharpness = rng.uniform(2.0, 8.0)
    wave = np.sin(np.pi * u / scale + rng.uniform(0, 2 * np.pi)) * np.sin(
        np.pi * v / scale + rng.uniform(0, 2 * np.pi)
    )
    return 0.5 + 0.5 * np.tanh(sharpness * wave)


def _canvas(height, width, fill):
    return np.full((height * SUPERSAMPLING, width * SUPERSAMPLING), fill, np.float32)


def _downsample(canvas, height, width):
    return cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA)


def _blobs_pattern(rng, height, width, scale):
    canvas = _canvas(height, width, rng.uniform(0.3, 0.7))
    count = int(min(4000, max(4, height * width / (3.0 * scale**2))))
    s = SUPERSAMPLING
    for _ in range(count):
        centre = (int(rng.uniform(0, width) * s), int(rng.uniform(0, height) * s))
        axes = tuple(max(1, int(scale * s * rng.uniform(0.4, 1.6))) for _ in range(2))
        cv2.ellipse(canvas, centre, axes, rng.uniform(0, 180), 0, 360, float(rng.uniform(0, 1)), thickness=-1)
    return _downsample(canvas, height, width)


def _lines_pattern(rng, height, width, scale):
    background = 0.5 + 0.15 * smooth_noise(rng, height, width, 4 * scale)
    canvas = cv2.resize(
        background, (width * SUPERSAMPLING, height * SUPERSAMPLING), interpolation=cv2.INTER_LINEAR
    )
    count = int(min(4000, max(4, height * width / (6.0 * scale**2))))
    s = SUPERSAMPLING
    for _ in range(count):
        x0, y0 = rng.uniform(0, width), rng.uniform(0, height)
        length = scale * rng.uniform(2, 10)
        angle = rng.uniform(0, np.pi)
        x1, y1 = x0 + length * np.cos(angle), y0 + length * np.sin(angle)
        value = float(rng.choice([0.0, 1.0]) if rng.random() < 0.8 else rng.uniform(0, 1))
        cv2.line(canvas, (int(x0 * s), int(y0 * s)), (int(x1 * s), int(y1 * s)), value, thickness=s)
    return _downsample(canvas, height, width)


def _weaken_patches(rng, texture, scale, fraction):
    field = smooth_noise(rng, *texture.shape, 8 * scale)
    threshold = np.quantile(field, 1 - fraction)
    weak = np.clip((field - threshold) / 0.3 + 0.5, 0, 1)
    contrast = 1 - (1 - WEAK_REGION_CONTRAST) * weak
    return 0.5 + (texture - 0.5) * contrast


_PATTERN_FUNCTIONS = {
    "noise": _noise_pattern,
    "stripes": _stripes_pattern,
    "checkers": _checkers_pattern,
    "blobs": _blobs_pattern,
    "lines": _lines_pattern,
}


# Largest side of the base images a texture bank draws its crops from, and their feature size.
BANK_SIDE = 384
BANK_SCALE_PX = 3.0
# No texture grows beyond this many texels, nor this many on a side (its texel is enlarged instead).
MAX_TEXTURE_TEXELS = 2**18
MAX_TEXTURE_SIDE = 2048


class TextureBank:
    """The textures of one scene: a few base images per texture model, made once (weak regions
    included), from which every surface takes a turned, mirrored and rescaled crop (so that a scene
    of forty objects costs a few base images, and surfaces of one scene share materials as real
    scenes do).

    Args:
        rng: the scene's random source.
        appearance: the texture-model weights, contrasts and weak-texture settings.
        side: side of the base images (default :data:`BANK_SIDE`; small images need less).
    """

    def __init__(self, rng: np.random.Generator, appearance, side: int = BANK_SIDE):
        self._rng = rng
        self._appearance = appearance
        self._models = TEXTURE_MODELS
        weights = np.asarray(appearance.texture_models, np.float64)
        self._weights = weights / weights.sum()
        self._bases: dict[tuple[str, str | None], np.ndarray] = {}
        self._side = int(side)

    def _base(self, model: str, group: str | None) -> np.ndarray:
        key = (model, group if model == "photo" else None)
        if key not in self._bases:
            rng, side = self._rng, self._side
            if model == "pattern":
                image = make_texture(rng, side, side, BANK_SCALE_PX, 0.0)
            elif model == "dead_leaves":
                image = natural.dead_leaves(rng, side, side, BANK_SCALE_PX * 0.75, BANK_SCALE_PX * 25)
            elif model == "power_law":
                image = natural.power_law_noise(
                    rng, side, side, rng.uniform(*self._appearance.power_law_alpha)
                )
            else:
                image = natural.photo_texture(rng, side, side, BANK_SCALE_PX, group)
            fraction = self._appearance.weak_region_fraction
            if fraction > 0:
                image = _weaken_patches(rng, image, BANK_SCALE_PX, fraction)
            self._bases[key] = np.clip(image, 0.0, 1.0).astype(np.float32)
        return self._bases[key]

    def pattern(self, height: int, width: int, scale_px: float, group: str | None = None) -> np.ndarray:
        """A texture pattern in [0, 1], float32 (height, width), with features of about ``scale_px`` texels.

        ``group``: ``"ground"`` or ``"facade"`` makes photographs come from those that look like it.
        """
        rng = self._rng
        model = self._models[int(rng.choice(len(self._models), p=self._weights))]
        base = self._base(model, group)
        # The base's features are BANK_SCALE_PX texels: a crop of it scaled by zoom has them at scale_px.
        zoom = max(float(scale_px), 0.25) / BANK_SCALE_PX
        image = np.rot90(base, int(rng.integers(4)))
        if rng.random() < 0.5:
            image = image[::-1]
        need_h, need_w = int(np.ceil(height / zoom)) + 2, int(np.ceil(width / zoom)) + 2
        reps_h = -(-need_h // image.shape[0])
        reps_w = -(-need_w // image.shape[1])
        if reps_h > 1 or reps_w > 1:
            image = np.pad(image, ((0, image.shape[0] * reps_h), (0, image.shape[1] * reps_w)), "symmetric")
        y0 = int(rng.integers(0, image.shape[0] - need_h + 1))
        x0 = int(rng.integers(0, image.shape[1] - need_w + 1))
        crop = np.ascontiguousarray(image[y0 : y0 + need_h, x0 : x0 + need_w], np.float32)
        size = (max(2, int(round(need_w * zoom))), max(2, int(round(need_h * zoom))))
        interpolation = cv2.INTER_AREA if zoom < 1 else cv2.INTER_LINEAR
        return np.clip(cv2.resize(crop, size, interpolation=interpolation)[:height, :width], 0.0, 1.0)

    def texture(
        self,
        height: int,
        width: int,
        scale_px: float | None = None,
        group: str | None = None,
        weak: bool | None = None,
    ) -> np.ndarray:
        """Linear intensity texture of one surface: ``exp(mean + contrast * (pattern - 0.5))``, float32.

        ``scale_px`` defaults to a log-uniform draw from ``appearance.texture_scale_px``; ``weak``
        (weakly textured all over) to a draw with ``appearance.weak_texture_fraction``.
        """
        a, rng = self._appearance, self._rng
        if scale_px is None:
            scale_px = float(np.exp(rng.uniform(*np.log(a.texture_scale_px))))
        if weak is None:
            weak = bool(rng.random() < a.weak_texture_fraction)
        pattern = self.pattern(int(height), int(width), scale_px, group)
        contrast = rng.uniform(*(a.weak_log_contrast if weak else a.log_contrast))
        mean = rng.uniform(*a.mean_log_intensity)
        return np.exp(mean + contrast * (pattern - 0.5)).astype(np.float32)
