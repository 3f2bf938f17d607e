"""ROS bags in and out, with rosbags (pure Python, no ROS install; the ``ros`` extra).

Reading (:class:`BagInput`): a ROS 2 bag (a folder with ``metadata.yaml``, or a bare
``.mcap`` / ``.db3`` file) or a ROS 1 ``.bag``. Colour and depth ``sensor_msgs/Image`` (or
``CompressedImage``) messages are paired by their header stamps (nearest, at most
:data:`MAX_PAIR_DT_NS` apart, each message used once); K comes from the
``sensor_msgs/CameraInfo`` message nearest in time. The topic names default to the
RealSense ROS 2 wrapper's (:data:`DEFAULT_RGB_TOPIC`, ...). Encodings: colour ``rgb8``,
``bgr8``, ``rgba8``, ``bgra8``, ``mono8`` and compressed JPEG/PNG; depth ``16UC1`` /
``mono16`` (millimetres, REP 118, or ``depth_scale``), ``32FC1`` (metres, NaN = missing)
and image_transport's ``compressedDepth`` PNG of 16UC1.

Writing (:class:`BagOutput`): a ROS 2 bag (``.mcap`` or ``.db3``: that one file; any other
name: a bag folder with MCAP storage) with, per completed frame, the completed depth on
:data:`OUT_DEPTH_TOPIC` (the input depth's encoding), its camera info on
:data:`OUT_INFO_TOPIC`, the mask (``mono8``, models with a mask head) on
:data:`OUT_MASK_TOPIC`, all with the input depth's header (stamp, frame id) and log time;
and, unless told not to, every message of the input bag as it was (ROS 1 messages
converted to ROS 2 by rosbags). The bag is written in a temporary folder beside the output
and moved into place when complete, so a failed or interrupted run leaves no output.
"""

from __future__ import annotations

import bisect
import contextlib
import functools
import io
import shutil
import sqlite3
import struct
import tempfile
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tode.deploy.loop import FrameFailure, Progress, SourceFrame, StageTimer
from tode.errors import InputError, first_line
from tode.robots.frames import NS_PER_S, RgbdFrame, completion_mask, require, source_frame

#: the RealSense ROS 2 wrapper's topics (realsense-ros 4.x, ``align_depth.enable:=true``)
DEFAULT_RGB_TOPIC = "/camera/camera/color/image_raw"
DEFAULT_DEPTH_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"
DEFAULT_INFO_TOPIC = "/camera/camera/color/camera_info"
#: the wrapper's frame id of the colour camera (aligned depth has the same)
DEFAULT_FRAME_ID = "camera_color_optical_frame"
#: what tode writes
OUT_DEPTH_TOPIC = "/tode/depth/image_raw"
OUT_INFO_TOPIC = "/tode/depth/camera_info"
OUT_MASK_TOPIC = "/tode/mask/image_raw"
#: colour and depth stamps further apart than this are not a pair (20 ms: under a frame
#: at 30 fps; the wrapper's aligned depth carries the colour frame's own stamp)
MAX_PAIR_DT_NS = 20_000_000
#: units per metre of 16UC1 depth: millimetres (REP 118, the wrapper's default)
ROS_DEPTH_SCALE = 1000.0
#: the message types read and written
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMAGE_TYPES = (IMAGE, COMPRESSED_IMAGE)
#: encoding -> (numpy dtype, channels) of the raw images understood
COLOUR_ENCODINGS = {"rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3), "rgba8": (np.uint8, 4),
                    "bgra8": (np.uint8, 4), "mono8": (np.uint8, 1)}
DEPTH_ENCODINGS = {"16UC1": (np.uint16, 1), "mono16": (np.uint16, 1), "32FC1": (np.float32, 1)}
FLOAT_DEPTH_ENCODING = "32FC1"
#: image_transport's compressedDepth messages start with a 12-byte header (format, 2 floats)
COMPRESSED_DEPTH_HEADER_BYTES = 12
COMPRESSED_DEPTH = "compressedDepth"
#: suffixes of one-file ROS 2 bags -> rosbags storage plugin name; other names are folders
FILE_STORAGES = {".mcap": "MCAP", ".db3": "SQLITE3"}
FOLDER_STORAGE = "MCAP"
#: rosbag2 format version written (rosbags' latest)
ROSBAG2_VERSION = 9


