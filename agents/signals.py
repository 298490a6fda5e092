"""How the long-running scripts stop: Ctrl-C, ``kill -INT`` and ``kill -TERM`` all raise
``KeyboardInterrupt`` in the main thread, which each script turns into a clean stop (its
checkpoints or stored cells kept, exit status 130), including a script started in the
background of a non-interactive shell (``cmd &``), which inherits SIGINT ignored."""

from __future__ import annotations

import contextlib
import signal
import threading

__all__ = ["handle_stop_signals", "stop_run", "stop_requested", "clear_stop", "signals_deferred",
           "reraise_interrupt"]

_STOP_REQUESTED = threading.Event()


def stop_run(signum, frame):
    """The SIGINT/SIGTERM handler of :func:`handle_stop_signals`: raise
    ``KeyboardInterrupt``, and remember that a stop was asked for (:func:`stop_requested`).

    Python runs a handler at the next bytecode of the main thread; if that bytecode
    belongs to a finalizer (a ``__del__``, a weakref callback, such as numba's while it
    loads its cache), the interpreter prints the exception and drops it, and the run would
    go on. A loop that checks :func:`stop_requested` stops anyway: PPO training does at
    every env step, the benchmark's and the robustness sweep's runner after every chunk of
    episodes."""
    _STOP_REQUESTED.set()
    raise KeyboardInterrupt(f"signal {signum}")


def stop_requested() -> bool:
    """Whether :func:`stop_run` has run since the last :func:`clear_stop`."""
    return _STOP_REQUESTED.is_set()


def clear_stop() -> None:
    """Forget an earlier stop request (a new run in the same process starts)."""
    _STOP_REQUESTED.clear()


def handle_stop_signals() -> None:
    """Make SIGINT and SIGTERM stop this process as Ctrl-C does (:func:`stop_run`), also
    where SIGINT was inherited ignored. Call it from the main thread."""
    signal.signal(signal.SIGTERM, stop_run)
    signal.signal(signal.SIGINT, stop_run)


@contextlib.contextmanager
def signals_deferred():
    """Hold SIGINT and SIGTERM back while a checkpoint's files (or a sweep's record in its
    storage) are written, so that an interrupt never leaves a model beside the state of an
    older one, or a storage lock held: a signal that arrives meanwhile is handled, by the
    handler it would have met, once the block is done.

    (Blocking them with ``pthread_sigmask`` would not do: the kernel hands a process's
    signal to any thread not blocking it, such as TensorBoard's writer.)"""
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may set handlers, and only it runs them
        return
    caught: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {signum: signal.signal(signum, lambda signum, frame: caught.append(signum)) for signum in held}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum in caught[:1]:
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)


def reraise_interrupt(exc: BaseException) -> None:
    """Raise the ``KeyboardInterrupt`` behind ``exc``, if any (an interrupt that landed
    inside compiled code can surface wrapped in other exceptions, numba's ``SystemError``):
    a Ctrl-C is never an agent's failure, nor a training run's error."""
    seen = 0
    while exc is not None and seen < 20:
        if isinstance(exc, KeyboardInterrupt):
            raise exc
        exc, seen = exc.__context__ or exc.__cause__, seen + 1
