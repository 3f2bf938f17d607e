"""The one frame loop of ``tode complete`` (a pair, a folder, ``--bag``) and ``tode live``:
a source of frames, one completer, sinks of completions.

A source (:class:`Source`: the files of a pair or a folder, :mod:`tode.deploy.files`; a
ROS bag, :mod:`tode.robots.bags`; a RealSense camera or recording,
:mod:`tode.robots.realsense`) yields :class:`SourceFrame` objects, depth already in metres
(converted once, where it is read), or a :class:`FrameFailure` for a frame it could not
read. :func:`complete_frames` prepares each frame
(:meth:`~tode.deploy.completer.DepthCompleter.prepare_metres`), completes them a batch at
a time (:meth:`~tode.deploy.completer.DepthCompleter.complete_prepared`) and hands each
frame with its :class:`~tode.deploy.completer.Completion` to every :class:`Sink` (files,
a bag, the ``.rrd`` log, the window), with one progress bar, one error policy (stop at a
bad frame, or leave it out and count it), an optional end (a stop flag, a frame count)
and the time of every stage (:class:`StageTimer`). A source that drops frames to keep up
with a camera says so in its ``dropped`` count. No optional package is imported here.
"""

from __future__ import annotations

import contextlib
import copy
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from tode.data.preprocess import preprocessing_of
from tode.errors import InputError
from tode.models.heads import has_mask_head

if TYPE_CHECKING:
    from tode.deploy.completer import Completion, DepthCompleter, PreparedFrame

#: the stage of :class:`StageTimer` that times the completer (checks, resizing, the
#: network, the upsampling, the policy)
COMPLETE_STAGE = "complete"
#: the stage of the network's calls inside :data:`COMPLETE_STAGE` (:class:`TimedRunner`)
NETWORK_STAGE = "network"
#: the stage of a source that names none of its own
SOURCE_STAGE = "read"


@dataclass
class SourceFrame:
    """One colour + depth frame as a source yields it, depth aligned to the colour image.

    Attributes:
        name: the frame's name in the outputs and in the lines of frames left out (a
            pair's name, a bag frame's stamp, a stream frame's zero-padded index).
        title: how the 3D log names it (the pair's name, ``frame N`` of a stream).
        rgb: (H,W,3) uint8 RGB.
        depth: (H,W) float32 metres, 0 = missing (NaN/inf as the source's rule says),
            converted once by the source.
        depth_scale: units per metre of the source's integer depth, to write depth back
            in them (None: the source's depth was float metres).
        K: (3,3) float64 intrinsics of the colour image in pixels, or None.
        mask: (H,W) bool, the caller's mask of the frame (``--mask``), or None.
        stamp_ns: the capture time in nanoseconds, or None where the source has none.
        index: the frame's position in its source, from 0.
        where: what names the frame in errors about its content (a pair's depth file), or
            "" (the name of the frame is enough).
        origin: the source's own record of the frame, for a sink that writes it back (the
            :class:`~tode.robots.frames.RgbdFrame` of a camera, the
            :class:`~tode.robots.bags.BagFrame` of a bag, the files of a pair).
        received_s: when the frame reached this process (``time.perf_counter()``
            seconds: a camera's frameset, before its producer thread aligned and queued
            it), the start of its latency; None: when the loop took it from the source.
    """

    name: str
    title: str
    rgb: np.ndarray
    depth: np.ndarray
    depth_scale: float | None
    K: np.ndarray | None = None
    mask: np.ndarray | None = None
    stamp_ns: int | None = None
    index: int = 0
    where: str = ""
    origin: Any = None
    received_s: float | None = None

    @property
    def write_scale(self) -> float:
        """Units per metre to write the completed depth back as integers: the source's
        ``depth_scale``, or :data:`~tode.data.io.DEFAULT_DEPTH_SCALE` (millimetres) for a
        source of float metres."""
        from tode.data.io import DEFAULT_DEPTH_SCALE

        return DEFAULT_DEPTH_SCALE if self.depth_scale is None else self.depth_scale