def _typestore() -> Any:
    """The ROS 2 message definitions tode writes with (rosbags' latest LTS store)."""
    typesys = require("rosbags.typesys")
    return typesys.get_typestore(typesys.Stores.LATEST)


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def _field(msg: Any, name: str) -> Any:
    """A CameraInfo field by its ROS 2 name (``k``), or its ROS 1 name (``K``)."""
    return getattr(msg, name) if hasattr(msg, name) else getattr(msg, name.upper())


def _raw_image(msg: Any, encodings: dict[str, tuple[Any, int]], where: str) -> np.ndarray:
    """An uncompressed ``sensor_msgs/Image`` as an (H,W,C) array in native byte order."""
    if msg.encoding not in encodings:
        raise InputError(f"{where}: unknown encoding {msg.encoding!r} "
                         f"(known: {', '.join(encodings)})")
    dtype, channels = encodings[msg.encoding]
    dtype = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row = width * channels * dtype.itemsize
    data = np.asarray(msg.data, dtype=np.uint8)
    if height < 1 or width < 1 or step < row or data.size < step * height:
        raise InputError(f"{where}: {data.size} bytes do not hold a {width}x{height} "
                         f"{msg.encoding} image with rows of {step} bytes")
    rows = data[:step * height].reshape(height, step)[:, :row]
    return np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels
                                                          ).astype(dtype.newbyteorder("="))


def _decode(buffer: np.ndarray, flag: int, where: str) -> np.ndarray:
    """A compressed image's bytes decoded (BGR colour) by the capture readers' decoder:
    InputError naming ``where`` when they do not decode or claim an absurd pixel count."""
    from tode.data.io import decode_image

    image = decode_image(np.asarray(buffer, dtype=np.uint8).tobytes(), flag, where)
    if image is None:
        raise InputError(f"{where}: the compressed image does not decode")
    return image


def colour_array(msg: Any, msgtype: str, where: str) -> np.ndarray:
    """A colour message (Image or CompressedImage) as (H,W,3) uint8 RGB."""
    import cv2

    if msgtype == COMPRESSED_IMAGE:
        bgr = _decode(msg.data, cv2.IMREAD_COLOR, where)
        return np.ascontiguousarray(bgr[..., ::-1])
    image = _raw_image(msg, COLOUR_ENCODINGS, where)
    if msg.encoding == "mono8":
        return np.repeat(image, 3, axis=2)
    if msg.encoding.startswith("bgr"):
        return np.ascontiguousarray(image[..., 2::-1])
    return np.ascontiguousarray(image[..., :3])


def depth_array(msg: Any, msgtype: str, where: str) -> tuple[np.ndarray, str]:
    """A depth message as (H,W) uint16 units or float32 metres, and its encoding."""
    import cv2

    if msgtype == COMPRESSED_IMAGE:
        fmt = str(msg.format)
        encoding = fmt.split(";")[0].strip()
        if encoding not in ("16UC1", "mono16"):
            raise InputError(f"{where}: unknown compressed depth format {fmt!r} (known: "
                             "16UC1 as PNG, or image_transport's compressedDepth PNG)")
        data = np.asarray(msg.data, dtype=np.uint8)
        if COMPRESSED_DEPTH in fmt:
            data = data[COMPRESSED_DEPTH_HEADER_BYTES:]
        depth = _decode(data, cv2.IMREAD_UNCHANGED, where)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise InputError(f"{where}: compressed depth is not a 16-bit one-channel image")
        return depth, encoding
    return _raw_image(msg, DEPTH_ENCODINGS, where)[..., 0], msg.encoding


@dataclass
class CameraInfo:
    """The fields of a ``sensor_msgs/CameraInfo`` that tode reads and writes again."""

    stamp_ns: int
    width: int
    height: int
    K: np.ndarray
    distortion_model: str
    D: np.ndarray
    R: np.ndarray
    P: np.ndarray

    @classmethod
    def from_message(cls, msg: Any) -> CameraInfo:
        """From a ROS 2 or ROS 1 message."""
        return cls(_stamp_ns(msg), int(msg.width), int(msg.height),
                   np.asarray(_field(msg, "k"), dtype=np.float64).reshape(3, 3),
                   str(msg.distortion_model), np.asarray(_field(msg, "d"), dtype=np.float64),
                   np.asarray(_field(msg, "r"), dtype=np.float64),
                   np.asarray(_field(msg, "p"), dtype=np.float64))

    @classmethod
    def pinhole(cls, K: np.ndarray, width: int, height: int, stamp_ns: int) -> CameraInfo:
        """An undistorted camera with intrinsics K (3,3 pixels) at ``width`` x ``height``."""
        K = np.asarray(K, dtype=np.float64)
        P = np.hstack([K, np.zeros((3, 1))]).ravel()
        return cls(stamp_ns, width, height, K, "plumb_bob", np.zeros(5), np.eye(3).ravel(), P)


