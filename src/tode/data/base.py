"""The dataset base class shared by every kind: frame list, error policy, epochs."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torch.utils.data import Dataset

from tode.data.kinds import ON_ERROR_CHOICES
from tode.data.preprocess import Preprocessing, RgbResize
from tode.data.sample import Item, RawFrame, finalize
from tode.errors import InputError

log = logging.getLogger("tode.data")


@dataclass
class FrameRef:
    """One frame of a dataset before it is read: its id, camera, the files it needs
    (name -> path) and extra metadata copied into the item's ``meta``."""

    frame: str
    camera: str
    files: dict[str, Path]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def source(self) -> str:
        """The path that identifies the frame (its colour image, else its first file)."""
        return str(self.files.get("rgb", next(iter(self.files.values()), "")))


class Unset:
    """The type of :data:`UNSET`."""

    def __repr__(self) -> str:
        return "UNSET"


#: a preprocessing option left out (``size``, ``depth_range``, ``rgb_resize``): its
#: default, or the value of ``preprocessing=``
UNSET = Unset()
#: the reader options that may be None, beyond what a Preprocessing holds: ``size``
#: (native resolution) and ``depth_range`` (every finite depth kept)
NONE_OPTIONS = ("size", "depth_range")


def resolve_preprocessing(size: Sequence[int] | Unset | None,
                          depth_range: Sequence[float] | Unset | None,
                          rgb_resize: str | Unset, preprocessing: Preprocessing | None
                          ) -> tuple[Preprocessing, bool, bool]:
    """(preprocessing, native, limit) of a reader, the arguments of
    :func:`~tode.data.sample.finalize`: its :class:`~tode.data.preprocess.Preprocessing`,
    whether it keeps the frames' own resolution and whether it limits the depth to that
    preprocessing's range. That is ``preprocessing`` (at its size, limited), or the options
    given one by one over the package default (:meth:`Preprocessing.override
    <tode.data.preprocess.Preprocessing.override>`, the one override rule and validator):
    a left-out or None size is native, a left-out range
    :data:`~tode.data.preprocess.DEFAULT_DEPTH_RANGE`, None keeps every finite depth, a
    left-out colour resizing :data:`~tode.data.preprocess.DEFAULT_RGB_RESIZE`. InputError
    for both at once."""
    options = {name: value for name, value in (("size", size), ("depth_range", depth_range),
                                               ("rgb_resize", rgb_resize))
               if value is not UNSET}
    if preprocessing is not None:
        if not isinstance(preprocessing, Preprocessing):
            raise InputError("preprocessing must be a tode.data.preprocess.Preprocessing, got "
                             f"{type(preprocessing).__name__}")
        if options:
            raise InputError(f"give preprocessing= or {', '.join(f'{n}=' for n in options)}, "
                             "not both")
        return preprocessing, False, True
    resolved = Preprocessing().override(**{
        name: value for name, value in options.items()
        if value is not None or name not in NONE_OPTIONS})
    native = options.get("size") is None
    limit = "depth_range" not in options or options["depth_range"] is not None
    return resolved, native, limit


def check_common_options(transform: Callable[[Item], Item] | None, on_error: str,
                         raw_transform: Callable[[RawFrame], RawFrame] | None = None) -> None:
    """Validate the options every kind takes besides the preprocessing."""
    for name, value in (("transform", transform), ("raw_transform", raw_transform)):
        if value is not None and not callable(value):
            raise InputError(f"{name} must be callable, got {type(value).__name__}")
    if on_error not in ON_ERROR_CHOICES:
        raise InputError(f"on_error must be one of {', '.join(ON_ERROR_CHOICES)}, "
                         f"got {on_error!r}")