@dataclass
class FrameFailure:
    """A frame its source could not read: its ``name`` and ``title`` (as
    :class:`SourceFrame`'s) and why (``error``)."""

    name: str
    title: str
    error: InputError


class Source(Protocol):
    """Frames to complete: an iterable of :class:`SourceFrame` (or :class:`FrameFailure`);
    ``stage`` names the time spent waiting for and reading each one in a
    :class:`StageTimer`. A source that drops frames to keep up with a camera also counts
    them in ``dropped``."""

    stage: str

    def __iter__(self) -> Iterator[SourceFrame | FrameFailure]: ...


class Sink(Protocol):
    """An output of completed frames. ``write`` takes each frame with its completion;
    ``close`` finishes the output (everything written so far stays intact); ``discard``
    removes an unfinished output (a run that failed leaves none behind). ``stage`` names
    its time in a :class:`StageTimer`."""

    stage: str

    def write(self, frame: SourceFrame, completion: Completion) -> None: ...

    def close(self) -> None: ...

    def discard(self) -> None: ...


#: the percentiles of the frames' latency :meth:`StageTimer.summary` reports
LATENCY_MEDIAN = 50.0
LATENCY_TAIL = 95.0


@dataclass
class StageTimer:
    """Wall time spent per stage (seconds, summed over frames), and the frames done.

    A stage may run inside another (``within``): its time is then part of the outer
    stage's and is shown beside it. Thread-safe: :meth:`stage`, :meth:`add` and
    :meth:`lap` may run on several threads at once (a frame loop and a producer thread,
    or workers completing frames in parallel); every update is made under one lock, so
    the sums and the frame count are those of all the threads' blocks and marks. A stage
    timed on several threads at once sums each thread's time (its seconds can exceed the
    wall time)."""

    seconds: dict[str, float] = field(default_factory=dict)
    within: dict[str, str] = field(default_factory=dict)
    frames: int = 0
    #: wall seconds from each completed frame to the next (see :meth:`lap`)
    laps: list[float] = field(default_factory=list)
    #: each completed frame's latency, seconds: from when it reached the process (or the
    #: loop took it) to when the sinks had it (see :meth:`lap`)
    latencies: list[float] = field(default_factory=list)
    _last: float | None = None
    #: held while any field above is read or updated
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False,
                                  compare=False)

    def lap(self, since: float | None = None) -> None:
        """Mark a frame done: counts it and keeps the time since the previous mark (the
        first mark only starts the clock of the second), and its latency, the time since
        ``since`` (``time.perf_counter()`` seconds; None: not kept)."""
        with self._lock:
            now = time.perf_counter()
            if self._last is not None:
                self.laps.append(now - self._last)
            if since is not None:
                self.latencies.append(now - since)
            self._last = now
            self.frames += 1

    def latency_ms(self, percentile: float) -> float | None:
        """The ``percentile`` (0-100) of the completed frames' latencies, milliseconds;
        None before the first."""
        with self._lock:
            latencies = list(self.latencies)
        return 1000 * float(np.percentile(latencies, percentile)) if latencies else None

    def median_lap_ms(self) -> float | None:
        """The median time between completed frames, milliseconds (robust to a pause of
        the whole process, which a mean over the run is not); None before two frames."""
        with self._lock:
            laps = list(self.laps)
        return 1000 * float(np.median(laps)) if laps else None

    def add(self, name: str, seconds: float, within: str | None = None) -> None:
        """Add ``seconds`` to the stage ``name`` (a part of the stage ``within``)."""
        with self._lock:
            if within is not None:
                self.within[name] = within
            self.seconds[name] = self.seconds.get(name, 0.0) + seconds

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
            self.add(name, time.perf_counter() - start)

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
        p50, p95 = self.latency_ms(LATENCY_MEDIAN), self.latency_ms(LATENCY_TAIL)
        if p50 is not None and p95 is not None:
            line += f"; latency from frame in to written: median {p50:.1f}, p95 {p95:.1f} ms"
        return line


