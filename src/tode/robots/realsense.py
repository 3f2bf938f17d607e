"""RealSense cameras and recordings as a stream of frames (pyrealsense2, the ``realsense``
extra; the wheel needs the system's libusb-1.0, Debian ``libusb-1.0-0``).

:class:`RealSenseSource` opens the first camera (or the one with a serial number), or a
recording (``.db3``, the format of librealsense 2.59's recorder, or an older ``.bag``)
through the same pipeline, and yields :class:`~tode.robots.frames.RgbdFrame` objects:
colour as RGB, depth aligned to colour (``rs.align``, skipped when the depth stream is
already in the colour image's geometry: same size and intrinsics, identity extrinsics),
the colour stream's intrinsics and the device's own depth scale.

A producer thread reads, aligns and copies the frames while the caller completes the
previous one. In real time (a camera, or a recording with ``real_time=True``) it keeps
only the newest frame, dropping older ones (:attr:`RealSenseSource.dropped`), so a slow
model never falls behind the camera; a recording played otherwise yields every frame,
its producer waiting for the caller (the playback is never paused: see
:meth:`RealSenseSource._put`).

:func:`write_recording` makes a recording from frames with pyrealsense2's software device
and recorder (the tests and the benchmark use it; librealsense refuses suffixes other than
``.db3``).
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tode.errors import InputError, first_line
from tode.robots.frames import RgbdFrame, require

#: recording suffixes librealsense plays (``.db3``: ROS 2 sqlite, 2.59+; ``.bag``: older)
RECORDING_SUFFIXES = (".db3", ".bag")
#: the suffix librealsense's recorder writes
RECORD_SUFFIX = ".db3"
#: the camera's default streams (width, height) pixels and frames per second
DEFAULT_SIZE = (640, 480)
DEFAULT_FPS = 30
#: a camera that sends no frameset for this long is an error
FRAME_TIMEOUT_MS = 5000
#: how often a recording's end (and the stop flag, while the caller is behind) is checked
#: for while waiting for the next frameset or for room in the queue
PLAYBACK_POLL_MS = 200
#: framesets the producer may read ahead of the caller when no frame is dropped
READ_AHEAD = 2
#: significant digits of the depth unit (a float32 option: 0.001 reads 0.0010000000475)
DEPTH_UNIT_DIGITS = 7
MS_TO_NS = 1_000_000
#: colour formats understood -> (channels, is BGR)
COLOUR_FORMATS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False),
                  "bgra8": (4, True)}


def _rs() -> Any:
    return require("pyrealsense2")


def _intrinsics_matrix(intrinsics: Any) -> np.ndarray:
    return np.array([[intrinsics.fx, 0.0, intrinsics.ppx], [0.0, intrinsics.fy, intrinsics.ppy],
                     [0.0, 0.0, 1.0]])


def _describe(intrinsics: Any) -> str:
    """A stream's geometry in words: ``640x480, fx 615.2 fy 615.4 cx 320.1 cy 240.3``."""
    return (f"{intrinsics.width}x{intrinsics.height}, fx {intrinsics.fx:g} fy "
            f"{intrinsics.fy:g} cx {intrinsics.ppx:g} cy {intrinsics.ppy:g}")


def _same_geometry(depth_profile: Any, colour_profile: Any, what: str) -> bool:
    """Whether depth is already in the colour image's pixels (no alignment needed).

    A device or recording that reports no depth-to-colour extrinsics (pyrealsense2's
    software device records none unless told) is taken as aligned already when the two
    streams share size, intrinsics and distortion (the identity); otherwise its depth
    cannot be aligned and :class:`InputError` names ``what`` (the recording or camera)."""
    d, c = depth_profile.get_intrinsics(), colour_profile.get_intrinsics()
    same_pixels = ((d.width, d.height) == (c.width, c.height)
                   and np.allclose(_intrinsics_matrix(d), _intrinsics_matrix(c))
                   and np.allclose(d.coeffs, c.coeffs) and d.model == c.model)
    try:
        extrinsics = depth_profile.get_extrinsics_to(colour_profile)
    except RuntimeError:  # pyrealsense2: "Requested extrinsics are not available!"
        if same_pixels:
            return True
        raise InputError(f"{what}: no depth-to-colour extrinsics, and depth ({_describe(d)}) "
                         f"is not in the colour image's pixels ({_describe(c)}), so it cannot "
                         "be aligned") from None
    return (same_pixels and np.allclose(np.reshape(extrinsics.rotation, (3, 3)), np.eye(3))
            and np.allclose(extrinsics.translation, 0.0))


