"""The one preprocessing contract: :class:`tode.data.preprocess.Preprocessing` validates
itself, ``from_dict`` is the one fallback rule, readers take ``preprocessing=`` and
``DepthCompleter`` takes it from its runner."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from data_fixtures import SIZE, write_transcg

from tode.data import open_dataset
from tode.data.base import UNSET, resolve_preprocessing
from tode.data.preprocess import (
    DEFAULT_DEPTH_RANGE,
    DEFAULT_RGB_RESIZE,
    DEFAULT_SIZE,
    Preprocessing,
    PreprocessingError,
    preprocessing_of,
)
from tode.data.sample import RawFrame, finalize
from tode.deploy import DepthCompleter
from tode.errors import InputError


@pytest.mark.parametrize(("fields", "field", "message"), [
    ({"size": (320, 0)}, "size", r"size must be \(width, height\) in positive whole pixels, "
                                 r"got \(320, 0\)"),
    ({"size": (320.5, 240)}, "size", "positive whole pixels"),
    ({"size": (320, 240, 3)}, "size", "positive whole pixels"),
    ({"size": (True, 240)}, "size", "positive whole pixels"),
    ({"size": "320x240"}, "size", "positive whole pixels"),
    ({"depth_range": (1.5, 0.3)}, "depth_range",
     r"depth_range must be \(lo, hi\) metres with 0 <= lo < hi, got \(1.5, 0.3\)"),
    ({"depth_range": (0.5, 0.5)}, "depth_range", "0 <= lo < hi"),
    ({"depth_range": (-0.1, 1.0)}, "depth_range", "0 <= lo < hi"),
    ({"depth_range": (math.nan, 1.0)}, "depth_range", "0 <= lo < hi"),
    ({"depth_range": (0.3,)}, "depth_range", "0 <= lo < hi"),
    ({"rgb_resize": "lanczos"}, "rgb_resize", "rgb_resize 'lanczos' is not one of bilinear, area$"),
    ({"rgb_resize": None}, "rgb_resize", "is not one of bilinear, area$"),
])
def test_a_bad_value_raises_a_value_error_naming_it(fields: dict, field: str,
                                                    message: str) -> None:
    with pytest.raises(ValueError, match=message) as caught:
        Preprocessing(**fields)
    assert isinstance(caught.value, InputError) and caught.value.field == field


def test_values_are_normalised_and_hi_may_be_infinite() -> None:
    made = Preprocessing(size=[160, 120.0], depth_range=[0, 2], rgb_resize="bilinear")
    assert made.size == (160, 120) and all(type(v) is int for v in made.size)
    assert made.depth_range == (0.0, 2.0) and all(type(v) is float for v in made.depth_range)
    assert made == Preprocessing(size=(160, 120), depth_range=(0.0, 2.0), rgb_resize="bilinear")
    assert Preprocessing(depth_range=(0.0, math.inf)).depth_range[1] == math.inf
    with pytest.raises(PreprocessingError):  # the checks hold for replace too
        replace(made, size=(0, 1))


def test_from_dict_is_the_one_fallback_rule() -> None:
    defaults = Preprocessing(DEFAULT_SIZE, DEFAULT_DEPTH_RANGE, DEFAULT_RGB_RESIZE)
    assert Preprocessing() == defaults
    assert Preprocessing.from_dict(None) == Preprocessing.from_dict({}) == defaults
    # a file that predates rgb_resize: area colour, the rest as recorded
    old = Preprocessing.from_dict({"size": [64, 48], "depth_range": [0.3, 1.5]})
    assert old == Preprocessing(size=(64, 48), depth_range=(0.3, 1.5), rgb_resize="area")
    # null values fall back too, and other keys (a file's provenance) are ignored
    assert Preprocessing.from_dict({"size": None, "source": "official"}) == defaults
    full = Preprocessing(size=(96, 72), depth_range=(0.1, 4.0), rgb_resize="bilinear")
    assert Preprocessing.from_dict(full.to_dict()) == full
    assert full.to_dict() == {"size": [96, 72], "depth_range": [0.1, 4.0],
                              "rgb_resize": "bilinear"}


def test_from_dict_names_the_file_of_a_bad_record() -> None:
    with pytest.raises(InputError, match=r"^m\.safetensors: recorded preprocessing: "
                                         r"depth_range must be"):
        Preprocessing.from_dict({"depth_range": [2.0, 1.0]}, "m.safetensors")
    with pytest.raises(InputError, match="must be a mapping, got list"):
        Preprocessing.from_dict([320, 240])  # type: ignore[arg-type]


def test_readers_take_preprocessing(tmp_path) -> None:
    expected = write_transcg(tmp_path, scenes={1: "cluttered"}, splits={"train": [1]},
                             perspectives=1)
    wanted = Preprocessing(size=SIZE, depth_range=(0.8, 1.2), rgb_resize="bilinear")
    limited = open_dataset("transcg", tmp_path, camera="d435", preprocessing=wanted,
                           mask_policy="objects")
    assert (limited.size, limited.depth_range, limited.rgb_resize) == (
        wanted.size, wanted.depth_range, wanted.rgb_resize)
    evaluated = open_dataset("transcg", tmp_path, camera="d435", preprocessing=wanted,
                             limit_gt=False, mask_policy="objects")[0]
    item = limited[0]
    exp = expected[item["meta"]["frame"]]
    for key in ("depth", "depth_gt"):
        keep = (exp[key] >= 0.8) & (exp[key] <= 1.2)
        assert not keep.all()  # the range cuts this frame
        np.testing.assert_array_equal(item[key][0].numpy(), np.where(keep, exp[key], 0))
    # limit_gt=False: the same input depth, GT as stored
    np.testing.assert_array_equal(evaluated["depth"].numpy(), item["depth"].numpy())
    np.testing.assert_array_equal(evaluated["depth_gt"][0].numpy(), exp["depth_gt"])
    # the options spelled one by one make the same items
    half = replace(wanted, size=(SIZE[0] // 2, SIZE[1] // 2))
    given = open_dataset("transcg", tmp_path, camera="d435", preprocessing=half)[0]
    spelled = open_dataset("transcg", tmp_path, camera="d435", size=half.size,
                           depth_range=half.depth_range, rgb_resize=half.rgb_resize)[0]
    for key in ("rgb", "depth", "depth_gt", "mask", "K"):
        assert np.array_equal(given[key].numpy(), spelled[key].numpy()), key
    with pytest.raises(InputError, match="give preprocessing= or size=, depth_range=, not both"):
        open_dataset("transcg", tmp_path, camera="d435", preprocessing=wanted, size=SIZE,
                     depth_range=None)
    with pytest.raises(InputError, match="depth_range must be"):
        open_dataset("transcg", tmp_path, camera="d435", depth_range=(1.0, 0.5))


class _Runner:
    """A runner that returns its input depth, with a recorded preprocessing."""

    mask_head = False

    def __init__(self, preprocessing: Preprocessing | None) -> None:
        self.model_config: dict = {}
        if preprocessing is not None:
            self.preprocessing = preprocessing

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return depth


def test_the_completer_takes_its_runners_preprocessing() -> None:
    recorded = Preprocessing(size=(40, 30), depth_range=(0.2, 3.0), rgb_resize="bilinear")
    completer = DepthCompleter(_Runner(recorded))
    assert completer.preprocessing == recorded == preprocessing_of(completer.runner)
    assert (completer.size, completer.depth_range, completer.rgb_resize) == (
        (40, 30), (0.2, 3.0), "bilinear")
    # its constructor's arguments still override, one field at a time
    resized = DepthCompleter(_Runner(recorded), (20, 16))
    assert resized.preprocessing == replace(recorded, size=(20, 16))
    assert DepthCompleter(_Runner(None)).preprocessing == Preprocessing()
    with pytest.raises(InputError, match="depth_range must be"):
        DepthCompleter(_Runner(recorded), depth_range=(1.0, 1.0))


def _frame(width: int = 16, height: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A small synthetic frame: random colour (H,W,3) uint8 and depth (H,W) float32 metres
    from 0 (missing) to 3 m."""
    rng = np.random.default_rng(7)
    rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    depth = rng.uniform(0.0, 3.0, (height, width)).astype(np.float32)
    depth[rng.random((height, width)) < 0.2] = 0.0
    return rgb, depth