class Sinks:
    """Several sinks as one, used as a context manager: closed when the block ends
    normally, discarded when it raises. Each sink's writes are timed in ``timer`` under its
    ``stage``."""

    def __init__(self, sinks: list[Sink], timer: StageTimer | None = None) -> None:
        self.sinks = sinks
        self.timer = timer or StageTimer()

    def write(self, frame: SourceFrame, completion: Completion) -> None:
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


class TimedRunner:
    """A :class:`~tode.deploy.runners.Runner` whose calls are timed as the stage
    :data:`NETWORK_STAGE` of ``timer`` (inside :data:`COMPLETE_STAGE`); everything else
    passes through."""

    def __init__(self, runner: Any, timer: StageTimer) -> None:
        self.runner = runner
        self.timer = timer
        self.model_config = runner.model_config
        self.preprocessing = preprocessing_of(runner)
        self.mask_head = has_mask_head(runner)

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        with self.timer.stage(NETWORK_STAGE, within=COMPLETE_STAGE):
            return self.runner(rgb, depth)


def warm_up(completer: DepthCompleter) -> None:
    """One forward pass of ``completer``'s runner at the network size, so that an engine's
    first-call cost (OpenVINO compiles the network for each input shape) is paid before
    the first frame, not by it."""
    width, height = completer.size
    completer.runner(np.zeros((1, 3, height, width), np.float32),
                     np.ones((1, 1, height, width), np.float32))


@dataclass(frozen=True)
class Progress:
    """The progress bar of a loop on stderr (tqdm): its ``desc`` and ``total`` (None:
    unknown), ``disable`` (None: on a terminal only; True: none) and whether it stays
    when it closes (``leave``; wiped, so that an error stays the one line on stderr)."""

    desc: str
    total: int | None = None
    disable: bool | None = None
    leave: bool = False


@dataclass
class LoopResult:
    """What :func:`complete_frames` did: the frames completed (``done``), one line
    ``NAME: error`` per frame left out (``failed``), the wall ``seconds`` from the first
    frame asked for to the last written, and the frames the source ``dropped``."""

    done: int
    failed: list[str]
    seconds: float
    dropped: int = 0


#: called on a frame left out with its error; returns a line for stderr now, or None
Skip = Callable[[SourceFrame | FrameFailure, InputError], "str | None"]
#: called on a frame with its completion after the sinks wrote it; returns a line, or None
Note = Callable[[SourceFrame, "Completion"], "str | None"]


