"""What the robot tools share: the frame a camera or a bag gives, the import of an
optional package, and the frames of a stream as the frame loop takes them.

A camera or recording (:mod:`tode.robots.realsense`) or a ROS bag (:mod:`tode.robots.bags`)
gives :class:`RgbdFrame` objects, depth in the sensor's units; :class:`StreamSource` makes
each a :class:`~tode.deploy.loop.SourceFrame` (:func:`source_frame`: depth converted to
metres once, there) for the one frame loop, :func:`tode.deploy.loop.complete_frames`;
every output (a bag, a folder of files, an ``.rrd`` log, the window) is a
:class:`~tode.deploy.loop.Sink`. The loop's names (``Sink``, ``Sinks``, ``StageTimer``,
``TimedRunner``, ``warm_up``, ``COMPLETE_STAGE``) are still importable from here.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from tode.deploy.loop import (
    COMPLETE_STAGE,
    FrameFailure,
    Sink,
    Sinks,
    SourceFrame,
    StageTimer,
    TimedRunner,
    warm_up,
)
from tode.errors import InputError
from tode.viz import probability_grey

__all__ = ["COMPLETE_STAGE", "EXTRAS", "NS_PER_S", "RgbdFrame", "Sink", "Sinks",
           "StageTimer", "StreamSource", "TimedRunner", "completion_mask", "require",
           "source_frame", "warm_up"]

#: nanoseconds per second (ROS stamps are seconds + nanoseconds)
NS_PER_S = 1_000_000_000
#: the optional extras of pyproject.toml, by the module each one brings
EXTRAS = {"pyrealsense2": "realsense", "rosbags": "ros", "rerun": "rerun"}
#: zero-padded digits of a stream frame's name (its index)
STREAM_NAME_DIGITS = 6


def require(module: str) -> ModuleType:
    """Import an optional package; if it is missing, an :class:`InputError` names the extra
    that installs it (``pip install 'tode[ros]'``) and the import's own message."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        extra = EXTRAS.get(module.partition(".")[0], module)
        raise InputError(f"{module} is needed here and cannot be imported ({err}); install "
                         f"it with pip install 'tode[{extra}]'") from None


@dataclass
class RgbdFrame:
    """One colour + depth frame as a camera or a bag gives it, depth aligned to the colour
    image.

    Attributes:
        rgb: (H,W,3) uint8 RGB.
        depth: (H,W) integer depth in units of ``depth_scale``, or float32 metres
            (0 or NaN = missing).
        depth_scale: units per metre of integer depth (1000 = millimetres); None for float
            metres.
        K: (3,3) float64 intrinsics of the colour image in pixels, or None.
        stamp_ns: the capture time in nanoseconds (the sensor's or the message header's).
        index: the frame's position in its source, from 0.
        frame_id: the ROS frame id of the camera (the optical frame of the colour image).
        received_s: when the camera's frameset reached this process
            (``time.perf_counter()`` seconds, the clock of the frame loop's latency), or
            None where the source has no such moment (a bag).
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_scale: float | None
    K: np.ndarray | None
    stamp_ns: int
    index: int
    frame_id: str = ""
    received_s: float | None = None


def source_frame(frame: RgbdFrame, name: str, origin: Any = None
                 ) -> SourceFrame | FrameFailure:
    """``frame`` as the frame loop takes it, named ``name`` and titled ``frame N`` (its
    index): depth converted to metres once (:func:`tode.data.io.depth_to_metres`, NaN/inf
    = missing, as sensors mean it); ``origin`` (default ``frame``) is kept for the sinks
    that write the input back. A depth the conversion refuses is a
    :class:`~tode.deploy.loop.FrameFailure`."""
    from tode.data.io import depth_to_metres

    title = f"frame {frame.index}"
    try:
        metres = depth_to_metres(frame.depth, frame.depth_scale, "missing")
    except InputError as err:
        return FrameFailure(name, title, err)
    return SourceFrame(name, title, frame.rgb, metres, frame.depth_scale, frame.K, None,
                       frame.stamp_ns, frame.index, "", frame if origin is None else origin,
                       frame.received_s)


class StreamSource:
    """A stream of :class:`RgbdFrame` (a camera or recording,
    :class:`~tode.robots.realsense.RealSenseSource`) as a source of the frame loop: each
    frame named by its zero-padded index (:func:`source_frame`); the time waiting for the
    next one is the stage ``"next frame"``, and the stream's ``dropped`` count is the
    source's."""

    stage = "next frame"

    def __init__(self, stream: Iterable[RgbdFrame]) -> None:
        self.stream = stream

    @property
    def dropped(self) -> int:
        """The frames the stream dropped to keep up (0 for one that drops none)."""
        return int(getattr(self.stream, "dropped", 0))

    def __iter__(self) -> Iterator[SourceFrame | FrameFailure]:
        for frame in self.stream:
            yield source_frame(frame, f"{frame.index:0{STREAM_NAME_DIGITS}d}")


def completion_mask(completion: Any) -> np.ndarray | None:
    """The completion's transparency mask as (H,W) uint8 0-255 (probability x 255,
    :func:`tode.viz.probability_grey`), at the completed depth's size as
    :class:`~tode.deploy.completer.Completion` gives it, or None when the model has no mask
    head (``completion.mask`` absent or None)."""
    mask = getattr(completion, "mask", None)
    if mask is None:
        return None
    return probability_grey(np.asarray(mask, dtype=np.float32))
