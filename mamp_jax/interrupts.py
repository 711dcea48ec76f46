"""Ctrl-C that is never lost: a SIGINT handler for the ``mamp`` command.

Python raises ``KeyboardInterrupt`` in whatever Python code runs when the signal is handled. Where that
code is a garbage-collector callback (JAX registers one), a ``__del__`` method or a weakref callback,
Python prints "Exception ignored in ..." and goes on: the Ctrl-C is swallowed and the run carries on as if
nothing happened. :func:`handle_ctrl_c` installs a handler that sees this case in the interrupted frames and
delivers the signal again a moment later, in ordinary code, where the run's own handling (status
``interrupted``, exit 130) takes over.
"""

from __future__ import annotations

import gc
import os
import signal
import threading
from types import FrameType

REDELIVER_AFTER_S = 0.05
_SWALLOWING_NAMES = ("__del__", "_remove", "_xla_gc_callback")


def _in_swallowing_code(frame: FrameType | None) -> bool:
    """Whether ``frame`` or a frame it was called from is code whose exceptions Python ignores."""
    callbacks = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        if frame.f_code in callbacks or frame.f_code.co_name in _SWALLOWING_NAMES:
            return True
        frame = frame.f_back
    return False


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    if _in_swallowing_code(frame):
        threading.Timer(REDELIVER_AFTER_S, os.kill, (os.getpid(), signum)).start()
        return
    raise KeyboardInterrupt


def handle_ctrl_c() -> None:
    """Installs the handler for SIGINT in the main thread, unless SIGINT is ignored (a process started in the
    background with ``nohup`` or ``&`` in a non-interactive shell keeps ignoring it)."""
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _on_sigint)
