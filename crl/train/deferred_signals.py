"""Ctrl-C and SIGTERM held back while a training step's state is half written.

An interrupt that lands inside the optimizer update, or inside the writing of the checkpoint
that saves the interrupted run, would leave weights half updated or a save half done. Inside
`signals_deferred()` the two signals are only noted; when the block ends the first one is
raised as KeyboardInterrupt, so the run stops at the edge of an iteration with its state
whole. Outside the main thread (where Python cannot install handlers) the block is plain.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

_DEFERRED = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def signals_deferred():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = {number: signal.getsignal(number) for number in _DEFERRED}

    def note(number, frame):
        received.append(number)

    for number in _DEFERRED:
        if previous[number] is not signal.SIG_IGN:  # an ignored signal stays ignored
            signal.signal(number, note)
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    if received:
        raise KeyboardInterrupt
