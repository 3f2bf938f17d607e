"""Valid raw depth outside the model's range is the user's: a far wall (about 2 m, beyond the
model's 1.5 m) and a near object (0.2 m, nearer than its 0.3 m) are kept bit for bit off the
glass by ``tode complete`` (uint16 PNG, EXR and NPY), ``tode complete --bag`` (16UC1 and
32FC1) and ``tode live --from-file``; a frame with no raw depth inside the model's range is
passed through as it was read.

The frame is the real D415 capture of ../shared/real with its top quarter moved 1.5 m
farther away and a near patch; the network is a stand-in whose output is known exactly
(0.75 m everywhere, transparent on one rectangle), so every expectation is computed here.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from robots_fixtures import DEPTH_TOPIC, read_topics, real_frame, write_bag

from tode.cli import main as tode_main
from tode.cli_args import EXIT_OK
from tode.deploy.completer import DepthCompleter

#: the model's range of the stand-in, as the bundled model's
MODEL_RANGE = (0.3, 1.5)
NETWORK_M = 0.75
#: added to the top quarter of the raw depth: a wall beyond the model's range
FAR_SHIFT_MM = 1500
NEAR_MM = 200
#: the stand-in's transparent rectangle, as fractions of the network's (rows, columns)
GLASS_ROWS, GLASS_COLS = (0.5, 0.75), (0.25, 0.5)
NETWORK_SIZE = (64, 48)
OUT_DEPTH = "/tode/depth/image_raw"
LOGIT = 8.0


class _GlassRunner:
    """A stand-in network with a mask head: NETWORK_M everywhere, the transparency logit
    +LOGIT on the glass rectangle and -LOGIT elsewhere."""

    mask_head = True

    def __init__(self) -> None:
        self.model_config: dict = {}

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        n, _, h, w = depth.shape
        out = np.full((n, 2, h, w), NETWORK_M, np.float32)
        out[:, 1] = -LOGIT
        out[:, 1, int(GLASS_ROWS[0] * h):int(GLASS_ROWS[1] * h),
            int(GLASS_COLS[0] * w):int(GLASS_COLS[1] * w)] = LOGIT
        return out


@pytest.fixture
def stand_in(monkeypatch) -> None:
    from tode.deploy import model_options

    monkeypatch.setattr(model_options, "load_completer", lambda *_a, **_k: DepthCompleter(
        _GlassRunner(), NETWORK_SIZE, MODEL_RANGE))


def _frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, depth mm uint16, K, off_glass): the D415 frame with a far wall on its top
    quarter and a near patch at the lower right; off_glass marks the pixels far from the
    stand-in's glass rectangle (more than a tenth of the frame away)."""
    rgb, depth, K = real_frame()
    h, w = depth.shape
    depth = depth.copy()
    top = depth[: h // 4]
    top[top > 0] += FAR_SHIFT_MM
    depth[int(0.8 * h):int(0.9 * h), int(0.7 * w):int(0.8 * w)] = NEAR_MM
    off_glass = np.ones((h, w), bool)
    margin_h, margin_w = h // 10, w // 10
    off_glass[int(GLASS_ROWS[0] * h) - margin_h:int(GLASS_ROWS[1] * h) + margin_h,
              int(GLASS_COLS[0] * w) - margin_w:int(GLASS_COLS[1] * w) + margin_w] = False
    return rgb, depth, K, off_glass


def _beyond(depth_mm: np.ndarray) -> np.ndarray:
    """The valid raw pixels outside the model's range."""
    lo, hi = (round(1000 * v) for v in MODEL_RANGE)
    return (depth_mm > 0) & ((depth_mm < lo) | (depth_mm > hi))


def _write_pair(folder: Path, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "rgb.png"), rgb[..., ::-1])
    cv2.imwrite(str(folder / "depth.png"), depth)
    (folder / "K.json").write_text(
        f'{{"fx": {K[0, 0]}, "fy": {K[1, 1]}, "cx": {K[0, 2]}, "cy": {K[1, 2]}}}')


def test_the_completer_keeps_far_and_near_raw_depth_off_the_glass() -> None:
    rgb, depth, K, off_glass = _frame()
    completer = DepthCompleter(_GlassRunner(), NETWORK_SIZE, MODEL_RANGE)
    beyond = _beyond(depth) & off_glass
    assert (depth[beyond] > 1500).sum() > 10_000 and (depth[beyond] == NEAR_MM).sum() > 1000
    raw = depth.astype(np.float32) / np.float32(1000)
    for policy in ("auto", "auto-anchored", "fill-missing"):
        out = completer.complete(rgb, depth, K, depth_scale=1000.0, policy=policy)
        valid = (depth > 0) & off_glass
        assert np.array_equal(out.depth[valid].view(np.uint32), raw[valid].view(np.uint32)), \
            policy
        assert (out.weight[beyond] == 0).all() and not out.passed_through
    replaced = completer.complete(rgb, depth, K, depth_scale=1000.0, policy="replace")
    assert (replaced.depth == NETWORK_M).all()  # the network's guess, clipped to its range


