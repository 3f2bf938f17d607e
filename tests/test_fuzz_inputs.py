"""Bad input, fuzzed (hypothesis): the capture readers (PNG, JPEG, TIFF, EXR, NPY,
intrinsics JSON/YAML/TXT/NPY), ``DepthCompleter``, ``tode complete`` and the bag reader
either give a well-formed result or raise :class:`tode.errors.InputError`: never another
exception, never a partial output, and an absurd pixel count is refused at once.

Every test is seeded (``derandomize=True``) and sized to keep the file under a minute on
two CPU cores; the network runs only in :func:`test_complete_gives_a_clean_result_or_an_input_error`
(the tiny random TODE-Trans of tests/test_inference.py), the file-writing paths use a
stand-in network.
"""

from __future__ import annotations

import io
import json
import re
import struct
import tempfile
import time
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import torch
import yaml
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from robots_fixtures import (
    DEPTH_TOPIC,
    INFO_TOPIC,
    PERIOD_NS,
    RGB_TOPIC,
    START_NS,
    _header,
    _info,
    _store,
    stand_in_model,
)

from tode.cli import main as tode_main
from tode.cli_args import EXIT_BAD_INPUT, EXIT_OK
from tode.data.capture import fit_intrinsics
from tode.data.io import (
    MAX_IMAGE_PIXELS,
    depth_to_metres,
    read_depth_file,
    read_intrinsics,
    read_mask,
    read_rgb,
)
from tode.data.preprocess import Preprocessing
from tode.deploy.completer import DepthCompleter
from tode.errors import InputError
from tode.models import build_model, save_checkpoint

#: the tiny network's size and range (as tests/test_inference.py's)
NET_W, NET_H = 64, 48
DEPTH_RANGE = (0.1, 5.0)
#: the largest side of the fuzzed images (small: the properties do not depend on size)
MAX_SIDE = 12
#: a refusal of an absurd header must come at once, not after a decode (seconds)
QUICK_S = 2.0
#: examples per test: together they keep the file under a minute on 2 cores
FEW, SOME, MANY = 30, 60, 200


def fuzz(examples: int) -> settings:
    """Seeded hypothesis settings for ``examples`` examples without a time limit each;
    function-scoped fixtures (the seeding autouse one, capfd, monkeypatch) are shared by
    the examples of a test, which these tests allow for."""
    return settings(max_examples=examples, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.data_too_large])


# ---------------------------------------------------------------- strategies: arrays

#: every kind of dtype a caller might pass
DTYPES = [np.dtype(d) for d in ("bool", "int8", "uint8", "uint16", "int32", "int64",
                                "float16", "float32", "float64", "complex64", "complex128",
                                "m8[s]", "M8[s]", "U3", "object")]
#: NaN, infinities, negatives, zero, huge and tiny values
SPECIAL_FLOATS = [float("nan"), float("inf"), -float("inf"), -1.0, 0.0, 1e-300, 1e300,
                  3.4e38, 65504.0]


def shapes(height: int | None = None, width: int | None = None) -> st.SearchStrategy:
    """0-d, 1-d, 2-d and 3-d shapes with 1-5 channels, zero-size ones included; with
    ``height``/``width``, mostly that image size."""
    side = st.integers(0, MAX_SIDE)
    anything = st.one_of(st.just(()), st.tuples(side), st.tuples(side, side),
                         st.tuples(side, side, st.integers(1, 5)))
    if height is None or width is None:
        return anything
    return st.one_of(st.just((height, width)), st.just((height, width, 1)),
                     st.tuples(st.just(height), st.just(width), st.integers(2, 5)), anything)


def elements(dtype: np.dtype) -> st.SearchStrategy | None:
    """Values of ``dtype``, special floats weighted in; None for hypothesis' default."""
    if dtype.kind == "f":
        with np.errstate(over="ignore"):  # 1e300 is inf in float32: special as well
            special = sorted({float(dtype.type(v)) for v in SPECIAL_FLOATS}, key=repr)
        return st.one_of(st.sampled_from(special),
                         st.floats(0.125, 6.0, width=dtype.itemsize * 8))
    if dtype.kind == "O":
        return st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=2))
    return None


@st.composite
def arrays(draw: st.DrawFn, height: int | None = None, width: int | None = None
           ) -> np.ndarray:
    """An array of a random dtype and shape (see :func:`shapes`) and values."""
    dtype = draw(st.sampled_from(DTYPES))
    shape = draw(shapes(height, width))
    return draw(hnp.arrays(dtype, shape, elements=elements(dtype)))


def plausible_depth(height: int, width: int, metres: bool) -> st.SearchStrategy:
    """Depth a camera gives: uint16 millimetres (holes, far values) or float32 metres
    (holes, and NaN/inf/negatives, which ``nonfinite`` decides about)."""
    if not metres:
        values = st.one_of(st.just(0), st.integers(100, 6000), st.integers(0, 65535))
        return hnp.arrays(np.uint16, (height, width), elements=values)
    return hnp.arrays(np.float32, (height, width), elements=elements(np.dtype("f4")))


