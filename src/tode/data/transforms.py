"""Augmentations on dataset items, each keeping rgb, depth, depth_gt, mask and K consistent.

Every transform is called ``t(item, rng)`` with an explicit ``np.random.Generator`` and
returns the (new) item. Geometric transforms apply to every tensor of the item whose last
two dimensions are the image's (H, W) and update ``K`` exactly (datasets.md conventions).

Determinism: :class:`Compose` holds a ``seed``; called without a generator (as the
datasets call their ``transform``) it derives one from ``(seed, meta["epoch"],
meta["index"], crc32(meta["source"]))``. The index and epoch are written into ``meta`` by
the dataset, so a DataLoader with any number of workers gives the same sample for a given
(seed, epoch, index), and ``dataset.set_epoch(e)`` changes the draw each epoch.

:func:`default_train_transform` is the TODE authors' recipe (tode-architecture.md, "Training
as their configs set it"), except that flips also flip K (their code leaves K unchanged).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np
import torch

from tode.data.sample import Item, RawFrame
from tode.geometry import (
    crop_intrinsics,
    flip_intrinsics,
    scale_intrinsics,
)

TransformFn = Callable[[Item, np.random.Generator], Item]

#: the authors' HLS jitter: hue +-9 on OpenCV's 0..180 scale, lightness/saturation +-12.8 of 256
HUE_SHIFT = 9.0 / 180.0
LIGHTNESS_SHIFT = 12.8 / 256.0
SATURATION_SHIFT = 12.8 / 256.0
HUE_DEGREES = 360.0
#: the authors' colour branch: applied with p=0.8; then noise 90% of the time, else blur
COLOUR_PROBABILITY = 0.8
NOISE_PROBABILITY = 0.9
#: Gaussian noise: sigma = U(0,1) * U(0, MAX_NOISE_LEVEL) in [0,1] intensity units
MAX_NOISE_LEVEL = 0.1
MOTION_BLUR_SIZES = (3, 5, 7, 9, 11, 15)
#: inpaint-and-ellipse depth augmentation (authors): ellipse centres = int(0.4% of the mask
#: pixels), drawn with replacement; semi-axes ~ Gamma(shape 3, scale 2) pixels
ELLIPSE_CENTRE_FRACTION = 0.004
ELLIPSE_GAMMA_SHAPE = 3.0
ELLIPSE_GAMMA_SCALE = 2.0
#: Navier-Stokes inpainting neighbourhood (pixels), the authors'
INPAINT_RADIUS = 5
UINT8_LEVELS = 255.0
HALF_TURN_DEGREES = 180.0
#: photometric augmentation for synthetic-to-real training (``PhotometricAugment``; off
#: by default): each step applies with its own probability; ranges in [0,1] intensity units
#: hue rotation, +- turns of the colour circle (0.05: 18 degrees, a strong white-balance miss)
PHOTO_HUE_TURNS = 0.05
#: saturation factor (0.5: washed-out webcam colour, 1.5: a vivid phone)
PHOTO_SATURATION = (0.5, 1.5)
#: contrast factor about the image mean, and additive brightness
PHOTO_CONTRAST = (0.6, 1.4)
PHOTO_BRIGHTNESS = 0.12
#: gamma applied to the [0,1] colour (tone-curve differences between cameras)
PHOTO_GAMMA = (0.7, 1.5)
#: white balance: log gain per channel, normal with this standard deviation
PHOTO_WB_LOG_SIGMA = 0.1
#: Gaussian blur sigma in pixels (defocus, a soft lens, upsampled streams)
PHOTO_BLUR_SIGMA_PX = (0.3, 1.5)
#: per-pixel Gaussian noise sigma (sensor noise at high gain)
PHOTO_NOISE_SIGMA = (0.003, 0.04)
#: JPEG quality (OpenCV) of the recompression
PHOTO_JPEG_QUALITY = (30, 95)
#: cutout: this many rectangles of a random grey, sides this share of the shorter side
PHOTO_CUTOUT_COUNT = (1, 3)
PHOTO_CUTOUT_SIZE = (0.05, 0.2)
#: the probability of each step: colour (hue, saturation, contrast, brightness, gamma,
#: white balance, as one), greyscale, blur, noise, JPEG, cutout
PHOTO_PROBABILITIES = {"colour": 0.8, "grey": 0.1, "blur": 0.3, "noise": 0.4, "jpeg": 0.5,
                       "cutout": 0.2}
#: :class:`FailureSwap`: the share of the frame outside the glass whose raw depth is
#: zeroed (drawn uniformly), the blob field's coarse grid (one random value per this many
#: pixels, smoothed up to the frame) and the share of glass regions read "through"
FALSE_HOLE_SHARE = (0.02, 0.12)
FALSE_HOLE_CELL_PX = 8
#: false holes fall mostly on objects (where real sensors lose steel, foil, black plastic):
#: a pixel whose GT is this much (metres) nearer than its box-filtered surroundings (this side,
#: pixels) counts as object, and its blob score is raised by this many standard deviations
OBJECT_HEIGHT_M = 0.01
OBJECT_WINDOW_PX = 31
OBJECT_HOLE_BONUS = 1.5
SEE_THROUGH_REGION_SHARE = 0.5
#: the see-through reading: the surroundings' depth inpainted (Navier-Stokes, this radius in
#: pixels) into the glass, plus Gaussian noise of this sigma (metres)
SEE_THROUGH_INPAINT_RADIUS = 5
SEE_THROUGH_NOISE_M = 0.003
#: the aspect ratio (width / height) of the streams users film with: RealSense D4xx and
#: L515 colour at 1280x720 / 640x360, Azure Kinect colour at 1920x1080. Their frames are
#: resized to the network's 4:3 size without keeping the aspect ratio (as the public
#: datasets' tools do), so every object there is stretched up-down by 4/3
WIDE_STREAM_ASPECT = 16.0 / 9.0
#: :class:`RandomZoom`: the largest magnification (the crop's side is 1/factor of the
#: frame's). The renders' grasping views (0.35-1.0 m, oblique) show objects 2-3x smaller
#: than top-down captures at 0.4-0.6 m do (the two real frames of ../shared/real); 2 is
#: as far as a render at twice the network's size keeps its full detail
ZOOM_MAX_FACTOR = 2.0
#: :class:`RandomZoom`'s stream of :func:`item_rng`: its draws independent of the item
#: transform's, which has the same seed and frame
ZOOM_STREAM = 1


def item_rng(seed: int, meta: dict[str, Any], stream: int | None = None) -> np.random.Generator:
    """The generator for one frame: from (seed, epoch, index, crc32 of the source path),
    and ``stream`` when given, so that a second random step of the same frame and seed
    (:class:`RandomZoom` beside :class:`Compose`) draws numbers of its own."""
    source = str(meta.get("source", ""))
    entropy = [int(seed), int(meta.get("epoch", 0)), int(meta.get("index", 0)),
               zlib.crc32(source.encode("utf-8"))]
    if stream is not None:
        entropy.append(int(stream))
    return np.random.default_rng(entropy)


def image_size(item: Item) -> tuple[int, int]:
    """(width, height) of the item's images."""
    height, width = item["rgb"].shape[-2:]
    return width, height


