"""What a completion keeps from the raw depth (the policy). No torch import.

Two ranges are kept apart: the camera's (a raw value > 0 is a reading: the camera says 0
where it has none, and a D405 reads from 7 cm, an L515 to 9 m) and the model's
``depth_range`` (what the network was trained on, e.g. 0.3-1.5 m: the network is given
the raw depth inside it only, and its output is clipped to it). A valid raw reading
outside the model's range is still the user's reading: every policy but ``replace``
keeps it bit for bit off the transparent objects.

- ``auto`` (the default for a network with a mask head; it needs one): the network's depth
  where the network's own transparency mask says transparent (probability >=
  :data:`AUTO_THRESHOLD`, the region grown by :data:`AUTO_GROW_PX` pixels and feathered
  over :data:`AUTO_FEATHER_PX` more, both at a capture of :data:`AUTO_REFERENCE_SIDE_PX`
  pixels on its shorter side and in proportion at other sizes) and wherever the raw depth
  is missing; elsewhere the raw depth exactly, the very float that was read. A raw reading
  outside the model's range is never blended: inside the grown region (weight 1) the
  network replaces it (far raw depth behind glass is the see-through error the network
  exists to fix) unless the network's output sits at its own range limit on the same side
  (within :data:`RANGE_LIMIT_TOLERANCE` of it: the network saw something beyond its
  range), and in the feather band and beyond the raw reading is kept (a clipped 1.5 m
  feathered into a 2 m reading would invent a surface between them);
- ``auto-anchored`` (opt-in; needs a mask head): ``auto`` with the network's depth first
  moved onto the raw depth it keeps: the raw - network residual of the kept pixels inside
  the model's range, averaged by a Gaussian of :data:`ANCHOR_SIGMA_PX` (normalised
  convolution), is added to the network's depth, so that an offset of the network against
  the camera around the objects is taken out before the network fills them. The same
  pixels keep the raw depth bit for bit; ``benchmarks/auto_variants.py`` measured it
  (docs/inference.md);
- ``replace``: the network's output everywhere (what the paper evaluates; the default for
  a network without a mask head), so also outside the model's range: there it is the
  network's guess clipped to that range (a wall at 2 m comes out at 1.5 m or nearer);
- ``fill-mask``: the network inside ``mask`` (e.g. the transparent objects), the raw depth
  exactly, holes included, outside it;
- ``fill-missing``: the raw depth wherever it is valid (> 0, at any range), the network
  where it is missing.

:func:`policy_weight` gives each policy's share of the network in every pixel (0: the raw
depth exactly), :func:`apply_policy` the depth, :func:`complete_by_policy` both.
"""

from __future__ import annotations

from typing import Literal, get_args

import cv2
import numpy as np

from tode.errors import InputError

Policy = Literal["auto", "auto-anchored", "replace", "fill-mask", "fill-missing"]
POLICIES: tuple[Policy, ...] = get_args(Policy)
#: the default policy of a network without a mask head ...
DEFAULT_POLICY: Policy = "replace"
#: ... and of a network with one
DEFAULT_MASK_HEAD_POLICY: Policy = "auto"
#: ``auto``: a pixel is transparent where the predicted probability is at least this
AUTO_THRESHOLD = 0.5
#: ``auto``: the transparent region is grown by AUTO_GROW_PX pixels (the network's weight
#: stays 1 there), then the weight ramps linearly down to 0 over AUTO_FEATHER_PX more
#: pixels, at a capture whose shorter side is AUTO_REFERENCE_SIDE_PX pixels (640x480: one
#: pixel of a 160x120 network is 4 pixels there, so the region is grown by about the mask's
#: own resolution and the sensor's artefacts at object borders are covered); at other sizes
#: both are scaled with the shorter side, and are at least AUTO_MIN_BAND_PX
AUTO_GROW_PX = 4.0
AUTO_FEATHER_PX = 4.0
AUTO_REFERENCE_SIDE_PX = 480
AUTO_MIN_BAND_PX = 1.0
#: the policies that use the network's transparency mask (they need a mask head)
MASK_HEAD_POLICIES: tuple[Policy, ...] = ("auto", "auto-anchored")
#: ``auto-anchored``: sigma of the Gaussian that averages the kept pixels' residual, at a
#: capture of AUTO_REFERENCE_SIDE_PX pixels on its shorter side (8 pixels of a 160x120
#: network; the larger of the two sigmas benchmarks/auto_variants.py tried, chosen by the
#: validation split's masked RMSE), scaled with the shorter side as the band is
ANCHOR_SIGMA_PX = 32.0
#: ``auto-anchored``: with fewer kept pixels than this the network's depth is not moved
ANCHOR_MIN_PIXELS = 20
#: ``auto-anchored``: the median residual of all kept pixels enters the local average with
#: this weight (a share of one fully kept neighbourhood), so that far from every kept pixel
#: (beyond the Gaussian's reach) the shift tends smoothly to that median instead of 0
ANCHOR_PRIOR_SHARE = 1e-3
#: ``auto-anchored``: the residual is averaged at 1/f of the capture's size, f the whole
#: number of times sigma holds this many pixels (1 at the 160x120 network's own size, 2
#: at 640x480, 3 at 1280x720), and the smooth shift enlarged bilinearly: a Gaussian of 48
#: pixels at full size took 200 ms a 1280x720 frame on one core of an AMD EPYC, at a third
#: of the size 24 ms for the whole function
ANCHOR_FULL_SIZE_SIGMA_PX = 16.0
#: ``auto``: the network's output "sits at its range limit" where it is within this share
#: of the limit (2%: 3 cm at a 1.5 m limit), a margin for the guided upsampling, which
#: smooths a clipped output slightly below the limit near edges
RANGE_LIMIT_TOLERANCE = 0.02