@dataclass
class BagFrame:
    """One colour/depth pair from a bag: the frame (None when it could not be decoded, then
    ``error`` says why), the input depth's encoding, the camera info, and the log time
    (ns) of the later of the pair's messages."""

    frame: RgbdFrame | None
    depth_encoding: str
    info: CameraInfo
    log_ns: int
    name: str
    error: str | None = None
    #: the input messages copied into the output bag (:meth:`BagOutput.copier`, deferred)
    #: up to and with this pair, written before its completion
    copied: int = 0


def _open_reader(path: Path) -> Any:
    highlevel = require("rosbags.highlevel")
    return highlevel.AnyReader([path], default_typestore=_typestore())


@functools.cache
def _read_errors() -> tuple[type[BaseException], ...]:
    """What rosbags raises on a corrupt, truncated or unreadable bag: its own errors (a
    bag, a message or a message definition it cannot read or convert), and those of the
    parsers under it (apsw and sqlite3 for SQLite bags, struct, files, truncated data)."""
    import apsw
    from rosbags.convert import ConverterError
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    return (AnyReaderError, Reader1Error, Reader2Error, SerdeError, TypesysError,
            ConverterError, apsw.Error, sqlite3.Error, OSError, ValueError, KeyError,
            IndexError,
            EOFError, struct.error)


@contextlib.contextmanager
def _bag_errors(path: Path) -> Iterator[None]:
    """rosbags' errors on reading ``path`` as one-line :class:`InputError`. Only rosbags'
    own calls go inside (opening, reading, deserialising), so an error of tode's code
    stays what it is."""
    errors = _read_errors()
    try:
        yield
    except InputError:
        raise
    except errors as err:
        raise InputError(f"{path}: cannot read the bag ({first_line(err)})") from None


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[Any]:
    """The bag ``path`` open in a rosbags reader; rosbags' errors on opening and closing
    it as :class:`InputError` (those of the block pass unchanged)."""
    with _bag_errors(path):
        reader = _open_reader(path)
        reader.open()
    try:
        yield reader
    finally:
        with _bag_errors(path):
            reader.close()


def _messages(reader: Any, path: Path, connections: list[Any] | None
              ) -> Iterator[tuple[Any, int, bytes]]:
    """``reader``'s (connection, log time ns, raw bytes) of ``connections`` (None: every
    connection) in log order; rosbags' errors on reading them as :class:`InputError`."""
    with _bag_errors(path):
        messages = reader.messages(connections=connections or ())
    while True:
        with _bag_errors(path):
            item = next(messages, None)
        if item is None:
            return
        yield item


def _deserialize(reader: Any, path: Path, raw: bytes, msgtype: str) -> Any:
    """One message of ``reader`` deserialised; rosbags' errors as :class:`InputError`."""
    with _bag_errors(path):
        return reader.deserialize(raw, msgtype)


def pair_stamps(rgb_ns: list[int], depth_ns: list[int], max_dt_ns: int = MAX_PAIR_DT_NS
                ) -> list[tuple[int, int]]:
    """Pairs (colour index, depth index) of the nearest stamps at most ``max_dt_ns`` apart,
    each message used once (closest pairs first), in depth order."""
    order = sorted(range(len(rgb_ns)), key=lambda i: rgb_ns[i])
    sorted_ns = [rgb_ns[i] for i in order]
    candidates = []
    for j, stamp in enumerate(depth_ns):
        k = bisect.bisect_left(sorted_ns, stamp)
        for m in (k - 1, k, k + 1):
            if 0 <= m < len(order) and abs(sorted_ns[m] - stamp) <= max_dt_ns:
                candidates.append((abs(sorted_ns[m] - stamp), order[m], j))
    used_rgb: set[int] = set()
    used_depth: set[int] = set()
    pairs = []
    for _, i, j in sorted(candidates):
        if i not in used_rgb and j not in used_depth:
            used_rgb.add(i)
            used_depth.add(j)
            pairs.append((i, j))
    return sorted(pairs, key=lambda p: p[1])


