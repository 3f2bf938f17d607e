"""Procedural textures made with numpy (no downloads): wood, fabric, noise, patterns.

All generators return float32 (S,S,3) sRGB colours in [0, 1]; ``to_linear`` converts them
for the renderer, which works in linear radiance.
"""

from __future__ import annotations

import cv2
import numpy as np

#: side of a generated texture in pixels
TEXTURE_SIZE = 256
TEXTURE_KINDS = ("wood", "fabric", "noise", "checker", "stripes", "dots", "tiles")

#: sRGB transfer function constants (IEC 61966-2-1)
SRGB_LINEAR_LIMIT = 0.04045
SRGB_SLOPE = 12.92
SRGB_OFFSET = 0.055
SRGB_GAMMA = 2.4


def to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB-encoded colours in [0,1] -> linear values (float32)."""
    c = np.clip(srgb, 0.0, 1.0)
    lin = np.where(c <= SRGB_LINEAR_LIMIT, c / SRGB_SLOPE,
                   ((c + SRGB_OFFSET) / (1 + SRGB_OFFSET)) ** SRGB_GAMMA)
    return lin.astype(np.float32)


def value_noise(rng: np.random.Generator, size: int, octaves: int = 5, base_cells: int = 4
                ) -> np.ndarray:
    """Fractal value noise (approximately tileable) in [0,1], (size,size) float32.

    Each octave is a random grid upsampled by bicubic interpolation (OpenCV's resize is the
    fastest well-tested interpolator at hand); amplitudes halve per octave.
    """
    total = np.zeros((size, size), np.float64)
    amp, weight = 1.0, 0.0
    for o in range(octaves):
        cells = base_cells * 2 ** o
        grid = rng.random((cells, cells))
        grid = np.pad(grid, 1, mode="wrap")
        up = cv2.resize(grid, (size * (cells + 2) // cells,) * 2, interpolation=cv2.INTER_CUBIC)
        off = size // cells
        total += amp * up[off:off + size, off:off + size]
        weight += amp
        amp *= 0.5
    total /= weight
    lo, hi = total.min(), total.max()
    return ((total - lo) / max(hi - lo, 1e-9)).astype(np.float32)


def _random_colour(rng: np.random.Generator, lo: float = 0.1, hi: float = 0.9) -> np.ndarray:
    return rng.uniform(lo, hi, 3)


def _blend(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a[None, None] * (1 - t[..., None]) + b[None, None] * t[..., None]


def wood(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Wood grain: distorted growth rings across the texture, brown tones."""
    y, x = np.mgrid[0:size, 0:size] / size
    warp = value_noise(rng, size, octaves=4, base_cells=2)
    rings = rng.uniform(8, 20)
    grain = np.sin(2 * np.pi * (rings * (y + 0.15 * warp) + 2 * x * 0.05)) * 0.5 + 0.5
    grain = grain ** rng.uniform(1.5, 3.0)
    fine = value_noise(rng, size, octaves=3, base_cells=32)
    light = np.array([0.62, 0.44, 0.27]) * rng.uniform(0.8, 1.2)
    dark = np.array([0.36, 0.22, 0.12]) * rng.uniform(0.7, 1.1)
    return np.clip(_blend(light, dark, 0.75 * grain + 0.25 * fine), 0, 1).astype(np.float32)


def fabric(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Woven cloth: alternating warp and weft threads with colour jitter."""
    threads = int(rng.integers(24, 64))
    y, x = np.mgrid[0:size, 0:size] * (threads / size)
    warp = (np.floor(x) + np.floor(y)) % 2
    shade = 0.5 + 0.5 * np.where(warp > 0, np.sin(np.pi * (x % 1)), np.sin(np.pi * (y % 1)))
    base = _random_colour(rng, 0.15, 0.85)
    second = np.clip(base * rng.uniform(0.6, 1.0) + rng.normal(0, 0.05, 3), 0, 1)
    col = _blend(base, second, warp.astype(np.float64))
    noise = value_noise(rng, size, octaves=3, base_cells=8)
    return np.clip(col * (0.7 + 0.3 * shade)[..., None] * (0.85 + 0.3 * noise)[..., None],
                   0, 1).astype(np.float32)


def noise(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Marble-like fractal noise between two random colours."""
    t = value_noise(rng, size, octaves=6, base_cells=int(rng.integers(2, 8)))
    return _blend(_random_colour(rng), _random_colour(rng), t).astype(np.float32)


def checker(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Checkerboard of two random colours."""
    n = int(rng.choice([4, 8, 16]))
    y, x = np.mgrid[0:size, 0:size] * (n / size)
    t = ((np.floor(x) + np.floor(y)) % 2).astype(np.float64)
    return _blend(_random_colour(rng), _random_colour(rng), t).astype(np.float32)


def stripes(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Soft stripes at a random angle (a table cloth)."""
    n, ang = rng.uniform(4, 16), rng.uniform(0, np.pi)
    y, x = np.mgrid[0:size, 0:size] / size
    t = (np.sin(2 * np.pi * n * (x * np.cos(ang) + y * np.sin(ang))) > rng.uniform(-0.5, 0.5))
    return _blend(_random_colour(rng), _random_colour(rng), t.astype(np.float64)).astype(
        np.float32)


def dots(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Polka dots on a plain ground."""
    n = int(rng.choice([4, 8, 12]))
    y, x = np.mgrid[0:size, 0:size] * (n / size)
    r = np.hypot(x % 1 - 0.5, y % 1 - 0.5)
    t = (r < rng.uniform(0.15, 0.4)).astype(np.float64)
    return _blend(_random_colour(rng), _random_colour(rng), t).astype(np.float32)


def tiles(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Square tiles with grout lines and per-tile colour variation."""
    n = int(rng.choice([4, 6, 8]))
    y, x = np.mgrid[0:size, 0:size] * (n / size)
    base = _random_colour(rng, 0.3, 0.95)
    jitter = rng.normal(0, 0.04, (n, n, 3))
    col = np.clip(base[None, None] + jitter[np.floor(y).astype(int) % n,
                                             np.floor(x).astype(int) % n], 0, 1)
    grout = (np.minimum(x % 1, y % 1) < 0.05)[..., None]
    return np.where(grout, base * 0.4, col).astype(np.float32)


_GENERATORS = {"wood": wood, "fabric": fabric, "noise": noise, "checker": checker,
               "stripes": stripes, "dots": dots, "tiles": tiles}


def make_texture(kind: str, seed: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Texture ``kind`` (one of ``TEXTURE_KINDS``) from integer ``seed``: (size,size,3) sRGB."""
    if kind not in _GENERATORS:
        raise ValueError(f"unknown texture {kind!r} (choose from {TEXTURE_KINDS})")
    return _GENERATORS[kind](np.random.default_rng(seed), size)