def _expected_inputs(rgb: np.ndarray, depth: np.ndarray, preprocessing: Preprocessing,
                     size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The network inputs worked out with OpenCV alone, by the module docstring's rules."""
    if size == (rgb.shape[1], rgb.shape[0]):
        colour = rgb.astype(np.float32)
    elif preprocessing.rgb_resize == "bilinear":
        colour = cv2.resize(rgb.astype(np.float32), size, interpolation=cv2.INTER_LINEAR)
    else:  # area averages when shrinking, bilinear on the 8-bit image when enlarging
        shrinking = size[0] <= rgb.shape[1] and size[1] <= rgb.shape[0]
        colour = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if shrinking
                            else cv2.INTER_LINEAR).astype(np.float32)
    colour = colour * np.float32(1 / 255)
    near = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
    lo, hi = preprocessing.depth_range
    near = np.where((near >= lo) & (near <= hi), near, np.float32(0)).astype(np.float32)
    return colour.transpose(2, 0, 1), near[None]


def _spy(monkeypatch: pytest.MonkeyPatch, name: str) -> list[Preprocessing]:
    """Record the Preprocessing each call of ``Preprocessing.<name>`` is made on."""
    calls: list[Preprocessing] = []
    real = getattr(Preprocessing, name)

    def spied(self: Preprocessing, *args: object, **kwargs: object) -> object:
        calls.append(self)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(Preprocessing, name, spied)
    return calls


