"""Low-level readers for the on-disk formats of the public datasets.

Every reader returns numpy arrays and raises :class:`tode.errors.InputError` with a one-line
message naming the file and the problem (missing, unreadable, wrong dtype, no depth channel,
unparsable intrinsics). Depth is returned in metres as float32 with NaN and infinities
already turned into 0 (invalid), except by :func:`read_depth_file` (users' captures), which
refuses them unless told to treat them as missing.
"""

from __future__ import annotations

import json
import os
import sys
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from tode.data.png import decode_png
from tode.errors import InputError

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
_STDERR_LOCK = threading.Lock()


@contextmanager
def _native_stderr_silenced() -> Iterator[None]:
    """Send what native code writes to the process's stderr during the block to the null
    device: OpenCV's own ``[ WARN]`` / ``[ERROR]`` log lines and libpng's / libjpeg's
    messages on a corrupt file, which the readers' one-line ``InputError`` replaces
    (``cv2.utils.logging.setLogLevel`` alone leaves libpng's lines). Python's
    ``sys.stderr`` is flushed first so nothing already written is lost; other threads'
    writes to stderr during the block are lost too, so keep the block to one decode.
    """
    sys.stderr.flush()
    with _STDERR_LOCK:
        saved = os.dup(_STDERR_FD)
        try:
            with open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), _STDERR_FD)
            yield
        finally:
            os.dup2(saved, _STDERR_FD)
            os.close(saved)


def _imread(path: Path, flag: int, rgb: bool = False) -> np.ndarray | None:
    """``cv2.imread(path, flag)`` (IMREAD_UNCHANGED or IMREAD_COLOR), same pixels; with
    ``rgb`` colour comes in RGB order instead of OpenCV's BGR. None when unreadable.

    PNGs without alpha (grey 8/16-bit, RGB 8-bit, and palette for colour reads: every PNG
    the datasets store) go to :func:`tode.data.png.decode_png`, about twice as fast as
    libpng; PNG decoding is nearly all of a TransCG frame's read time. Anything else, or a
    PNG it rejects, goes to OpenCV, whose messages about a corrupt file are silenced (the
    caller reports None as one line naming the file).
    """
    try:
        data = path.read_bytes()
    except OSError:
        return None
    image = decode_png(data, flag, rgb)
    if image is not None:
        return image
    with _native_stderr_silenced():
        image = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if rgb and image is not None and image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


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
        with OpenEXR.File(str(path)) as exr:
            channels = {name: channel.pixels for name, channel in exr.channels().items()}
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


def depth_to_metres(depth: np.ndarray, depth_scale: float | None,
                    nonfinite: NonFinite = "error", name: str = "depth") -> np.ndarray:
    """(H,W) depth as float32 metres: integer images are divided by ``depth_scale`` (units
    per metre, required for them), float images are metres (divided by ``depth_scale`` when
    given). Negative values become 0; NaN/inf raise :class:`InputError` unless
    ``nonfinite="missing"`` (then 0). ``name`` starts the error messages (a file, or
    "depth")."""
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.ndim != 2:
        raise InputError(f"{name}: depth must be (H,W), got shape {depth.shape}")
    if depth_scale is not None and not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"{name}: depth scale must be a positive number, got {depth_scale}")
    if nonfinite not in NONFINITE:
        raise InputError(f"nonfinite must be one of {', '.join(NONFINITE)}, got {nonfinite!r}")
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None:
            raise InputError(f"{name}: {depth.dtype} depth needs a depth scale (units per metre, "
                             "e.g. 1000 for millimetres)")
        metres = units_to_metres(depth, depth_scale)
    elif np.issubdtype(depth.dtype, np.floating):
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
    if suffix == ".exr":
        data = _read_exr_channel(path)
    elif suffix == ".npy":
        try:
            data = np.squeeze(np.load(path, allow_pickle=False))
        except (OSError, ValueError) as err:
            raise InputError(f"{path}: cannot read the .npy depth ({err})") from err
    else:
        data = _read_image(path, cv2.IMREAD_UNCHANGED, "depth")
    if data.ndim != 2:
        raise InputError(f"{path}: depth has shape {data.shape}; expected one channel")
    if data.dtype == np.uint8 and depth_scale is None:
        raise InputError(f"{path}: 8-bit depth needs an explicit depth scale (units per "
                         "metre); 8 bits usually means a preview image, not depth")
    scale = DEFAULT_DEPTH_SCALE if depth_scale is None else float(depth_scale)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"{path}: depth scale must be a positive number (units per metre), "
                         f"got {depth_scale}")
    integer = np.issubdtype(data.dtype, np.integer)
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
        return _matrix_from_numbers(np.asarray(matrix, dtype=np.float64), path)
    fx, fy = data.get("fx"), data.get("fy")
    cx, cy = _first(data, _CX_KEYS), _first(data, _CY_KEYS)
    if None in (fx, fy, cx, cy):
        raise InputError(f"{path}: intrinsics need fx, fy, cx, cy (or a 3x3 matrix)")
    return _matrix_from_numbers(np.array([fx, fy, cx, cy], dtype=np.float64), path)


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
            K = np.load(path, allow_pickle=False)
            if K.shape != (3, 3):
                raise InputError(f"{path}: intrinsics .npy has shape {K.shape}, expected (3, 3)")
            K = K.astype(np.float64)
        elif suffix == ".txt":
            K = _matrix_from_numbers(np.loadtxt(path, dtype=np.float64, comments="#"), path)
        elif suffix in (".yaml", ".yml", ".json"):
            text = path.read_text(encoding="utf-8")
            data = json.loads(text) if suffix == ".json" else yaml.safe_load(text)
            if not isinstance(data, Mapping):
                raise InputError(f"{path}: intrinsics file does not hold a mapping")
            K = _matrix_from_mapping(data, path)
            width, height = _first(data, _WIDTH_KEYS), _first(data, _HEIGHT_KEYS)
            if width is not None and height is not None:
                size = (int(width), int(height))
        else:
            raise InputError(f"{path}: unknown intrinsics format (use one of "
                             f"{', '.join(_INTRINSICS_EXTENSIONS)})")
    except InputError:
        raise
    except (OSError, ValueError, TypeError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise InputError(f"{path}: cannot parse the intrinsics ({err})") from err
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"{path}: intrinsics have a non-positive or non-finite focal length")
    return K, size