class BagInput:
    """A bag's colour/depth pairs with their camera info.

    Args:
        path: a ROS 2 bag folder, a ``.mcap`` / ``.db3`` file, or a ROS 1 ``.bag``.
        rgb_topic, depth_topic, info_topic: the topics (default the RealSense wrapper's).
        depth_scale: units per metre of 16-bit depth (default 1000: millimetres).

    :meth:`scan` reads every message's header once and checks the topics, types,
    encodings and sizes (raising :class:`InputError` naming the bag and the topic);
    :meth:`frames` then decodes the pairs in bag order. :func:`complete_bag` scans a bag
    that was not scanned yet.
    """

    def __init__(self, path: str | Path, rgb_topic: str = DEFAULT_RGB_TOPIC,
                 depth_topic: str = DEFAULT_DEPTH_TOPIC, info_topic: str = DEFAULT_INFO_TOPIC,
                 depth_scale: float | None = None) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: bag not found")
        self.topics = {"rgb": rgb_topic, "depth": depth_topic, "info": info_topic}
        self.depth_scale = ROS_DEPTH_SCALE if depth_scale is None else float(depth_scale)
        self.pairs: list[tuple[int, int]] = []
        self.infos: list[CameraInfo] = []
        self.counts: dict[str, int] = {}
        self.is_ros2 = True

    def _connections(self, reader: Any) -> dict[str, list[Any]]:
        """The connections of each role, checked for existence and message type."""
        found: dict[str, list[Any]] = {}
        names = sorted({c.topic for c in reader.connections})
        for role, topic in self.topics.items():
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                raise InputError(f"{self.path}: no topic {topic} (the bag has: "
                                 f"{', '.join(names) or 'no topics'}; choose with "
                                 f"--{role}-topic)")
            wanted = (CAMERA_INFO,) if role == "info" else IMAGE_TYPES
            for conn in conns:
                if conn.msgtype not in wanted:
                    raise InputError(f"{self.path}: topic {topic} holds {conn.msgtype}, not "
                                     f"{' or '.join(wanted)}")
            found[role] = conns
        return found

    def scan(self) -> None:
        """Pass 1: check the bag and pair its frames (no pixels decoded)."""
        stamps: dict[str, list[int]] = {"rgb": [], "depth": []}
        sizes: dict[str, list[tuple[int, int] | None]] = {"rgb": [], "depth": []}
        with _reading(self.path) as reader:
            self.is_ros2 = reader.is2
            conns = self._connections(reader)
            role_of = {c.id: role for role, cs in conns.items() for c in cs}
            wanted = [c for cs in conns.values() for c in cs]
            for conn, _, raw in _messages(reader, self.path, wanted):
                role = role_of[conn.id]
                msg = _deserialize(reader, self.path, raw, conn.msgtype)
                where = f"{self.path}: {conn.topic} message {len(stamps.get(role, self.infos))}"
                if role == "info":
                    self.infos.append(CameraInfo.from_message(msg))
                    continue
                stamps[role].append(_stamp_ns(msg))
                if conn.msgtype == IMAGE:
                    encodings = COLOUR_ENCODINGS if role == "rgb" else DEPTH_ENCODINGS
                    _raw_image(msg, encodings, where)  # checks encoding and size
                    sizes[role].append((int(msg.width), int(msg.height)))
                else:
                    sizes[role].append(None)
        self.counts = {role: len(s) for role, s in stamps.items()} | {"info": len(self.infos)}
        if not self.infos:
            raise InputError(f"{self.path}: no message on {self.topics['info']} (K is read "
                             "from the camera info; choose with --info-topic)")
        self.pairs = pair_stamps(stamps["rgb"], stamps["depth"])
        if not self.pairs:
            raise InputError(f"{self.path}: no colour message of {self.topics['rgb']} has a "
                             f"depth message of {self.topics['depth']} within "
                             f"{MAX_PAIR_DT_NS / 1e6:g} ms")
        for i, j in self.pairs:
            rgb_size, depth_size = sizes["rgb"][i], sizes["depth"][j]
            if rgb_size and depth_size and rgb_size != depth_size:
                raise InputError(f"{self.path}: colour is {rgb_size[0]}x{rgb_size[1]} but "
                                 f"depth is {depth_size[0]}x{depth_size[1]} pixels "
                                 f"({self.topics['rgb']} message {i}, {self.topics['depth']} "
                                 f"message {j}; depth must be aligned to colour)")
            size = rgb_size or depth_size
            info = self._info_near(stamps["depth"][j])
            if size and (info.width, info.height) != size:
                raise InputError(f"{self.path}: camera info on {self.topics['info']} is "
                                 f"{info.width}x{info.height} but the images are "
                                 f"{size[0]}x{size[1]} pixels")

    def _info_near(self, stamp_ns: int) -> CameraInfo:
        return min(self.infos, key=lambda info: abs(info.stamp_ns - stamp_ns))

    def _frame(self, index: int, rgb: tuple[Any, str, int], depth: tuple[Any, str, int]
               ) -> BagFrame:
        """Decode one pair: ``rgb`` and ``depth`` are (message, msgtype, log time)."""
        depth_msg, depth_type, depth_log = depth
        stamp = _stamp_ns(depth_msg)
        info = self._info_near(stamp)
        name = f"{stamp // NS_PER_S}.{stamp % NS_PER_S:09d}"
        encoding = depth_msg.format.split(";")[0].strip() if depth_type == COMPRESSED_IMAGE \
            else depth_msg.encoding
        log_ns = max(rgb[2], depth_log)
        try:
            colour = colour_array(rgb[0], rgb[1], f"{self.topics['rgb']} at {name}")
            depth_image, encoding = depth_array(depth_msg, depth_type,
                                                f"{self.topics['depth']} at {name}")
            # colour against depth: the completer compares them (a failed frame as well)
            if (info.width, info.height) != (colour.shape[1], colour.shape[0]):
                raise InputError(f"camera info is {info.width}x{info.height} but the images "
                                 f"are {colour.shape[1]}x{colour.shape[0]} pixels")
        except InputError as err:
            return BagFrame(None, encoding, info, log_ns, name, str(err))
        scale = None if encoding == FLOAT_DEPTH_ENCODING else self.depth_scale
        frame = RgbdFrame(colour, depth_image, scale, info.K, stamp, index,
                          str(depth_msg.header.frame_id))
        return BagFrame(frame, encoding, info, log_ns, name)

    def frames(self, copier: Callable[[Any], Callable[[Any, int, bytes], None]] | None = None,
               timer: StageTimer | None = None) -> Iterator[BagFrame]:
        """Pass 2 (after :meth:`scan`): the pairs in bag order. ``copier(reader)`` (given
        the open rosbags reader) returns ``copy(connection, log_ns, raw)``, then called on
        every message of the bag. Reading and decoding are timed as the stage
        ``"decode"`` of ``timer``."""
        timer = timer or StageTimer()
        partner: dict[tuple[str, int], int] = {}
        for n, (i, j) in enumerate(self.pairs):
            partner[("rgb", i)] = n
            partner[("depth", j)] = n
        pending: dict[int, dict[str, tuple[Any, str, int]]] = {}
        seen = {"rgb": 0, "depth": 0}
        with _reading(self.path) as reader:
            conns = self._connections(reader)
            role_of = {c.id: role for role in ("rgb", "depth") for c in conns[role]}
            copy = copier(reader) if copier else None
            wanted = None if copy else [c for role in ("rgb", "depth") for c in conns[role]]
            messages = _messages(reader, self.path, wanted)
            while True:
                with timer.stage("decode"):
                    item = next(messages, None)
                    if item is None:
                        return
                    conn, log_ns, raw = item
                    if copy:
                        copy(conn, log_ns, raw)
                    role = role_of.get(conn.id)
                    if role is None:
                        continue
                    index = seen[role]
                    seen[role] += 1
                    n = partner.get((role, index))
                    if n is None:
                        continue
                    pending.setdefault(n, {})[role] = (
                        _deserialize(reader, self.path, raw, conn.msgtype), conn.msgtype,
                        log_ns)
                    if len(pending[n]) < 2:
                        continue
                    pair = pending.pop(n)
                    bag_frame = self._frame(n, pair["rgb"], pair["depth"])
                yield bag_frame