@pytest.mark.parametrize("preprocessing", [
    Preprocessing(size=(8, 6), depth_range=(0.5, 2.0), rgb_resize="bilinear"),
    Preprocessing(size=(8, 6), depth_range=(0.5, 2.0), rgb_resize="area"),
    Preprocessing(size=(24, 20), depth_range=(1.0, 2.5), rgb_resize="area"),  # enlarging
])
def test_finalize_and_the_completer_make_the_same_inputs_through_the_one_method(
        preprocessing: Preprocessing, monkeypatch: pytest.MonkeyPatch) -> None:
    rgb, depth = _frame()
    raw = RawFrame(rgb=rgb, depth=depth, depth_gt=depth.copy(),
                   mask=np.zeros(depth.shape, bool), K=np.eye(3), meta={})
    calls = _spy(monkeypatch, "network_inputs")
    item = finalize(raw, preprocessing)
    prepared = DepthCompleter(_Runner(preprocessing)).prepare_metres(rgb, depth)
    assert calls == [preprocessing, preprocessing]  # each through the one method, once
    expected_rgb, expected_depth = _expected_inputs(rgb, depth, preprocessing,
                                                    preprocessing.size)
    unlimited = cv2.resize(depth, preprocessing.size, interpolation=cv2.INTER_NEAREST)
    assert 0 < (expected_depth > 0).sum() < (unlimited > 0).sum()  # the range cuts the frame
    for got_rgb, got_depth in ((item["rgb"].numpy(), item["depth"].numpy()),
                               (prepared.rgb_net, prepared.depth_net)):
        assert got_rgb.dtype == got_depth.dtype == np.float32
        assert got_rgb.tobytes() == expected_rgb.tobytes()
        assert got_depth.tobytes() == expected_depth.tobytes()