def plausible_K() -> st.SearchStrategy:
    """A pinhole K (3,3) with positive focal lengths."""
    return st.tuples(st.floats(1, 2000), st.floats(1, 2000), st.floats(0, 100),
                     st.floats(0, 100)).map(
        lambda f: np.array([[f[0], 0, f[2]], [0, f[1], f[3]], [0, 0, 1]]))


def depth_scales() -> st.SearchStrategy:
    """None, plausible units per metre, and numbers or objects that are no scale."""
    return st.one_of(st.none(), st.sampled_from([1000.0, 4000, 1.0, np.float32(1000.0)]),
                     st.floats(), st.integers(-10, 10**6),
                     st.sampled_from(["1000", 1000j, True, np.array([1000.0])]))


def intrinsics_values() -> st.SearchStrategy:
    """A K that is no K: any array, non-finite numbers, nested garbage, ragged lists."""
    number = st.floats(allow_nan=True, allow_infinity=True)
    garbage = st.recursive(st.one_of(number, st.text(max_size=2), st.none()),
                           lambda inner: st.lists(inner, max_size=4), max_leaves=12)
    return st.one_of(arrays(), garbage, st.lists(st.lists(number, min_size=3, max_size=3),
                                                 min_size=3, max_size=3))


# ---------------------------------------------------------------- strategies: files

#: how a valid file is spoiled
MUTATIONS = ("none", "truncate", "flip", "garbage", "empty")
#: signatures that get random bytes past the readers' first check
MAGICS = (b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"II*\x00", b"MM\x00*",
          b"v/1\x01", b"\x93NUMPY\x01\x00", b"PK\x03\x04")
#: the suffixes a fuzzed file may carry (a file's bytes may not match its name)
SUFFIXES = (".png", ".jpg", ".tif", ".exr", ".npy", ".bmp")


def _exr_bytes(array: np.ndarray, channel: str) -> bytes:
    """An OpenEXR file of one (H,W) half/float channel, as bytes."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "depth.exr"
        with OpenEXR.File(header, {channel: array}) as exr:
            exr.write(str(path))
        return path.read_bytes()


def _npy_bytes(array: np.ndarray) -> bytes:
    """``np.save``'s file of ``array``, as bytes."""
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def _cv2_bytes(suffix: str, array: np.ndarray) -> bytes:
    """OpenCV's file of ``array`` in the format of ``suffix``, as bytes."""
    ok, buffer = cv2.imencode(suffix, array)
    assert ok, suffix
    return buffer.tobytes()


@st.composite
def image_files(draw: st.DrawFn, height: int | None = None, width: int | None = None
                ) -> tuple[bytes, str]:
    """(file bytes, suffix): a capture file written by OpenCV/OpenEXR/numpy (16-bit and
    8-bit PNG/TIFF, colour with and without alpha, JPEG, float TIFF/EXR, .npy of any
    array), then truncated, with bytes flipped, or replaced by garbage or nothing."""
    h = height or draw(st.integers(1, MAX_SIDE))
    w = width or draw(st.integers(1, MAX_SIDE))
    u16 = hnp.arrays(np.uint16, (h, w), elements=st.integers(0, 65535))
    u8 = hnp.arrays(np.uint8, (h, w, draw(st.sampled_from([1, 3, 4]))))
    f32 = hnp.arrays(np.float32, (h, w), elements=elements(np.dtype("f4")))
    kind = draw(st.sampled_from(["png16", "png8", "png-rgb16", "jpg", "tif16", "tif-float",
                                 "exr", "exr-half", "npy"]))
    if kind == "png16":
        data, suffix = _cv2_bytes(".png", draw(u16)), ".png"
    elif kind == "png8":
        data, suffix = _cv2_bytes(".png", draw(u8)), ".png"
    elif kind == "png-rgb16":
        data, suffix = _cv2_bytes(".png", np.dstack([draw(u16)] * 3)), ".png"
    elif kind == "jpg":
        data, suffix = _cv2_bytes(".jpg", draw(u8)), ".jpg"
    elif kind == "tif16":
        data, suffix = _cv2_bytes(".tif", draw(u16)), ".tif"
    elif kind == "tif-float":
        data, suffix = _cv2_bytes(".tif", draw(f32)), ".tif"
    elif kind in ("exr", "exr-half"):
        array = draw(f32).astype(np.float16 if kind == "exr-half" else np.float32)
        data, suffix = _exr_bytes(array, draw(st.sampled_from(["Z", "R", "depth", "A"]))), ".exr"
    else:
        data, suffix = _npy_bytes(draw(arrays(h, w).filter(lambda a: a.dtype.kind != "O"))), ".npy"
    data = draw(mutated(data))
    if draw(st.integers(0, 9)) == 0:  # a file whose name lies about its format
        suffix = draw(st.sampled_from(SUFFIXES))
    return data, suffix