def _header(store: Any, stamp_ns: int, frame_id: str) -> Any:
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=int(stamp_ns // NS_PER_S),
                                                 nanosec=int(stamp_ns % NS_PER_S))
    return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def image_message(store: Any, array: np.ndarray, encoding: str, stamp_ns: int,
                  frame_id: str) -> Any:
    """A ``sensor_msgs/msg/Image`` of an (H,W) or (H,W,C) array (little-endian)."""
    array = np.ascontiguousarray(array)
    height, width = array.shape[:2]
    data = array.astype(array.dtype.newbyteorder("<"), copy=False).view(np.uint8).ravel()
    return store.types[IMAGE](header=_header(store, stamp_ns, frame_id), height=height,
                              width=width, encoding=encoding, is_bigendian=0,
                              step=data.size // height, data=data)


def info_message(store: Any, info: CameraInfo, stamp_ns: int, frame_id: str) -> Any:
    """A ``sensor_msgs/msg/CameraInfo`` of ``info`` with a new header."""
    types = store.types
    roi = types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                    width=0, do_rectify=False)
    return types[CAMERA_INFO](header=_header(store, stamp_ns, frame_id), height=info.height,
                              width=info.width, distortion_model=info.distortion_model,
                              d=info.D, k=info.K.ravel(), r=info.R, p=info.P, binning_x=0,
                              binning_y=0, roi=roi)


