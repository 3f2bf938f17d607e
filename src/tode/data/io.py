"""Low-level readers for the on-disk formats of the public datasets.

Every reader returns numpy arrays and raises :class:`tode.errors.InputError` with a one-line
message naming the file and the problem (missing, unreadable, wrong dtype, no depth channel,
unparsable intrinsics). Depth is returned in metres as float32 with NaN and infinities
already turned into 0 (invalid), except by :func:`read_depth_file` (users' captures), which
refuses them unless told to treat them as missing.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import struct
import sys
import threading
import warnings
from collections.abc import Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from tode.data.png import SIGNATURE as PNG_SIGNATURE
from tode.data.png import decode_png
from tode.errors import InputError, first_line

#: EXR channels that may hold depth, in order of preference ("RGB"/"RGBA" layers use channel 0)
EXR_DEPTH_CHANNELS = ("RGB", "RGBA", "R", "Y", "Z", "depth", "D")
#: what to do with NaN/inf in float depth: refuse ("error") or treat as missing ("missing")
NonFinite = Literal["error", "missing"]
NONFINITE: tuple[NonFinite, ...] = ("error", "missing")
#: units per metre of integer depth files when no scale is given (millimetres)
DEFAULT_DEPTH_SCALE = 1000.0
#: the depth file formats :func:`read_depth_file` decodes
DEPTH_FILE_SUFFIXES = (".png", ".tif", ".tiff", ".exr", ".npy")
#: value above which a 0/255 mask pixel counts as set
MASK_0255_THRESHOLD = 127
#: the most pixels (width x height; elements of a .npy) a capture's file may claim: 100
#: megapixels, over ten times a 4K colour frame and a hundred times a 1280x720 depth frame.
#: A PNG/JPEG/TIFF/EXR/.npy header claiming more (a corrupt or hostile file) is refused
#: before anything is decoded or allocated, so it costs neither minutes of decoding nor
#: gigabytes of memory; other formats are left to OpenCV's own limit (2**30 pixels)
MAX_IMAGE_PIXELS = 100_000_000
#: the most numbers an intrinsics entry may hold (a 3x3 matrix)
_MAX_INTRINSICS_NUMBERS = 9
#: JPEG markers that stand alone (no length field): TEM, RST0-7, SOI
_JPEG_STANDALONE = {0x01, *range(0xD0, 0xD8), 0xD8}
#: JPEG start-of-frame markers (they hold the image size); C4, C8 and CC are not frames
_JPEG_FRAMES = set(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_JPEG_START_OF_SCAN = 0xDA
#: TIFF byte-order marks -> struct prefix; tags and field types of the image size
_TIFF_ORDERS = {b"II*\x00": "<", b"MM\x00*": ">"}
_TIFF_WIDTH, _TIFF_HEIGHT = 256, 257
_TIFF_SHORT, _TIFF_LONG = 3, 4
_TIFF_ENTRY_BYTES = 12
#: the depth scales that float32 division can use (units per metre), as Python floats
_SCALE_MIN = float(np.finfo(np.float32).tiny)
_SCALE_MAX = float(np.finfo(np.float32).max)
#: keys that name the principal point in intrinsics dictionaries (ours, RealSense's)
_CX_KEYS = ("cx", "ppx")
_CY_KEYS = ("cy", "ppy")
_MATRIX_KEYS = ("K", "k", "camera_matrix", "intrinsic_matrix", "intrinsics", "matrix")
_WIDTH_KEYS = ("width", "xres", "image_width", "w")
_HEIGHT_KEYS = ("height", "yres", "image_height", "h")
_INTRINSICS_EXTENSIONS = (".yaml", ".yml", ".json", ".npy", ".txt")
#: the process's standard error file descriptor, and a lock so that two threads decoding at
#: once do not restore each other's redirection
_STDERR_FD = 2
_STDOUT_FD = 1
_STDERR_LOCK = threading.Lock()


@contextmanager
def _native_stderr_silenced(stdout: bool = False) -> Iterator[None]:
    """Send what native code writes to the process's stderr (and with ``stdout`` its
    stdout) during the block to the null device: OpenCV's own ``[ WARN]`` / ``[ERROR]``
    log lines, libpng's / libjpeg's messages on a corrupt file and OpenEXR's (its Python
    bindings print their warnings to stdout), which the readers' one-line ``InputError``
    replaces (``cv2.utils.logging.setLogLevel`` alone leaves libpng's lines). Python's
    streams are flushed first so nothing already written is lost; other threads' writes
    to them during the block are lost too, so keep the block to one decode.
    """
    fds = (_STDERR_FD, _STDOUT_FD) if stdout else (_STDERR_FD,)
    sys.stderr.flush()
    sys.stdout.flush()
    with _STDERR_LOCK, ExitStack() as stack:
        for fd in fds:
            saved = os.dup(fd)
            stack.callback(os.close, saved)
            stack.callback(os.dup2, saved, fd)
            with open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), fd)
        yield


def _check_pixels(width: int, height: int, name: str, what: str = "image") -> None:
    """InputError naming ``name`` when a header claims more than :data:`MAX_IMAGE_PIXELS`."""
    if width * height > MAX_IMAGE_PIXELS:
        raise InputError(f"{name}: the {what} claims {width}x{height} pixels, more than the "
                         f"{MAX_IMAGE_PIXELS:,} tode reads (a corrupt file?)")


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of a JPEG's first start-of-frame marker, None before it is found."""
    pos = 2
    while pos + 9 <= len(data) and data[pos] == 0xFF:
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
        elif marker in _JPEG_STANDALONE:
            pos += 2
        elif marker in _JPEG_FRAMES:
            height, width = struct.unpack_from(">HH", data, pos + 5)
            return width, height
        elif marker == _JPEG_START_OF_SCAN:
            return None
        else:
            pos += 2 + struct.unpack_from(">H", data, pos + 2)[0]
    return None


def _tiff_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of a classic TIFF's first image, None when its tags are not there."""
    order = _TIFF_ORDERS[data[:4]]
    (offset,) = struct.unpack_from(order + "I", data, 4)
    (count,) = struct.unpack_from(order + "H", data, offset)
    size: dict[int, int] = {}
    for entry in range(count):
        at = offset + 2 + entry * _TIFF_ENTRY_BYTES
        tag, kind = struct.unpack_from(order + "HH", data, at)
        if tag in (_TIFF_WIDTH, _TIFF_HEIGHT) and kind in (_TIFF_SHORT, _TIFF_LONG):
            size[tag] = struct.unpack_from(order + ("H" if kind == _TIFF_SHORT else "I"),
                                           data, at + 8)[0]
    if _TIFF_WIDTH in size and _TIFF_HEIGHT in size:
        return size[_TIFF_WIDTH], size[_TIFF_HEIGHT]
    return None


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) that the header of PNG, JPEG or TIFF file bytes states, read
    without decoding; None for other formats or a header cut short (the decoder then
    refuses the file)."""
    try:
        if data.startswith(PNG_SIGNATURE) and data[12:16] == b"IHDR":
            width, height = struct.unpack_from(">II", data, 16)
            return width, height
        if data.startswith(b"\xff\xd8"):
            return _jpeg_size(data)
        if data[:4] in _TIFF_ORDERS:
            return _tiff_size(data)
    except struct.error:
        return None
    return None


def decode_image(data: bytes, flag: int, name: str, rgb: bool = False) -> np.ndarray | None:
    """Image file bytes decoded as ``cv2.imdecode(data, flag)`` (IMREAD_UNCHANGED or
    IMREAD_COLOR), same pixels; with ``rgb`` colour comes in RGB order instead of
    OpenCV's BGR. None when they do not decode; InputError naming ``name`` when the header
    claims more than :data:`MAX_IMAGE_PIXELS` (checked before decoding).

    PNGs without alpha (grey 8/16-bit, RGB 8-bit, and palette for colour reads: every PNG
    the datasets store) go to :func:`tode.data.png.decode_png`, about twice as fast as
    libpng; PNG decoding is nearly all of a TransCG frame's read time. Anything else, or a
    PNG it rejects, goes to OpenCV, whose messages about a corrupt file are silenced (the
    caller reports None as one line naming the file).
    """
    size = image_size(data)
    if size is not None:
        _check_pixels(*size, name)
    image = decode_png(data, flag, rgb)
    if image is not None:
        return image
    with _native_stderr_silenced():
        try:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
        except cv2.error:  # OpenCV's own refusals: an empty buffer, over 2**30 pixels
            return None
    if rgb and image is not None and image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def _imread(path: Path, flag: int, rgb: bool = False) -> np.ndarray | None:
    """``cv2.imread(path, flag)`` (IMREAD_UNCHANGED or IMREAD_COLOR), same pixels, by
    :func:`decode_image`; None when unreadable, InputError for an absurd pixel count."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    return decode_image(data, flag, str(path), rgb)


