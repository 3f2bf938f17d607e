"""Data for the robot tests, made by the tests: frames from the real captures in
``../shared/real`` (their README), ROS 2 / ROS 1 bags written with rosbags itself,
RealSense recordings written with pyrealsense2's software device, and a stand-in model."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

#: ../shared/real beside the repository (as benchmarks/pretrained.py finds it)
REAL = Path(__file__).resolve().parents[1].parent / "shared" / "real"
D415 = REAL / "d415-xiaomeng"  # 640x360
D435 = REAL / "transcg-collector-d435"  # 1280x720
RGB_TOPIC = "/camera/camera/color/image_raw"
DEPTH_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/camera/color/camera_info"
FRAME_ID = "camera_color_optical_frame"
#: the stamps of the test frames: 30 fps from a wall-clock start
START_NS = 1_700_000_000_000_000_000
PERIOD_NS = 33_333_333


def real_frame(folder: Path = D415) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb (H,W,3) uint8, depth (H,W) uint16 mm, K (3,3)) of a real capture."""
    if not (folder / "rgb.png").is_file():
        pytest.skip(f"{folder} (the shared real captures) is not here")
    rgb = cv2.cvtColor(cv2.imread(str(folder / "rgb.png")), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(folder / "depth.png"), cv2.IMREAD_UNCHANGED)
    info = json.loads((folder / "intrinsics.json").read_text())
    K = np.array([[info["fx"], 0, info["cx"]], [0, info["fy"], info["cy"]], [0, 0, 1]])
    return rgb, depth, K


def frames(count: int, folder: Path = D415) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``count`` distinct frames of a capture: frame i is shifted i pixels to the right
    (its columns rolled), so no two are alike."""
    rgb, depth, K = real_frame(folder)
    return [(np.roll(rgb, i, axis=1), np.roll(depth, i, axis=1), K) for i in range(count)]


def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _header(store, stamp_ns: int):
    t = store.types
    return t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=FRAME_ID)


def _image(store, array: np.ndarray, encoding: str, stamp_ns: int):
    height, width = array.shape[:2]
    data = np.ascontiguousarray(array).view(np.uint8).ravel()
    return store.types["sensor_msgs/msg/Image"](
        header=_header(store, stamp_ns), height=height, width=width, encoding=encoding,
        is_bigendian=0, step=data.size // height, data=data)


def _info(store, K: np.ndarray, width: int, height: int, stamp_ns: int):
    t = store.types
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return t["sensor_msgs/msg/CameraInfo"](
        header=_header(store, stamp_ns), height=height, width=width,
        distortion_model="plumb_bob", d=np.zeros(5), k=np.asarray(K, float).ravel(),
        r=np.eye(3).ravel(), p=np.hstack([K, np.zeros((3, 1))]).ravel(), binning_x=0,
        binning_y=0, roi=roi)


def write_bag(path: Path, storage: str, items: list, depth_encoding: str = "16UC1",
              rgb_encoding: str = "rgb8", extra_topic: bool = True,
              depth_topic: str = DEPTH_TOPIC) -> list[int]:
    """A ROS 2 bag as the RealSense wrapper records it (``storage`` "mcap" or "sqlite3"):
    per frame colour, aligned depth (``depth_encoding``: 16UC1 mm or 32FC1 m) and camera
    info with the same stamp, and (``extra_topic``) an unrelated String topic. Depth is
    logged 5 ms after colour, as a wrapper does. Returns the stamps (ns)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store()
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    stamps = []
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        image_type, info_type = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
        rgb_conn = writer.add_connection(RGB_TOPIC, image_type, typestore=store)
        depth_conn = writer.add_connection(depth_topic, image_type, typestore=store)
        info_conn = writer.add_connection(INFO_TOPIC, info_type, typestore=store)
        text_conn = (writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
                     if extra_topic else None)
        for n, (rgb, depth, K) in enumerate(items):
            stamp = START_NS + n * PERIOD_NS
            stamps.append(stamp)
            colour = rgb[..., ::-1] if rgb_encoding == "bgr8" else rgb
            if depth_encoding == "32FC1":
                depth = np.where(depth > 0, depth / 1000.0, np.nan).astype(np.float32)
            height, width = depth.shape
            writer.write(info_conn, stamp, store.serialize_cdr(
                _info(store, K, width, height, stamp), info_type))
            writer.write(rgb_conn, stamp, store.serialize_cdr(
                _image(store, colour, rgb_encoding, stamp), image_type))
            writer.write(depth_conn, stamp + 5_000_000, store.serialize_cdr(
                _image(store, depth, depth_encoding, stamp), image_type))
            if text_conn is not None:
                msg = store.types["std_msgs/msg/String"](data=f"frame {n}")
                writer.write(text_conn, stamp + 1, store.serialize_cdr(msg, "std_msgs/msg/String"))
    return stamps