def complete_frames(completer: DepthCompleter, source: Iterable[SourceFrame | FrameFailure],
                    sinks: list[Sink], *, timer: StageTimer | None = None,
                    skip: Skip | None = None, note: Note | None = None,
                    progress: Progress | None = None,
                    stop: Callable[[], bool] | None = None, limit: int | None = None,
                    nothing_done: Callable[[list[str]], InputError] | None = None,
                    overlap: bool = False) -> LoopResult:
    """Complete every frame of ``source`` and write it to every sink: the one loop.

    Args:
        completer: completes the frames, a batch of its ``batch_size`` at a time; its
            runner's calls are timed (on a copy of the completer: the caller's is left as
            it is).
        source: the frames (:class:`Source`; its ``stage`` names the time spent on it,
            default :data:`SOURCE_STAGE`).
        sinks: the outputs, closed when every frame is done and discarded when anything
            fails (Ctrl-C included), ``nothing_done`` too.
        timer: where the stages are timed (default a timer of its own): the source's
            stage, :data:`COMPLETE_STAGE` (with :data:`NETWORK_STAGE` inside it) and each
            sink's; a completed frame is a lap.
        skip: the error policy. None: a bad frame (one the source could not read, or the
            completer refuses) raises its :class:`InputError`. Given: the frame is left
            out, counted in ``failed``, and the line ``skip(frame, error)`` returns (if
            any) is written on stderr above the progress bar.
        note: a line to write above the bar after each completed frame (or None).
        progress: the progress bar (default none); it counts completed frames, and shows
            the source's ``dropped`` count when it has one.
        stop: checked after each frame is taken and after each is written: True ends the
            loop there (a Ctrl-C flag, a closed window).
        limit: end after this many completed frames (None: every frame).
        nothing_done: the error raised (the sinks discarded) when no frame was completed
            (given the lines of ``failed``); None: an empty run is not an error.
        overlap: run the three stages of the loop at once, each on its own thread
            (:func:`_overlapped`): reading and preparing frame N+2 (a thread
            ``tode-read``), the network and the rest of the completion of frame N+1 (a
            thread ``tode-network``) and the sinks' writing of frame N (the caller's
            thread, so that a window stays on it), with bounded queues between them
            (:data:`READ_AHEAD`, :data:`WRITE_AHEAD` frames). The same completions reach
            the sinks in the same order, with the same errors, lines and end as without
            it; a stage may run ahead of the sinks by those queues' frames (read from the
            source, never written, when the loop ends at ``limit`` or ``stop``; after
            ``stop`` every frame whose completion had begun is still written). False:
            one frame at a time, on the caller's thread.
    """
    timer = timer or StageTimer()
    with Sinks(sinks, timer) as outputs:  # discarded if anything below fails
        run = _Run(completer, source, outputs, timer, skip, note, progress, stop, limit)
        try:
            if overlap:
                _overlapped(run)
            else:
                _serial(run)
            seconds = time.perf_counter() - run.start
            if not run.done and nothing_done is not None:
                raise nothing_done(run.failed)
        finally:  # the bar ends its line before an error is printed
            run.bar.close()
    return LoopResult(run.done, run.failed, seconds, int(getattr(source, "dropped", 0)))


#: frames an overlapped loop (``complete_frames(overlap=True)``) may hold read and
#: prepared ahead of the network ...
READ_AHEAD = 1
#: ... and completed ahead of the sinks
WRITE_AHEAD = 2
#: how often (seconds) a thread of an overlapped loop blocked on a queue checks whether
#: the loop has ended
QUEUE_POLL_S = 0.1


class _Run:
    """The state of one :func:`complete_frames` call shared by its stages (arguments as
    there): the timed copy of the completer, the progress bar, the frames done and
    failed, and what the sinks' side does with each frame."""

    def __init__(self, completer: DepthCompleter,
                 source: Iterable[SourceFrame | FrameFailure], outputs: Sinks,
                 timer: StageTimer, skip: Skip | None, note: Note | None,
                 progress: Progress | None, stop: Callable[[], bool] | None,
                 limit: int | None) -> None:
        from tqdm import tqdm

        self.timed = copy.copy(completer)
        self.timed.runner = TimedRunner(completer.runner, timer)
        self.source, self.outputs, self.timer = source, outputs, timer
        self.skip, self.note, self.stop, self.limit = skip, note, stop, limit
        self.stage = getattr(source, "stage", SOURCE_STAGE)
        self.failed: list[str] = []
        self.done = 0
        #: when each frame in flight came in (``time.perf_counter()``), by ``id``
        self.arrived: dict[int, float] = {}
        shown = progress or Progress("", disable=True)
        self.bar = tqdm(total=shown.total, desc=shown.desc, unit="frame", file=sys.stderr,
                        disable=shown.disable, leave=shown.leave)
        self.start = time.perf_counter()

    def stopped(self) -> bool:
        return self.stop is not None and self.stop()

    def took(self, item: SourceFrame | FrameFailure | None) -> None:
        """Note when ``item`` came in: when it reached the process where its source says
        (``received_s``), else now, as the loop takes it."""
        if isinstance(item, SourceFrame):
            self.arrived[id(item)] = (time.perf_counter() if item.received_s is None
                                      else item.received_s)

    def fail(self, item: SourceFrame | FrameFailure, error: InputError) -> None:
        """Leave ``item`` out under the error policy (or raise ``error``)."""
        self.arrived.pop(id(item), None)
        if self.skip is None:
            raise error
        self.failed.append(f"{item.name}: {error}")
        line = self.skip(item, error)
        if line is not None:
            self.bar.write(line, file=sys.stderr)

    def prepare(self, item: SourceFrame) -> PreparedFrame | InputError:
        """The frame's network inputs, timed as :data:`COMPLETE_STAGE`, or the error that
        leaves it out."""
        with self.timer.stage(COMPLETE_STAGE):
            try:
                return self.timed.prepare_metres(item.rgb, item.depth, item.K, item.mask)
            except InputError as err:
                return InputError(f"{item.where}: {err}") if item.where else err

    def write(self, item: SourceFrame, completion: Completion, stop: bool = True) -> bool:
        """Hand one completed frame to the sinks, its note and the bar; True when the loop
        ends after it (``limit``, or ``stop`` where ``stop`` is true)."""
        self.outputs.write(item, completion)
        line = None if self.note is None else self.note(item, completion)
        if line is not None:
            self.bar.write(line, file=sys.stderr)
        self.timer.lap(self.arrived.pop(id(item), None))
        self.done += 1
        self.bar.update(1)
        if hasattr(self.source, "dropped"):
            self.bar.set_postfix(dropped=self.source.dropped, refresh=False)
        return (self.limit is not None and self.done >= self.limit) or (stop
                                                                        and self.stopped())


