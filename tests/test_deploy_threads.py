"""One DepthCompleter shared by several threads: every engine gives each call, bit for
bit, what a sequential run gives; OpenVINO compiles a new input shape once however many
threads ask for it; a signal after OpenVINO's objects were freed on another thread finds
every thread on a valid signal stack; StageTimer sums the stages and frames of all its
threads exactly."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_deploy import _frame
from test_deploy_modes import NET_SIZE, _tiny_checkpoint

from tode.deploy import Completion, DepthCompleter
from tode.deploy import loop as loop_module
from tode.deploy.loop import StageTimer
from tode.deploy.runners import OpenVinoRunner

#: threads sharing one completer
THREADS = 4
#: frames per forward pass of each call of a thread (its second call: a second input
#: shape, batch 2)
BATCH_SIZES = (1, 2, 1)
#: how long the signal worker may take, seconds (it builds a completer: an export at most)
WORKER_TIMEOUT_S = 300
#: StageTimer hammering: blocks and marks per thread, and the seconds each block lasts on
#: the fake clock (a power of two, so that every sum of them is exact)
TIMER_ROUNDS = 500
BLOCK_S = 0.25


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _tiny_checkpoint(tmp_path_factory.mktemp("threads"))


def _calls() -> list[list[list[tuple[np.ndarray, np.ndarray]]]]:
    """Per thread, its calls, each a list of (rgb (H,W,3) uint8, depth (H,W) uint16 mm)
    frames: every frame of different content, the second call of each thread a batch of
    two."""
    seeds = iter(range(THREADS * sum(BATCH_SIZES)))
    return [[[_frame(next(seeds)) for _ in range(batch)] for batch in BATCH_SIZES]
            for _ in range(THREADS)]


def _complete(completer: DepthCompleter, frames: list[tuple[np.ndarray, np.ndarray]]
              ) -> list[Completion]:
    """One call of ``completer`` on ``frames``: one forward pass for all of them."""
    return completer.complete_batch([f[0] for f in frames], [f[1] for f in frames],
                                    depth_scale=1000.0, batch_size=len(frames))


def _run_threads(target: Callable[[int], Any], count: int = THREADS) -> list[Any]:
    """``target(i)`` on ``count`` threads started together; their results in order (an
    exception of a thread is raised here)."""
    barrier = threading.Barrier(count)
    results: list[Any] = [None] * count
    errors: list[BaseException] = []

    def run(index: int) -> None:
        try:
            barrier.wait()
            results[index] = target(index)
        except BaseException as err:  # re-raised in the test's thread
            errors.append(err)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(count)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]
    return results


@pytest.mark.parametrize("engine", ["torch", "onnxruntime", "openvino"])
def test_a_shared_completer_gives_every_thread_the_sequential_output(
        checkpoint: Path, engine: str, monkeypatch: pytest.MonkeyPatch) -> None:
    options = {} if engine == "torch" else {"threads": 1}
    calls = _calls()
    sequential = DepthCompleter.from_checkpoint(checkpoint, engine=engine, **options)
    expected = [[_complete(sequential, call) for call in thread_calls]
                for thread_calls in calls]
    # a fresh completer, so that OpenVINO compiles the batch-2 shape while threads wait
    shared = DepthCompleter.from_checkpoint(checkpoint, engine=engine, **options)
    compiled: list[tuple[Any, ...]] = []
    if engine == "openvino":
        original = OpenVinoRunner._compile

        def counted(self: OpenVinoRunner, shapes: Any) -> Any:
            compiled.append(shapes)
            return original(self, shapes)

        monkeypatch.setattr(OpenVinoRunner, "_compile", counted)
    got = _run_threads(lambda i: [_complete(shared, call) for call in calls[i]])
    for thread_expected, thread_got in zip(expected, got, strict=True):
        for call_expected, call_got in zip(thread_expected, thread_got, strict=True):
            for want, have in zip(call_expected, call_got, strict=True):
                assert np.array_equal(have.depth, want.depth), engine
                assert np.array_equal(have.network_depth, want.network_depth), engine
    if engine == "openvino":
        width, height = NET_SIZE
        assert compiled == [((2, 3, height, width), (2, 1, height, width))]


def test_signals_after_openvino_objects_were_freed_on_another_thread(checkpoint: Path
                                                                     ) -> None:
    """OpenVINO puts its signal stack on the thread that builds its objects and unmaps it
    when they are freed, on whichever thread; a thread left on it died with SIGSEGV at
    its next signal (tode.deploy.signal_stack)."""
    width, height = NET_SIZE
    worker = Path(__file__).with_name("threads_signal_worker.py")
    done = subprocess.run([sys.executable, str(worker), str(checkpoint), str(width), str(height)],
                          capture_output=True, text=True, timeout=WORKER_TIMEOUT_S, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:5] == ["stacks kept: True", "freed on another thread: True",
                                           "handled: ['SIGCHLD', 'SIGINT']",
                                           "KeyboardInterrupt handled", "survived"]


class _ThreadClock:
    """A clock per thread for :class:`StageTimer`: ``perf_counter`` is the calling thread's
    own time in seconds, which only :meth:`advance` moves. Each read lets the other
    threads run (as a thread switch may at any point), so that an update of the timer
    made of a read, a clock read and a write without a lock loses the others' updates."""

    def __init__(self) -> None:
        self._local = threading.local()

    def perf_counter(self) -> float:
        time.sleep(0)  # gives up the interpreter lock
        return getattr(self._local, "now", 0.0)

    def advance(self, seconds: float) -> None:
        self._local.now = self.perf_counter() + seconds


def test_stage_timer_sums_every_threads_stages_and_frames(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    clock = _ThreadClock()
    monkeypatch.setattr(loop_module, "time", clock)
    timer = StageTimer()

    def hammer(index: int) -> None:
        for _ in range(TIMER_ROUNDS):
            with timer.stage("network", within="complete"), timer.stage(f"thread {index}"):
                clock.advance(BLOCK_S)
            timer.lap()

    _run_threads(hammer)
    rounds = THREADS * TIMER_ROUNDS
    assert timer.frames == rounds and len(timer.laps) == rounds - 1
    assert timer.seconds["network"] == rounds * BLOCK_S
    assert all(timer.seconds[f"thread {i}"] == TIMER_ROUNDS * BLOCK_S for i in range(THREADS))
    assert timer.within == {"network": "complete"}
    assert timer.per_frame_ms()["network"] == 1000 * BLOCK_S