def encode_depth(depth_m: np.ndarray, encoding: str, depth_scale: float | None) -> np.ndarray:
    """Completed depth (H,W) metres in a ROS depth encoding: ``32FC1`` float32 metres
    (0 -> NaN, REP 118's "no measurement"), 16-bit encodings uint16 units of
    ``depth_scale`` (rounded, clipped to the uint16 range)."""
    if encoding == FLOAT_DEPTH_ENCODING:
        return np.where(depth_m > 0, depth_m, np.nan).astype(np.float32)
    scale = ROS_DEPTH_SCALE if depth_scale is None else depth_scale
    top = np.iinfo(np.uint16).max
    return np.clip(np.round(depth_m * scale), 0, top).astype(np.uint16)


class BagOutput:
    """A ROS 2 bag written atomically.

    ``path`` ending in ``.mcap`` / ``.db3``: that single file (MCAP / SQLite storage);
    any other name: a rosbag2 folder with MCAP storage. An existing ``path`` is refused.
    Messages go to a bag in a temporary folder beside ``path``; :meth:`close` moves it into
    place, :meth:`discard` removes it.
    """

    def __init__(self, path: str | Path) -> None:
        rosbag2 = require("rosbags.rosbag2")
        self.path = Path(path)
        if self.path.exists():
            raise InputError(f"{self.path}: exists already (a bag is never overwritten)")
        storage_name = FILE_STORAGES.get(self.path.suffix.lower())
        self.single_file = storage_name is not None
        storage = getattr(rosbag2.StoragePlugin, storage_name or FOLDER_STORAGE)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.part-",
                                         dir=self.path.parent))
        self.bag_dir = self.tmp / (self.path.stem if self.single_file else self.path.name)
        self.store = _typestore()
        self.writer = rosbag2.Writer(self.bag_dir, version=ROSBAG2_VERSION,
                                     storage_plugin=storage)
        self.writer.open()
        self.connections: dict[tuple[str, str], Any] = {}
        self.copied: dict[tuple[int, object], tuple[Any, Callable[[Any], Any]]] = {}
        self.counts: dict[str, int] = {}
        #: copied messages not written yet (a deferred :meth:`copier`): connection, log
        #: time, data, topic; appended by the thread that reads the input bag, written by
        #: :meth:`write_copies` on the thread that writes the completions
        self._copies: deque[tuple[Any, int, bytes, str]] = deque()
        #: messages a deferred copier has queued so far, and how many of them are written
        self.copies_queued = 0
        self._copies_written = 0

    def _connection(self, topic: str, msgtype: str) -> Any:
        key = (topic, msgtype)
        if key not in self.connections:
            self.connections[key] = self.writer.add_connection(topic, msgtype,
                                                               typestore=self.store)
        return self.connections[key]

    def write(self, topic: str, msg: Any, log_ns: int) -> None:
        """Serialise one message of tode's own (a ROS 2 type of :func:`_typestore`)."""
        msgtype = msg.__msgtype__
        raw = self.store.serialize_cdr(msg, msgtype)
        self.writer.write(self._connection(topic, msgtype), log_ns, raw)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def copier(self, reader: Any, defer: bool = False) -> Callable[[Any, int, bytes], None]:
        """A ``copy`` callback for :meth:`BagInput.frames`: every message of ``reader``'s
        bag written unchanged (ROS 1 messages converted to ROS 2). ``defer``: converted
        as it is read, but only queued (counted in :attr:`copies_queued`) and written by
        :meth:`write_copies` (and :meth:`close`), so that a bag read on one thread while
        its completions are written on another gets its messages in the order of reading
        and writing one frame at a time."""
        from rosbags.convert.converter import create_connections_converters

        # ROS 2 messages keep their bag's own definitions; ROS 1 ones become the ROS 2
        # types of the same name (rosbags migrates them: the header loses its seq)
        store = None if reader.is2 else self.store
        source = Path(reader.paths[0])
        # rosbags notes conversions on stdout; a message definition it cannot convert, or
        # a message that does not parse, is the input bag's error
        with _bag_errors(source), contextlib.redirect_stdout(io.StringIO()):
            connmap, convmap = create_connections_converters(reader.connections, store,
                                                             reader, self.writer)

        def copy(conn: Any, log_ns: int, raw: bytes) -> None:
            with _bag_errors(source):
                converted = convmap[conn.msgtype](raw)
            if defer:
                self._copies.append((connmap[(conn.id, conn.owner)], log_ns, converted,
                                     conn.topic))
                self.copies_queued += 1
                return
            self.writer.write(connmap[(conn.id, conn.owner)], log_ns, converted)
            self.counts[conn.topic] = self.counts.get(conn.topic, 0) + 1

        return copy

    def write_copies(self, through: int | None = None) -> None:
        """Write the messages a deferred :meth:`copier` queued, the first ``through`` of
        all it has queued (None: every one queued so far)."""
        while self._copies and (through is None or self._copies_written < through):
            connection, log_ns, data, topic = self._copies.popleft()
            self.writer.write(connection, log_ns, data)
            self.counts[topic] = self.counts.get(topic, 0) + 1
            self._copies_written += 1

    def write_completion(self, frame: RgbdFrame, completion: Any, depth_encoding: str,
                         info: CameraInfo, log_ns: int) -> None:
        """The completed depth (in ``depth_encoding``), its camera info and the mask
        (when the model gives one), with the frame's stamp and frame id."""
        stamp, frame_id = frame.stamp_ns, frame.frame_id
        depth = encode_depth(completion.depth, depth_encoding, frame.depth_scale)
        self.write(OUT_DEPTH_TOPIC, image_message(self.store, depth, depth_encoding, stamp,
                                                  frame_id), log_ns)
        self.write(OUT_INFO_TOPIC, info_message(self.store, info, stamp, frame_id), log_ns)
        mask = completion_mask(completion)
        if mask is not None:
            self.write(OUT_MASK_TOPIC, image_message(self.store, mask, "mono8", stamp,
                                                     frame_id), log_ns)

    def close(self) -> None:
        """Finish the bag (the messages still queued by a deferred :meth:`copier`
        written first) and move it to :attr:`path`."""
        self.write_copies()
        self.writer.close()
        source = self.bag_dir / self.path.name if self.single_file else self.bag_dir
        source.rename(self.path)
        shutil.rmtree(self.tmp, ignore_errors=True)

    def discard(self) -> None:
        """Remove the unfinished bag."""
        with contextlib.suppress(Exception):
            self.writer.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