def _read_image(path: Path, flag: int, what: str, rgb: bool = False) -> np.ndarray:
    """Decode the image at ``path`` (see :func:`_imread`), InputError naming it otherwise."""
    _require_file(path)
    image = _imread(path, flag, rgb)
    if image is None:
        raise InputError(f"{path}: cannot decode the {what} image")
    return image


def _require_file(path: Path) -> None:
    if not path.is_file():
        raise InputError(f"{path}: file is missing")


def clean_depth(depth: np.ndarray) -> np.ndarray:
    """Return ``depth`` as float32 with NaN, +-inf and negative values set to 0 (invalid)."""
    depth = np.asarray(depth, dtype=np.float32)
    bad = ~np.isfinite(depth) | (depth < 0)
    if bad.any():
        depth = depth.copy()
        depth[bad] = 0.0
    return depth


def read_rgb(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a colour image (PNG, JPEG, ...) as (H,W,3) uint8 in RGB order.

    Alpha is dropped; 16-bit colour PNGs are reduced to 8 bits by OpenCV; grey images are
    expanded to three channels.
    """
    return _read_image(Path(path), cv2.IMREAD_COLOR, "colour", rgb=True)


def read_depth_png_units(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a single-channel uint16 depth PNG as stored: (H,W) uint16 in the file's units
    (e.g. millimetres), 0 = missing."""
    path = Path(path)
    image = _read_image(path, cv2.IMREAD_UNCHANGED, "depth")
    if image.dtype != np.uint16:
        raise InputError(f"{path}: depth PNG is {image.dtype}, expected uint16")
    if image.ndim != 2:
        raise InputError(f"{path}: depth PNG has {image.shape[2]} channels, expected 1")
    return image


def units_to_metres(depth: np.ndarray, scale: float) -> np.ndarray:
    """Integer depth in units of 1/``scale`` metre -> float32 metres."""
    return depth.astype(np.float32) / np.float32(scale)


def read_depth_png(path: str | os.PathLike[str], scale: float) -> np.ndarray:
    """Read a single-channel uint16 depth PNG and divide by ``scale`` (units per metre,
    e.g. 1000 for millimetres). Returns (H,W) float32 metres, 0 = missing."""
    return units_to_metres(read_depth_png_units(path), scale)


def _read_exr_channel(path: Path) -> np.ndarray:
    """The depth channel of an OpenEXR file as stored, (H,W) half or float (NaN/inf kept)."""
    import OpenEXR

    _require_file(path)
    try:
        # the header first: its data window's pixel count is checked before any pixels
        # are allocated; the bindings and the library print their errors themselves
        with _native_stderr_silenced(stdout=True):
            with OpenEXR.File(str(path), header_only=True) as exr:
                windows = [part.header["dataWindow"] for part in exr.parts]
            for (x_min, y_min), (x_max, y_max) in windows:
                _check_pixels(int(x_max) - int(x_min) + 1, int(y_max) - int(y_min) + 1,
                              str(path), "OpenEXR file")
            with OpenEXR.File(str(path)) as exr:
                channels = {name: channel.pixels for name, channel in exr.channels().items()}
    except InputError:
        raise
    except Exception as err:  # the bindings raise plain RuntimeError/OSError on bad files
        raise InputError(f"{path}: cannot read the OpenEXR file ({err})") from err
    for name in EXR_DEPTH_CHANNELS:
        if name in channels:
            data = channels[name]
            break
    else:
        if len(channels) != 1:
            raise InputError(f"{path}: no depth channel in the EXR (channels: "
                             f"{', '.join(sorted(channels)) or 'none'})")
        data = next(iter(channels.values()))
    if data is None or data.ndim not in (2, 3):
        raise InputError(f"{path}: EXR depth channel has an unexpected layout")
    return data[..., 0] if data.ndim == 3 else data


def read_exr_depth(path: str | os.PathLike[str]) -> np.ndarray:
    """Read planar depth in metres from an OpenEXR file (half or float).

    Supports one ``"RGB"`` layer of shape (H,W,3) (the ClearGrasp files; channel 0 is used)
    and separately named channels (R, or a single Y/Z/depth channel, or the only channel).
    Returns (H,W) float32, NaN/inf -> 0.
    """
    return clean_depth(_read_exr_channel(Path(path)))


def _load_npy(path: Path, what: str) -> np.ndarray:
    """The array of a .npy file, read once its header's element count is checked against
    :data:`MAX_IMAGE_PIXELS` (so an absurd header allocates nothing); InputError naming the
    file when it is no .npy (a .npz archive included) or cannot be read."""
    try:
        with open(path, "rb") as fp:
            version = np.lib.format.read_magic(fp)
            # version 3.0 differs from 2.0 in the header's text encoding alone
            read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                           else np.lib.format.read_array_header_2_0)
            shape, _, _ = read_header(fp)
        if math.prod(shape) > MAX_IMAGE_PIXELS:
            raise InputError(f"{path}: the .npy {what} claims shape {shape}, more than the "
                             f"{MAX_IMAGE_PIXELS:,} values tode reads (a corrupt file?)")
        return np.load(path, allow_pickle=False)
    except InputError:
        raise
    except (OSError, ValueError, EOFError) as err:
        raise InputError(f"{path}: cannot read the .npy {what} ({first_line(err)})") from err


