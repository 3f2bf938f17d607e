"""Users' own captures, without torch: colour and depth files paired by a file-name
pattern, one pair read and checked, intrinsics fitted to the images.

A pattern is a path relative to the root whose file name holds ``{id}`` (the frame id,
shared by the partners), e.g. ``color/{id}.png`` and ``depth/{id}.png``. Depth files are
uint16 PNG/TIFF divided by ``depth_scale`` (units per metre; 1000 = millimetres, RealSense
L515 exports use 4000), or float TIFF/EXR/.npy in metres
(:func:`tode.data.io.read_depth_file`).

The pairing (:func:`find_pairs`), the reading of one capture (:func:`read_capture`) and the
fitting of intrinsics to the images (:func:`fit_intrinsics`) serve both the ``folder``
dataset kind (:class:`tode.data.folder.Folder`, which re-exports these names) and ``tode
complete``, which imports this module so that a run with a cached model needs no torch.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tode.data.io import NonFinite, read_depth_file, read_mask, read_rgb
from tode.errors import InputError
from tode.geometry import scale_intrinsics

ID = "{id}"
#: (colour, depth) patterns tried in order when none is given: the first with a match wins
DEFAULT_PATTERNS = (
    ("color/{id}.png", "depth/{id}.png"),
    ("color/{id}.jpg", "depth/{id}.png"),
    ("rgb/{id}.png", "depth/{id}.png"),
    ("rgb/{id}.jpg", "depth/{id}.png"),
    ("{id}_Color.png", "{id}_Depth.png"),
    ("{id}_color.png", "{id}_depth.png"),
    ("{id}_color.jpg", "{id}_depth.png"),
    ("{id}-color.png", "{id}-depth.png"),
    ("color_{id}.png", "depth_{id}.png"),
    ("rgb_{id}.png", "depth_{id}.png"),
    ("{id}_rgb.png", "{id}_depth.png"),
)
#: intrinsics files looked for in the root when ``intrinsics`` is not given
INTRINSICS_NAMES = ("intrinsics", "camera_intrinsics", "camera", "K", "cam_K")
INTRINSICS_EXTENSIONS = (".json", ".yaml", ".yml", ".npy", ".txt")
#: relative aspect-ratio difference up to which intrinsics stated for another image size are
#: rescaled rather than refused
ASPECT_TOLERANCE = 0.01
#: (K (3,3) pixels, the (width, height) the file states or None), as read_intrinsics gives
Intrinsics = tuple[np.ndarray, tuple[int, int] | None]


def _natural_key(text: str) -> list[Any]:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


def fill_pattern(pattern: str, frame_id: str) -> str:
    """``pattern`` with ``{id}`` replaced by ``frame_id``."""
    return pattern.replace(ID, frame_id)


def match_ids(root: Path, pattern: str) -> list[str]:
    """Frame ids of the files under ``root`` matching ``pattern`` (``{id}`` in the file
    name; ``*`` matches within a name), in natural order."""
    directory, _, name = pattern.rpartition("/")
    if ID not in name:
        raise InputError(f"pattern {pattern!r} must hold {ID} in its file name")
    if ID in directory or "*" in directory:
        raise InputError(f"pattern {pattern!r}: only the file name may hold {ID} or *")
    parts = [re.escape(part).replace(r"\*", "[^/]*") for part in name.split(ID)]
    regex = re.compile("(?P<id>.+?)".join(parts))
    folder = root / directory if directory else root
    if not folder.is_dir():
        return []
    ids = [m.group("id") for p in folder.iterdir() if p.is_file()
           and (m := regex.fullmatch(p.name)) is not None]
    return sorted(ids, key=_natural_key)


def find_intrinsics(root: Path) -> Path | None:
    """The first ``intrinsics.json`` / ``camera_intrinsics.yaml`` / ... found in ``root``."""
    for name in INTRINSICS_NAMES:
        for ext in INTRINSICS_EXTENSIONS:
            if (root / f"{name}{ext}").is_file():
                return root / f"{name}{ext}"
    return None


@dataclass
class Pairs:
    """Frames of a folder paired by id: the colour and depth patterns used, the paired ids
    (natural order) and the ids of colour files without a depth partner (left out)."""

    rgb_pattern: str
    depth_pattern: str
    ids: list[str]
    unpaired: list[str]


def find_pairs(root: Path, rgb: str | None = None, depth: str | None = None) -> Pairs:
    """Pair the colour and depth files of ``root`` by frame id with the ``rgb`` and
    ``depth`` patterns (give both or neither), or else the first of
    :data:`DEFAULT_PATTERNS` that pairs at least one frame. InputError when the folder is
    missing or nothing pairs."""
    if not root.is_dir():
        raise InputError(f"{root}: folder not found")
    if (rgb is None) != (depth is None):
        raise InputError("give both the colour and the depth pattern, or neither")
    candidates = [(rgb, depth)] if rgb is not None and depth is not None else DEFAULT_PATTERNS
    for rgb_pattern, depth_pattern in candidates:
        rgb_ids = match_ids(root, rgb_pattern)
        depth_ids = set(match_ids(root, depth_pattern))
        paired = [i for i in rgb_ids if i in depth_ids]
        if paired:
            unpaired = [i for i in rgb_ids if i not in depth_ids]
            return Pairs(rgb_pattern, depth_pattern, paired, unpaired)
    tried = "; ".join(f"{r} + {d}" for r, d in candidates)
    raise InputError(f"{root}: no colour/depth pairs found (tried {tried})")


def fit_intrinsics(intrinsics: Intrinsics, size: tuple[int, int],
                   source: Path | str) -> np.ndarray:
    """K (3,3, pixels) for images of ``size`` (width, height): as read when the file states
    no size or this one, rescaled (:func:`tode.geometry.scale_intrinsics`) when it states
    another size of the same aspect ratio (within :data:`ASPECT_TOLERANCE`), InputError
    naming ``source`` (the intrinsics file) for another aspect ratio."""
    K, stated = intrinsics
    if stated is None or tuple(stated) == tuple(size):
        return K
    if abs(stated[0] * size[1] - stated[1] * size[0]) > ASPECT_TOLERANCE * stated[0] * size[1]:
        raise InputError(f"{source}: intrinsics are for {stated[0]}x{stated[1]}, the images are "
                         f"{size[0]}x{size[1]} (another aspect ratio)")
    return scale_intrinsics(K, stated, size)


@dataclass
class Capture:
    """One capture as arrays at its stored size: ``rgb`` (H,W,3) uint8 RGB, ``depth``
    (H,W) float32 metres (0 = missing), ``depth_scale`` (units per metre to write depth
    back as uint16), ``mask`` (H,W) bool or None, ``K`` (3,3) float64 pixels or None."""

    rgb: np.ndarray
    depth: np.ndarray
    depth_scale: float
    mask: np.ndarray | None
    K: np.ndarray | None


def decode_capture(rgb: Path, depth: Path, mask: Path | None = None,
                   intrinsics: Intrinsics | None = None, intrinsics_file: Path | str = "",
                   depth_scale: float | None = None, nonfinite: NonFinite = "error"
                   ) -> Capture:
    """Decode one colour/depth pair (and its mask), each file once, without comparing
    their sizes: :func:`read_capture` compares them, ``tode complete`` leaves that to
    :meth:`tode.deploy.completer.DepthCompleter.prepare`. Depth is decoded by
    :func:`tode.data.io.read_depth_file` with ``depth_scale`` and ``nonfinite``; masks may
    be 0/1 or 0/255; ``intrinsics`` (as :func:`tode.data.io.read_intrinsics` returns them,
    from ``intrinsics_file``) are fitted to the colour image's size by
    :func:`fit_intrinsics`. Errors name the file."""
    colour = read_rgb(rgb)
    metres, scale = read_depth_file(depth, depth_scale, nonfinite)
    bits = None if mask is None else read_mask(mask, "auto")
    height, width = colour.shape[:2]
    K = None if intrinsics is None else fit_intrinsics(intrinsics, (width, height),
                                                        intrinsics_file)
    return Capture(colour, metres, scale, bits, K)


def read_capture(rgb: Path, depth: Path, mask: Path | None = None,
                 intrinsics: Intrinsics | None = None, intrinsics_file: Path | str = "",
                 depth_scale: float | None = None, nonfinite: NonFinite = "error") -> Capture:
    """Read one colour/depth pair (and its mask) with :func:`decode_capture` and check that
    the sizes agree; errors name the file."""
    capture = decode_capture(rgb, depth, mask, intrinsics, intrinsics_file, depth_scale,
                             nonfinite)
    height, width = capture.rgb.shape[:2]
    if capture.depth.shape != (height, width):
        raise InputError(f"{depth}: depth is {capture.depth.shape[1]}x"
                         f"{capture.depth.shape[0]} but colour {rgb.name} is {width}x{height} "
                         "pixels")
    if capture.mask is not None and capture.mask.shape != (height, width):
        raise InputError(f"{mask}: mask is {capture.mask.shape[1]}x{capture.mask.shape[0]} "
                         f"but the images are {width}x{height} pixels")
    return capture