def test_native_resolution_is_the_frames_own_size() -> None:
    rgb, depth = _frame()
    native = (rgb.shape[1], rgb.shape[0])
    preprocessing = Preprocessing(size=(8, 6), depth_range=(0.5, 2.0), rgb_resize="bilinear")
    raw = RawFrame(rgb=rgb, depth=depth, depth_gt=depth.copy(),
                   mask=np.zeros(depth.shape, bool), K=np.eye(3), meta={})
    item = finalize(raw, preprocessing, native=True)
    colour, near = preprocessing.network_inputs(rgb, depth, native)
    prepared = DepthCompleter(_Runner(preprocessing), size=native).prepare_metres(rgb, depth)
    expected_rgb, expected_depth = _expected_inputs(rgb, depth, preprocessing, native)
    assert colour.shape == (3, *depth.shape)
    for got_rgb, got_depth in ((item["rgb"].numpy(), item["depth"].numpy()),
                               (colour, near), (prepared.rgb_net, prepared.depth_net)):
        assert got_rgb.tobytes() == expected_rgb.tobytes()
        assert got_depth.tobytes() == expected_depth.tobytes()
    np.testing.assert_array_equal(item["K"].numpy(), np.eye(3))  # K as it was
    # limit=False: only non-finite depth becomes 0 (a reader with depth_range=None)
    holed = np.where(depth > 2.5, np.float32(np.nan), depth)
    _, kept = preprocessing.network_inputs(rgb, holed, native, limit=False)
    np.testing.assert_array_equal(kept[0], np.nan_to_num(holed, nan=0.0))


@pytest.mark.parametrize("given", [
    {"size": (64, 48)},
    {"depth_range": (0.2, 3.0), "rgb_resize": "bilinear"},
    {"size": [96, 72.0], "depth_range": [0, 2], "rgb_resize": "area"},
])
def test_one_override_rule_for_readers_the_completer_and_records(
        given: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _spy(monkeypatch, "override")
    expected = replace(Preprocessing(), **given)
    reader, native, limit = resolve_preprocessing(
        given.get("size", UNSET), given.get("depth_range", UNSET),
        given.get("rgb_resize", UNSET), None)
    completer = DepthCompleter(_Runner(None), given.get("size"), given.get("depth_range"),
                               rgb_resize=given.get("rgb_resize"))
    recorded = Preprocessing.from_dict(given)
    assert reader == completer.preprocessing == recorded == expected
    assert calls == [Preprocessing()] * 3  # each over the package default, by the one rule
    assert (native, limit) == ("size" not in given, True)


@pytest.mark.parametrize(("given", "message"), [
    ({"size": (0, 48)}, r"^size must be \(width, height\) in positive whole pixels, "
                        r"got \(0, 48\)$"),
    ({"depth_range": (2.0, 1.0)}, r"^depth_range must be \(lo, hi\) metres with 0 <= lo < hi, "
                                  r"got \(2.0, 1.0\)$"),
    ({"rgb_resize": "lanczos"}, "^rgb_resize 'lanczos' is not one of bilinear, area$"),
])
def test_one_override_rule_gives_one_error(given: dict, message: str) -> None:
    (field,) = given
    errors = []
    for override in (
            lambda: resolve_preprocessing(given.get("size", UNSET),
                                          given.get("depth_range", UNSET),
                                          given.get("rgb_resize", UNSET), None),
            lambda: DepthCompleter(_Runner(Preprocessing()), **given),
            lambda: Preprocessing().override(**given)):
        with pytest.raises(PreprocessingError, match=message) as caught:
            override()
        errors.append((type(caught.value), str(caught.value), caught.value.field))
    assert errors == [(PreprocessingError, errors[0][1], field)] * 3


def test_readers_keep_their_none_options_beyond_a_preprocessing() -> None:
    resolved, native, limit = resolve_preprocessing(None, None, "bilinear", None)
    assert (resolved, native, limit) == (Preprocessing(rgb_resize="bilinear"), True, False)
    with pytest.raises(PreprocessingError, match="rgb_resize None is not one of"):
        resolve_preprocessing(UNSET, UNSET, None, None)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="give preprocessing= or rgb_resize=, not both"):
        resolve_preprocessing(UNSET, UNSET, "area", Preprocessing())
