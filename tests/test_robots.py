"""tode on a robot (tode.robots): ROS bags in and out (tode complete --bag), the RealSense
stream (tode live --from-file on a recording the test writes with pyrealsense2's software
device), the .rrd 3D log read back with rerun's own reader, and bad bags refused.

The frames are the real captures of ../shared/real (640x360 D415, 1280x720 D435), shifted
a pixel per frame; bags are written with rosbags itself. The model is the bundled one with
the exact torch f32 engine, so the bag's and the files' depths can be compared exactly.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from robots_fixtures import (
    D435,
    DEPTH_TOPIC,
    FRAME_ID,
    INFO_TOPIC,
    RGB_TOPIC,
    ConstantRunner,
    frames,
    make_recording,
    read_topics,
    stand_in_model,
    write_bag,
    write_ros1_bag,
)

from tode.cli import main as tode_main
from tode.cli_args import EXIT_BAD_INPUT, EXIT_OK
from tode.deploy.outputs import MANIFEST_NAME

pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")

#: the exact engine, so bag and file outputs are comparable value for value
ENGINE = ["--engine", "torch", "--precision", "f32"]
OUT_DEPTH = "/tode/depth/image_raw"
OUT_INFO = "/tode/depth/camera_info"
#: written beside them because the bundled default has a transparency head
OUT_MASK = "/tode/mask/image_raw"
COUNT = 3
#: 32FC1 input is metres computed by the test in float64: within a millimetre of the
#: uint16 run (the network sees depths that differ in the last float32 bit)
FLOAT_TOLERANCE_M = 1e-3


def _run(capsys, *argv: object) -> tuple[int, str, str]:
    code = tode_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _pixels(msg) -> np.ndarray:
    dtype = {"16UC1": np.uint16, "32FC1": np.float32, "rgb8": np.uint8, "bgr8": np.uint8,
             "mono8": np.uint8}[msg.encoding]
    return np.asarray(msg.data).view(dtype).reshape(msg.height, msg.width, -1).squeeze()


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _complete_folder(tmp: Path, items) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """What ``tode complete --folder`` writes for ``items``: uint16 mm per frame, and the
    uint8 transparency mask of each (the bundled default has the head)."""
    folder, out = tmp / "in", tmp / "out"
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    for i, (rgb, depth, _) in enumerate(items):
        cv2.imwrite(str(folder / "color" / f"{i}.png"), rgb[..., ::-1])
        cv2.imwrite(str(folder / "depth" / f"{i}.png"), depth)
    K = items[0][2]
    (folder / "intrinsics.json").write_text(
        f'{{"fx": {K[0, 0]}, "fy": {K[1, 1]}, "cx": {K[0, 2]}, "cy": {K[1, 2]}}}')
    assert tode_main(["complete", "--folder", str(folder), "--out", str(out), "--no-viz",
                      *ENGINE]) == EXIT_OK
    read = [(cv2.imread(str(out / f"{i}_depth.png"), cv2.IMREAD_UNCHANGED),
             cv2.imread(str(out / f"{i}_mask.png"), cv2.IMREAD_UNCHANGED))
            for i in range(len(items))]
    return [depth for depth, _ in read], [mask for _, mask in read]


@pytest.fixture(scope="module")
def d415(tmp_path_factory) -> tuple[list, list[np.ndarray], list[np.ndarray]]:
    """The 640x360 test frames, and tode complete's completed depth and mask of each."""
    items = frames(COUNT)
    return items, *_complete_folder(tmp_path_factory.mktemp("d415"), items)


def test_pairing_takes_the_nearest_stamps_once_within_the_bound() -> None:
    from tode.robots.bags import MAX_PAIR_DT_NS, pair_stamps

    ms = 1_000_000
    rgb = [0, 33 * ms, 66 * ms, 200 * ms]
    depth = [1 * ms, 34 * ms, 35 * ms, 66 * ms + MAX_PAIR_DT_NS + 1]
    # depth 2 loses colour 1 to the nearer depth 1; depth 3 is too far from colour 2
    assert pair_stamps(rgb, depth) == [(0, 0), (1, 1)]
    assert pair_stamps([5, 0], [0, 5]) == [(1, 0), (0, 1)]


