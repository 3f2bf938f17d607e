"""Procedural textures made with numpy (no downloads) of the surfaces people film objects
on and in front of: wood, laminate, cloth, paper, painted walls, stone, shelves of clutter.

Natural-image statistics rather than test patterns: every texture is built on 1/f noise
(the amplitude spectrum of photographs falls off about as 1/f, ``pink_noise``), colours are
desaturated (``natural_colour``: saturation mostly under 0.3) and linear albedos stay in
``ALBEDO_RANGE`` (0.1-0.7, from dark wood to white paper). The saturated patterns of the
first generator (checker, stripes, dots, tiles) survive, muted, as one kind (``pattern``)
out of ``len(TEXTURE_KINDS)``.

All generators return float32 (S,S,3) sRGB colours in [0, 1] that tile seamlessly (the
noise is synthesised with the FFT, which is periodic); ``to_linear`` converts them for the
renderer, which works in linear radiance.
"""

from __future__ import annotations

import cv2
import numpy as np

#: side of a generated texture in pixels
TEXTURE_SIZE = 256
TEXTURE_KINDS = ("wood", "laminate", "cloth", "paper", "painted", "stone", "shelves",
                 "pattern")
#: the kinds that suit each surface (for a scene sampler that picks per surface): tables
#: are wood, laminate, cloth, paper, stone; walls painted, wood panels, stone, shelves
TABLE_KINDS = ("wood", "laminate", "cloth", "paper", "stone", "pattern")
WALL_KINDS = ("painted", "wood", "stone", "shelves", "laminate")

#: sRGB transfer function constants (IEC 61966-2-1)
SRGB_LINEAR_LIMIT = 0.04045
SRGB_SLOPE = 12.92
SRGB_OFFSET = 0.055
SRGB_GAMMA = 2.4

#: linear diffuse albedo of indoor surfaces: dark wood / cloth about 0.1, white paper and
#: painted walls about 0.7 (brighter than that is rare outside of fresh snow)
ALBEDO_RANGE = (0.1, 0.7)
#: saturation (HSV, of the sRGB colour) of natural surfaces: drawn as ``SAT_SCALE * u**2``
#: (u uniform), so most are near grey and a few reach a muted colour
SAT_SCALE = 0.45
#: every texture is band-limited by a Gaussian of this standard deviation (texels; wraps
#: around, so tiling stays seamless): a texel is 1-3 mm, about a pixel at the nearest
#: views, and detail finer than a pixel would alias into noise-like speckle at the few
#: samples per pixel of the denoised renders
TEXTURE_BLUR_TEXELS = 1.2
#: exponent of the amplitude spectrum 1/f**beta of ``pink_noise`` (photographs: about 1)
PINK_BETA = (0.8, 1.3)


def to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB-encoded colours in [0,1] -> linear values (float32)."""
    c = np.clip(srgb, 0.0, 1.0)
    lin = np.where(c <= SRGB_LINEAR_LIMIT, c / SRGB_SLOPE,
                   ((c + SRGB_OFFSET) / (1 + SRGB_OFFSET)) ** SRGB_GAMMA)
    return lin.astype(np.float32)


def to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear values -> sRGB-encoded colours in [0,1] (float32; input clipped to [0, 1])."""
    c = np.clip(linear, 0.0, 1.0)
    srgb = np.where(c <= SRGB_LINEAR_LIMIT / SRGB_SLOPE, c * SRGB_SLOPE,
                    (1 + SRGB_OFFSET) * c ** (1 / SRGB_GAMMA) - SRGB_OFFSET)
    return srgb.astype(np.float32)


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