def _checked_scale(depth_scale: Any, name: str) -> float | None:
    """``depth_scale`` (units per metre) as a float, None for None; InputError naming
    ``name`` unless it is a positive number float32 division can use."""
    if depth_scale is None:
        return None
    if isinstance(depth_scale, bool) or not isinstance(depth_scale, numbers.Real) \
            or not _SCALE_MIN <= float(depth_scale) <= _SCALE_MAX:
        raise InputError(f"{name}: depth scale must be a positive number (units per metre), "
                         f"got {depth_scale!r}")
    return float(depth_scale)


def depth_to_metres(depth: np.ndarray, depth_scale: float | None,
                    nonfinite: NonFinite = "error", name: str = "depth") -> np.ndarray:
    """(H,W) depth as float32 metres: integer images are divided by ``depth_scale`` (units
    per metre, required for them), float images are metres (divided by ``depth_scale`` when
    given). Negative values become 0; NaN/inf raise :class:`InputError` unless
    ``nonfinite="missing"`` (then 0). ``name`` starts the error messages (a file, or
    "depth")."""
    try:
        depth = np.asarray(depth)
    except (TypeError, ValueError) as err:  # ragged nested sequences
        raise InputError(f"{name}: depth is not an array ({err})") from None
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise InputError(f"{name}: depth must be (H,W), got shape {depth.shape}")
    depth_scale = _checked_scale(depth_scale, name)
    if nonfinite not in NONFINITE:
        raise InputError(f"nonfinite must be one of {', '.join(NONFINITE)}, got {nonfinite!r}")
    # dtype kinds, not np.issubdtype: timedelta64 counts as an integer there
    if depth.dtype.kind in "iu":
        if depth_scale is None:
            raise InputError(f"{name}: {depth.dtype} depth needs a depth scale (units per metre, "
                             "e.g. 1000 for millimetres)")
        metres = units_to_metres(depth, depth_scale)
    elif depth.dtype.kind == "f":
        metres = depth.astype(np.float32)
        if depth_scale is not None:
            metres = metres / np.float32(depth_scale)
    else:
        raise InputError(f"{name}: unsupported depth dtype {depth.dtype}")
    bad = ~np.isfinite(metres)
    if bad.any():
        if nonfinite != "missing":
            raise InputError(f"{name}: {int(bad.sum())} NaN/inf depth values (mark missing "
                             "depth with 0, or allow treating them as missing)")
        metres = np.where(bad, np.float32(0), metres)
    return np.maximum(metres, np.float32(0))