def _spatial_keys(item: Item) -> list[str]:
    hw = tuple(item["rgb"].shape[-2:])
    return [key for key, value in item.items() if key != "K" and isinstance(value, torch.Tensor)
            and value.dim() >= 2 and tuple(value.shape[-2:]) == hw]


def _set_K(item: Item, K: np.ndarray) -> None:
    item["K"] = torch.as_tensor(K, dtype=torch.float32)


def _rgb_hwc(item: Item) -> np.ndarray:
    return np.ascontiguousarray(item["rgb"].permute(1, 2, 0).numpy(), dtype=np.float32)


def _set_rgb(item: Item, rgb: np.ndarray) -> None:
    item["rgb"] = torch.from_numpy(np.clip(rgb, 0.0, 1.0).astype(np.float32)
                                   ).permute(2, 0, 1).contiguous()


class Compose:
    """Apply transforms in order with one generator; with no generator given, derive it
    from ``seed`` and the item's meta (see the module docstring). Nests freely."""

    def __init__(self, transforms: Sequence[TransformFn], seed: int = 0) -> None:
        self.transforms = list(transforms)
        self.seed = int(seed)

    def __call__(self, item: Item, rng: np.random.Generator | None = None) -> Item:
        if rng is None:
            rng = item_rng(self.seed, item.get("meta", {}))
        item = dict(item)
        for transform in self.transforms:
            item = transform(item, rng)
        return item

    def __repr__(self) -> str:
        inner = ", ".join(repr(t) for t in self.transforms)
        return f"Compose([{inner}], seed={self.seed})"


