"""Keep the calling thread's alternate signal stack across OpenVINO calls.

OpenVINO's CPU plugin installs a signal stack of its own on the thread that creates its
objects (a ``Core``, a compiled network, an inference request) and, when it frees them,
puts back the stack that was there before it. Objects freed in another order than the
reverse of their creation (two networks compiled at two input shapes, two runners) leave
the thread on a stack that is already unmapped; the next signal with a Python handler
(``SIGCHLD`` once a DataLoader with workers has run, ``SIGINT`` under ``tode live``) is
then delivered onto it and the kernel kills the process with SIGSEGV, silently.

:func:`keep_signal_stack` saves the thread's stack before a block of OpenVINO calls and
puts it back after, so OpenVINO only ever records, and later restores, a stack that stays
valid. Python has no binding for ``sigaltstack``, hence ctypes; it is a no-op where the
layout of ``stack_t`` is not Linux's.

The stack is per thread, and so is the guard: it keeps the stack of the thread that runs
the block, so a runner called from several threads keeps each one's. A thread needs it
for every OpenVINO call, not only when it frees objects: the stack OpenVINO installs is
unmapped when its objects are freed on whichever thread (it puts the old stack back only
on the freeing thread, and only if that thread is on it), so a thread that built them
unguarded and is still running gets SIGSEGV at its next signal with a Python handler
(``tests/threads_signal_worker.py``).
"""

from __future__ import annotations

import contextlib
import ctypes
import sys
from collections.abc import Iterator
from functools import cache

#: ``ss_flags`` bit of a disabled stack (Linux); the only flag ``sigaltstack`` takes back
SS_DISABLE = 2


class StackT(ctypes.Structure):
    """Linux's ``stack_t`` (glibc and musl, every architecture): pointer, flags, size."""

    _fields_ = [("ss_sp", ctypes.c_void_p), ("ss_flags", ctypes.c_int),
                ("ss_size", ctypes.c_size_t)]


@cache
def _sigaltstack() -> ctypes._CFuncPtr | None:  # type: ignore[name-defined]
    """libc's ``sigaltstack`` on Linux, else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        function = ctypes.CDLL(None, use_errno=True).sigaltstack
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.POINTER(StackT), ctypes.POINTER(StackT)]
    function.restype = ctypes.c_int
    return function


def current_signal_stack() -> StackT | None:
    """The calling thread's alternate signal stack (None where it cannot be read)."""
    sigaltstack = _sigaltstack()
    if sigaltstack is None:
        return None
    stack = StackT()
    return stack if sigaltstack(None, ctypes.byref(stack)) == 0 else None


@contextlib.contextmanager
def keep_signal_stack() -> Iterator[None]:
    """Put the calling thread's alternate signal stack back as it was when the block
    ends (see the module's text)."""
    saved = current_signal_stack()
    try:
        yield
    finally:
        now = current_signal_stack()
        if saved is not None and now is not None and (now.ss_sp, now.ss_size, now.ss_flags) \
                != (saved.ss_sp, saved.ss_size, saved.ss_flags):
            restore = StackT(saved.ss_sp, saved.ss_flags & SS_DISABLE, saved.ss_size)
            _sigaltstack()(ctypes.byref(restore), None)