def test_a_frame_with_no_depth_in_the_models_range_is_passed_through() -> None:
    rgb, depth, K, _ = _frame()
    far = np.where(depth > 0, 2500, 0).astype(np.uint16)
    completer = DepthCompleter(_GlassRunner(), NETWORK_SIZE, MODEL_RANGE)
    for policy in ("auto", "replace", "fill-missing"):
        out = completer.complete(rgb, far, K, depth_scale=1000.0, policy=policy)
        assert out.passed_through and not out.weight.any()
        assert np.array_equal(out.depth, far.astype(np.float32) / np.float32(1000))


def test_tode_complete_writes_far_and_near_depth_as_read(tmp_path, capsys, stand_in) -> None:
    rgb, depth, K, off_glass = _frame()
    _write_pair(tmp_path / "in", rgb, depth, K)
    out = tmp_path / "out"
    code = tode_main(["complete", "--rgb", str(tmp_path / "in" / "rgb.png"), "--depth",
                      str(tmp_path / "in" / "depth.png"), "--intrinsics",
                      str(tmp_path / "in" / "K.json"), "--out", str(out), "--exr", "--npy"])
    assert code == EXIT_OK, capsys.readouterr().err
    valid = (depth > 0) & off_glass
    png = cv2.imread(str(out / "rgb_depth.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(png[valid], depth[valid])
    metres = depth.astype(np.float32) / np.float32(1000)
    npy = np.load(out / "rgb_depth.npy")
    assert np.array_equal(npy[valid], metres[valid])
    import OpenEXR

    with OpenEXR.File(str(out / "rgb_depth.exr")) as exr:
        channels = exr.channels()
        stored = np.asarray(channels["Z"].pixels, np.float32)
    assert np.array_equal(stored[valid], metres[valid])
    # in the glass (the grown rectangle) the network's depth is used
    h, w = depth.shape
    core = (slice(int(GLASS_ROWS[0] * h) + 5, int(GLASS_ROWS[1] * h) - 5),
            slice(int(GLASS_COLS[0] * w) + 5, int(GLASS_COLS[1] * w) - 5))
    assert (png[core] == round(1000 * NETWORK_M)).all()


@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_a_bag_keeps_far_and_near_depth_as_read(tmp_path, capsys, stand_in, encoding) -> None:
    rgb, depth, K, off_glass = _frame()
    bag = tmp_path / "in"
    write_bag(bag, "mcap", [(rgb, depth, K)], encoding)
    out = tmp_path / "out.mcap"
    code = tode_main(["complete", "--bag", str(bag), "--out", str(out)])
    assert code == EXIT_OK, capsys.readouterr().err
    got = read_topics(out)[OUT_DEPTH][0][1]
    given = read_topics(bag)[DEPTH_TOPIC][0][1]
    dtype = np.uint16 if encoding == "16UC1" else np.float32
    completed = np.asarray(got.data).view(dtype).reshape(got.height, got.width)
    raw = np.asarray(given.data).view(dtype).reshape(given.height, given.width)
    valid = (depth > 0) & off_glass
    assert valid.sum() > 100_000 and np.array_equal(completed[valid], raw[valid])


def test_live_keeps_far_and_near_depth_as_read(tmp_path, capsys, stand_in) -> None:
    pytest.importorskip("pyrealsense2", reason="pyrealsense2 (the 'realsense' extra) cannot "
                        "be imported: is the system's libusb-1.0 (Debian libusb-1.0-0) there?")
    from tode.robots.frames import RgbdFrame
    from tode.robots.realsense import write_recording

    rgb, depth, K, off_glass = _frame()
    recording = tmp_path / "rec.db3"
    write_recording(recording, [RgbdFrame(rgb, depth, 1000.0, K, 0, 0)])
    code = tode_main(["live", "--from-file", str(recording), "--no-window", "--out",
                      str(tmp_path / "files"), "--no-viz"])
    assert code == EXIT_OK, capsys.readouterr().err
    written = cv2.imread(str(tmp_path / "files" / "000000_depth.png"), cv2.IMREAD_UNCHANGED)
    valid = (depth > 0) & off_glass
    assert np.array_equal(written[valid], depth[valid])