class RandomApply:
    """Apply ``transforms`` (in order) with probability ``p``."""

    def __init__(self, transforms: TransformFn | Sequence[TransformFn], p: float) -> None:
        self.transforms = list(transforms) if isinstance(transforms, Sequence) else [transforms]
        self.p = p

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if rng.random() < self.p:
            for transform in self.transforms:
                item = transform(item, rng)
        return item


class OneOf:
    """Apply exactly one of ``transforms``, chosen with the given ``weights``."""

    def __init__(self, transforms: Sequence[TransformFn], weights: Sequence[float]) -> None:
        if len(transforms) != len(weights) or not transforms:
            raise ValueError("OneOf needs one weight per transform")
        total = float(sum(weights))
        self.transforms = list(transforms)
        self.weights = [w / total for w in weights]

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        choice = int(rng.choice(len(self.transforms), p=self.weights))
        return self.transforms[choice](item, rng)


class RandomFlip:
    """Flip left-right (``horizontal``) or up-down with probability ``p``; K follows
    (cx -> W - 1 - cx, or cy -> H - 1 - cy)."""

    def __init__(self, horizontal: bool = True, p: float = 0.5) -> None:
        self.horizontal = horizontal
        self.p = p

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if rng.random() >= self.p:
            return item
        size = image_size(item)
        dim = -1 if self.horizontal else -2
        for key in _spatial_keys(item):
            item[key] = item[key].flip(dim)
        _set_K(item, flip_intrinsics(item["K"].double().numpy(), size, self.horizontal))
        return item


def RandomHorizontalFlip(p: float = 0.5) -> RandomFlip:
    """Left-right flip with probability ``p``."""
    return RandomFlip(horizontal=True, p=p)


def RandomVerticalFlip(p: float = 0.5) -> RandomFlip:
    """Up-down flip with probability ``p``."""
    return RandomFlip(horizontal=False, p=p)


class RandomCrop:
    """Crop a random window of ``size`` (width, height) pixels; K's principal point moves."""

    def __init__(self, size: tuple[int, int]) -> None:
        self.size = (int(size[0]), int(size[1]))

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        width, height = image_size(item)
        crop_w, crop_h = self.size
        if crop_w > width or crop_h > height:
            raise ValueError(f"crop {crop_w}x{crop_h} is larger than the image "
                             f"{width}x{height} ({item.get('meta', {}).get('source', '')})")
        left = int(rng.integers(0, width - crop_w + 1))
        top = int(rng.integers(0, height - crop_h + 1))
        for key in _spatial_keys(item):
            item[key] = item[key][..., top:top + crop_h, left:left + crop_w].contiguous()
        _set_K(item, crop_intrinsics(item["K"].double().numpy(), left, top))
        return item


class HLSJitter:
    """Shift hue (fraction of the colour circle), lightness and saturation (in [0,1]
    units) by amounts drawn uniformly from +-``hue``, +-``lightness``, +-``saturation``.
    Defaults are the authors' (+-9/180, +-12.8/256, +-12.8/256)."""

    def __init__(self, hue: float = HUE_SHIFT, lightness: float = LIGHTNESS_SHIFT,
                 saturation: float = SATURATION_SHIFT) -> None:
        self.hue, self.lightness, self.saturation = hue, lightness, saturation

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        d_h, d_l, d_s = rng.uniform(-1.0, 1.0, 3) * (self.hue, self.lightness, self.saturation)
        hls = cv2.cvtColor(_rgb_hwc(item), cv2.COLOR_RGB2HLS)  # H in degrees, L, S in [0,1]
        hls[..., 0] = np.mod(hls[..., 0] + d_h * HUE_DEGREES, HUE_DEGREES)
        hls[..., 1] = np.clip(hls[..., 1] + d_l, 0.0, 1.0)
        hls[..., 2] = np.clip(hls[..., 2] + d_s, 0.0, 1.0)
        _set_rgb(item, cv2.cvtColor(hls, cv2.COLOR_HLS2RGB))
        return item