def read_topics(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of a bag by topic: (log time ns, deserialised message)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.LATEST)) as reader:
        for conn, log_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((log_ns, reader.deserialize(raw, conn.msgtype)))
    return out


def write_ros1_bag(path: Path, items: list) -> list[int]:
    """A ROS 1 ``.bag`` of the frames (rgb8, 16UC1 mm, CameraInfo with ROS 1's field names)
    on the wrapper's topics, and a String topic. Returns the stamps (ns)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    t = store.types
    stamps = []
    with Writer(path) as writer:
        image_type, info_type = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo"
        conns = {topic: writer.add_connection(topic, kind, typestore=store)
                 for topic, kind in [(RGB_TOPIC, image_type), (DEPTH_TOPIC, image_type),
                                     (INFO_TOPIC, info_type), ("/chatter", "std_msgs/msg/String")]}
        for n, (rgb, depth, K) in enumerate(items):
            stamp = START_NS + n * PERIOD_NS
            stamps.append(stamp)
            header = t["std_msgs/msg/Header"](
                seq=n, stamp=t["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                                              nanosec=stamp % 10**9),
                frame_id=FRAME_ID)
            height, width = depth.shape
            roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                        width=0, do_rectify=False)
            info = t[info_type](header=header, height=height, width=width,
                                distortion_model="plumb_bob", D=np.zeros(5),
                                K=np.asarray(K, float).ravel(), R=np.eye(3).ravel(),
                                P=np.hstack([K, np.zeros((3, 1))]).ravel(), binning_x=0,
                                binning_y=0, roi=roi)
            messages = [(INFO_TOPIC, info, info_type)]
            for topic, array, encoding in [(RGB_TOPIC, rgb, "rgb8"), (DEPTH_TOPIC, depth, "16UC1")]:
                data = np.ascontiguousarray(array).view(np.uint8).ravel()
                messages.append((topic, t[image_type](
                    header=header, height=height, width=width, encoding=encoding,
                    is_bigendian=0, step=data.size // height, data=data), image_type))
            messages.append(("/chatter", t["std_msgs/msg/String"](data=f"frame {n}"),
                             "std_msgs/msg/String"))
            for topic, msg, kind in messages:
                writer.write(conns[topic], stamp, store.serialize_ros1(msg, kind))
    return stamps


def make_recording(path: Path, items: list, **options: Any) -> Path:
    """A RealSense recording (``.db3``) of the frames, written with pyrealsense2's software
    device and recorder (:func:`tode.robots.realsense.write_recording`, given
    ``options``: ``extrinsics=False``, ``depth_K=...``), frame n stamped n frame periods
    after 0. Skips the test without pyrealsense2."""
    pytest.importorskip("pyrealsense2", reason="pyrealsense2 (the 'realsense' extra) cannot "
                        "be imported: is the system's libusb-1.0 (Debian libusb-1.0-0) there?")
    from tode.robots.frames import RgbdFrame
    from tode.robots.realsense import write_recording

    write_recording(path, [RgbdFrame(rgb, depth, 1000.0, K, n * PERIOD_NS, n)
                           for n, (rgb, depth, K) in enumerate(items)], **options)
    return path


class ConstantRunner:
    """A stand-in network for tests about reading and writing (1 m everywhere, after
    ``seconds``)."""

    def __init__(self, seconds: float = 0.0) -> None:
        self.seconds = seconds
        self.model_config: dict = {}

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        time.sleep(self.seconds)
        return np.ones_like(depth)


def stand_in_model(monkeypatch: pytest.MonkeyPatch, seconds: float = 0.0) -> None:
    """Make the commands load a :class:`ConstantRunner` at 64x48 instead of a model."""
    from tode.deploy import model_options
    from tode.deploy.completer import DepthCompleter

    monkeypatch.setattr(model_options, "load_completer", lambda *_args, **_kw: DepthCompleter(
        ConstantRunner(seconds), (64, 48)))