class BagSource:
    """The frames of a :class:`BagInput` (scanned) as a source of the frame loop
    (:func:`tode.deploy.loop.complete_frames`): each pair named by its stamp, titled
    ``frame N`` (its position among the pairs), depth converted to metres once
    (:func:`~tode.robots.frames.source_frame`), the :class:`BagFrame` kept as its
    ``origin``; a pair that does not decode is a :class:`~tode.deploy.loop.FrameFailure`.
    ``output``: the bag every input message is copied into, by a deferred
    :meth:`BagOutput.copier` (each pair's :attr:`BagFrame.copied` marks how far;
    :class:`BagCompletions` writes the copies before the pair's completion), so the
    output's messages come in one order whether the loop reads ahead or not. Reading and
    decoding are the stage ``"decode"``."""

    stage = "decode"

    def __init__(self, bag: BagInput, output: BagOutput | None = None) -> None:
        self.bag = bag
        self.output = output

    def __iter__(self) -> Iterator[SourceFrame | FrameFailure]:
        output = self.output
        copier = None if output is None else (
            lambda reader: output.copier(reader, defer=True))
        for item in self.bag.frames(copier):
            if output is not None:
                item.copied = output.copies_queued
            if item.frame is None:
                yield FrameFailure(item.name, item.name, InputError(item.error or ""))
            else:
                yield source_frame(item.frame, item.name, item)