def _serial(run: _Run) -> None:
    """The loop one frame at a time on the caller's thread."""
    items = iter(run.source)
    pending: deque[SourceFrame] = deque()
    # the seconds of the step in hand spent in the source and on preparing frames, timed
    # as stages of their own and not again as the completer's
    elsewhere = [0.0]
    # set when the source itself raised: its error ends the run, whatever the policy
    source_failed = [False]

    def prepared() -> Iterator[PreparedFrame]:
        while True:
            start = time.perf_counter()
            try:
                try:
                    with run.timer.stage(run.stage):
                        item = next(items, None)
                except BaseException:
                    source_failed[0] = True
                    raise
                run.took(item)
                if item is None or run.stopped():
                    return
                if isinstance(item, FrameFailure):
                    run.fail(item, item.error)
                    continue
                frame = run.prepare(item)
                if isinstance(frame, InputError):
                    run.fail(item, frame)
                    continue
                pending.append(item)
            finally:
                elsewhere[0] += time.perf_counter() - start
            yield frame

    stream = run.timed.complete_prepared(prepared())
    while True:
        elsewhere[0] = 0.0
        began = time.perf_counter()
        try:
            completion = next(stream, None)
        except InputError as err:
            # the batch in hand failed past its preparation (its forward pass, or what
            # the policy needs of each frame): each of its frames is left out
            if run.skip is None or source_failed[0] or not pending:
                raise
            while pending:
                run.fail(pending.popleft(), err)
            stream = run.timed.complete_prepared(prepared())
            continue
        if completion is None:
            return
        run.timer.add(COMPLETE_STAGE, time.perf_counter() - began - elsewhere[0])
        if run.write(pending.popleft(), completion):
            return


class _SourceError(Exception):
    """Raised inside the network stage of :func:`_overlapped` when the source raised."""


class _Channel:
    """A bounded queue between two stages of :func:`_overlapped`, whose ``put`` and
    ``get`` give up once the loop has ended (``ended`` is set)."""

    def __init__(self, size: int, ended: threading.Event) -> None:
        import queue

        self.queue: Any = queue.Queue(maxsize=size)
        self.ended = ended
        self.Full, self.Empty = queue.Full, queue.Empty

    def put(self, event: tuple) -> bool:
        while not self.ended.is_set():
            try:
                self.queue.put(event, timeout=QUEUE_POLL_S)
                return True
            except self.Full:
                continue
        return False

    def get(self) -> tuple | None:
        while not self.ended.is_set():
            try:
                return self.queue.get(timeout=QUEUE_POLL_S)
            except self.Empty:
                continue
        return None