def default_policy(mask_head: bool) -> Policy:
    """The default policy of a network with (``mask_head``) or without a mask head."""
    return DEFAULT_MASK_HEAD_POLICY if mask_head else DEFAULT_POLICY


def check_mask_given(policy: str, has_mask: bool) -> None:
    """InputError when ``policy`` needs the caller's mask ("fill-mask") and ``has_mask``
    is false: the per-frame part of :func:`check_policy`."""
    if policy == "fill-mask" and not has_mask:
        raise InputError("policy 'fill-mask' needs a mask")


def check_policy(policy: str, has_mask: bool = True, mask_head: bool = True) -> Policy:
    """``policy`` if it is one of :data:`POLICIES` (and, for "fill-mask", ``has_mask``: a
    mask is given, :func:`check_mask_given`; for "auto" and "auto-anchored",
    ``mask_head``: the network predicts the mask), else InputError."""
    if policy not in POLICIES:
        raise InputError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
    check_mask_given(policy, has_mask)
    if policy in MASK_HEAD_POLICIES and not mask_head:
        others = ", ".join(p for p in POLICIES if p not in MASK_HEAD_POLICIES)
        raise InputError(f"policy {policy!r} needs a network with a mask head, and this one "
                         f"has none (choose {others})")
    return policy  # type: ignore[return-value]


def auto_band_px(shape: tuple[int, ...]) -> tuple[float, float]:
    """(grow, feather) in pixels of ``auto`` for a capture of ``shape`` (H, W, ...):
    :data:`AUTO_GROW_PX` and :data:`AUTO_FEATHER_PX` scaled with the shorter side."""
    scale = min(shape[0], shape[1]) / AUTO_REFERENCE_SIDE_PX
    return (max(AUTO_MIN_BAND_PX, AUTO_GROW_PX * scale),
            max(AUTO_MIN_BAND_PX, AUTO_FEATHER_PX * scale))


def anchor_sigma_px(shape: tuple[int, ...]) -> float:
    """``auto-anchored``'s Gaussian sigma in pixels for a capture of ``shape`` (H, W, ...):
    :data:`ANCHOR_SIGMA_PX` scaled with the shorter side, at least AUTO_MIN_BAND_PX."""
    return max(AUTO_MIN_BAND_PX,
               ANCHOR_SIGMA_PX * min(shape[0], shape[1]) / AUTO_REFERENCE_SIDE_PX)