class BagCompletions:
    """The :class:`~tode.deploy.loop.Sink` of ``tode complete --bag``: each completion
    of a :class:`BagSource` frame into ``output`` (:meth:`BagOutput.write_completion`,
    with the input depth's encoding, camera info and log time), the stage
    ``"encode+write"``."""

    stage = "encode+write"

    def __init__(self, output: BagOutput) -> None:
        self.output = output

    def write(self, frame: SourceFrame, completion: Any) -> None:
        """Write the frame's completion (``frame.origin`` is its :class:`BagFrame`)."""
        item: BagFrame = frame.origin
        assert item.frame is not None  # a BagSource yields decoded pairs only as frames
        self.output.write_copies(item.copied)  # the input messages read up to the pair
        self.output.write_completion(item.frame, completion, item.depth_encoding, item.info,
                                     item.log_ns)

    def close(self) -> None:
        """Finish the bag and move it into place."""
        self.output.close()

    def discard(self) -> None:
        """Remove the unfinished bag."""
        self.output.discard()


class BagSink:
    """The :class:`~tode.deploy.loop.Sink` of ``tode live --record``: per frame the
    input colour (``rgb8``) and depth (``16UC1``, or ``32FC1`` for float depth) as the
    camera gave them (the frame's ``origin``, an :class:`~tode.robots.frames.RgbdFrame`)
    on the RealSense wrapper's topics with their camera info, and the completion on
    tode's topics, so ``tode complete --bag`` reads the recording with its default
    topics."""

    stage = "record"

    def __init__(self, path: str | Path) -> None:
        self.bag = BagOutput(path)

    def write(self, frame: SourceFrame, completion: Any) -> None:
        """Write one frame's input and completion, logged at the frame's stamp."""
        given: RgbdFrame = frame.origin
        if given.K is None:
            raise InputError("a bag needs the camera intrinsics K")
        store, stamp = self.bag.store, given.stamp_ns
        frame_id = given.frame_id or DEFAULT_FRAME_ID
        given = RgbdFrame(given.rgb, given.depth, given.depth_scale, given.K, stamp,
                          given.index, frame_id)
        height, width = given.depth.shape
        info = CameraInfo.pinhole(given.K, width, height, stamp)
        encoding = FLOAT_DEPTH_ENCODING if given.depth_scale is None else "16UC1"
        depth = given.depth if given.depth_scale is None else given.depth.astype(np.uint16)
        self.bag.write(DEFAULT_RGB_TOPIC, image_message(store, given.rgb, "rgb8", stamp,
                                                        frame_id), stamp)
        self.bag.write(DEFAULT_DEPTH_TOPIC, image_message(store, depth, encoding, stamp,
                                                          frame_id), stamp)
        self.bag.write(DEFAULT_INFO_TOPIC, info_message(store, info, stamp, frame_id), stamp)
        self.bag.write_completion(given, completion, encoding, info, stamp)

    def close(self) -> None:
        """Finish the bag."""
        self.bag.close()

    def discard(self) -> None:
        """Remove the unfinished bag."""
        self.bag.discard()


def complete_bag(completer: Any, bag: BagInput, out: Path, copy: bool = True,
                 sinks: list[Any] | None = None, timer: StageTimer | None = None,
                 progress: bool = True, overlap: bool = True
                 ) -> tuple[int, list[str], float]:
    """Complete every pair of ``bag`` into the bag ``out`` (and ``sinks``, e.g. an
    ``.rrd`` log) with the frame loop (:func:`tode.deploy.loop.complete_frames`, a
    :class:`BagSource` into :class:`BagCompletions`); returns (frames completed, one line
    per failed frame, seconds the frames took: reading, completing and writing them).

    ``copy``: also write every input message. Frames that cannot be decoded or completed
    are left out of the completion topics, counted and named (by stamp). If none can be
    completed, or anything else fails (Ctrl-C included), no output is left behind.
    Stages timed in ``timer``: decode, complete (with network inside it), encode+write,
    and each sink's stage. ``overlap``: reading, the network and writing on three
    threads at once (``complete_frames(overlap=True)``; the output is the same).
    """
    from tode.deploy.loop import complete_frames

    timer = timer or StageTimer()
    if not bag.pairs:
        bag.scan()
    output = BagOutput(out)

    def nothing_done(failed: list[str]) -> InputError:
        return InputError(f"{bag.path}: no frame could be completed ({len(failed)} failed; "
                          f"first: {failed[0] if failed else 'none'})")

    source = BagSource(bag, output if copy else None)
    result = complete_frames(completer, source, [BagCompletions(output), *(sinks or [])],
                             timer=timer, skip=lambda _frame, _error: None,
                             progress=Progress("completing", len(bag.pairs),
                                               None if progress else True),
                             nothing_done=nothing_done, overlap=overlap)
    return result.done, result.failed, result.seconds
