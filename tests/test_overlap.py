"""The overlapped frame loop (``complete_frames(overlap=True)``, what ``tode complete``,
``--bag`` and ``tode live`` run): the same completions reach the sinks in the same order
with the same errors as one frame at a time; its stages do run at once; a sink's error
ends the run with its threads; a bag's copied messages keep their order; and a recording
played behind a slow sink is not stalled (issue #34: the producer paused the playback,
and librealsense's ``pause()`` blocked for seconds)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from robots_fixtures import ConstantRunner, frames, make_recording, read_topics, write_bag
from test_frame_loop import ListSource

from tode.deploy.completer import DepthCompleter
from tode.deploy.loop import (
    WRITE_AHEAD,
    FrameFailure,
    SourceFrame,
    StageTimer,
    complete_frames,
)
from tode.errors import InputError

H, W = 24, 32


def _frame(index: int, depth_m: float = 1.0) -> SourceFrame:
    rng = np.random.default_rng(index)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = np.where(rng.random((H, W)) < 0.1, 0.0, depth_m + rng.random((H, W))
                     ).astype(np.float32)
    return SourceFrame(f"f{index}", f"frame {index}", rgb, depth, 1000.0, index=index)


class RecordingSink:
    """What it was given (name, completed depth), and how it ended."""

    stage = "record"

    def __init__(self) -> None:
        self.written: list[tuple[str, np.ndarray]] = []
        self.ended = ""

    def write(self, frame: SourceFrame, completion) -> None:
        self.written.append((frame.name, completion.depth.copy()))

    def close(self) -> None:
        self.ended = "closed"

    def discard(self) -> None:
        self.ended = "discarded"


class ShiftRunner(ConstantRunner):
    """A stand-in network whose output depends on its input (the depth plus 0.1 m), and
    which refuses its ``fail_call``-th call."""

    def __init__(self, fail_call: int | None = None) -> None:
        super().__init__()
        self.calls = 0
        self.fail_call = fail_call
        self.lock = threading.Lock()

    def __call__(self, rgb, depth):
        with self.lock:
            self.calls += 1
            calls = self.calls
        if calls == self.fail_call:
            raise InputError("the network gave 3 output channels")
        return depth + np.float32(0.1)


def _items() -> list:
    bad = _frame(2, depth_m=0.0)
    bad.depth[:] = 0  # no valid depth: the completer refuses it
    bad.where = "b.png"
    unread = FrameFailure("f4", "frame 4", InputError("f4.png: cannot decode"))
    return [_frame(0), _frame(1), bad, _frame(3), unread, _frame(5), _frame(6)]


def _run(overlap: bool, batch_size: int, fail_call: int | None = None):
    sink, lines = RecordingSink(), []
    completer = DepthCompleter(ShiftRunner(fail_call), (16, 12), (0.1, 5.0),
                               batch_size=batch_size)
    result = complete_frames(completer, ListSource(_items()), [sink], overlap=overlap,
                             skip=lambda item, err: lines.append((item.name, str(err))),
                             note=lambda frame, _c: f"note {frame.name}")
    return sink, lines, result


@pytest.mark.parametrize("batch_size", [1, 2])
@pytest.mark.parametrize("fail_call", [None, 2])
def test_overlapped_gives_what_one_frame_at_a_time_gives(batch_size, fail_call, capsys
                                                          ) -> None:
    serial = _run(False, batch_size, fail_call)
    serial_err = capsys.readouterr().err
    overlapped = _run(True, batch_size, fail_call)
    assert capsys.readouterr().err == serial_err  # the notes, in the same order
    (s_sink, s_lines, s_result), (o_sink, o_lines, o_result) = serial, overlapped
    assert [n for n, _ in o_sink.written] == [n for n, _ in s_sink.written]
    for (_, a), (_, b) in zip(s_sink.written, o_sink.written, strict=True):
        assert a.tobytes() == b.tobytes()  # bit for bit
    assert o_lines == s_lines and o_result.failed == s_result.failed
    assert o_result.done == s_result.done == len(s_sink.written)
    assert o_sink.ended == s_sink.ended == "closed"
    assert not [t for t in threading.enumerate() if t.name.startswith("tode-")]


def test_overlapped_raises_the_first_bad_frame_without_a_skip_policy() -> None:
    sink = RecordingSink()
    with pytest.raises(InputError, match=r"^b\.png: depth has no valid value"):
        complete_frames(DepthCompleter(ShiftRunner(), (16, 12)), ListSource(_items()),
                        [sink], overlap=True)
    assert [n for n, _ in sink.written] == ["f0", "f1"] and sink.ended == "discarded"
    assert not [t for t in threading.enumerate() if t.name.startswith("tode-")]


def test_a_source_error_or_a_sink_error_ends_the_overlapped_run() -> None:
    def broken():
        yield _frame(0)
        raise InputError("the bag ends in the middle of a message")

    sink = RecordingSink()
    with pytest.raises(InputError, match="ends in the middle"):  # whatever the policy
        complete_frames(DepthCompleter(ShiftRunner(), (16, 12)), broken(), [sink],
                        skip=lambda *_: None, overlap=True)
    assert sink.ended == "discarded"

    class FullDisk(RecordingSink):
        def write(self, frame, completion) -> None:
            if frame.name == "f1":
                raise OSError("No space left on device")
            super().write(frame, completion)

    sink = FullDisk()
    with pytest.raises(OSError, match="No space left"):
        complete_frames(DepthCompleter(ShiftRunner(), (16, 12)),
                        ListSource([_frame(i) for i in range(6)]), [sink], overlap=True)
    assert [n for n, _ in sink.written] == ["f0"] and sink.ended == "discarded"
    assert not [t for t in threading.enumerate() if t.name.startswith("tode-")]


def test_the_network_runs_while_the_sinks_write() -> None:
    """The sink's write of frame 0 waits for the network's call on frame 1: one frame at a
    time that never comes (the wait times out); overlapped it comes."""
    second_call = threading.Event()

    class Runner(ConstantRunner):
        calls = 0

        def __call__(self, rgb, depth):
            self.calls += 1
            if self.calls == 2:
                second_call.set()
            return super().__call__(rgb, depth)

    class WaitingSink(RecordingSink):
        def write(self, frame, completion) -> None:
            if frame.name == "f0":
                self.saw = second_call.wait(timeout=10)
            super().write(frame, completion)

    for overlap in (False, True):
        second_call.clear()
        sink = WaitingSink()
        completer = DepthCompleter(Runner(), (16, 12))
        if overlap:
            complete_frames(completer, ListSource([_frame(i) for i in range(3)]), [sink],
                            overlap=True)
            assert sink.saw
        else:  # no need to wait the timeout out: the serial loop reaches the network
            # only once the sink has returned
            second_call.set()
            complete_frames(completer, ListSource([_frame(i) for i in range(3)]), [sink])
        assert [n for n, _ in sink.written] == ["f0", "f1", "f2"]


def test_overlapped_limit_and_stop() -> None:
    items = [_frame(i) for i in range(8)]
    completer = DepthCompleter(ShiftRunner(), (16, 12))
    sink = RecordingSink()
    assert complete_frames(completer, ListSource(items), [sink], limit=3,
                           overlap=True).done == 3
    assert [n for n, _ in sink.written] == ["f0", "f1", "f2"]
    written: list[str] = []

    class Sink(RecordingSink):
        def write(self, frame, completion) -> None:
            written.append(frame.name)

    result = complete_frames(completer, ListSource(items), [Sink()], overlap=True,
                             stop=lambda: len(written) >= 2)
    # the frames whose completion began before the stop are written too (at most those
    # the network and the queue to the sinks held), in order
    assert 2 <= result.done <= 2 + WRITE_AHEAD + 1
    assert written == [f"f{i}" for i in range(result.done)]


def test_a_bag_completed_overlapped_is_the_bag_completed_one_frame_at_a_time(tmp_path
                                                                               ) -> None:
    pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")
    from tode.robots.bags import BagInput, complete_bag

    items = frames(4)
    write_bag(tmp_path / "in", "mcap", items)  # with a topic of its own, copied as well
    outputs = {}
    for overlap in (False, True):
        out = tmp_path / str(overlap) / "out.mcap"  # the name is in the bag
        done, failed, _ = complete_bag(DepthCompleter(ConstantRunner(), (64, 48)),
                                       BagInput(tmp_path / "in"), out, progress=False,
                                       overlap=overlap)
        assert done == 4 and not failed
        outputs[overlap] = out
    serial, overlapped = (read_topics(outputs[o]) for o in (False, True))
    assert list(serial) == list(overlapped)  # the topics, in the order first written
    for topic, messages in serial.items():
        assert [t for t, _ in overlapped[topic]] == [t for t, _ in messages]
    assert outputs[False].read_bytes() == outputs[True].read_bytes()


class SlowSink:
    """A sink that takes ``seconds`` a frame (a slow disk), and when each write began."""

    stage = "slow"

    def __init__(self, seconds: float) -> None:
        self.seconds = seconds
        self.began: list[float] = []
        self.names: list[str] = []

    def write(self, frame, completion) -> None:
        self.began.append(time.perf_counter())
        self.names.append(frame.name)
        time.sleep(self.seconds)

    def close(self) -> None:
        pass

    def discard(self) -> None:
        pass


def test_a_recording_keeps_the_pace_of_a_slow_sink(tmp_path) -> None:
    """Every frame of a recording, at the sink's own rate within 10%: the producer waits
    for room without pausing the playback (it paused once its queue had been full for
    200 ms, and each pause and resume blocked about 10 s: 20 s for a frame here). The rate
    is counted between the starts of the first and the last write, so that the start of
    the playback and the first frame's completion are not the sink's; the 10% (0.25 s
    over the 9 intervals) is what reading and completing the next frame may add while
    the sink writes, on a loaded machine."""
    from tode.robots.frames import StreamSource
    from tode.robots.realsense import RealSenseSource

    count, seconds = 10, 0.25  # each write longer than the 200 ms that paused playback
    recording = make_recording(tmp_path / "rec.db3", frames(count))
    sink = SlowSink(seconds)
    timer = StageTimer()
    with RealSenseSource(from_file=recording) as camera:
        result = complete_frames(DepthCompleter(ConstantRunner(), (64, 48)),
                                 StreamSource(camera), [sink], timer=timer, overlap=True)
    # every frame (librealsense's playback misses the first one now and then, with or
    # without a slow consumer: a start-up race of its own, seen before this change too)
    assert result.done >= count - 1 and result.dropped == 0
    assert sink.names == [f"{n:06d}" for n in range(result.done)]
    rate = (len(sink.began) - 1) / (sink.began[-1] - sink.began[0])
    assert rate >= 0.9 / seconds, (rate, timer.summary())
