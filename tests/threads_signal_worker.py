"""Run by tests/test_deploy_threads.py in a process of its own: a thread builds an
OpenVINO completer (OpenVINO installs its signal stack on that thread) and completes
frames while other threads do too, at two batch sizes (one network compiled on a worker
thread); those threads exit, the completer (its requests, networks and Core) is freed on
yet another thread, and then SIGINT is sent to the thread that built it (a signal with a
Python handler runs its C handler on the receiving thread's alternate stack), SIGCHLD
comes from child processes, and SIGINT goes to the process (KeyboardInterrupt in the
main thread). Exit code 0 when the process survives; it died with SIGSEGV when a thread
was left on OpenVINO's unmapped stack.

Arguments: the checkpoint, the network width and height in pixels."""

import faulthandler
import gc
import os
import signal
import subprocess
import sys
import threading
import time
import weakref

import numpy as np

from tode.deploy import DepthCompleter
from tode.deploy.signal_stack import current_signal_stack

#: threads that complete frames besides the one that builds the completer
WORKERS = 3
#: how long a signal may take to reach its Python handler, seconds
SIGNAL_WAIT_S = 10.0
#: how often the main thread looks whether it has, seconds
POLL_S = 0.01
#: child processes whose exit sends SIGCHLD
CHILDREN = 3

faulthandler.enable()  # gives the main thread an alternate signal stack, as pytest does
checkpoint, width, height = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
holder: dict[str, DepthCompleter] = {}
stacks_kept: list[bool] = []
built, release = threading.Event(), threading.Event()
handled: list[int] = []


def stack_key() -> tuple[int, int, int]:
    """The calling thread's alternate signal stack: (address, size, flags)."""
    stack = current_signal_stack()
    return (stack.ss_sp or 0, stack.ss_size, stack.ss_flags)


def complete_frames(seed: int) -> None:
    """Complete one frame alone and two in one forward pass (batch 2) with the shared
    completer; records whether the thread's signal stack came back unchanged."""
    before = stack_key()
    rng = np.random.default_rng(seed)
    frames = [(rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
               rng.integers(300, 1400, (height, width)).astype(np.uint16)) for _ in range(3)]
    completer = holder["completer"]
    completer.complete_batch([f[0] for f in frames[:1]], [f[1] for f in frames[:1]],
                             depth_scale=1000.0, batch_size=1)
    completer.complete_batch([f[0] for f in frames[1:]], [f[1] for f in frames[1:]],
                             depth_scale=1000.0, batch_size=2)
    stacks_kept.append(stack_key() == before)


def builder() -> None:
    """Build the completer on this thread, complete frames, and stay alive while the
    signals come."""
    before = stack_key()
    holder["completer"] = DepthCompleter.from_checkpoint(checkpoint, engine="openvino",
                                                         threads=1)
    stacks_kept.append(stack_key() == before)
    complete_frames(0)
    built.set()
    release.wait()


def free_completer() -> None:
    """Drop the last reference to the completer, on this thread."""
    del holder["completer"]
    gc.collect()


def record(signum: int, frame: object) -> None:
    """The Python handler of SIGINT and SIGCHLD: notes the signal."""
    handled.append(signum)


def wait_for(signum: int) -> None:
    """Wait until ``signum`` reached its Python handler (at most :data:`SIGNAL_WAIT_S`)."""
    deadline = time.monotonic() + SIGNAL_WAIT_S
    while signum not in handled and time.monotonic() < deadline:
        time.sleep(POLL_S)


builder_thread = threading.Thread(target=builder)
builder_thread.start()
built.wait()
runner = weakref.ref(holder["completer"].runner)
workers = [threading.Thread(target=complete_frames, args=(seed,))
           for seed in range(1, WORKERS + 1)]
for thread in workers:
    thread.start()
for thread in workers:
    thread.join()
freer = threading.Thread(target=free_completer)
freer.start()
freer.join()
print("stacks kept:", len(stacks_kept) == WORKERS + 2 and all(stacks_kept), flush=True)
print("freed on another thread:", runner() is None, flush=True)

signal.signal(signal.SIGINT, record)
signal.pthread_kill(builder_thread.ident, signal.SIGINT)
wait_for(signal.SIGINT)
signal.signal(signal.SIGCHLD, record)
for _ in range(CHILDREN):
    subprocess.run(["true"], check=True)
wait_for(signal.SIGCHLD)  # signals that arrive together reach the handler once
print("handled:", sorted({signal.Signals(s).name for s in handled}), flush=True)
signal.signal(signal.SIGINT, signal.default_int_handler)
try:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(SIGNAL_WAIT_S)
    print("no KeyboardInterrupt", flush=True)
except KeyboardInterrupt:
    print("KeyboardInterrupt handled", flush=True)
release.set()
builder_thread.join()
print("survived", flush=True)
