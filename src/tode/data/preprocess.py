"""The one path from a frame's colour and raw depth to the network's inputs at size S.

What a network was trained with is one :class:`Preprocessing` value, and it is the
transform: training readers (:func:`tode.data.sample.finalize`), ``tode eval`` and
:class:`tode.DepthCompleter` all call :meth:`Preprocessing.network_inputs` (built on
:func:`prepare_colour` and :func:`prepare_depth`), so a frame gives the network the same
tensors whichever way it arrives, and explicit options change a preprocessing only
through :meth:`Preprocessing.override` (the one override rule). The training config holds
it, checkpoints and exports record it (metadata ``tode.data``), a loaded network and every
runner carry it as ``.preprocessing``, and readers, ``tode eval`` and ``DepthCompleter``
take it from there.

The rules, in the authors' order:

- colour: ``"bilinear"`` (the authors' loaders: float RGB resized with ``cv2.INTER_LINEAR``,
  no anti-aliasing) or ``"area"`` (``cv2.INTER_AREA`` on the 8-bit image when shrinking,
  bilinear when enlarging); then divided by 255.
- depth: nearest neighbour (``cv2.INTER_NEAREST``: holes and edges are not blurred into
  fake depths), then values outside ``[lo, hi]`` metres (and NaN/inf) become 0, so 0 =
  missing. Nearest resizing picks pixels, so the order of the two does not matter.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from numbers import Real
from typing import Any, Literal, get_args

import cv2
import numpy as np

from tode.data.io import units_to_metres
from tode.errors import InputError

RgbResize = Literal["bilinear", "area"]
RGB_RESIZES: tuple[str, ...] = get_args(RgbResize)
#: colour resizing of our own datasets and checkpoints when none is recorded
DEFAULT_RGB_RESIZE: RgbResize = "area"
#: the authors' loaders (and so their released weights)
AUTHORS_RGB_RESIZE: RgbResize = "bilinear"
#: network input size (width, height) in pixels when a checkpoint records none
DEFAULT_SIZE = (320, 240)
#: valid depth range in metres when none is given (the authors' loaders: [0, 10])
DEFAULT_DEPTH_RANGE = (0.0, 10.0)
RGB_MAX = 255.0


class PreprocessingError(InputError):
    """A preprocessing value that breaks the contract; ``field`` names it (``size``,
    ``depth_range`` or ``rgb_resize``), so a config can name its key."""

    def __init__(self, message: str, field: str = "") -> None:
        super().__init__(message)
        self.field = field


def _pair(value: Any) -> tuple[Any, Any] | None:
    """``value`` as a pair when it is a sequence (or 1-D array) of two numbers, not bools,
    else None."""
    if isinstance(value, np.ndarray):
        value = value.tolist() if value.ndim == 1 else None
    if not isinstance(value, Sequence) or isinstance(value, str | bytes) or len(value) != 2:
        return None
    if not all(isinstance(v, Real) and not isinstance(v, bool) for v in value):
        return None
    return value[0], value[1]


def check_size(size: Any) -> tuple[int, int]:
    """``size`` as (width, height) ints if it is two positive whole numbers of pixels, else
    :class:`PreprocessingError`."""
    pair = _pair(size)
    if pair is None or not all(float(v).is_integer() and v > 0 for v in pair):
        raise PreprocessingError("size must be (width, height) in positive whole pixels, "
                                 f"got {size!r}", "size")
    return int(pair[0]), int(pair[1])


def check_depth_range(depth_range: Any) -> tuple[float, float]:
    """``depth_range`` as (lo, hi) floats if it is two numbers of metres with
    ``0 <= lo < hi`` (hi may be infinite), else :class:`PreprocessingError`."""
    pair = _pair(depth_range)
    if pair is None or not 0 <= pair[0] < pair[1]:  # False for NaN
        raise PreprocessingError("depth_range must be (lo, hi) metres with 0 <= lo < hi, "
                                 f"got {depth_range!r}", "depth_range")
    return float(pair[0]), float(pair[1])


def check_rgb_resize(rgb_resize: Any) -> RgbResize:
    """``rgb_resize`` if it is one of :data:`RGB_RESIZES`, else
    :class:`PreprocessingError`."""
    if not isinstance(rgb_resize, str) or rgb_resize not in RGB_RESIZES:
        raise PreprocessingError(f"rgb_resize {rgb_resize!r} is not one of "
                                 f"{', '.join(RGB_RESIZES)}", "rgb_resize")
    return rgb_resize  # type: ignore[return-value]


@dataclass(frozen=True)
class Preprocessing:
    """What a network's inputs go through, the one contract between training, checkpoints,
    exports and every consumer (as timm's ``pretrained_cfg``): ``size`` (width, height)
    pixels, ``depth_range`` (lo, hi) metres, ``rgb_resize`` (see :data:`RGB_RESIZES`).

    Checked when made (:func:`check_size`, :func:`check_depth_range`,
    :func:`check_rgb_resize`: the one validator; a bad value raises
    :class:`PreprocessingError`, an :class:`~tode.errors.InputError`) and normalised to
    tuples of int and float, so ``Preprocessing(size=[320, 240])`` equals the default.
    A network carries its own as ``model.preprocessing``
    (:func:`tode.models.load_checkpoint`), a runner as ``runner.preprocessing``."""

    size: tuple[int, int] = DEFAULT_SIZE
    depth_range: tuple[float, float] = DEFAULT_DEPTH_RANGE
    rgb_resize: RgbResize = DEFAULT_RGB_RESIZE

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", check_size(self.size))
        object.__setattr__(self, "depth_range", check_depth_range(self.depth_range))
        check_rgb_resize(self.rgb_resize)

    def override(self, **given: Any) -> Preprocessing:
        """The one override rule: this preprocessing with each option ``given`` (``size``,
        ``depth_range``, ``rgb_resize``, as the fields) in place of its own, checked by the
        one validator (a bad value raises :class:`PreprocessingError` naming it, a name
        that is not a field TypeError); an option left out keeps this one's value.
        ``DepthCompleter`` applies its arguments over its runner's preprocessing, readers
        their options over the package default, :meth:`from_dict` a record's values over
        the package default; each passes only the options it was given."""
        return replace(self, **given)

    def network_inputs(self, rgb: np.ndarray, depth: np.ndarray,
                       size: tuple[int, int] | None = None, *,
                       depth_scale: float | None = None, limit: bool = True
                       ) -> tuple[np.ndarray, np.ndarray]:
        """The transform: a frame's colour (H,W,3) uint8 and raw depth (H,W) -> the
        network's inputs, colour (3,h,w) float32 in [0,1] and depth (1,h,w) float32
        metres (0 = missing), at ``size`` (width, height) pixels, :attr:`size` unless
        given (the frame's own (W, H) for native resolution: nothing is resized). Colour
        is resized as :attr:`rgb_resize` says, depth nearest; depth outside
        :attr:`depth_range` becomes 0 (only non-finite depth with ``limit=False``: a reader
        opened with ``depth_range=None``). ``depth`` is metres, or integer units of
        1/``depth_scale`` metre when ``depth_scale`` is given. See the module docstring
        for the rules."""
        size = self.size if size is None else size
        colour = prepare_colour(rgb, size, self.rgb_resize)
        raw = prepare_depth(depth, size, self.depth_range if limit else None, depth_scale)
        return np.ascontiguousarray(colour.transpose(2, 0, 1)), raw[None]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, as checkpoints and exports record it (``tode.data``)."""
        return {"size": list(self.size), "depth_range": list(self.depth_range),
                "rgb_resize": self.rgb_resize}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, source: str | os.PathLike[str] | None
                  = None) -> Preprocessing:
        """The one fallback rule: from a recorded dict (a checkpoint's or an export's
        ``tode.data``, a Lightning checkpoint's hyperparameter), a key it lacks (or holds
        as null) takes the package default (:data:`DEFAULT_SIZE`,
        :data:`DEFAULT_DEPTH_RANGE`, :data:`DEFAULT_RGB_RESIZE`: files that predate
        ``rgb_resize`` were trained on area-resized colour); other keys are ignored. A bad
        value raises :class:`PreprocessingError`, prefixed with ``source`` (the file)."""
        try:
            if data is not None and not isinstance(data, Mapping):
                raise PreprocessingError("recorded preprocessing must be a mapping, got "
                                         f"{type(data).__name__}")
            data = data or {}
            return cls().override(**{name: data[name] for name in PREPROCESSING_FIELDS
                                     if data.get(name) is not None})
        except PreprocessingError as err:
            if source is None:
                raise
            raise PreprocessingError(f"{source}: recorded preprocessing: {err}",
                                     err.field) from None


#: the fields of :class:`Preprocessing`, the keys of its recorded form
PREPROCESSING_FIELDS = tuple(f.name for f in fields(Preprocessing))
#: the authors' loaders for TransCG, ClearGrasp and OOD (what their weights expect)
AUTHORS_PREPROCESSING = Preprocessing(size=(320, 240), depth_range=(0.0, 10.0),
                                      rgb_resize=AUTHORS_RGB_RESIZE)


def preprocessing_of(carrier: Any) -> Preprocessing:
    """The :class:`Preprocessing` a network or runner carries (``.preprocessing``), the
    package default (``Preprocessing()``) when it carries none."""
    found = getattr(carrier, "preprocessing", None)
    return found if isinstance(found, Preprocessing) else Preprocessing()


def in_depth_range(depth: np.ndarray, depth_range: tuple[float, float] | None) -> np.ndarray:
    """Bool mask of the depths (metres) kept as valid: finite and ``lo <= d <= hi``
    (finite only when ``depth_range`` is None)."""
    if depth_range is None:
        return np.isfinite(depth)
    lo, hi = depth_range
    return (depth >= lo) & (depth <= hi)  # False for NaN


def limit_depth(depth: np.ndarray, depth_range: tuple[float, float] | None) -> np.ndarray:
    """float32 copy (or the array itself when nothing changes) with the depths outside
    ``depth_range`` (see :func:`in_depth_range`) set to 0."""
    depth = np.asarray(depth, dtype=np.float32)
    keep = in_depth_range(depth, depth_range)
    if keep.all():
        return depth
    return np.where(keep, depth, np.float32(0.0))


def resize_nearest_np(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of an (H,W) array to ``size`` (width, height)
    (OpenCV ``INTER_NEAREST``); bool arrays stay bool."""
    size = (int(size[0]), int(size[1]))
    if (image.shape[1], image.shape[0]) == size:
        return image
    if image.dtype == np.bool_:
        return cv2.resize(image.view(np.uint8), size,
                          interpolation=cv2.INTER_NEAREST).astype(bool)
    return cv2.resize(image, size, interpolation=cv2.INTER_NEAREST)


def resize_colour(rgb: np.ndarray, size: tuple[int, int],
                  rgb_resize: RgbResize = DEFAULT_RGB_RESIZE) -> np.ndarray:
    """Resize (H,W,3) colour (uint8 or float, any scale) to ``size`` (width, height),
    keeping its scale. ``"bilinear"``: ``INTER_LINEAR`` on float32 values, as the authors
    resize (returns float32); ``"area"``: ``INTER_AREA`` when shrinking both sides, else
    ``INTER_LINEAR``, in the input's dtype."""
    check_rgb_resize(rgb_resize)
    size = (int(size[0]), int(size[1]))
    if (rgb.shape[1], rgb.shape[0]) == size:
        return rgb
    if rgb_resize == "bilinear":
        return cv2.resize(rgb.astype(np.float32, copy=False), size,
                          interpolation=cv2.INTER_LINEAR)
    shrinking = size[0] <= rgb.shape[1] and size[1] <= rgb.shape[0]
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return cv2.resize(rgb, size, interpolation=interpolation)


def prepare_colour(rgb: np.ndarray, size: tuple[int, int] | None,
                   rgb_resize: RgbResize = DEFAULT_RGB_RESIZE) -> np.ndarray:
    """(H,W,3) uint8 RGB -> (h,w,3) float32 in [0,1] at ``size`` (width, height; None =
    as stored), resized as ``rgb_resize`` says."""
    if rgb.dtype != np.uint8:
        raise ValueError(f"colour must be uint8, got {rgb.dtype}")
    resized = rgb if size is None else resize_colour(rgb, size, rgb_resize)
    return resized.astype(np.float32) * np.float32(1 / RGB_MAX)


def prepare_depth(depth: np.ndarray, size: tuple[int, int] | None,
                  depth_range: tuple[float, float] | None,
                  depth_scale: float | None = None) -> np.ndarray:
    """(H,W) depth -> (h,w) float32 metres at ``size`` (nearest), 0 outside
    ``depth_range``. ``depth`` is metres, or integer units of 1/``depth_scale`` metre when
    ``depth_scale`` is given (converted after resizing, so only the kept pixels are)."""
    if size is not None:
        depth = resize_nearest_np(depth, size)
    if depth_scale is not None:
        depth = units_to_metres(depth, depth_scale)
    return limit_depth(depth, depth_range)