def _overlapped(run: _Run) -> None:
    """The loop of ``complete_frames(overlap=True)``: three stages on three threads.

    ``tode-read`` takes each item of the source (timed as its stage), checks ``stop`` and
    prepares the frame; ``tode-network`` completes the prepared frames a batch at a time;
    the caller's thread takes the events in the source's order: a frame left out (the
    error policy), a completed frame (the sinks, note, bar, ``limit``), an error that
    ends the run (raised here, on the caller's thread, where the sinks are then
    discarded), the end. ``stop`` is checked where a frame is taken from the source and
    where its completion would begin: the frames begun before it are finished and
    written (as the one in hand is without ``overlap``), the others are not begun. Each
    queue holds a few frames (:data:`READ_AHEAD`, :data:`WRITE_AHEAD`), so a slow stage
    holds the others back instead of filling memory."""
    ended = threading.Event()
    to_network = _Channel(READ_AHEAD, ended)
    to_sinks = _Channel(WRITE_AHEAD, ended)

    def read() -> None:
        items = iter(run.source)
        try:
            while not ended.is_set():
                with run.timer.stage(run.stage):
                    item = next(items, None)
                run.took(item)
                if item is None or run.stopped():
                    break
                if isinstance(item, FrameFailure):
                    to_network.put(("fail", item, item.error))
                    continue
                frame = run.prepare(item)
                to_network.put(("fail", item, frame) if isinstance(frame, InputError)
                               else ("frame", item, frame))
            to_network.put(("end",))
        except BaseException as err:  # the source's error ends the run, whatever the policy
            to_network.put(("raise", err))
        finally:
            close = getattr(items, "close", None)
            if close is not None:
                with contextlib.suppress(Exception):
                    close()

    def network() -> None:
        pending: deque[SourceFrame] = deque()
        waited = [0.0]
        source_error: list[BaseException] = []

        def prepared() -> Iterator[PreparedFrame]:
            while True:
                start = time.perf_counter()
                event = to_network.get()
                if event is not None and event[0] == "fail":
                    to_sinks.put(event)  # in the source's order, ahead of later frames
                waited[0] += time.perf_counter() - start
                if event is None or event[0] == "end":
                    return
                if event[0] == "raise":
                    source_error.append(event[1])
                    raise _SourceError
                if event[0] == "frame":
                    if run.stopped():  # as in _serial: no frame is begun after a stop
                        return
                    pending.append(event[1])
                    yield event[2]

        try:
            stream = run.timed.complete_prepared(prepared())
            while True:
                waited[0] = 0.0
                began = time.perf_counter()
                try:
                    completion = next(stream, None)
                except _SourceError:
                    to_sinks.put(("raise", source_error[0]))
                    return
                except InputError as err:
                    # as in _serial: the batch in hand is left out, or the error ends the run
                    if run.skip is None or not pending:
                        raise
                    while pending:
                        to_sinks.put(("fail", pending.popleft(), err))
                    stream = run.timed.complete_prepared(prepared())
                    continue
                if completion is None:
                    to_sinks.put(("end",))
                    return
                run.timer.add(COMPLETE_STAGE, time.perf_counter() - began - waited[0])
                to_sinks.put(("done", pending.popleft(), completion))
        except BaseException as err:
            to_sinks.put(("raise", err))

    threads = [threading.Thread(target=read, name="tode-read", daemon=True),
               threading.Thread(target=network, name="tode-network", daemon=True)]
    for thread in threads:
        thread.start()
    try:
        while True:
            event = to_sinks.get()
            assert event is not None  # only this thread ends the loop
            if event[0] == "end":
                return
            if event[0] == "raise":
                raise event[1]
            if event[0] == "fail":
                run.fail(event[1], event[2])
            elif run.write(event[1], event[2], stop=False):  # a stop ends the stream
                return
    finally:
        ended.set()
        for thread in threads:
            thread.join()