def anchor_to_raw(network: np.ndarray, raw: np.ndarray, kept: np.ndarray, sigma_px: float
                  ) -> np.ndarray:
    """(H,W) float32 metres: ``network`` (H,W) metres plus the residual ``raw - network``
    of the ``kept`` (H,W) bool pixels, averaged by a Gaussian of ``sigma_px`` pixels
    (normalised convolution: the blurred residual over the blurred share of kept pixels,
    with the kept pixels' median residual as a prior of weight
    :data:`ANCHOR_PRIOR_SHARE`; for a large sigma computed at a reduced size,
    :data:`ANCHOR_FULL_SIZE_SIGMA_PX`), clipped to the span of the depths it is made of.
    Unchanged when fewer than :data:`ANCHOR_MIN_PIXELS` pixels are kept."""
    network = np.asarray(network, np.float32)
    if kept.sum() < ANCHOR_MIN_PIXELS:
        return network
    residual = np.where(kept, raw - network, 0).astype(np.float32)
    prior = float(np.median(residual[kept])) * ANCHOR_PRIOR_SHARE
    share = kept.astype(np.float32)
    factor = max(1, int(sigma_px // ANCHOR_FULL_SIZE_SIGMA_PX))
    shape = network.shape
    if factor > 1:
        small = (max(1, round(shape[1] / factor)), max(1, round(shape[0] / factor)))
        residual = cv2.resize(residual, small, interpolation=cv2.INTER_AREA)
        share = cv2.resize(share, small, interpolation=cv2.INTER_AREA)
    blurred = cv2.GaussianBlur(residual, (0, 0), sigma_px / factor)
    share = cv2.GaussianBlur(share, (0, 0), sigma_px / factor)
    shift = (blurred + prior) / (share + ANCHOR_PRIOR_SHARE)
    if factor > 1:
        shift = cv2.resize(shift, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
    lo = min(float(network.min()), float(raw[kept].min()))
    hi = max(float(network.max()), float(raw[kept].max()))
    return np.clip(network + shift, lo, hi).astype(np.float32)


def auto_weight(probability: np.ndarray) -> np.ndarray:
    """(H,W) float32 in [0, 1]: the weight ``auto`` gives the network from the (H,W)
    transparency ``probability`` alone. 1 where the probability is >= AUTO_THRESHOLD and
    within the grow distance of such a pixel (Euclidean distance, :func:`auto_band_px`),
    ramping linearly to 0 over the feather band beyond, 0 farther away."""
    region = np.asarray(probability) >= AUTO_THRESHOLD
    weight = np.zeros(region.shape, np.float32)
    rows, cols = np.flatnonzero(region.any(axis=1)), np.flatnonzero(region.any(axis=0))
    if not rows.size:
        return weight
    grow, feather = auto_band_px(region.shape)
    # only the box around the region, widened by the band, can get a weight above 0; the
    # exact distance transform inside it is the whole image's there (every transparent
    # pixel is inside the box), so the weight is the same bit for bit
    band = int(np.ceil(grow + feather)) + 1
    top, left = max(0, rows[0] - band), max(0, cols[0] - band)
    box = (slice(top, rows[-1] + band + 1), slice(left, cols[-1] + band + 1))
    # distance of every pixel to the nearest transparent one (0 inside)
    distance = cv2.distanceTransform((~region[box]).astype(np.uint8), cv2.DIST_L2,
                                     cv2.DIST_MASK_PRECISE)
    weight[box] = np.clip((grow + feather - distance) / feather, 0.0, 1.0)
    return weight


def network_weight(probability: np.ndarray, raw_valid: np.ndarray,
                   auto: np.ndarray | None = None) -> np.ndarray:
    """(H,W) float32 in [0, 1]: the weight ``auto`` gives the network: :func:`auto_weight`
    of the transparency ``probability`` (``auto``: that weight, worked out already) where
    the raw depth is valid (``raw_valid``), 1 where it is not."""
    return np.where(raw_valid, auto_weight(probability) if auto is None else auto,
                    np.float32(1))


def out_of_range(raw: np.ndarray, depth_range: tuple[float, float]) -> np.ndarray:
    """(H,W) bool: the raw readings (> 0, metres) outside the model's ``depth_range``
    (lo, hi) metres, nearer than lo or farther than hi."""
    lo, hi = depth_range
    return (raw > 0) & ((raw < lo) | (raw > hi))


def at_range_limit(network: np.ndarray, raw: np.ndarray,
                   depth_range: tuple[float, float]) -> np.ndarray:
    """(H,W) bool: where the ``network`` depth (H,W) metres sits at the limit of the
    model's ``depth_range`` on the side the ``raw`` (H,W) metres lies beyond (within
    :data:`RANGE_LIMIT_TOLERANCE` of it): farther raw and the network at hi, or nearer raw
    and the network at lo."""
    lo, hi = depth_range
    return (((raw > hi) & (network >= hi * (1 - RANGE_LIMIT_TOLERANCE)))
            | ((raw > 0) & (raw < lo) & (network <= lo * (1 + RANGE_LIMIT_TOLERANCE))))


def keep_out_of_range(weight: np.ndarray, network: np.ndarray, raw: np.ndarray,
                      depth_range: tuple[float, float]) -> np.ndarray:
    """(H,W) float32: ``auto``'s network ``weight`` with the raw readings outside the
    model's ``depth_range`` never blended: weight 1 where it was 1 and the network is not
    at its range limit (:func:`at_range_limit`), 0 (the raw reading) elsewhere."""
    outside = out_of_range(raw, depth_range)
    if not outside.any():
        return weight
    network_wins = (weight >= 1) & ~at_range_limit(network, raw, depth_range)
    return np.where(outside, network_wins.astype(np.float32), weight).astype(np.float32)


def blend_by_weight(network: np.ndarray, raw: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(H,W) metres: ``weight`` x ``network`` + (1 - ``weight``) x ``raw``, with the
    network's value itself where the weight is 1 and the raw depth's exactly where it is 0."""
    network, raw, weight = np.broadcast_arrays(network, raw, weight)
    full = weight >= 1
    out = np.where(full, network, raw).astype(np.result_type(weight, network, raw),
                   copy=False)
    # the blend is worked out only where it is used, the same float operations there
    between = ~(full | (weight <= 0))
    if between.any():
        share = weight[between]
        out[between] = share * network[between] + (1 - share) * raw[between]
    return out


def policy_weight(policy: Policy, network: np.ndarray, raw: np.ndarray,
                  mask: np.ndarray | None, raw_valid: np.ndarray,
                  probability: np.ndarray | None = None,
                  depth_range: tuple[float, float] | None = None,
                  auto: np.ndarray | None = None) -> np.ndarray:
    """(H,W) float32 in [0, 1]: the network's share of each output pixel under ``policy``
    (0: the raw depth exactly, 1: the network's). Arguments as :func:`apply_policy`;
    ``auto``: :func:`auto_weight` of ``probability`` when the caller has it already."""
    if policy == "fill-mask":
        return np.asarray(mask, bool).astype(np.float32)
    if policy == "fill-missing":
        return (~raw_valid).astype(np.float32)
    if policy in MASK_HEAD_POLICIES:
        if probability is None:
            raise ValueError(f"policy {policy!r} needs the network's transparency probability")
        weight = network_weight(probability, raw_valid, auto)
        if depth_range is not None:
            weight = keep_out_of_range(weight, network, raw, depth_range)
        return weight
    return np.ones(raw.shape, np.float32)


def complete_by_policy(policy: Policy, network: np.ndarray, raw: np.ndarray,
                       mask: np.ndarray | None, raw_valid: np.ndarray,
                       probability: np.ndarray | None = None,
                       depth_range: tuple[float, float] | None = None,
                       auto: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(depth, weight): the (H,W) metres of :func:`apply_policy` and the (H,W) float32
    network share of :func:`policy_weight` it was blended with (``auto`` as there)."""
    weight = policy_weight(policy, network, raw, mask, raw_valid, probability, depth_range,
                           auto)
    if policy == "auto-anchored":
        kept = raw_valid & (weight <= 0)
        if depth_range is not None:
            kept &= ~out_of_range(raw, depth_range)
        network = anchor_to_raw(network, raw, kept, anchor_sigma_px(raw.shape))
    return blend_by_weight(network, raw, weight), weight


def apply_policy(policy: Policy, network: np.ndarray, raw: np.ndarray,
                 mask: np.ndarray | None, raw_valid: np.ndarray,
                 probability: np.ndarray | None = None,
                 depth_range: tuple[float, float] | None = None) -> np.ndarray:
    """(H,W) metres: the network's ``network`` (H,W) metres combined with the ``raw``
    (H,W) metres by ``policy``; ``mask`` (H,W) bool is needed by "fill-mask",
    ``raw_valid`` (H,W) bool marks the raw readings "fill-missing" and "auto" may keep (the
    camera's: > 0 at any range), ``probability`` (H,W) in [0, 1], the network's
    transparency mask, is needed by "auto" and "auto-anchored" (checked beforehand by
    :func:`check_policy`), and ``depth_range`` (lo, hi) metres is the model's range, for
    the raw readings outside it (see the module docstring; None: no reading is outside).
    Where a policy keeps the raw depth the output is ``raw``'s value exactly."""
    return complete_by_policy(policy, network, raw, mask, raw_valid, probability,
                              depth_range)[0]