@st.composite
def mutated(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` as it is, truncated at a random offset, with random bytes replaced, or
    replaced by random bytes (after a format's signature) or by nothing."""
    how = draw(st.sampled_from(MUTATIONS))
    if not data and how in ("truncate", "flip"):
        return data
    if how == "truncate":
        return data[:draw(st.integers(0, max(len(data) - 1, 0)))]
    if how == "flip":
        spoiled = bytearray(data)
        for _ in range(draw(st.integers(1, 8))):
            spoiled[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(spoiled)
    if how == "garbage":
        return draw(st.sampled_from(MAGICS)) + draw(st.binary(max_size=64))
    return b"" if how == "empty" else data


#: the keys the intrinsics readers look for, so that fuzzed mappings hit them
INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "ppx", "ppy", "K", "camera_matrix", "data",
                   "width", "height", "xres", "yres", "w", "h")


def _plausible_intrinsics() -> st.SearchStrategy:
    """Intrinsics mappings as users write them: fx/fy/cx/cy or a 3x3 K, perhaps a size."""
    focal, centre = st.floats(1, 2000), st.floats(0, 1000)
    size = st.integers(1, 4000)
    return st.one_of(
        st.fixed_dictionaries({"fx": focal, "fy": focal, "cx": centre, "cy": centre},
                              optional={"width": size, "height": size}),
        st.fixed_dictionaries({"K": st.lists(st.lists(focal, min_size=3, max_size=3),
                                             min_size=3, max_size=3)},
                              optional={"width": size, "height": size}))


@st.composite
def intrinsics_files(draw: st.DrawFn) -> tuple[bytes, str]:
    """(file bytes, suffix) of an intrinsics file: plausible JSON/YAML mappings, .txt
    numbers and .npy matrices, half of the time spoiled: entries replaced by garbage (wrong
    types, NaN, nesting) or removed, any JSON value, any numbers or array; then perhaps
    made non-UTF-8 and spoiled like the image files."""
    spoil = draw(st.booleans())
    scalar = st.one_of(st.floats(), st.integers(-10**30, 10**30), st.booleans(),
                       st.text(max_size=4), st.none())
    value = st.recursive(scalar, lambda inner: st.lists(inner, max_size=10)
                         | st.dictionaries(st.sampled_from(INTRINSICS_KEYS), inner, max_size=4),
                         max_leaves=24)
    suffix = draw(st.sampled_from([".json", ".yaml", ".yml", ".json", ".yaml", ".txt", ".npy"]))
    if suffix == ".txt":
        numbers = draw(st.lists(st.floats(), max_size=12) if spoil else st.one_of(
            st.lists(st.floats(1, 2000), min_size=4, max_size=4),
            plausible_K().map(lambda K: K.ravel().tolist())))
        data = " ".join(map(repr, numbers)).encode()
    elif suffix == ".npy":
        matrix = draw(arrays().filter(lambda a: a.dtype.kind != "O") if spoil else plausible_K())
        data = _npy_bytes(matrix)
    else:
        mapping = draw(_plausible_intrinsics())
        if spoil and draw(st.booleans()):
            mapping = draw(value)
        elif spoil:
            for key in draw(st.lists(st.sampled_from(INTRINSICS_KEYS), max_size=3)):
                mapping[key] = draw(value)
            for key in draw(st.lists(st.sampled_from(sorted(mapping)), max_size=2)):
                mapping.pop(key, None)
        text = json.dumps(mapping) if suffix == ".json" else yaml.safe_dump(mapping)
        data = text.encode()
    if spoil and draw(st.integers(0, 3)) == 0:
        data = b"\xff\xfe" + data  # not UTF-8
    return draw(mutated(data)) if spoil else data, suffix


# ---------------------------------------------------------------- helpers


@contextmanager
def _folder() -> Iterator[Path]:
    """A fresh temporary folder for one example (function-scoped tmp_path is shared)."""
    with tempfile.TemporaryDirectory(prefix="tode-fuzz-") as tmp:
        yield Path(tmp)


def _write(folder: Path, name: str, data: bytes) -> Path:
    """``data`` written to ``folder / name``; returns the path."""
    path = folder / name
    path.write_bytes(data)
    return path


def _clean_or_input_error(call: Callable[[], Any]) -> Any:
    """``call()``'s result, or None when it raised InputError (any other error fails);
    which of the two is a hypothesis event (``--hypothesis-show-statistics``)."""
    try:
        result = call()
    except InputError as err:
        assert str(err) and "\n" not in str(err), repr(str(err))
        event("InputError")
        return None
    event("clean result")
    return result


def _assert_metres(depth: np.ndarray, shape: tuple[int, ...] | None = None) -> None:
    """``depth`` is (H,W) float32 metres, finite and >= 0 (of ``shape`` when given)."""
    assert depth.dtype == np.float32 and depth.ndim == 2
    assert np.isfinite(depth).all() and (depth >= 0).all()
    if shape is not None:
        assert depth.shape == shape


@pytest.fixture
def stand_in(monkeypatch: pytest.MonkeyPatch) -> None:
    """``tode complete`` loads the robot tests' stand-in network (1 m everywhere)."""
    stand_in_model(monkeypatch)


@pytest.fixture(scope="module")
def completer(tmp_path_factory: pytest.TempPathFactory) -> DepthCompleter:
    """The tiny random TODE-Trans of tests/test_inference.py, one for the module."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("fuzz-ckpt") / "tiny.safetensors"
    save_checkpoint(build_model("tode").eval(), path,
                    Preprocessing(size=(NET_W, NET_H), depth_range=DEPTH_RANGE))
    return DepthCompleter.from_checkpoint(path, mode="torch-f32")


# ---------------------------------------------------------------- arrays


@st.composite
def depths_and_scales(draw: st.DrawFn) -> tuple[np.ndarray, Any]:
    """(depth, depth_scale): plausible depth with its scale, the depth, the scale or both
    replaced by fuzzed ones."""
    height, width = draw(st.integers(0, MAX_SIDE)), draw(st.integers(0, MAX_SIDE))
    metres = draw(st.booleans())
    depth = draw(plausible_depth(height, width, metres))
    scale = None if metres else draw(st.sampled_from([1000.0, 4000, np.float32(1000.0)]))
    if draw(st.booleans()):
        depth = draw(arrays())
    if draw(st.booleans()):
        scale = draw(depth_scales())
    return depth, scale


@fuzz(MANY)
@given(depth_scale=depths_and_scales(), nonfinite=st.sampled_from(["error", "missing", "x"]))
def test_depth_to_metres_gives_metres_or_an_input_error(depth_scale: tuple[np.ndarray, Any],
                                                        nonfinite: Any) -> None:
    depth, scale = depth_scale
    metres = _clean_or_input_error(lambda: depth_to_metres(depth, scale, nonfinite))
    if metres is not None:
        _assert_metres(metres, depth.shape[:2])


@st.composite
def frames(draw: st.DrawFn) -> dict[str, Any]:
    """Arguments of ``DepthCompleter.complete``: a plausible frame (colour, depth with its
    scale, K, mask, policy), and half of the time one of them replaced by a fuzzed one."""
    height, width = draw(st.integers(1, MAX_SIDE)), draw(st.integers(1, MAX_SIDE))
    metres = draw(st.booleans())
    mask = draw(st.one_of(st.none(), hnp.arrays(np.bool_, (height, width))))
    frame = {"rgb": draw(hnp.arrays(np.uint8, (height, width, 3))),
             "depth": draw(plausible_depth(height, width, metres)),
             "K": draw(st.one_of(st.none(), plausible_K())), "mask": mask,
             "depth_scale": None if metres else 1000.0,
             "policy": draw(st.sampled_from([None, "replace", "fill-missing"]
                                            + (["fill-mask"] if mask is not None else []))),
             "nonfinite": draw(st.sampled_from(["error", "missing"]))}
    fuzzed = {"rgb": arrays(height, width), "depth": arrays(height, width),
              "K": intrinsics_values(), "mask": arrays(height, width),
              "depth_scale": depth_scales(),
              "policy": st.sampled_from(["auto", "fill-mask", "bogus", ""]),
              "nonfinite": st.sampled_from(["x", None])}
    if draw(st.booleans()):
        name = draw(st.sampled_from(sorted(fuzzed)))
        frame[name] = draw(fuzzed[name])
    return frame


def _assert_completion(out: Any, frame: dict[str, Any]) -> None:
    """``out`` is a well-formed :class:`~tode.deploy.completer.Completion` of ``frame``."""
    height, width = frame["rgb"].shape[:2]
    _assert_metres(out.depth, (height, width))
    _assert_metres(out.raw, (height, width))
    assert out.network_depth.shape == (NET_H, NET_W)
    assert np.isfinite(out.network_depth).all()
    if frame["K"] is None:
        assert out.K is None and out.K_net is None
    else:
        assert out.K.shape == (3, 3) and np.isfinite(out.K).all()


@fuzz(MANY)
@given(frame=frames())
def test_check_refuses_bad_frames_with_an_input_error_only(completer: DepthCompleter,
                                                          frame: dict[str, Any]) -> None:
    _clean_or_input_error(lambda: completer.check(**frame))


@fuzz(FEW)
@given(frame=frames())
def test_complete_gives_a_clean_result_or_an_input_error(completer: DepthCompleter,
                                                        frame: dict[str, Any]) -> None:
    out = _clean_or_input_error(lambda: completer.complete(**frame))
    if out is not None:
        _assert_completion(out, frame)


# ---------------------------------------------------------------- files


@fuzz(SOME)
@given(file=image_files(), scale=st.one_of(st.none(), st.just(1000.0), depth_scales()),
       nonfinite=st.sampled_from(["error", "missing"]))
@example(file=(b"", ".png"), scale=None, nonfinite="error")
@example(file=(b"", ".npy"), scale=None, nonfinite="error")
@example(file=(b"PK\x03\x04" + bytes(40), ".npy"), scale=None, nonfinite="error")
def test_capture_files_give_arrays_or_an_input_error(file: tuple[bytes, str], scale: Any,
                                                     nonfinite: Any) -> None:
    with _folder() as folder:
        path = _write(folder, f"capture{file[1]}", file[0])
        read = _clean_or_input_error(lambda: read_depth_file(path, scale, nonfinite))
        if read is not None:
            metres, units = read
            _assert_metres(metres)
            assert np.isfinite(units) and units > 0
        rgb = _clean_or_input_error(lambda: read_rgb(path))
        if rgb is not None:
            assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3
        mask = _clean_or_input_error(lambda: read_mask(path, "auto"))
        if mask is not None:
            assert mask.dtype == np.bool_ and mask.ndim == 2


#: a YAML "billion laughs": nine lists of nine, nested nine deep (9**9 numbers unfolded)
_ALIASES = "a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]\n" + "".join(
    f"a{n}: &a{n} [{', '.join([f'*a{n - 1}'] * 9)}]\n" for n in range(1, 9))


@fuzz(SOME)
@given(file=intrinsics_files(), size=st.tuples(st.integers(1, 4000), st.integers(1, 4000)))
@example(file=(b"[" * 100_000, ".json"), size=(640, 480))
@example(file=(b"a: " + b"[" * 100_000, ".yaml"), size=(640, 480))
@example(file=(f"{_ALIASES}K: *a8\n".encode(), ".yaml"), size=(640, 480))
@example(file=(f"{_ALIASES}fx: *a8\nfy: 1\ncx: 1\ncy: 1\n".encode(), ".yaml"), size=(640, 480))
@example(file=(b'{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 1e400, "height": 1}', ".json"),
         size=(640, 480))
@example(file=(b'{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "width": 0, "height": 0}', ".json"),
         size=(640, 480))
@example(file=(b"fx: 2001-01-01\nfy: 1\ncx: 1\ncy: 1\n", ".yaml"), size=(640, 480))
@example(file=(b"", ".txt"), size=(640, 480))
@example(file=(b"", ".npy"), size=(640, 480))
def test_intrinsics_files_give_a_matrix_or_an_input_error(file: tuple[bytes, str],
                                                          size: tuple[int, int]) -> None:
    with _folder() as folder:
        path = _write(folder, f"intrinsics{file[1]}", file[0])
        start = time.perf_counter()
        read = _clean_or_input_error(lambda: read_intrinsics(path))
        assert time.perf_counter() - start < QUICK_S
        if read is None:
            return
        K, stated = read
        assert K.shape == (3, 3) and K.dtype == np.float64 and np.isfinite(K).all()
        assert K[0, 0] > 0 and K[1, 1] > 0
        assert stated is None or (len(stated) == 2 and all(
            isinstance(v, int) and v >= 1 for v in stated))
        fitted = _clean_or_input_error(lambda: fit_intrinsics(read, size, path))
        assert fitted is None or fitted.shape == (3, 3)


# ---------------------------------------------------------------- absurd pixel counts


def _png_claiming(width: int, height: int, depth: int, colour: int) -> bytes:
    """A PNG whose header claims width x height (bit depth, colour type) over 64 bytes."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(
            ">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(bytes(64)))
            + chunk(b"IEND", b""))


def _jpeg_claiming(width: int, height: int) -> bytes:
    """An 8x8 JPEG whose start-of-frame claims width x height."""
    data = bytearray(_cv2_bytes(".jpg", np.zeros((8, 8, 3), np.uint8)))
    frame = data.find(b"\xff\xc0")
    data[frame + 5:frame + 9] = struct.pack(">HH", height, width)
    return bytes(data)


def _tiff_claiming(width: int, height: int) -> bytes:
    """An 8x8 uint16 TIFF whose width and length tags claim width x height."""
    data = bytearray(_cv2_bytes(".tif", np.zeros((8, 8), np.uint16)))
    order = "<" if data[:2] == b"II" else ">"
    (offset,) = struct.unpack_from(order + "I", data, 4)
    (count,) = struct.unpack_from(order + "H", data, offset)
    for entry in range(count):
        at = offset + 2 + 12 * entry
        tag, kind = struct.unpack_from(order + "HH", data, at)
        if tag in (256, 257):
            value = width if tag == 256 else height
            struct.pack_into(order + ("H" if kind == 3 else "I"), data, at + 8, value)
    return bytes(data)


def _exr_claiming(width: int, height: int) -> bytes:
    """An 8x8 EXR whose data window claims width x height."""
    data = bytearray(_exr_bytes(np.zeros((8, 8), np.float32), "Z"))
    window = data.find(b"dataWindow\x00box2i\x00") + len(b"dataWindow\x00box2i\x00") + 4
    struct.pack_into("<ii", data, window + 8, width - 1, height - 1)
    return bytes(data)


def _npy_claiming(width: int, height: int) -> bytes:
    """A .npy whose header claims float32 of shape (height, width), over 64 bytes."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f4", "fortran_order": False,
                                                  "shape": (height, width)})
    return buffer.getvalue() + bytes(64)


#: format -> (suffix, bytes whose header claims width x height, the largest side it can state)
CLAIMS: dict[str, tuple[str, Callable[[int, int], bytes], int]] = {
    "png16": (".png", lambda w, h: _png_claiming(w, h, 16, 0), 2**31 - 1),
    "png8": (".png", lambda w, h: _png_claiming(w, h, 8, 0), 2**31 - 1),
    "png-rgb": (".png", lambda w, h: _png_claiming(w, h, 8, 2), 2**31 - 1),
    "png-rgba": (".png", lambda w, h: _png_claiming(w, h, 8, 6), 2**31 - 1),
    "jpg": (".jpg", _jpeg_claiming, 65535),
    "tif": (".tif", _tiff_claiming, 65535),
    "exr": (".exr", _exr_claiming, 2**31 - 1),
    "npy": (".npy", _npy_claiming, 2**62),
}


@st.composite
def absurd_headers(draw: st.DrawFn) -> tuple[str, int, int]:
    """(format, width, height) with width x height above MAX_IMAGE_PIXELS."""
    name = draw(st.sampled_from(sorted(CLAIMS)))
    largest = CLAIMS[name][2]
    width = draw(st.integers(MAX_IMAGE_PIXELS // largest + 1, largest))
    height = draw(st.integers(MAX_IMAGE_PIXELS // width + 1, largest))
    return name, width, height


@fuzz(SOME)
@given(claim=absurd_headers())
@example(claim=("png16", 100_000, 100_000))
@example(claim=("png8", 30_000, 30_000))
@example(claim=("jpg", 30_000, 30_000))
def test_absurd_pixel_counts_are_refused_at_once(claim: tuple[str, int, int]) -> None:
    name, width, height = claim
    suffix, claiming, _ = CLAIMS[name]
    with _folder() as folder:
        path = _write(folder, f"huge{suffix}", claiming(width, height))
        readers = [lambda: read_depth_file(path, 1000.0), lambda: read_rgb(path),
                   lambda: read_mask(path, "auto")]
        for reader in readers[:1] if suffix in (".exr", ".npy") else readers:
            start = time.perf_counter()
            with pytest.raises(InputError, match=re.escape(str(path))):
                reader()
            assert time.perf_counter() - start < QUICK_S, (claim, reader)


# ---------------------------------------------------------------- tode complete


@st.composite
def depth_files(draw: st.DrawFn, height: int, width: int) -> tuple[bytes, str]:
    """(file bytes, suffix) of a plausible depth file: uint16 millimetre PNG/TIFF, float32
    metre .npy/EXR (whose NaN/inf ``--nan-as-missing`` decides about)."""
    suffix = draw(st.sampled_from([".png", ".tif", ".npy", ".exr"]))
    if suffix in (".png", ".tif"):
        return _cv2_bytes(suffix, draw(plausible_depth(height, width, metres=False))), suffix
    metres = draw(plausible_depth(height, width, metres=True))
    return (_npy_bytes(metres) if suffix == ".npy" else _exr_bytes(metres, "Z")), suffix


#: ``tode complete`` options that change how files are read or written, and bad values
GOOD_OPTIONS = ("--nan-as-missing", "--exr", "--npy", "--depth-scale=1000")
BAD_OPTIONS = ("--depth-scale=nan", "--depth-scale=-1", "--depth-scale=0",
               "--depth-scale=1e-300", "--depth-scale=1e300", "--depth-scale=inf")


@fuzz(SOME)
@given(size=st.tuples(st.integers(1, MAX_SIDE), st.integers(1, MAX_SIDE)), data=st.data())
def test_tode_complete_on_bad_files_exits_2_in_one_line_and_writes_nothing(
        stand_in: None, capfd: pytest.CaptureFixture[str], size: tuple[int, int],
        data: st.DataObject) -> None:
    height, width = size
    spoil = data.draw(st.sampled_from([None, "rgb", "depth", "intrinsics", "options"]))
    rgb_file = data.draw(image_files(height, width) if spoil == "rgb" else hnp.arrays(
        np.uint8, (height, width, 3)).map(lambda a: (_cv2_bytes(".png", a), ".png")))
    depth_file = data.draw(image_files(height, width) if spoil == "depth"
                           else depth_files(height, width))
    intrinsics = data.draw(intrinsics_files() if spoil == "intrinsics" else st.one_of(
        st.none(), _plausible_intrinsics().map(lambda m: (json.dumps(m).encode(), ".json"))))
    options = data.draw(st.lists(st.sampled_from(GOOD_OPTIONS), max_size=2, unique=True))
    if spoil == "options":
        options.append(data.draw(st.sampled_from(BAD_OPTIONS)))
    with _folder() as folder:
        argv = ["complete", "--rgb", str(_write(folder, f"in_color{rgb_file[1]}", rgb_file[0])),
                "--depth", str(_write(folder, f"in_depth{depth_file[1]}", depth_file[0])),
                "--out", str(folder / "out"), "--no-viz", *options]
        if intrinsics is not None:
            argv += ["--intrinsics", str(_write(folder, f"K{intrinsics[1]}", intrinsics[0]))]
        capfd.readouterr()
        code = tode_main(argv)
        err = capfd.readouterr().err
        assert code in (EXIT_OK, EXIT_BAD_INPUT), err
        assert not [p for p in folder.iterdir() if p.name.startswith(".")], "staging left"
        event(f"exit {code}")
        if code == EXIT_BAD_INPUT:
            assert len(err.strip().splitlines()) == 1, err
            assert not (folder / "out").exists()
            return
        depth = cv2.imread(str(folder / "out" / "in_depth.png"), cv2.IMREAD_UNCHANGED)
        assert depth is not None and depth.dtype == np.uint16 and depth.shape == (height, width)


# ---------------------------------------------------------------- bags


@st.composite
def bag_images(draw: st.DrawFn, role: str, height: int, width: int, spoil: bool
               ) -> tuple[str, dict]:
    """(message type, fields) of a colour or depth message of this size: a raw image of a
    known encoding or a compressed JPEG/PNG; with ``spoil`` an unknown encoding or format,
    size fields that lie about the bytes, spoiled bytes or an absurdly large image."""
    colour = role == "rgb"
    if draw(st.integers(0, 3)) == 0:
        image = (draw(hnp.arrays(np.uint8, (height, width, 3))) if colour
                 else draw(plausible_depth(height, width, metres=False)))
        payload = _cv2_bytes(".jpg" if colour else ".png", image)
        fmt = "jpeg" if colour else draw(st.sampled_from(["16UC1; compressedDepth png",
                                                          "16UC1; png"]))
        what = draw(st.sampled_from(["payload", "format", "absurd"])) if spoil else None
        if what == "payload":
            payload = draw(mutated(payload))
        elif what == "format":
            fmt = draw(st.sampled_from(["bogus", "32FC1; png", "png" if colour else "rgb8"]))
        elif what == "absurd":
            payload = _png_claiming(30_000, 30_000, 8 if colour else 16, 2 if colour else 0)
        if "compressedDepth" in fmt:
            payload = bytes(12) + payload
        return "sensor_msgs/msg/CompressedImage", {"format": fmt, "data": payload}
    encoding = draw(st.sampled_from(["rgb8", "bgr8", "rgba8", "bgra8", "mono8"] if colour
                                    else ["16UC1", "mono16", "32FC1"]))
    if encoding == "32FC1":
        pixels = draw(plausible_depth(height, width, metres=True)).tobytes()
    elif not colour:
        pixels = draw(plausible_depth(height, width, metres=False)).tobytes()
    else:
        channels = {"rgba8": 4, "bgra8": 4, "mono8": 1}.get(encoding, 3)
        pixels = draw(st.binary(min_size=height * width * channels,
                                max_size=height * width * channels))
    fields = {"height": height, "width": width, "step": len(pixels) // height,
              "encoding": encoding, "is_bigendian": 0, "data": pixels}
    what = draw(st.sampled_from(["encoding", "size", "data", "endian"])) if spoil else None
    if what == "encoding":
        fields["encoding"] = draw(st.sampled_from(["yuv422", "", "8UC3",
                                                   "16UC1" if colour else "rgb8"]))
    elif what == "size":
        fields[draw(st.sampled_from(["height", "width", "step"]))] = draw(
            st.sampled_from([0, 1, 2**31 - 1, 2**32 - 1]) | st.integers(0, 64))
    elif what == "data":
        fields["data"] = draw(mutated(pixels))
    elif what == "endian":
        fields["is_bigendian"] = 1
    return "sensor_msgs/msg/Image", fields


#: how a bag recipe is spoiled (None: not at all)
BAG_SPOILS = (None, None, "rgb", "depth", "k", "info size", "stamps", "truncate", "flip")
#: the storages of the bags whose file is spoiled
SPOILED_BAG_STORAGES = ("mcap", "sqlite3")


@st.composite
def bags(draw: st.DrawFn) -> dict[str, Any]:
    """A recipe for a small ROS 2 bag: 1-2 frames of colour, depth and camera info on the
    RealSense wrapper's topics, with one thing spoiled (see :data:`BAG_SPOILS`): a colour
    or depth message, K (NaN, zero, negative, huge), the info's size, the stamps' pairing,
    or the written file (truncated, bytes flipped)."""
    height, width = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    count = draw(st.integers(1, 2))
    spoil = draw(st.sampled_from(BAG_SPOILS))
    spoilt = draw(st.integers(0, count - 1))
    frames_ = []
    for n in range(count):
        here = n == spoilt
        k = [500.0, 0, width / 2, 0, 500.0, height / 2, 0, 0, 1]
        if here and spoil == "k":
            k = draw(st.lists(st.sampled_from([*SPECIAL_FLOATS, 500.0]), min_size=9,
                              max_size=9))
        frames_.append({
            "rgb": draw(bag_images("rgb", height, width, here and spoil == "rgb")),
            "depth": draw(bag_images("depth", height, width, here and spoil == "depth")),
            "k": k, "info_size": (width + 1, height) if here and spoil == "info size"
            else (width, height),
            "dt_ns": 50_000_000 if here and spoil == "stamps" else draw(st.sampled_from(
                [0, 5_000_000]))})
    file_spoil = spoil if spoil in ("truncate", "flip") else "none"
    storages = SPOILED_BAG_STORAGES if file_spoil != "none" else ("mcap", "sqlite3")
    return {"frames": frames_, "storage": draw(st.sampled_from(storages)), "spoil": file_spoil,
            "cut": draw(st.floats(0, 1)), "flips": draw(st.lists(
                st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=8))}


#: a 1x1 frame's raw colour and depth messages, as :func:`bag_images` gives them
RGB8 = ("sensor_msgs/msg/Image", {"height": 1, "width": 1, "step": 3, "encoding": "rgb8",
                                  "is_bigendian": 0, "data": bytes(3)})
MM16 = ("sensor_msgs/msg/Image", {"height": 1, "width": 1, "step": 2, "encoding": "16UC1",
                                  "is_bigendian": 0, "data": struct.pack("<H", 1000)})


def one_frame_bag(rgb: tuple[str, dict] = RGB8, depth: tuple[str, dict] = MM16,
                  storage: str = "mcap", spoil: str = "none", cut: float = 0.0
                  ) -> dict[str, Any]:
    """A :func:`bags` recipe of one 1x1 frame of these messages."""
    return {"frames": [{"rgb": rgb, "depth": depth, "k": [500.0, 0, 0.5, 0, 500.0, 0.5, 0, 0, 1],
                        "info_size": (1, 1), "dt_ns": 0}],
            "storage": storage, "spoil": spoil, "cut": cut, "flips": []}


#: a compressed colour message without bytes (it raised cv2.error; a JPEG header claiming
#: 30000x30000, the second example below, decoded for 25 s into 2.7 GB)
EMPTY_JPEG = ("sensor_msgs/msg/CompressedImage", {"format": "jpeg", "data": b""})


def _write_bag(folder: Path, recipe: dict[str, Any]) -> Path:
    """The bag of a :func:`bags` recipe, spoiled as it says; returns its path."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store()
    path = folder / "bag"
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[recipe["storage"]]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns: dict[tuple[str, str], Any] = {}
        for n, frame in enumerate(recipe["frames"]):
            stamp = START_NS + n * PERIOD_NS
            width, height = frame["info_size"]
            info = _info(store, np.reshape(frame["k"], (3, 3)), width, height, stamp)
            messages = [(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", info, stamp)]
            for topic, (msgtype, fields), at in [
                    (RGB_TOPIC, frame["rgb"], stamp),
                    (DEPTH_TOPIC, frame["depth"], stamp + frame["dt_ns"])]:
                fields = fields | {"data": np.frombuffer(fields["data"], np.uint8).copy()}
                messages.append((topic, msgtype, store.types[msgtype](
                    header=_header(store, at), **fields), at))
            for topic, msgtype, msg, at in messages:
                if (topic, msgtype) not in conns:
                    conns[topic, msgtype] = writer.add_connection(topic, msgtype,
                                                                  typestore=store)
                writer.write(conns[topic, msgtype], at, store.serialize_cdr(msg, msgtype))
    if recipe["spoil"] == "none":
        return path
    (file,) = [p for p in path.iterdir() if p.suffix in (".mcap", ".db3")]
    data = bytearray(file.read_bytes())
    if recipe["spoil"] == "truncate":
        del data[int(recipe["cut"] * (len(data) - 1)):]
    else:
        for where, value in recipe["flips"]:
            data[int(where * (len(data) - 1))] = value
    bare = folder / f"spoiled{file.suffix}"  # a bare file: the metadata would not match
    bare.write_bytes(bytes(data))
    return bare


def _read_bag(bag: Any) -> list[Any]:
    """Every frame of a :class:`tode.robots.bags.BagInput` after its scan."""
    bag.scan()
    return list(bag.frames())


@fuzz(SOME)
@given(recipe=bags())
@example(recipe=one_frame_bag(rgb=EMPTY_JPEG))
@example(recipe=one_frame_bag(rgb=("sensor_msgs/msg/CompressedImage", {
    "format": "jpeg", "data": _jpeg_claiming(30_000, 30_000)})))
@example(recipe=one_frame_bag(depth=("sensor_msgs/msg/CompressedImage", {
    "format": "16UC1; png", "data": b""})))
def test_bags_give_frames_or_an_input_error(recipe: dict[str, Any]) -> None:
    pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")
    from tode.robots.bags import BagInput

    with _folder() as folder:
        bag = BagInput(_write_bag(folder, recipe))
        for item in _clean_or_input_error(lambda: _read_bag(bag)) or []:
            if item.frame is None:
                assert item.error and "\n" not in item.error
                continue
            rgb, depth = item.frame.rgb, item.frame.depth
            assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3
            assert depth.ndim == 2 and depth.dtype in (np.uint16, np.float32)


def test_a_truncated_sqlite3_bag_is_an_input_error() -> None:
    pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")
    from tode.robots.bags import BagInput

    with _folder() as folder:
        bag = BagInput(_write_bag(folder, one_frame_bag(storage="sqlite3", spoil="truncate",
                                                        cut=0.95)))
        with pytest.raises(InputError, match="cannot read the bag"):
            _read_bag(bag)


@fuzz(FEW)
@given(recipe=bags())
def test_tode_complete_on_bad_bags_exits_2_in_one_line_and_writes_nothing(
        stand_in: None, capfd: pytest.CaptureFixture[str],
        recipe: dict[str, Any]) -> None:
    pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")
    with _folder() as folder:
        out = folder / "out.mcap"
        bag = _write_bag(folder, recipe)
        capfd.readouterr()
        code = tode_main(["complete", "--bag", str(bag), "--out", str(out), "--no-copy"])
        err = capfd.readouterr().err
        assert code in (EXIT_OK, EXIT_BAD_INPUT), err
        assert not [p for p in folder.iterdir() if p.name.startswith(".")], "staging left"
        event(f"exit {code}")
        if code == EXIT_BAD_INPUT:
            # the error is one line; complete_bag's progress bar may stand before it
            errors = [line for line in err.splitlines() if line.startswith("tode complete")]
            assert len(errors) == 1 and err.rstrip().endswith(errors[0]), err
            assert errors[0].startswith("tode complete: error: "), err
            assert not out.exists()
        else:
            assert out.is_file()