def test_wrapper_encodings_and_compressed_images_decode() -> None:
    from rosbags.typesys import Stores, get_typestore

    from tode.robots.bags import COMPRESSED_IMAGE, IMAGE, colour_array, depth_array, image_message

    store = get_typestore(Stores.LATEST)
    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    depth = np.arange(24, dtype=np.uint16).reshape(4, 6) * 100
    for encoding, pixels in [("rgb8", rgb), ("bgr8", rgb[..., ::-1])]:
        msg = image_message(store, pixels, encoding, 0, FRAME_ID)
        assert np.array_equal(colour_array(msg, IMAGE, "t"), rgb)
    msg = image_message(store, depth, "16UC1", 0, FRAME_ID)
    assert np.array_equal(depth_array(msg, IMAGE, "t")[0], depth)
    big = image_message(store, depth.astype(">u2"), "16UC1", 0, FRAME_ID)
    big.is_bigendian = 1
    big.data = np.frombuffer(depth.astype(">u2").tobytes(), np.uint8)
    assert np.array_equal(depth_array(big, IMAGE, "t")[0], depth)
    compressed = store.types[COMPRESSED_IMAGE]
    header = msg.header
    png = cv2.imencode(".png", rgb[..., ::-1])[1]
    assert np.array_equal(colour_array(compressed(header=header, format="png", data=png),
                                       COMPRESSED_IMAGE, "t"), rgb)
    # image_transport's compressedDepth: a 12-byte header, then a 16-bit PNG
    data = np.concatenate([np.zeros(12, np.uint8), cv2.imencode(".png", depth)[1]])
    got, encoding = depth_array(compressed(header=header, format="16UC1; compressedDepth png",
                                           data=data), COMPRESSED_IMAGE, "t")
    assert encoding == "16UC1" and np.array_equal(got, depth)


@pytest.mark.parametrize("storage,depth_encoding,rgb_encoding,out_name", [
    ("mcap", "16UC1", "rgb8", "out.mcap"),
    ("sqlite3", "32FC1", "bgr8", "out_folder"),
])
def test_bag_round_trip(d415, tmp_path, capsys, storage, depth_encoding, rgb_encoding,
                        out_name) -> None:
    items, reference, masks = d415
    bag = tmp_path / "in"
    stamps = write_bag(bag, storage, items, depth_encoding, rgb_encoding)
    out = tmp_path / out_name
    code, stdout, err = _run(capsys, "complete", "--bag", bag, "--out", out, *ENGINE)
    assert code == EXIT_OK, err
    assert f"completed {COUNT} frame(s)" in stdout
    assert "ms per frame: decode" in err
    assert out.is_file() == out_name.endswith(".mcap")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries
    got, given = read_topics(out), read_topics(bag)
    # the input topics are copied as they were, beside the completion's three
    assert set(got) == set(given) | {OUT_DEPTH, OUT_INFO, OUT_MASK}
    for topic, messages in given.items():
        assert [t for t, _ in got[topic]] == [t for t, _ in messages]
    depth_log_times = [t for t, _ in given[DEPTH_TOPIC]]
    assert [t for t, _ in got[OUT_DEPTH]] == depth_log_times
    assert len(got[OUT_INFO]) == COUNT
    for n, ((_, msg), (_, info), (_, mask)) in enumerate(zip(
            got[OUT_DEPTH], got[OUT_INFO], got[OUT_MASK], strict=True)):
        assert _stamp(msg) == _stamp(info) == _stamp(mask) == stamps[n]
        assert msg.header.frame_id == info.header.frame_id == FRAME_ID
        assert mask.encoding == "mono8" and np.array_equal(_pixels(mask), masks[n])
        assert msg.encoding == depth_encoding
        assert np.allclose(info.k.reshape(3, 3), items[n][2])
        depth = _pixels(msg)
        if depth_encoding == "16UC1":
            assert np.array_equal(depth, reference[n])
        else:
            assert np.nanmax(np.abs(depth - reference[n] / 1000.0)) <= FLOAT_TOLERANCE_M