class GaussianNoise:
    """Add grey (same on every channel) Gaussian noise with sigma = U(0,1) x U(0,
    ``max_level``) in [0,1] intensity units; clip to [0,1]."""

    def __init__(self, max_level: float = MAX_NOISE_LEVEL) -> None:
        self.max_level = max_level

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        sigma = rng.random() * rng.uniform(0.0, self.max_level)
        height, width = item["rgb"].shape[-2:]
        noise = rng.standard_normal((height, width)).astype(np.float32) * np.float32(sigma)
        _set_rgb(item, _rgb_hwc(item) + noise[..., None])
        return item


class MotionBlur:
    """Blur the colour with a horizontal or vertical line kernel of a length drawn from
    ``sizes`` (pixels)."""

    def __init__(self, sizes: Sequence[int] = MOTION_BLUR_SIZES) -> None:
        self.sizes = tuple(sizes)

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        size = int(self.sizes[int(rng.integers(len(self.sizes)))])
        kernel = np.zeros((size, size), dtype=np.float32)
        if rng.random() < 0.5:
            kernel[size // 2, :] = 1.0 / size
        else:
            kernel[:, size // 2] = 1.0 / size
        _set_rgb(item, cv2.filter2D(_rgb_hwc(item), -1, kernel))
        return item


def _rotate_hue(rgb: np.ndarray, turns: float) -> np.ndarray:
    """Rotate the hue of (H,W,3) [0,1] RGB by ``turns`` of the colour circle (OpenCV HSV)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)  # H in degrees
    hsv[..., 0] = np.mod(hsv[..., 0] + turns * HUE_DEGREES, HUE_DEGREES)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


class PhotometricAugment:
    """Strong photometric augmentation of the colour only (depth, masks and K untouched),
    as synthetic-to-real segmentation recipes use, so that a network cannot key on a
    renderer's colour: with the probabilities of ``PHOTO_PROBABILITIES``, a colour change
    (hue rotation, saturation, contrast, brightness, gamma, white-balance gains), greyscale,
    Gaussian blur, Gaussian noise, JPEG recompression, and cutout rectangles of a random
    grey. ``strength`` in [0, 1] scales every probability (0: the identity). Ranges: the
    ``PHOTO_*`` constants."""

    def __init__(self, strength: float = 1.0) -> None:
        if not 0.0 <= strength <= 1.0:
            raise ValueError(f"strength must be in [0, 1], got {strength}")
        self.p = {k: v * strength for k, v in PHOTO_PROBABILITIES.items()}

    def __repr__(self) -> str:
        return f"PhotometricAugment(p={self.p})"

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        draws = {k: rng.random() < p for k, p in self.p.items()}
        if not any(draws.values()):
            return item
        rgb = _rgb_hwc(item)
        if draws["colour"]:
            rgb = _rotate_hue(rgb, rng.uniform(-PHOTO_HUE_TURNS, PHOTO_HUE_TURNS))
            grey = (rgb @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
            rgb = grey + (rgb - grey) * np.float32(rng.uniform(*PHOTO_SATURATION))
            rgb = rgb * np.exp(rng.normal(0.0, PHOTO_WB_LOG_SIGMA, 3)).astype(np.float32)
            mean = np.float32(rgb.mean())
            rgb = (rgb - mean) * np.float32(rng.uniform(*PHOTO_CONTRAST)) + mean
            rgb = rgb + np.float32(rng.uniform(-PHOTO_BRIGHTNESS, PHOTO_BRIGHTNESS))
            rgb = np.clip(rgb, 0.0, 1.0) ** np.float32(rng.uniform(*PHOTO_GAMMA))
        if draws["grey"]:
            grey = rgb @ np.array([0.299, 0.587, 0.114], np.float32)
            rgb = np.repeat(grey[..., None], 3, axis=-1)
        if draws["blur"]:
            rgb = cv2.GaussianBlur(rgb, (0, 0), rng.uniform(*PHOTO_BLUR_SIGMA_PX))
        if draws["noise"]:
            sigma = np.float32(rng.uniform(*PHOTO_NOISE_SIGMA))
            rgb = rgb + rng.standard_normal(rgb.shape, dtype=np.float32) * sigma
        rgb = np.clip(rgb, 0.0, 1.0).astype(np.float32)
        if draws["jpeg"]:
            quality = int(rng.integers(PHOTO_JPEG_QUALITY[0], PHOTO_JPEG_QUALITY[1] + 1))
            bgr8 = cv2.cvtColor(np.round(rgb * UINT8_LEVELS).astype(np.uint8),
                                cv2.COLOR_RGB2BGR)
            ok, buf = cv2.imencode(".jpg", bgr8, [cv2.IMWRITE_JPEG_QUALITY, quality])
            if ok:
                rgb = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR),
                                   cv2.COLOR_BGR2RGB).astype(np.float32) / UINT8_LEVELS
        if draws["cutout"]:
            height, width = rgb.shape[:2]
            short = min(height, width)
            for _ in range(int(rng.integers(PHOTO_CUTOUT_COUNT[0], PHOTO_CUTOUT_COUNT[1] + 1))):
                h, w = (max(1, round(rng.uniform(*PHOTO_CUTOUT_SIZE) * short)) for _ in range(2))
                top = int(rng.integers(0, height - h + 1))
                left = int(rng.integers(0, width - w + 1))
                rgb[top:top + h, left:left + w] = np.float32(rng.random())
        _set_rgb(item, rgb)
        return item


class _InputDropout:
    """One of the network's two inputs blanked with probability ``p`` (the subclass says
    which, in its ``__call__``)."""

    def __init__(self, p: float) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p}")
        self.p = p

    def __repr__(self) -> str:
        return f"{type(self).__name__}(p={self.p})"


class ColourDropout(_InputDropout):
    """With probability ``p``, the whole colour image black (zeros; depth, masks and K
    untouched), so that a network trained on renders also learns the cues of the depth
    alone and cannot lean on a renderer's colour for every frame (not in the paper)."""

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if rng.random() < self.p:
            item["rgb"] = torch.zeros_like(item["rgb"])
        return item


class DepthDropout(_InputDropout):
    """With probability ``p``, the whole raw depth missing (zeros; colour, GT, masks and K
    untouched), so that a mask network trained on renders also learns the colour's cues
    of glass and cannot lean on the simulated sensor's failures for every frame (on real
    frames a camera often reads glass right; not in the paper). A frame whose colour is
    all black (:class:`ColourDropout` ran before it) keeps its depth: a frame with
    neither input teaches nothing."""

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if rng.random() < self.p and item["rgb"].any():
            item["depth"] = torch.zeros_like(item["depth"])
        return item


def _blob_field(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Smooth random field (H, W) in float32: Gaussian values on a coarse grid of one per
    :data:`FALSE_HOLE_CELL_PX` pixels, resized bicubically; its upper quantiles are blobs
    of a few to a few tens of pixels, irregular as a sensor's holes on metal are."""
    height, width = shape
    coarse = rng.standard_normal((max(2, height // FALSE_HOLE_CELL_PX),
                                  max(2, width // FALSE_HOLE_CELL_PX))).astype(np.float32)
    return cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)


class FailureSwap:
    """The sensor's failures decoupled from the label, each with probability ``p`` per
    frame (not in the paper): on a render every hole and see-through reading is glass, so a
    mask head learns "the depth failed here" as its cue, and on real frames it marks steel,
    foil and black plastic (which real sensors also lose) and misses glass the sensor reads.

    - false holes: blobs covering a share :data:`FALSE_HOLE_SHARE` of the pixels outside
      the transparent mask get raw depth 0 (mask and GT untouched: still not glass),
      mostly on the opaque objects (:data:`OBJECT_HOLE_BONUS`);
    - see-through: each connected glass region, with probability
      :data:`SEE_THROUGH_REGION_SHARE`, gets the depth of its surroundings inpainted into
      it (what a sensor reading the table through the glass returns) plus noise, and no
      holes there (mask and GT untouched: still glass).

    Only the raw depth changes; colour, GT, mask and K stay. Depths in metres, 0 = missing.
    """

    def __init__(self, p: float) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p}")
        self.p = p

    def __repr__(self) -> str:
        return f"FailureSwap(p={self.p})"

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        holes, see_through = rng.random() < self.p, rng.random() < self.p
        mask = item["mask"][0].numpy()
        if not holes and not (see_through and mask.any()):
            return item
        depth = item["depth"][0].numpy().copy()
        if see_through and mask.any():
            count, regions = cv2.connectedComponents(mask.astype(np.uint8))
            chosen = np.flatnonzero(rng.random(count - 1) < SEE_THROUGH_REGION_SHARE) + 1
            through = np.isin(regions, chosen)
            surround = (depth > 0) & ~mask
            if through.any() and surround.any():
                unknown = (~surround).astype(np.uint8)
                behind = cv2.inpaint(np.where(surround, depth, 0).astype(np.float32), unknown,
                                     SEE_THROUGH_INPAINT_RADIUS, cv2.INPAINT_NS)
                noise = rng.normal(0.0, SEE_THROUGH_NOISE_M, int(through.sum()))
                depth[through] = np.maximum(behind[through] + noise, 0.0)
        if holes:
            outside = ~mask
            field = _blob_field(depth.shape, rng)
            gt = item["depth_gt"][0].numpy().astype(np.float32)
            surroundings = cv2.blur(gt, (OBJECT_WINDOW_PX, OBJECT_WINDOW_PX))
            field += OBJECT_HOLE_BONUS * float(field.std()) * (
                (gt > 0) & (surroundings - gt > OBJECT_HEIGHT_M))
            share = rng.uniform(*FALSE_HOLE_SHARE)
            cut = np.quantile(field[outside], 1.0 - share) if outside.any() else np.inf
            depth[outside & (field > cut)] = 0.0
        item["depth"] = torch.from_numpy(depth.astype(np.float32))[None]
        return item


class AspectSquash:
    """With probability ``p``, the frame as a camera of aspect ratio ``aspect`` (width /
    height) would give it after the resize to this frame's size: a full-width band of
    ``width / aspect`` rows (at a random height) stretched back to the frame's height, so a
    network trained on 4:3 renders also sees the up-down stretch of a 16:9 stream resized
    to 4:3 (not in the paper). Colour is resized bilinearly, depth, GT and masks by nearest
    neighbour (no depth made up between a surface and a hole); K follows exactly. A frame
    already wider than ``aspect`` is left alone."""

    def __init__(self, p: float, aspect: float = WIDE_STREAM_ASPECT) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p}")
        if aspect <= 0:
            raise ValueError(f"aspect must be > 0, got {aspect}")
        self.p = p
        self.aspect = aspect

    def __repr__(self) -> str:
        return f"AspectSquash(p={self.p}, aspect={self.aspect:.4g})"

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if rng.random() >= self.p:
            return item
        width, height = image_size(item)
        band = round(width / self.aspect)
        if band >= height:
            return item
        top = int(rng.integers(0, height - band + 1))
        for key in _spatial_keys(item):
            value = item[key]
            crop = value[..., top:top + band, :]
            interpolation = cv2.INTER_LINEAR if key == "rgb" else cv2.INTER_NEAREST
            planes = crop.reshape(-1, band, width).numpy()
            resized = np.stack([cv2.resize(plane.astype(np.float32) if plane.dtype == bool
                                           else plane, (width, height),
                                           interpolation=interpolation)
                                for plane in planes])
            item[key] = torch.from_numpy(resized.astype(planes.dtype)).reshape(
                *value.shape[:-2], height, width)
        K = crop_intrinsics(item["K"].double().numpy(), 0, top)
        _set_K(item, scale_intrinsics(K, (width, band), (width, height)))
        return item


class RandomZoom:
    """With probability ``p``, a decoded frame cut to a window of its own aspect ratio, 1/f
    of its width and height at a random place, f log-uniform in [1, ``max_factor``]
    (not in the paper): the frame as a camera nearer the objects (or of a longer focal
    length) sees it, so a network trained on renders of grasping views also sees objects
    as large as close captures show them. Runs on a :class:`~tode.data.sample.RawFrame` at
    its stored resolution, before the resize to the network's size (a frame rendered at
    twice that size keeps its detail at f = 2); every array is cut alike and K follows
    exactly (the resize after it scales K as for any frame).

    Called ``zoom(raw)``, it draws from ``(seed, epoch, index, source)`` of ``raw.meta`` as
    :class:`Compose` does (so a frame's crop does not depend on the DataLoader's workers),
    in a stream of its own (:data:`ZOOM_STREAM`): with the transform's seed it still draws
    independently of the transform's steps.
    """

    def __init__(self, p: float, max_factor: float = ZOOM_MAX_FACTOR, seed: int = 0) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p}")
        if max_factor < 1.0:
            raise ValueError(f"max_factor must be >= 1, got {max_factor}")
        self.p = p
        self.max_factor = float(max_factor)
        self.seed = int(seed)

    def __repr__(self) -> str:
        return f"RandomZoom(p={self.p}, max_factor={self.max_factor:.4g}, seed={self.seed})"

    def __call__(self, raw: RawFrame, rng: np.random.Generator | None = None) -> RawFrame:
        if rng is None:
            rng = item_rng(self.seed, raw.meta, ZOOM_STREAM)
        if rng.random() >= self.p:
            return raw
        factor = float(np.exp(rng.uniform(0.0, np.log(self.max_factor))))
        width, height = raw.size
        crop_w = max(1, round(width / factor))
        crop_h = max(1, round(height / factor))
        left = int(rng.integers(0, width - crop_w + 1))
        top = int(rng.integers(0, height - crop_h + 1))
        window = (slice(top, top + crop_h), slice(left, left + crop_w))
        return replace(raw, rgb=raw.rgb[window], depth=raw.depth[window],
                       depth_gt=raw.depth_gt[window], mask=raw.mask[window],
                       K=crop_intrinsics(raw.K, left, top), meta=dict(raw.meta))


class ColourShift:
    """With probability ``p``, the colour image moved by a whole number of pixels (up to
    ``max_px`` each way, edges repeated) against the depth, GT, masks and K, which stay:
    real captures whose depth is not registered to the colour (two streams with their own
    intrinsics, a baseline between the sensors) are misaligned by a few pixels, and the
    mask must follow the depth it replaces (not in the paper)."""

    def __init__(self, max_px: int, p: float = 1.0) -> None:
        if max_px < 0:
            raise ValueError(f"max_px must be >= 0, got {max_px}")
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p}")
        self.max_px = int(max_px)
        self.p = p

    def __repr__(self) -> str:
        return f"ColourShift(max_px={self.max_px}, p={self.p})"

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if self.max_px == 0 or rng.random() >= self.p:
            return item
        dx, dy = (int(v) for v in rng.integers(-self.max_px, self.max_px + 1, 2))
        width, height = image_size(item)
        cols = np.clip(np.arange(width) - dx, 0, width - 1)
        rows = np.clip(np.arange(height) - dy, 0, height - 1)
        item["rgb"] = item["rgb"][:, rows][:, :, cols].contiguous()
        return item


def _ellipse_labels(shape: tuple[int, int], centres: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """Label image: 0 outside, i + 1 inside ellipse i (later ellipses paint over earlier)."""
    labels = np.zeros(shape, dtype=np.int32)
    for i, (row, col) in enumerate(centres):
        axes = rng.gamma(ELLIPSE_GAMMA_SHAPE, ELLIPSE_GAMMA_SCALE, 2)
        angle = rng.uniform(0.0, HALF_TURN_DEGREES)
        semi_axes = tuple(int(a) for a in np.rint(axes))
        cv2.ellipse(labels, (int(col), int(row)), semi_axes, angle, 0.0, 360.0, i + 1,
                    thickness=-1)
    return labels


class InpaintEllipseDepth:
    """The TODE authors' depth augmentation, with probability ``p``.

    The transparent region of the raw depth is zeroed; an 8-bit copy of the depth (scaled
    by its maximum) is inpainted there (Navier-Stokes, radius 5); ellipses are centred on
    int(0.4% of the mask pixels) mask pixels drawn with replacement (semi-axes ~ Gamma(3,
    2) px, random angle), and inside the mask half of them are filled with the inpainted
    depth and half with the GT; the rest of the mask stays 0 (no ellipse when the mask
    has fewer than 250 pixels). Outside the mask the raw depth is kept.
    """

    def __init__(self, p: float = 1.0, centre_fraction: float = ELLIPSE_CENTRE_FRACTION) -> None:
        self.p = p
        self.centre_fraction = centre_fraction

    def __call__(self, item: Item, rng: np.random.Generator) -> Item:
        if rng.random() >= self.p:
            return item
        mask = item["mask"][0].numpy()
        if not mask.any():
            return item
        depth = item["depth"][0].numpy().copy()
        gt = item["depth_gt"][0].numpy()
        depth[mask] = 0.0
        top = float(depth.max())
        if top > 0:
            scaled = np.round(depth / top * UINT8_LEVELS).astype(np.uint8)
            filled = cv2.inpaint(scaled, mask.astype(np.uint8), INPAINT_RADIUS, cv2.INPAINT_NS)
            inpainted = filled.astype(np.float32) * np.float32(top / UINT8_LEVELS)
        else:
            inpainted = np.zeros_like(depth)
        rows, cols = np.nonzero(mask)
        picks = rng.choice(rows.size, size=int(self.centre_fraction * rows.size), replace=True)
        labels = _ellipse_labels(depth.shape, np.stack([rows[picks], cols[picks]], 1), rng)
        order = rng.permutation(len(picks))
        use_inpainted = np.zeros(len(picks) + 1, dtype=bool)
        use_inpainted[order[: len(picks) // 2] + 1] = True
        inside = mask & (labels > 0)
        from_inpaint = inside & use_inpainted[labels]
        from_gt = inside & ~use_inpainted[labels]
        depth[from_inpaint] = inpainted[from_inpaint]
        depth[from_gt] = gt[from_gt]
        item["depth"] = torch.from_numpy(depth)[None]
        return item


def default_train_transform(seed: int = 0, depth_augmentation: bool = False,
                            photometric: float = 0.0, colour_dropout: float = 0.0,
                            aspect_squash: float = 0.0, colour_shift: int = 0,
                            failure_swap: float = 0.0, depth_dropout: float = 0.0) -> Compose:
    """The TODE authors' training augmentation with K kept right on flips: with p=0.8 HLS
    jitter then Gaussian noise (90%) or motion blur (10%); horizontal and vertical flips
    (p=0.5 each); optionally (``depth_augmentation``; the authors turn it off for TransCG)
    the inpaint-and-ellipse depth fill. For training on synthetic data (none in the paper):
    ``aspect_squash`` > 0 first applies :class:`AspectSquash` with that probability,
    ``photometric`` > 0 then :class:`PhotometricAugment` at that strength; after the flips,
    ``colour_shift`` > 0 moves the colour by up to that many pixels
    (:class:`ColourShift`), ``failure_swap`` > 0 adds :class:`FailureSwap` (the raw depth's
    failures decoupled from the label) at that probability, ``colour_dropout`` > 0 ends
    with :class:`ColourDropout` at that probability and ``depth_dropout`` > 0 then with
    :class:`DepthDropout` (never on a frame whose colour was dropped). At the defaults (0)
    the transform is exactly the authors'."""
    colour = RandomApply([HLSJitter(), OneOf([GaussianNoise(), MotionBlur()],
                                             [NOISE_PROBABILITY, 1.0 - NOISE_PROBABILITY])],
                         p=COLOUR_PROBABILITY)
    steps: list[TransformFn] = [colour, RandomHorizontalFlip(0.5), RandomVerticalFlip(0.5)]
    if photometric > 0:
        steps.insert(0, PhotometricAugment(photometric))
    if aspect_squash > 0:
        steps.insert(0, AspectSquash(aspect_squash))
    if colour_shift > 0:
        steps.append(ColourShift(colour_shift))
    if failure_swap > 0:
        steps.append(FailureSwap(failure_swap))
    if colour_dropout > 0:
        steps.append(ColourDropout(colour_dropout))
    if depth_dropout > 0:
        steps.append(DepthDropout(depth_dropout))
    if depth_augmentation:
        steps.insert(0, InpaintEllipseDepth())
    return Compose(steps, seed=seed)
