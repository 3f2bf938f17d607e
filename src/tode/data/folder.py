"""Users' own captures: colour and depth files paired by a file-name pattern.

A pattern is a path relative to the root whose file name holds ``{id}`` (the frame id,
shared by the partners), e.g. ``color/{id}.png`` and ``depth/{id}.png``. Depth files are
uint16 PNGs divided by ``depth_scale`` (units per metre; 1000 = millimetres, RealSense
L515 exports use 4000), or EXR/.npy in metres.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from tode.data.base import FrameDataset, FrameRef
from tode.data.io import read_depth_any, read_intrinsics, read_mask, read_rgb
from tode.data.sample import RawFrame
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
DEFAULT_DEPTH_SCALE = 1000.0


def _natural_key(text: str) -> list[Any]:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text)]


def _fill(pattern: str, frame_id: str) -> str:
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


class Folder(FrameDataset):
    """Pairs of colour and depth files in a folder.

    Options: ``rgb`` and ``depth`` patterns (default: the first of
    :data:`DEFAULT_PATTERNS` that matches); ``depth_scale`` (PNG units per metre, 1000);
    ``intrinsics``: a file (yaml/json/npy/txt) or a per-frame pattern with ``{id}``,
    relative to the root or absolute (default: an ``intrinsics.*``/``camera_intrinsics.*``
    in the root; required); optional ``depth_gt`` and ``mask`` patterns (without them GT is
    all 0 = invalid and the mask all False; masks may be 0/1 or 0/255); ``camera`` (a name
    for ``meta``, default ``"folder"``).
    """

    kind = "folder"

    def __init__(self, root: str | Path, split: str | None = None, *, rgb: str | None = None,
                 depth: str | None = None, depth_gt: str | None = None,
                 mask: str | None = None, intrinsics: str | Path | None = None,
                 depth_scale: float = DEFAULT_DEPTH_SCALE, camera: str = "folder",
                 **common: Any) -> None:
        root = Path(root)
        if split is not None:
            raise InputError(f"folder datasets have no splits (got {split!r})")
        if depth_scale <= 0:
            raise InputError(f"depth_scale must be positive (units per metre), "
                             f"got {depth_scale!r}")
        if (rgb is None) != (depth is None):
            raise InputError("give both the rgb and the depth pattern, or neither")
        candidates = [(rgb, depth)] if rgb is not None else list(DEFAULT_PATTERNS)
        found = next(((c, d, ids) for c, d in candidates if (ids := match_ids(root, c))), None)
        if found is None:
            tried = ", ".join(c for c, _ in candidates)
            raise InputError(f"{root}: no colour files match {tried}; pass rgb= and depth= "
                             f"patterns")
        rgb_pattern, depth_pattern, ids = found
        self.depth_scale = float(depth_scale)
        self.patterns = {"rgb": rgb_pattern, "depth": depth_pattern, "depth_gt": depth_gt,
                         "mask": mask}
        intrinsics_pattern = self._intrinsics_pattern(root, intrinsics)
        self._shared_K: tuple[np.ndarray, tuple[int, int] | None] | None = None
        if ID not in intrinsics_pattern:
            self._shared_K = read_intrinsics(intrinsics_pattern)
        frames = []
        for frame_id in ids:
            files = {name: root / _fill(pattern, frame_id)
                     for name, pattern in self.patterns.items() if pattern is not None}
            files["intrinsics"] = Path(_fill(intrinsics_pattern, frame_id))
            frames.append(FrameRef(frame=frame_id, camera=camera, files=files))
        super().__init__(root, frames, **common)

    @staticmethod
    def _intrinsics_pattern(root: Path, intrinsics: str | Path | None) -> str:
        if intrinsics is None:
            found = find_intrinsics(root)
            if found is None:
                names = ", ".join(f"{n}{e}" for n in INTRINSICS_NAMES[:2]
                                  for e in INTRINSICS_EXTENSIONS)
                raise InputError(f"{root}: no intrinsics file found (looked for {names}); "
                                 f"pass intrinsics=FILE")
            return str(found)
        path = Path(intrinsics)
        return str(path if path.is_absolute() else root / path)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        rgb = read_rgb(ref.files["rgb"])
        depth = read_depth_any(ref.files["depth"], self.depth_scale)
        shape = depth.shape
        gt = (read_depth_any(ref.files["depth_gt"], self.depth_scale)
              if "depth_gt" in ref.files else np.zeros(shape, dtype=np.float32))
        mask = (read_mask(ref.files["mask"], "auto") if "mask" in ref.files
                else np.zeros(shape, dtype=bool))
        K, stated = self._shared_K or read_intrinsics(ref.files["intrinsics"])
        size = (rgb.shape[1], rgb.shape[0])
        if stated is not None and stated != size:
            K = scale_intrinsics(K, stated, size)
        return RawFrame(rgb, depth, gt, mask, K, {})