class FrameDataset(Dataset):
    """Base of every reader: subclasses list :class:`FrameRef` s and implement
    :meth:`read_frame`; this class resizes, range-limits, transforms and applies the error
    policy.

    The preprocessing is ``preprocessing=`` (a :class:`~tode.data.preprocess.Preprocessing`,
    e.g. a network's ``model.preprocessing``) or the options ``size`` (None: native),
    ``depth_range`` (None: every finite depth) and ``rgb_resize``
    (:func:`resolve_preprocessing`). ``raw_transform`` (e.g.
    :class:`~tode.data.transforms.RandomZoom`) is called on each decoded
    :class:`~tode.data.sample.RawFrame` at its stored resolution, before the resize;
    ``transform`` on the finished item. GT is range-limited like the raw depth unless
    ``limit_gt`` is False (evaluation: the protocol decides which GT counts).

    With ``on_error="raise"`` a bad frame raises :class:`InputError`. With ``"skip"`` it is
    logged (logger ``tode.data``), recorded in :attr:`skipped` (path, reason) and the next
    good frame is returned instead; when no frame can be read an InputError is raised.
    Counts are per process (each DataLoader worker logs its own).

    :meth:`set_epoch` stores the epoch in every item's ``meta`` so seeded transforms give a
    different sample each epoch (see :mod:`tode.data.transforms`). DataLoader workers get a
    copy of the dataset when they start, so call it before each epoch with
    ``persistent_workers=False`` (the default).
    """

    kind = "frames"
    #: whether the frames carry transparent masks (a folder of captures without a ``mask``
    #: pattern has none: its masks are all False)
    has_masks = True

    def __init__(self, root: Path, frames: list[FrameRef], *,
                 size: tuple[int, int] | Unset | None = UNSET,
                 depth_range: tuple[float, float] | Unset | None = UNSET,
                 transform: Callable[[Item], Item] | None = None, on_error: str = "raise",
                 rgb_resize: RgbResize | Unset = UNSET,
                 raw_transform: Callable[[RawFrame], RawFrame] | None = None,
                 preprocessing: Preprocessing | None = None, limit_gt: bool = True) -> None:
        self._preprocessing, native, limit = resolve_preprocessing(
            size, depth_range, rgb_resize, preprocessing)
        self.size = None if native else self._preprocessing.size
        self.depth_range = self._preprocessing.depth_range if limit else None
        self.rgb_resize = self._preprocessing.rgb_resize
        check_common_options(transform, on_error, raw_transform)
        self.limit_gt = bool(limit_gt)
        self.root = Path(root)
        self.frames = frames
        self.transform = transform
        self.raw_transform = raw_transform
        self.on_error = on_error
        self.epoch = 0
        self.skipped: list[tuple[str, str]] = []
        self._bad: set[int] = set()

    def __len__(self) -> int:
        return len(self.frames)

    def set_epoch(self, epoch: int) -> None:
        """Set the epoch that seeded transforms mix into each frame's random stream."""
        self.epoch = int(epoch)

    def read_frame(self, ref: FrameRef) -> RawFrame:
        """Decode one frame at its stored resolution (implemented by each kind)."""
        raise NotImplementedError

    def read_raw(self, index: int) -> RawFrame:
        """The decoded frame ``index`` with its metadata, before resizing."""
        ref = self.frames[index]
        raw = self.read_frame(ref)
        raw.meta = {"source": ref.source, "kind": self.kind, "camera": ref.camera,
                    "frame": ref.frame, **ref.extra, "index": index, "epoch": self.epoch}
        raw.files.update({name: str(path) for name, path in ref.files.items()
                          if name not in raw.files})
        return raw

    def load(self, index: int) -> Item:
        """Item ``index`` (through ``raw_transform`` when set) resized and range-limited,
        without the transform; errors raise."""
        raw = self.read_raw(index)
        if self.raw_transform is not None:
            raw = self.raw_transform(raw)
        return finalize(raw, self._preprocessing, native=self.size is None,
                        limit=self.depth_range is not None, limit_gt=self.limit_gt)

    def __getitem__(self, index: int) -> Item:
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} frames")
        for attempt in range(len(self)):
            current = (index + attempt) % len(self)
            if current in self._bad:
                continue
            try:
                item = self.load(current)
            except InputError as err:
                if self.on_error == "raise":
                    raise
                self._bad.add(current)
                self.skipped.append((self.frames[current].source, str(err)))
                log.warning("skipping frame %s: %s (%d skipped so far)",
                            self.frames[current].source, err, len(self.skipped))
                continue
            return self.transform(item) if self.transform is not None else item
        raise InputError(f"{self.root}: no frame could be read ({len(self.skipped)} skipped)")

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(root={str(self.root)!r}, frames={len(self)}, "
                f"size={self.size}, depth_range={self.depth_range}, "
                f"rgb_resize={self.rgb_resize!r}, limit_gt={self.limit_gt})")