def read_depth_file(path: str | os.PathLike[str], depth_scale: float | None = None,
                    nonfinite: NonFinite = "error") -> tuple[np.ndarray, float]:
    """Depth of a user's capture in metres, the one decoder of ``tode complete`` and the
    ``folder`` dataset kind.

    Integer PNG/TIFF: units of 1/``depth_scale`` metre (default
    :data:`DEFAULT_DEPTH_SCALE`, millimetres); 8-bit depth (usually a preview image, not
    depth) only with an explicit ``depth_scale``. Float TIFF/EXR/.npy:
    metres (``depth_scale`` does not apply). NaN/inf raise :class:`InputError` unless
    ``nonfinite="missing"``; negative values become 0 (missing).

    Returns ((H,W) float32 metres, the scale in units per metre to write it back as uint16).
    """
    path = Path(path)
    _require_file(path)
    suffix = path.suffix.lower()
    if suffix not in DEPTH_FILE_SUFFIXES:
        raise InputError(f"{path}: unknown depth format (use {', '.join(DEPTH_FILE_SUFFIXES)})")
    given_scale = _checked_scale(depth_scale, str(path))
    if suffix == ".exr":
        data = _read_exr_channel(path)
    elif suffix == ".npy":
        data = np.squeeze(_load_npy(path, "depth"))
    else:
        data = _read_image(path, cv2.IMREAD_UNCHANGED, "depth")
    if data.ndim != 2:
        raise InputError(f"{path}: depth has shape {data.shape}; expected one channel")
    if data.dtype == np.uint8 and depth_scale is None:
        raise InputError(f"{path}: 8-bit depth needs an explicit depth scale (units per "
                         "metre); 8 bits usually means a preview image, not depth")
    scale = DEFAULT_DEPTH_SCALE if given_scale is None else given_scale
    integer = data.dtype.kind in "iu"
    metres = depth_to_metres(data, scale if integer else None, nonfinite, str(path))
    return metres, scale


