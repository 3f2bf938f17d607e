"""What the robot tools share: the frame every source yields, the outputs' protocol, the
per-stage timer and the import of an optional package.

A source (a RealSense camera or recording, :mod:`tode.robots.realsense`; a ROS bag,
:mod:`tode.robots.bags`) yields :class:`RgbdFrame` objects; the completer turns each into a
:class:`~tode.deploy.completer.Completion`; every output (a bag, a folder of files, an
``.rrd`` log, the window) is a :class:`Sink` that takes the pair.
"""

from __future__ import annotations

import contextlib
import importlib
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Protocol

import numpy as np

from tode.data.preprocess import preprocessing_of
from tode.errors import InputError
from tode.viz import probability_grey

#: nanoseconds per second (ROS stamps are seconds + nanoseconds)
NS_PER_S = 1_000_000_000
#: the stage of :class:`StageTimer` that times ``DepthCompleter.complete`` (resizing, the
#: network, the policy)
COMPLETE_STAGE = "complete"
#: the optional extras of pyproject.toml, by the module each one brings
EXTRAS = {"pyrealsense2": "realsense", "rosbags": "ros", "rerun": "rerun"}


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
    """One colour + depth frame, depth aligned to the colour image.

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
    """

    rgb: np.ndarray
    depth: np.ndarray
    depth_scale: float | None
    K: np.ndarray | None
    stamp_ns: int
    index: int
    frame_id: str = ""


class Sink(Protocol):
    """An output of completed frames. ``write`` takes each frame with its completion;
    ``close`` finishes the output (everything written so far stays intact); ``discard``
    removes an unfinished output (a run that failed leaves none behind). ``stage`` names
    its time in a :class:`StageTimer`."""

    stage: str

    def write(self, frame: RgbdFrame, completion: Any) -> None: ...

    def close(self) -> None: ...

    def discard(self) -> None: ...


class Sinks:
    """Several sinks as one, used as a context manager: closed when the block ends
    normally, discarded when it raises. Each sink's writes are timed in ``timer`` under its
    ``stage``."""

    def __init__(self, sinks: list[Sink], timer: StageTimer | None = None) -> None:
        self.sinks = sinks
        self.timer = timer or StageTimer()

    def write(self, frame: RgbdFrame, completion: Any) -> None:
        """Write the frame to every sink in turn."""
        for sink in self.sinks:
            with self.timer.stage(sink.stage):
                sink.write(frame, completion)

    def __enter__(self) -> Sinks:
        return self

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        for sink in self.sinks:
            if kind is None:
                sink.close()
            else:
                sink.discard()


@dataclass
class StageTimer:
    """Wall time spent per stage (seconds, summed over frames), and the frames done.

    A stage may run inside another (``within``): its time is then part of the outer
    stage's and is shown beside it. Thread-safe: :meth:`stage` and :meth:`lap` may run on
    several threads at once (a frame loop and a producer thread, or workers completing
    frames in parallel); every update is made under one lock, so the sums and the frame
    count are those of all the threads' blocks and marks. A stage timed on several threads
    at once sums each thread's time (its seconds can exceed the wall time)."""

    seconds: dict[str, float] = field(default_factory=dict)
    within: dict[str, str] = field(default_factory=dict)
    frames: int = 0
    #: wall seconds from each completed frame to the next (see :meth:`lap`)
    laps: list[float] = field(default_factory=list)
    _last: float | None = None
    #: held while any field above is read or updated
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False,
                                  compare=False)

    def lap(self) -> None:
        """Mark a frame done: counts it and keeps the time since the previous mark (the
        first mark only starts the clock of the second)."""
        with self._lock:
            now = time.perf_counter()
            if self._last is not None:
                self.laps.append(now - self._last)
            self._last = now
            self.frames += 1

    def median_lap_ms(self) -> float | None:
        """The median time between completed frames, milliseconds (robust to a pause of
        the whole process, which a mean over the run is not); None before two frames."""
        with self._lock:
            laps = list(self.laps)
        return 1000 * float(np.median(laps)) if laps else None

    @contextlib.contextmanager
    def stage(self, name: str, within: str | None = None) -> Iterator[None]:
        """Add the time the block takes to ``name`` (a part of the stage ``within``)."""
        if within is not None:
            with self._lock:
                self.within[name] = within
        start = time.perf_counter()
        try:
            yield
        finally:
            elapsed = time.perf_counter() - start
            with self._lock:
                self.seconds[name] = self.seconds.get(name, 0.0) + elapsed

    def per_frame_ms(self) -> dict[str, float]:
        """Milliseconds per completed frame of each stage."""
        with self._lock:
            return {name: 1000 * s / max(self.frames, 1) for name, s in self.seconds.items()}

    def summary(self) -> str:
        """One line: milliseconds per frame of each stage, in the order first timed,
        inner stages in brackets after their outer one."""
        if not self.frames:
            return "no frame completed"
        ms = self.per_frame_ms()
        with self._lock:
            within = dict(self.within)
        parts = []
        for name, value in ms.items():
            if name in within:
                continue
            inner = [f"{n} {v:.1f}" for n, v in ms.items() if within.get(n) == name]
            parts.append(f"{name} {value:.1f}" + (f" (of which {', '.join(inner)})"
                                                  if inner else ""))
        line = "ms per frame: " + ", ".join(parts)
        median = self.median_lap_ms()
        if median is not None:
            line += f"; median {median:.1f} ms from frame to frame ({1000 / median:.1f} fps)"
        return line


class TimedRunner:
    """A :class:`~tode.deploy.runners.Runner` whose calls are timed as the stage
    ``"network"`` of ``timer`` (inside :data:`COMPLETE_STAGE`); everything else passes
    through."""

    def __init__(self, runner: Any, timer: StageTimer) -> None:
        self.runner = runner
        self.timer = timer
        self.model_config = runner.model_config
        self.preprocessing = preprocessing_of(runner)

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        with self.timer.stage("network", within=COMPLETE_STAGE):
            return self.runner(rgb, depth)


def completion_mask(completion: Any) -> np.ndarray | None:
    """The completion's transparency mask as (H,W) uint8 0-255 (probability x 255,
    :func:`tode.viz.probability_grey`), at the completed depth's size as
    :class:`~tode.deploy.completer.Completion` gives it, or None when the model has no mask
    head (``completion.mask`` absent or None)."""
    mask = getattr(completion, "mask", None)
    if mask is None:
        return None
    return probability_grey(np.asarray(mask, dtype=np.float32))


def complete_frame(completer: Any, frame: RgbdFrame, timer: StageTimer) -> Any:
    """``completer.complete`` on one frame (NaN/inf depth = missing, as sensors mean it),
    timed as :data:`COMPLETE_STAGE`; bad frames raise :class:`InputError`."""
    with timer.stage(COMPLETE_STAGE):
        return completer.complete(frame.rgb, frame.depth, frame.K,
                                  depth_scale=frame.depth_scale, nonfinite="missing")


def warm_up(completer: Any) -> None:
    """One forward pass of ``completer``'s runner at the network size, so that an engine's
    first-call cost (OpenVINO compiles the network for each input shape) is paid before
    the first frame, not by it."""
    width, height = completer.size
    completer.runner(np.zeros((1, 3, height, width), np.float32),
                     np.ones((1, 1, height, width), np.float32))