def test_ros1_bags_are_read_and_copied_as_ros2(tmp_path, capsys, monkeypatch) -> None:
    stand_in_model(monkeypatch)
    items = frames(2)
    bag, out = tmp_path / "in.bag", tmp_path / "out.mcap"
    stamps = write_ros1_bag(bag, items)
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", out)
    assert code == EXIT_OK, err
    got = read_topics(out)
    assert {t: len(m) for t, m in got.items()} == {
        RGB_TOPIC: 2, DEPTH_TOPIC: 2, INFO_TOPIC: 2, "/chatter": 2, OUT_DEPTH: 2, OUT_INFO: 2}
    for n, (_, msg) in enumerate(got[OUT_DEPTH]):
        assert _stamp(msg) == stamps[n] and msg.encoding == "16UC1"
        assert np.all(_pixels(msg) == 1000)  # the stand-in's 1 m, in millimetres
    assert np.array_equal(_pixels(got[RGB_TOPIC][1][1]), items[1][0])
    assert np.allclose(got[INFO_TOPIC][0][1].k.reshape(3, 3), items[0][2])


def test_no_copy_and_the_rerun_log_read_back_with_rerun(tmp_path, capsys, monkeypatch) -> None:
    pytest.importorskip("rerun", reason="rerun-sdk (the 'rerun' extra) is not installed")
    from rerun.chunk import RrdReader

    stand_in_model(monkeypatch)
    items = frames(2)
    bag = tmp_path / "in.mcap"
    write_bag(tmp_path / "bagdir", "mcap", items)
    (tmp_path / "bagdir" / "bagdir.mcap").rename(bag)  # a bare .mcap file reads too
    out, rrd = tmp_path / "out.db3", tmp_path / "scene.rrd"
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", out, "--no-copy",
                        "--rerun", rrd)
    assert code == EXIT_OK, err
    assert set(read_topics(out)) == {OUT_DEPTH, OUT_INFO}
    rows: dict[str, int] = {}
    completed = points = None
    for chunk in RrdReader(rrd).store().stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        batch = chunk.to_record_batch()
        # each cell is a list (one per row) of lists: the first frame's one buffer
        if chunk.entity_path == "/world/camera/completed" and completed is None:
            completed = batch.column("DepthImage:buffer")[0].values.flatten().to_numpy()
        if chunk.entity_path == "/world/points" and points is None:
            points = batch.column("Points3D:positions")[0].values.flatten().to_numpy()
    for entity in ("/world/camera", "/world/camera/rgb", "/world/camera/raw",
                   "/world/camera/completed", "/world/points", "/frames"):
        assert rows.get(entity) == 2, (entity, rows)
    # the stand-in completes everything to 1 m: the depth image and the point cloud say so
    assert np.all(completed.view(np.float32) == 1.0) and completed.size == 640 * 360 * 4
    assert np.allclose(points.reshape(-1, 3)[:, 2], 1.0) and points.size == 320 * 180 * 3


class _MaskHeadRunner(ConstantRunner):
    """A stand-in network with a mask head: 1 m everywhere and the transparency logit 0
    (probability 0.5, stored as round(0.5 x 255) = 128 in the mask PNG)."""

    mask_head = True

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return np.concatenate([np.ones_like(depth), np.zeros_like(depth)], axis=1)


def test_a_models_mask_goes_to_the_bag_the_log_and_the_window(tmp_path, capsys,
                                                             monkeypatch) -> None:
    pytest.importorskip("rerun", reason="rerun-sdk (the 'rerun' extra) is not installed")
    from rerun.chunk import RrdReader

    from tode.deploy import model_options
    from tode.deploy.completer import DepthCompleter
    from tode.robots.window import live_panel

    # a mask head's probability 0.5 everywhere, at the input size (Completion.mask)
    completer = DepthCompleter(_MaskHeadRunner(), (64, 48))
    monkeypatch.setattr(model_options, "load_completer", lambda *_a, **_k: completer)
    bag, out, rrd = tmp_path / "in", tmp_path / "out.mcap", tmp_path / "m.rrd"
    items = frames(1)
    write_bag(bag, "mcap", items, extra_topic=False)
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", out, "--no-copy",
                        "--rerun", rrd)
    assert code == EXIT_OK, err
    (_, mask), = read_topics(out)[OUT_MASK]
    assert mask.encoding == "mono8" and (mask.width, mask.height) == (640, 360)
    assert np.all(_pixels(mask) == 128)
    entities = {chunk.entity_path for chunk in RrdReader(rrd).store().stream()}
    assert "/world/camera/mask" in entities
    rgb, depth, K = items[0]
    panel = live_panel(rgb, completer.complete(rgb, depth, K, depth_scale=1000.0))
    assert panel.shape == (225, 1600, 3)  # four 640x360 tiles shrunk to 1600 pixels wide