def read_mask(path: str | os.PathLike[str], convention: str) -> np.ndarray:
    """Read a uint8 mask as (H,W) bool.

    ``convention``: ``"0255"`` (set where > 127, ClearGrasp), ``"01"`` (set where > 0,
    TransCG) or ``"auto"`` (0/1 files when the maximum is 1, else 0/255). A colour mask uses
    its first channel.
    """
    path = Path(path)
    image = _read_image(path, cv2.IMREAD_UNCHANGED, "mask")
    if image.dtype != np.uint8:
        raise InputError(f"{path}: mask is {image.dtype}, expected uint8")
    if image.ndim == 3:
        image = image[..., 0]
    if convention == "auto":
        convention = "01" if image.max(initial=0) <= 1 else "0255"
    if convention == "01":
        return image > 0
    if convention == "0255":
        return image > MASK_0255_THRESHOLD
    raise ValueError(f"unknown mask convention {convention!r}")


def read_json(path: str | os.PathLike[str]) -> Any:
    """Parse a JSON file; InputError naming the file when missing or malformed."""
    path = Path(path)
    _require_file(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise InputError(f"{path}: cannot parse JSON ({err})") from err


def _first(mapping: Mapping[str, Any], keys: tuple[str, ...]) -> Any:
    return next((mapping[k] for k in keys if k in mapping), None)


def _numbers(value: Any, path: Path) -> np.ndarray:
    """An intrinsics entry parsed from JSON/YAML (a number, a list of them or a list of
    rows) as a flat float64 array; InputError for anything else. The structure is checked
    before numpy sees it: a YAML alias can nest a list in itself millions of times."""
    flat: list[Any] = []
    for row in value if isinstance(value, list | tuple) else [value]:
        flat.extend(row if isinstance(row, list | tuple) else [row])
        if len(flat) > _MAX_INTRINSICS_NUMBERS:
            raise InputError(f"{path}: intrinsics hold more than "
                             f"{_MAX_INTRINSICS_NUMBERS} numbers where a matrix is expected")
    if not all(isinstance(item, int | float | str) for item in flat):
        raise InputError(f"{path}: intrinsics hold something that is not a number")
    try:
        return np.array(flat, dtype=np.float64)
    except (ValueError, OverflowError) as err:
        raise InputError(f"{path}: intrinsics hold something that is not a number "
                         f"({err})") from None


def _stated_size(width: Any, height: Any, path: Path) -> tuple[int, int]:
    """The image size an intrinsics file states (numbers or numeric strings), InputError
    unless both are whole numbers >= 1 and at most :data:`MAX_IMAGE_PIXELS` in all."""
    values = _numbers([width, height], path)
    whole = all(1 <= v <= MAX_IMAGE_PIXELS and v == int(v) for v in values)
    if any(isinstance(v, list | tuple) for v in (width, height)) or not whole \
            or values.prod() > MAX_IMAGE_PIXELS:
        raise InputError(f"{path}: intrinsics state an image size of {width!r} x {height!r}; "
                         "expected two whole numbers >= 1")
    return int(values[0]), int(values[1])


def _matrix_from_numbers(values: np.ndarray, path: Path) -> np.ndarray:
    """K from 9 numbers (row-major, or column-major as Open3D writes) or 4 (fx fy cx cy)."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size == 4:
        fx, fy, cx, cy = values
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
    if values.size != 9:
        raise InputError(f"{path}: intrinsics need 9 numbers (3x3) or 4 (fx fy cx cy), "
                         f"got {values.size}")
    K = values.reshape(3, 3)
    if not np.allclose(K[2], [0, 0, 1]) and np.allclose(K.T[2], [0, 0, 1]):
        K = K.T
    return K


def _matrix_from_mapping(data: Mapping[str, Any], path: Path) -> np.ndarray:
    matrix = _first(data, _MATRIX_KEYS)
    if isinstance(matrix, Mapping) and "data" in matrix:
        matrix = matrix["data"]
    if matrix is not None and not isinstance(matrix, Mapping):
        return _matrix_from_numbers(_numbers(matrix, path), path)
    fx, fy = data.get("fx"), data.get("fy")
    cx, cy = _first(data, _CX_KEYS), _first(data, _CY_KEYS)
    if None in (fx, fy, cx, cy):
        raise InputError(f"{path}: intrinsics need fx, fy, cx, cy (or a 3x3 matrix)")
    if any(isinstance(v, list | tuple | Mapping) for v in (fx, fy, cx, cy)):
        raise InputError(f"{path}: intrinsics fx, fy, cx, cy must be numbers")
    return _matrix_from_numbers(_numbers([fx, fy, cx, cy], path), path)


def read_intrinsics(path: str | os.PathLike[str]) -> tuple[np.ndarray, tuple[int, int] | None]:
    """Read pinhole intrinsics from a YAML/JSON (fx, fy, cx|ppx, cy|ppy or a 3x3 matrix
    under K/camera_matrix/intrinsic_matrix), a .npy (3x3) or a .txt (3x3 or fx fy cx cy).

    Returns ``(K, size)``: K float64 (3,3) in pixels, and the (width, height) it refers to
    when the file states it (keys width/height or xres/yres), else None.
    """
    import yaml

    path = Path(path)
    _require_file(path)
    suffix = path.suffix.lower()
    size = None
    try:
        if suffix == ".npy":
            K = _load_npy(path, "intrinsics")
            if K.shape != (3, 3):
                raise InputError(f"{path}: intrinsics .npy has shape {K.shape}, expected (3, 3)")
            if K.dtype.kind not in "iuf":
                raise InputError(f"{path}: intrinsics .npy holds {K.dtype}, expected numbers")
            K = K.astype(np.float64)
        elif suffix == ".txt":
            with warnings.catch_warnings():  # an empty file is refused below, not warned of
                warnings.simplefilter("ignore", UserWarning)
                numbers_read = np.loadtxt(path, dtype=np.float64, comments="#")
            K = _matrix_from_numbers(numbers_read, path)
        elif suffix in (".yaml", ".yml", ".json"):
            text = path.read_text(encoding="utf-8")
            # libyaml's parser where PyYAML has it: it refuses nesting over 1000 deep at
            # once, where the pure-Python one takes seconds to reach a RecursionError
            loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
            data = json.loads(text) if suffix == ".json" else yaml.load(text, Loader=loader)
            if not isinstance(data, Mapping):
                raise InputError(f"{path}: intrinsics file does not hold a mapping")
            K = _matrix_from_mapping(data, path)
            width, height = _first(data, _WIDTH_KEYS), _first(data, _HEIGHT_KEYS)
            if width is not None and height is not None:
                size = _stated_size(width, height, path)
        else:
            raise InputError(f"{path}: unknown intrinsics format (use one of "
                             f"{', '.join(_INTRINSICS_EXTENSIONS)})")
    except InputError:
        raise
    except (OSError, ValueError, TypeError, UnicodeDecodeError, yaml.YAMLError,
            RecursionError) as err:  # RecursionError: JSON/YAML nested thousands deep
        raise InputError(f"{path}: cannot parse the intrinsics ({first_line(err)})") from err
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{path}: intrinsics have a non-positive or non-finite focal length")
    return K, size