class RealSenseSource:
    """Frames from a RealSense camera or recording; use it as a context manager and
    iterate it.

    Args:
        serial: the camera's serial number (default: the first camera found).
        from_file: a recording to play instead of a camera.
        real_time: keep only the newest frame, dropping the others (default: True for a
            camera, False for a recording: every recorded frame, as fast as the caller
            takes them).
        size: the camera's stream size (width, height) pixels (a recording has its own).
        fps: the camera's frame rate.
    """

    def __init__(self, serial: str | None = None, from_file: str | Path | None = None,
                 real_time: bool | None = None, size: tuple[int, int] = DEFAULT_SIZE,
                 fps: int = DEFAULT_FPS) -> None:
        self.from_file = None if from_file is None else Path(from_file)
        if self.from_file is not None:
            if serial is not None:
                raise InputError("give either a camera serial or a recording, not both")
            if not self.from_file.is_file():
                raise InputError(f"{self.from_file}: recording not found")
            if self.from_file.suffix.lower() not in RECORDING_SUFFIXES:
                raise InputError(f"{self.from_file}: a RealSense recording ends in "
                                 f"{' or '.join(RECORDING_SUFFIXES)}")
        self.serial = serial
        self.real_time = self.from_file is None if real_time is None else real_time
        self.size = size
        self.fps = fps
        self.rs = _rs()
        self.dropped = 0
        self.received = 0
        self._queue: queue.Queue[RgbdFrame | BaseException | None] = queue.Queue(
            maxsize=1 if self.real_time else READ_AHEAD)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pipeline: Any = None
        #: the recording's playback device, held from the start to :meth:`_stop_pipeline`
        self._playback: Any = None
        #: the thread that resumes a recording started paused (see :meth:`_start`)
        self._resumer: threading.Thread | None = None

    def _what(self) -> str:
        return str(self.from_file) if self.from_file else (
            f"RealSense {self.serial}" if self.serial else "RealSense camera")

    def _start(self) -> Any:
        """Start the pipeline on the camera or recording; returns its active profile."""
        rs = self.rs
        config = rs.config()
        self._pipeline = rs.pipeline()
        try:
            if self.from_file is not None:
                config.enable_device_from_file(str(self.from_file), repeat_playback=False)
                # the playback's mode set before it plays (the device the pipeline then
                # starts): switched after the start, the first frames were played in real
                # time and some were lost
                self._playback = config.resolve(rs.pipeline_wrapper(self._pipeline)
                                                ).get_device().as_playback()
                self._playback.set_real_time(self.real_time)
                # started paused, resumed once every stream is started (__enter__):
                # librealsense starts reading a recording when the first of its sensors
                # starts and drops the frames of a sensor not started yet, so a playback
                # otherwise lost its first depth (or colour) frame now and then (the
                # other one then paired with the next frame's), and a one-frame
                # recording its frame (2 to 3 plays in 100 under load)
                self._playback.pause()
            else:
                if self.serial:
                    config.enable_device(self.serial)
                width, height = self.size
                config.enable_stream(rs.stream.depth, width, height, rs.format.z16, self.fps)
                config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, self.fps)
            profile = self._pipeline.start(config)
        except RuntimeError as err:
            self._playback = None
            hint = "" if self.from_file else " (is it connected, by USB 3, and free?)"
            raise InputError(f"{self._what()}: cannot start{hint}: {first_line(err)}"
                             ) from None
        return profile

    def _geometry(self, profile: Any) -> None:
        """Read the depth scale, K and whether depth needs aligning from the started
        ``profile``; pyrealsense2's errors on the device or recording as InputError."""
        rs = self.rs
        try:
            depth_profile = profile.get_stream(rs.stream.depth).as_video_stream_profile()
            colour_profile = profile.get_stream(rs.stream.color).as_video_stream_profile()
        except RuntimeError as err:
            raise InputError(f"{self._what()}: needs a depth and a colour stream "
                             f"({first_line(err)})") from None
        try:
            units = profile.get_device().first_depth_sensor().get_depth_scale()
        except RuntimeError as err:
            raise InputError(f"{self._what()}: no depth scale ({first_line(err)})") from None
        if not units > 0:
            raise InputError(f"{self._what()}: the depth unit is {units}, not a positive "
                             "number of metres")
        self.depth_scale = 1.0 / float(f"{units:.{DEPTH_UNIT_DIGITS}g}")
        self.K = _intrinsics_matrix(colour_profile.get_intrinsics())
        self.align = None if _same_geometry(depth_profile, colour_profile, self._what()
                                            ) else rs.align(rs.stream.color)

    def _open(self) -> None:
        """Start the pipeline and read its geometry (stopped again if that fails)."""
        profile = self._start()
        try:
            self._geometry(profile)
        except BaseException:
            self._stop_pipeline()
            raise

    def _stop_pipeline(self) -> None:
        """Stop the pipeline, and with a recording release its playback device only
        once the device's own thread has done what the stop handed it.

        ``pipeline.stop()`` closes the playback's sensors, which queues the disabling of
        their streams on the playback device's thread; released by the pipeline at the
        end of ``stop()``, the device was then destroyed under that thread while it still
        ran that work (librealsense 2.59), and the process died now and then ("pure
        virtual method called", "double free or corruption", SIGSEGV in
        ``ros2_reader_base::disable_stream``), in the next test as often as not.
        Holding the device past ``stop()`` and pausing it, which returns once its thread
        has run everything queued before (and only sets a flag on a stopped playback),
        leaves that thread idle when the device is released."""
        try:
            self._pipeline.stop()
        finally:
            if self._resumer is not None:  # it returns once the stop has stopped the reading
                self._resumer.join()
            playback, self._playback = self._playback, None
            if playback is not None:
                playback.pause()

    def _resume(self) -> None:
        """Resume the recording started paused: on a thread of its own, since librealsense
        returns from ``resume()`` only once its reading thread gets to it, and that thread
        waits for room in a playback not in real time, which the producer makes."""
        with contextlib.suppress(RuntimeError):  # a playback already stopped
            self._playback.resume()

    def __enter__(self) -> RealSenseSource:
        self._open()
        self._thread = threading.Thread(target=self._produce, name="realsense", daemon=True)
        self._thread.start()
        if self._playback is not None:
            self._resumer = threading.Thread(target=self._resume, name="realsense-resume",
                                             daemon=True)
            self._resumer.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self._stop_pipeline()

    def _frame(self, frameset: Any) -> RgbdFrame | None:
        received = time.perf_counter()
        if self.align is not None:
            frameset = self.align.process(frameset)
        colour, depth = frameset.get_color_frame(), frameset.get_depth_frame()
        if not colour or not depth:
            return None
        fmt = str(colour.get_profile().format()).rpartition(".")[2]
        if fmt not in COLOUR_FORMATS:
            raise InputError(f"{self._what()}: colour format {fmt} is not one of "
                             f"{', '.join(COLOUR_FORMATS)}")
        _, is_bgr = COLOUR_FORMATS[fmt]
        pixels = np.asanyarray(colour.get_data())
        # copies: a view would keep librealsense's frame out of its pool while queued
        rgb = np.array(pixels[..., 2::-1] if is_bgr else pixels[..., :3], order="C")
        index = self.received
        self.received += 1
        return RgbdFrame(rgb, np.array(np.asanyarray(depth.get_data()), dtype=np.uint16),
                         self.depth_scale, self.K.copy(),
                         round(colour.get_timestamp() * MS_TO_NS), index,
                         received_s=received)

    def _next_frameset(self) -> Any:
        """The next frameset, or None at the end of a recording."""
        waited = 0
        while not self._stop.is_set():
            ok, frameset = self._pipeline.try_wait_for_frames(PLAYBACK_POLL_MS)
            if ok:
                return frameset
            if self.from_file is not None:
                status = self._pipeline.get_active_profile().get_device().as_playback(
                ).current_status()
                if status == self.rs.playback_status.stopped:
                    return None
            waited += PLAYBACK_POLL_MS
            if waited >= FRAME_TIMEOUT_MS:
                raise InputError(f"{self._what()}: no frames for {FRAME_TIMEOUT_MS} ms")
        return None

    def _put(self, item: RgbdFrame | BaseException | None) -> None:
        """Hand ``item`` to the caller: in real time in place of a frame not taken yet;
        otherwise wait for room (checking the stop flag every :data:`PLAYBACK_POLL_MS`).

        A recording played not in real time is not paused while the caller is behind:
        librealsense's playback then waits for its reader by itself (a consumer taking 6 s
        a frame still got every frame of a 640x480 recording), while ``pause()`` and
        ``resume()`` each blocked for about 10 s in that mode (librealsense 2.59), which
        held a 10-frame recording behind a consumer slower than 200 ms a frame for 41 s
        (issue #34)."""
        while not self._stop.is_set():
            if self.real_time and isinstance(item, RgbdFrame):
                try:  # keep only the newest frame
                    self._queue.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass
            try:
                self._queue.put(item, timeout=PLAYBACK_POLL_MS / 1000)
                return
            except queue.Full:
                continue

    def _produce(self) -> None:
        try:
            while not self._stop.is_set():
                try:  # pyrealsense2 raises RuntimeError on the device's or file's errors
                    frameset = self._next_frameset()
                    frame = None if frameset is None else self._frame(frameset)
                except RuntimeError as err:
                    raise InputError(f"{self._what()}: {first_line(err)}") from None
                if frameset is None:
                    break
                if frame is not None:
                    self._put(frame)
        except BaseException as err:  # handed to the caller's thread
            self._put(err)
            return
        self._put(None)

    def __iter__(self) -> Iterator[RgbdFrame]:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if isinstance(item, BaseException):
                raise item
            yield item