def test_1280x720_frames_complete_from_a_bag(tmp_path, capsys) -> None:
    items = frames(1, D435)
    reference, _ = _complete_folder(tmp_path / "files", items)
    bag, out = tmp_path / "in", tmp_path / "out.mcap"
    write_bag(bag, "mcap", items, extra_topic=False)
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", out, *ENGINE)
    assert code == EXIT_OK, err
    (_, msg), = read_topics(out)[OUT_DEPTH]
    assert (msg.width, msg.height) == (1280, 720)
    assert np.array_equal(_pixels(msg), reference[0])


def _bad_bags(tmp: Path) -> dict[str, tuple[Path, list[str], str]]:
    """name -> (bag, extra options, what the error says)."""
    items = frames(2)
    good = tmp / "good"
    write_bag(good, "mcap", items)
    unknown = tmp / "unknown"
    write_bag(unknown, "sqlite3", items, rgb_encoding="yuv422")
    sizes = tmp / "sizes"
    small = [(rgb, cv2.resize(depth, (320, 180), interpolation=cv2.INTER_NEAREST), K)
             for rgb, depth, K in items]
    write_bag(sizes, "mcap", small)
    truncated = tmp / "truncated.mcap"
    data = (good / "good.mcap").read_bytes()
    truncated.write_bytes(data[:len(data) // 2])
    truncated_db3 = tmp / "truncated.db3"
    data = (unknown / "unknown.db3").read_bytes()
    truncated_db3.write_bytes(data[:len(data) // 2])
    not_sqlite = tmp / "not_sqlite.db3"
    not_sqlite.write_bytes(b"not a bag\n" * 64)
    ros1 = tmp / "ros1.bag"
    write_ros1_bag(ros1, items)
    truncated_ros1 = tmp / "truncated.bag"
    data = ros1.read_bytes()
    truncated_ros1.write_bytes(data[:len(data) // 2])
    return {
        "missing topic": (good, ["--depth-topic", "/camera/depth"], "no topic /camera/depth"),
        "unknown encoding": (unknown, [], "unknown encoding 'yuv422'"),
        "mismatched sizes": (sizes, [], "colour is 640x360 but depth is 320x180"),
        "truncated": (truncated, [], "cannot read the bag"),
        "truncated db3": (truncated_db3, [], "cannot read the bag"),
        "not sqlite": (not_sqlite, [], "cannot read the bag"),
        "truncated ros1": (truncated_ros1, [], "cannot read the bag"),
    }


def test_bad_bags_give_one_line_exit_2_and_no_output(tmp_path, capsys, monkeypatch) -> None:
    stand_in_model(monkeypatch)
    for name, (bag, options, message) in _bad_bags(tmp_path / "bags").items():
        out = tmp_path / f"{name.replace(' ', '_')}.mcap"
        code, _, err = _run(capsys, "complete", "--bag", bag, "--out", out, *options, *ENGINE)
        assert code == EXIT_BAD_INPUT, (name, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0] and str(bag) in lines[0], (name, err)
        assert not out.exists()
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], name


def test_live_from_a_recording_completes_every_frame_like_tode_complete(d415, tmp_path,
                                                                          capsys) -> None:
    items, reference, masks = d415
    recording = make_recording(tmp_path / "rec.db3", items)
    record, files = tmp_path / "live.mcap", tmp_path / "files"
    code, stdout, err = _run(capsys, "live", "--from-file", recording, "--no-window",
                             "--record", record, "--out", files, "--no-viz", *ENGINE)
    assert code == EXIT_OK, err
    assert f"completed {COUNT} frame(s)" in stdout and "0 dropped" in stdout
    topics = read_topics(record)
    assert set(topics) == {RGB_TOPIC, DEPTH_TOPIC, INFO_TOPIC, OUT_DEPTH, OUT_INFO, OUT_MASK}
    for n, (rgb, depth, _) in enumerate(items):
        # the recording played back bit for bit, and completed as tode complete does
        assert np.array_equal(_pixels(topics[RGB_TOPIC][n][1]), rgb)
        assert np.array_equal(_pixels(topics[DEPTH_TOPIC][n][1]), depth)
        assert np.array_equal(_pixels(topics[OUT_DEPTH][n][1]), reference[n])
        assert np.array_equal(_pixels(topics[OUT_MASK][n][1]), masks[n])
        written = cv2.imread(str(files / f"{n:06d}_depth.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(written, reference[n])


def test_live_in_real_time_drops_frames_it_cannot_keep_up_with(tmp_path, capsys,
                                                               monkeypatch) -> None:
    count = 12
    recording = make_recording(tmp_path / "rec.db3", frames(count))
    stand_in_model(monkeypatch, seconds=0.1)  # slower than the recording's 30 fps
    code, stdout, err = _run(capsys, "live", "--from-file", recording, "--real-time",
                             "--no-window", "--record", tmp_path / "rt.mcap")
    assert code == EXIT_OK, err
    done = int(stdout.split("completed ")[1].split(" ")[0])
    dropped = int(stdout.split("; ")[1].split(" dropped")[0])
    assert 1 <= done < count and dropped >= 1 and done + dropped <= count, stdout
    assert len(read_topics(tmp_path / "rt.mcap")[OUT_DEPTH]) == done
    # not in real time, the same slow model completes every recorded frame
    code, stdout, err = _run(capsys, "live", "--from-file", recording, "--no-window")
    assert code == EXIT_OK, err
    assert f"completed {count} frame(s)" in stdout and "0 dropped" in stdout, stdout


def test_live_out_writes_the_files_tode_complete_writes_the_mask_included(tmp_path, capsys,
                                                                         monkeypatch) -> None:
    from tode.deploy import model_options
    from tode.deploy.completer import DepthCompleter

    monkeypatch.setattr(model_options, "load_completer", lambda *_a, **_k: DepthCompleter(
        _MaskHeadRunner(), (64, 48)))
    items = frames(1)
    rgb, depth, K = items[0]
    single = tmp_path / "single"
    single.mkdir()
    cv2.imwrite(str(single / "0_Color.png"), rgb[..., ::-1])
    cv2.imwrite(str(single / "0_Depth.png"), depth)
    (single / "K.json").write_text(
        f'{{"fx": {K[0, 0]}, "fy": {K[1, 1]}, "cx": {K[0, 2]}, "cy": {K[1, 2]}}}')
    code, _, err = _run(capsys, "complete", "--rgb", single / "0_Color.png", "--depth",
                        single / "0_Depth.png", "--intrinsics", single / "K.json",
                        "--out", tmp_path / "complete")
    assert code == EXIT_OK, err
    recording = make_recording(tmp_path / "rec.db3", items)
    code, _, err = _run(capsys, "live", "--from-file", recording, "--no-window",
                        "--out", tmp_path / "live")
    assert code == EXIT_OK, err
    kinds = {"_depth.png", "_mask.png", "_viz.png", ".ply"}
    for folder, prefix in (("complete", "0"), ("live", "000000")):
        names = {p.name for p in (tmp_path / folder).iterdir()}
        assert names == {prefix + kind for kind in kinds} | {MANIFEST_NAME}  # and the record
    for mask_file in (tmp_path / "complete" / "0_mask.png", tmp_path / "live" / "000000_mask.png"):
        mask = cv2.imread(str(mask_file), cv2.IMREAD_UNCHANGED)
        assert mask.dtype == np.uint8 and mask.shape == depth.shape and np.all(mask == 128)


def test_live_out_draws_its_picture_under_the_stream_cap(tmp_path) -> None:
    """``tode live --out``'s sink draws a 480-row frame's picture with 240-row tiles
    (VIZ_STREAM_TILE_HEIGHT), where ``tode complete`` keeps 480 (VIZ_MAX_TILE_HEIGHT)."""
    from tode.deploy.completer import Completion
    from tode.deploy.files import VIZ_MAX_TILE_HEIGHT, VIZ_STREAM_TILE_HEIGHT
    from tode.deploy.loop import SourceFrame
    from tode.robots.cli_live import FolderSink
    from tode.viz import TILE_GAP_PX

    h, w = VIZ_MAX_TILE_HEIGHT, 160
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.4, 1.2, (h, w)).astype(np.float32)
    completion = Completion(depth, depth[::4, ::4], depth, None, None)
    sink = FolderSink(tmp_path / "live")
    sink.write(SourceFrame("000000", "frame 0", rgb, depth, 1000.0), completion)
    sink.close()
    picture = cv2.imread(str(tmp_path / "live" / "000000_viz.png"))
    tile_w = w * VIZ_STREAM_TILE_HEIGHT // h
    assert picture.shape[1] == 4 * tile_w + 3 * TILE_GAP_PX


def test_upsample_is_a_model_option_of_live_and_of_bags(tmp_path, capsys, monkeypatch) -> None:
    from tode.deploy.completer import DepthCompleter

    asked: list[str] = []

    def from_checkpoint(_path, _device="cpu", **options):
        from tode.deploy.modes import EXACT_MODE, ModeChoice

        asked.append(options["upsample"])
        completer = DepthCompleter(ConstantRunner(), (64, 48), upsample=options["upsample"])
        completer.mode_choice = ModeChoice(EXACT_MODE, None)
        return completer

    monkeypatch.setattr(DepthCompleter, "from_checkpoint", from_checkpoint)
    items = frames(1)
    bag = tmp_path / "in"
    write_bag(bag, "mcap", items, extra_topic=False)
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", tmp_path / "out.mcap",
                        "--upsample", "bilinear")
    assert code == EXIT_OK, err
    recording = make_recording(tmp_path / "rec.db3", items)
    code, _, err = _run(capsys, "live", "--from-file", recording, "--no-window",
                        "--upsample", "bilinear")
    assert code == EXIT_OK, err
    code, _, err = _run(capsys, "live", "--from-file", recording, "--no-window")
    assert code == EXIT_OK, err
    assert asked == ["bilinear", "bilinear", "guided"]


#: plays of the repeated-playback test: before the fix about 1 play in 50 lost a frame
REPLAYS = 20


def test_every_play_of_a_recording_gives_each_frame_whole(tmp_path) -> None:
    # librealsense starts reading when the first sensor starts and drops the frames of
    # one not started yet: the playback lost its first depth (or colour) frame and paired
    # the other with the next frame's, and its device was destroyed in pipeline.stop()
    # under its own thread (aborts). RealSenseSource starts the playback paused, resumes
    # it once both streams run, and releases the device after its thread is idle. Timing:
    # a regression shows in about a third of the runs of this test, never falsely.
    from tode.robots.realsense import RealSenseSource

    K = np.array([[50.0, 0.0, 16.0], [0.0, 50.0, 12.0], [0.0, 0.0, 1.0]])
    rgb = np.arange(24 * 32 * 3, dtype=np.uint8).reshape(24, 32, 3)
    items = [(np.roll(rgb, n, axis=1), np.full((24, 32), 800 + n, np.uint16), K)
             for n in range(2)]
    recording = make_recording(tmp_path / "two.db3", items)
    for _ in range(REPLAYS):
        with RealSenseSource(from_file=recording) as camera:
            got = [(f.rgb, f.depth) for f in camera]
        assert len(got) == len(items)
        for (rgb_in, depth_in, _), (rgb_out, depth_out) in zip(items, got, strict=True):
            assert np.array_equal(rgb_out, rgb_in) and np.array_equal(depth_out, depth_in)


def test_live_refuses_a_missing_recording_in_one_line(tmp_path, capsys) -> None:
    pytest.importorskip("pyrealsense2", reason="pyrealsense2 cannot be imported")
    code, _, err = _run(capsys, "live", "--from-file", tmp_path / "none.db3", "--no-window")
    assert code == EXIT_BAD_INPUT
    assert err.strip() == f"tode live: error: {tmp_path / 'none.db3'}: recording not found"


def test_live_plays_a_recording_without_extrinsics_frame_for_frame(tmp_path, capsys,
                                                                   monkeypatch) -> None:
    # pyrealsense2's software device records no extrinsics unless told: both streams at
    # the same size and intrinsics are taken as aligned already (nothing resampled)
    stand_in_model(monkeypatch)
    items = frames(COUNT)
    rec = make_recording(tmp_path / "rec.db3", items, extrinsics=False)
    record = tmp_path / "live.mcap"
    code, stdout, err = _run(capsys, "live", "--from-file", rec, "--no-window",
                             "--record", record)
    assert code == EXIT_OK, err
    assert f"completed {COUNT} frame(s)" in stdout and "0 dropped, 0 failed" in stdout
    depths = read_topics(record)[DEPTH_TOPIC]
    assert len(depths) == COUNT
    for (_, msg), (_, depth, _) in zip(depths, items, strict=True):
        assert np.array_equal(_pixels(msg), depth)


def test_live_refuses_depth_it_cannot_align_in_one_line(tmp_path, capsys, monkeypatch
                                                         ) -> None:
    items = frames(1)
    depth_K = items[0][2] * [[1.1], [1.1], [1.0]]  # another lens: fx, fy, cx, cy x 1.1
    rec = make_recording(tmp_path / "rec.db3", items, extrinsics=False, depth_K=depth_K)
    stand_in_model(monkeypatch)
    record = tmp_path / "live.mcap"
    code, _, err = _run(capsys, "live", "--from-file", rec, "--no-window", "--record", record)
    assert code == EXIT_BAD_INPUT, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"tode live: error: {rec}: no depth-to-"
                                                   "colour extrinsics"), err
    assert "cannot be aligned" in lines[0] and not record.exists()
    # with the extrinsics registered, the same streams are aligned by pyrealsense2
    rec = make_recording(tmp_path / "aligned.db3", items, depth_K=depth_K)
    code, stdout, err = _run(capsys, "live", "--from-file", rec, "--no-window")
    assert code == EXIT_OK, err
    assert "completed 1 frame(s)" in stdout


def test_live_refuses_a_corrupt_recording_in_one_line(tmp_path, capsys, monkeypatch) -> None:
    stand_in_model(monkeypatch)
    good = make_recording(tmp_path / "good.db3", frames(2)).read_bytes()
    truncated, garbage = tmp_path / "truncated.db3", tmp_path / "garbage.db3"
    truncated.write_bytes(good[:len(good) // 2])
    garbage.write_bytes(b"not a recording\n" * 64)
    for bad in (truncated, garbage):
        code, _, err = _run(capsys, "live", "--from-file", bad, "--no-window")
        assert code == EXIT_BAD_INPUT, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"tode live: error: {bad}: cannot "
                                                       "start"), err


def test_ctrl_c_ends_live_cleanly_with_what_was_written(tmp_path, capsys, monkeypatch) -> None:
    import os
    import signal

    from tode.deploy import model_options
    from tode.deploy.completer import DepthCompleter

    class InterruptingRunner(ConstantRunner):
        """Presses Ctrl-C during the third frame (the first call is the warm-up)."""

        calls = 0

        def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
            self.calls += 1
            if self.calls == 4:
                os.kill(os.getpid(), signal.SIGINT)
            return super().__call__(rgb, depth)

    pytest.importorskip("rerun", reason="rerun-sdk (the 'rerun' extra) is not installed")
    # what the command must put back (SIG_IGN where the test runner was started in the
    # background, Python's default handler otherwise)
    before = signal.getsignal(signal.SIGINT)
    recording = make_recording(tmp_path / "rec.db3", frames(6))
    monkeypatch.setattr(model_options, "load_completer", lambda *_a, **_k: DepthCompleter(
        InterruptingRunner(), (64, 48)))
    record, rrd = tmp_path / "out.mcap", tmp_path / "out.rrd"
    code, stdout, err = _run(capsys, "live", "--from-file", recording, "--no-window",
                             "--record", record, "--rerun", rrd)
    assert code == EXIT_OK, err
    assert "stopping" in err
    # Ctrl-C came during the third frame's network call, on the network's thread; Python
    # runs the handler on the main thread when it next gets the interpreter, so the frame
    # after it may already be under way and is finished too, never more, and never all six
    completed = int(re.search(r"completed (\d+) frame\(s\)", stdout).group(1))
    assert completed in (3, 4), stdout
    assert len(read_topics(record)[OUT_DEPTH]) == completed  # the bag is whole and readable
    assert rrd.is_file()
    assert signal.getsignal(signal.SIGINT) is before