def pink_noise(rng: np.random.Generator, size: int, beta: float = 1.0,
               stretch: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """Seamlessly tiling noise with amplitude spectrum 1/f**beta: (size,size) float32,
    zero mean, unit standard deviation. ``stretch`` (sx, sy) > 1 elongates the structures
    along x / y (wood grain, brushed paint)."""
    fy = np.fft.fftfreq(size)[:, None] * stretch[1]
    fx = np.fft.rfftfreq(size)[None, :] * stretch[0]
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    amp = f ** -beta
    amp[0, 0] = 0.0
    phase = rng.uniform(0, 2 * np.pi, amp.shape)
    field = np.fft.irfft2(amp * np.exp(1j * phase), s=(size, size))
    return ((field - field.mean()) / max(field.std(), 1e-12)).astype(np.float32)


def natural_colour(rng: np.random.Generator, albedo: tuple[float, float] = ALBEDO_RANGE,
                   hue: tuple[float, float] = (0.0, 1.0), sat_scale: float = SAT_SCALE,
                   sat_min: float = 0.0) -> np.ndarray:
    """A desaturated sRGB colour (3,) in [0,1] whose linear luminance lies in ``albedo``;
    ``hue`` in turns (0 red, 0.08 orange-brown, 0.33 green, 0.6 blue), saturation
    ``sat_min + sat_scale * u**2`` (u uniform in [0, 1))."""
    h = rng.uniform(*hue) % 1.0
    s = sat_min + sat_scale * rng.random() ** 2
    rgb = np.clip(np.abs(((h * 6 + np.array([0.0, 4.0, 2.0])) % 6) - 3) - 1, 0, 1)
    tint = 1 - s + s * rgb  # unit value, saturation s
    lum = float(to_linear(tint) @ np.array([0.2126, 0.7152, 0.0722]))
    target = rng.uniform(*albedo)
    return to_srgb(to_linear(tint) * (target / max(lum, 1e-6))).astype(np.float64)


def _shade(colour: np.ndarray, t: np.ndarray, depth: float) -> np.ndarray:
    """``colour`` (3,) modulated by a zero-mean field ``t`` (S,S) with relative strength
    ``depth`` (in linear light, so dark and bright parts keep their albedo ratio)."""
    lin = to_linear(colour)[None, None] * np.exp(depth * t)[..., None]
    return to_srgb(lin)


def wood(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Wood: grain lines along x (elongated 1/f noise warping growth rings), planks with
    their own tone, warm low-saturation browns (oak, beech, walnut)."""
    base = natural_colour(rng, (0.1, 0.45), hue=(0.05, 0.11), sat_scale=0.4, sat_min=0.25)
    grain = pink_noise(rng, size, rng.uniform(*PINK_BETA), stretch=(8.0, 1.0))
    y = np.arange(size)[:, None] / size
    rings = np.sin(2 * np.pi * (rng.uniform(6, 20) * y + 0.25 * grain))
    fine = pink_noise(rng, size, 0.6, stretch=(12.0, 1.0))
    field = 0.5 * rings + 0.6 * grain + 0.3 * fine
    planks = int(rng.choice([1, 2, 4]))
    row = (np.arange(size) * planks // size)[:, None]
    tone = rng.normal(0, 0.15, planks)[row]
    seam = ((np.arange(size) * planks) % size < 2)[:, None] if planks > 1 else 0
    return _shade(base, field * rng.uniform(0.12, 0.3) + tone - 0.8 * seam, 1.0)


def laminate(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Laminate / melamine table tops: a flat colour (white, grey, beige, wood print) with a
    faint printed 1/f mottle."""
    if rng.random() < 0.5:
        return wood(rng, size) * np.float32(rng.uniform(0.9, 1.05))
    base = natural_colour(rng, (0.25, 0.7), sat_scale=0.25)
    mottle = pink_noise(rng, size, rng.uniform(*PINK_BETA))
    return _shade(base, mottle, rng.uniform(0.02, 0.08))


def cloth(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Cloth (table cloth, felt, linen): a fine weave, soft folds (low-frequency shading)
    and fibre noise; occasionally a muted woven check."""
    base = natural_colour(rng, (0.1, 0.7))
    threads = int(rng.integers(16, 48))
    y, x = np.mgrid[0:size, 0:size] * (2 * np.pi * threads / size)
    weave = np.sin(x) * np.sin(y)
    folds = pink_noise(rng, size, 1.6)
    fibre = pink_noise(rng, size, 0.5)
    field = (rng.uniform(0.03, 0.1) * weave + rng.uniform(0.05, 0.15) * folds
             + 0.04 * fibre)
    img = _shade(base, field, 1.0)
    if rng.random() < 0.25:  # gingham-like check in a second muted colour
        n = int(rng.choice([8, 16]))
        yy, xx = np.mgrid[0:size, 0:size] * (n / size)
        band = ((np.floor(xx) % 2) + (np.floor(yy) % 2))[..., None] / 2
        second = _shade(natural_colour(rng, (0.1, 0.5)), field, 1.0)
        img = img * (1 - band * 0.7) + second * band * 0.7
    return img.astype(np.float32)


def paper(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Paper / card / a desk mat: bright, nearly neutral, fine fibres and a slight
    large-scale unevenness."""
    base = natural_colour(rng, (0.45, 0.7), sat_scale=0.12)
    field = 0.03 * pink_noise(rng, size, 0.4) + 0.04 * pink_noise(rng, size, 1.5)
    return _shade(base, field, 1.0)


def painted(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Painted wall / plaster: one muted colour, roller stipple and broad unevenness."""
    base = natural_colour(rng, (0.3, 0.7), sat_scale=0.3)
    field = (rng.uniform(0.01, 0.04) * pink_noise(rng, size, 0.3)
             + rng.uniform(0.03, 0.08) * pink_noise(rng, size, 1.8))
    return _shade(base, field, 1.0)


def stone(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Stone, concrete, granite or marble counter tops: 1/f mottle between two close
    tones plus a sprinkle of grains."""
    a = natural_colour(rng, (0.1, 0.6), sat_scale=0.2)
    t = pink_noise(rng, size, rng.uniform(*PINK_BETA))
    grains = pink_noise(rng, size, 0.5)
    field = rng.uniform(0.08, 0.25) * t + rng.uniform(0.0, 0.06) * grains
    return _shade(a, field, 1.0)


def shelves(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A wall of shelves / clutter seen from 1-3 m: horizontal boards, and on them blocks
    (books, boxes, binders) of varied muted colours and heights, each with 1/f shading."""
    img = np.empty((size, size, 3), np.float64)
    img[:] = natural_colour(rng, (0.05, 0.3))  # the dark back of the shelf
    rows = int(rng.integers(2, 5))
    h = size // rows
    board = wood(rng, size)
    shade = pink_noise(rng, size, 1.2)
    for r in range(rows):
        top, x = r * h, 0
        while x < size:
            w = int(rng.integers(size // 40, size // 6))
            if rng.random() < 0.8:  # an object, else a gap
                height = int(h * rng.uniform(0.4, 0.9))
                col = to_linear(natural_colour(rng, (0.05, 0.6), sat_scale=0.6))
                img[top + h - height:top + h, x:x + w] = col
            x += w
        img[top + h - max(h // 10, 2):top + h] = to_linear(board[top:top + 1, :1][0, 0])
    img *= np.exp(0.15 * shade)[..., None]
    return to_srgb(img)


def pattern(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """The old test patterns, muted (printed table cloths, tiles): checker, stripes, dots or
    square tiles of two natural colours."""
    a = natural_colour(rng)
    b = natural_colour(rng)
    kind = int(rng.integers(4))
    n = int(rng.choice([4, 8, 16]))
    y, x = np.mgrid[0:size, 0:size] * (n / size)
    if kind == 0:
        t = (np.floor(x) + np.floor(y)) % 2
    elif kind == 1:
        t = np.sin(2 * np.pi * x) > rng.uniform(-0.5, 0.5)
    elif kind == 2:
        t = np.hypot(x % 1 - 0.5, y % 1 - 0.5) < rng.uniform(0.15, 0.4)
    else:
        t = np.minimum(x % 1, y % 1) < 0.05
    t = t.astype(np.float64)[..., None]
    img = a[None, None] * (1 - t) + b[None, None] * t
    return (img * np.exp(0.05 * pink_noise(rng, size, 1.2))[..., None]).clip(0, 1).astype(
        np.float32)


_GENERATORS = {"wood": wood, "laminate": laminate, "cloth": cloth, "paper": paper,
               "painted": painted, "stone": stone, "shelves": shelves, "pattern": pattern}


def make_texture(kind: str, seed: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """Texture ``kind`` (one of ``TEXTURE_KINDS``) from integer ``seed``: (size,size,3) sRGB
    float32 in [0, 1]."""
    if kind not in _GENERATORS:
        raise ValueError(f"unknown texture {kind!r} (choose from {TEXTURE_KINDS})")
    img = np.clip(_GENERATORS[kind](np.random.default_rng(seed), size), 0.0, 1.0)
    pad = int(np.ceil(3 * TEXTURE_BLUR_TEXELS))
    wrapped = np.pad(img.astype(np.float32), ((pad, pad), (pad, pad), (0, 0)), mode="wrap")
    smooth = cv2.GaussianBlur(wrapped, (0, 0), TEXTURE_BLUR_TEXELS)[pad:-pad, pad:-pad]
    return np.ascontiguousarray(smooth, dtype=np.float32)