def _rs_intrinsics(rs: Any, K: np.ndarray, width: int, height: int) -> Any:
    """pyrealsense2's undistorted intrinsics of K (3,3 pixels) at ``width`` x ``height``."""
    intrinsics = rs.intrinsics()
    intrinsics.width, intrinsics.height = width, height
    intrinsics.fx, intrinsics.fy = float(K[0, 0]), float(K[1, 1])
    intrinsics.ppx, intrinsics.ppy = float(K[0, 2]), float(K[1, 2])
    intrinsics.model, intrinsics.coeffs = rs.distortion.none, [0.0] * 5
    return intrinsics


def write_recording(path: str | Path, frames: Iterable[RgbdFrame], fps: int = DEFAULT_FPS,
                    extrinsics: bool = True, depth_K: np.ndarray | None = None) -> int:
    """Write ``frames`` (uint16 depth already aligned to the colour image, all of one size,
    with K) as a RealSense recording that :class:`RealSenseSource` plays back with the
    frames bit for bit; colour is stored as ``rgb8``, depth as ``z16`` with the first
    frame's depth scale. ``path`` must end in ``.db3``. Returns the frames written.

    ``extrinsics``: register the identity depth-to-colour extrinsics (False: none, as a
    recorder may leave them out). ``depth_K``: the intrinsics the depth stream reports
    (default the frames' K: depth in the colour image's pixels)."""
    rs = _rs()
    path = Path(path)
    if path.suffix != RECORD_SUFFIX:
        raise InputError(f"{path}: librealsense records only {RECORD_SUFFIX} files")
    frames = list(frames)
    if not frames:
        raise InputError("no frames to record")
    first = frames[0]
    height, width = first.depth.shape
    if first.K is None or first.depth_scale is None:
        raise InputError("a recording needs K and integer depth with a depth scale")
    colour_intrinsics = _rs_intrinsics(rs, first.K, width, height)
    depth_intrinsics = _rs_intrinsics(rs, first.K if depth_K is None else depth_K, width,
                                      height)
    device = rs.software_device()
    sensors, profiles = [], []
    for uid, (name, kind, fmt, bpp, intrinsics) in enumerate(
            [("Depth", rs.stream.depth, rs.format.z16, 2, depth_intrinsics),
             ("Color", rs.stream.color, rs.format.rgb8, 3, colour_intrinsics)]):
        stream = rs.video_stream()
        stream.type, stream.index, stream.uid = kind, 0, uid
        stream.width, stream.height, stream.fps = width, height, fps
        stream.bpp, stream.fmt, stream.intrinsics = bpp, fmt, intrinsics
        sensor = device.add_sensor(name)
        sensors.append(sensor)
        profiles.append(sensor.add_video_stream(stream))
    sensors[0].add_read_only_option(rs.option.depth_units, 1.0 / first.depth_scale)
    if extrinsics:
        identity = rs.extrinsics()
        identity.rotation, identity.translation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0] * 3
        profiles[0].register_extrinsics_to(profiles[1], identity)
    device.create_matcher(rs.matchers.default)
    recorder = rs.recorder(str(path), device)
    kept = []  # the pixels must outlive the frames handed to librealsense
    for sensor, profile in zip(sensors, profiles, strict=True):
        sensor.open(profile)
        sensor.start(lambda _frame: None)
    for number, frame in enumerate(frames):
        if frame.depth.shape != (height, width) or frame.rgb.shape[:2] != (height, width):
            raise InputError(f"frame {number}: not {width}x{height} like the first")
        for sensor, profile, pixels in zip(sensors, profiles,
                                           (frame.depth.astype(np.uint16), frame.rgb),
                                           strict=True):
            pixels = np.ascontiguousarray(pixels)
            kept.append(pixels)
            video = rs.software_video_frame()
            video.pixels, video.bpp = pixels, pixels.itemsize * (pixels.size // (width * height))
            video.stride = width * video.bpp
            video.timestamp = frame.stamp_ns / MS_TO_NS
            video.domain = rs.timestamp_domain.hardware_clock
            video.frame_number = number
            video.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(video)
    for sensor in sensors:
        sensor.stop()
        sensor.close()
    del recorder, device  # the recorder writes its file out when it is released
    return len(frames)
