"""The worker thread that does the fluid's side of an interval while LIGGGHTS runs (``run.overlap``).

Steps 5 and 6 of an interval (DESIGN 5) use only what steps 1-3 read and computed, never the
engine, so a worker thread can do them while LIGGGHTS runs step 4 in the calling thread:
ctypes releases the GIL for the duration of the C call. When LIGGGHTS returns, the calling
thread needs the GIL back for a few microseconds; by default CPython makes a waiting thread
wait up to 5 ms for it, longer than the whole fluid step. So while an overlapped interval
runs, the interpreter's switch interval is lowered to ``GIL_SWITCH_INTERVAL`` (and restored
afterwards: nothing changes for the rest of the process).
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

GIL_SWITCH_INTERVAL = 5e-5  # [s]


@contextmanager
def switch_interval(seconds: float):
    """Lower the interpreter's thread switch interval to at most ``seconds`` [s] inside the
    block; the previous value is restored on leaving it."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(min(previous, seconds))
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


class OverlapWorker:
    """One worker thread, started on first use, for the work done beside an engine call.

    Close it (``close``, or use it as a context manager) to stop the thread.
    """

    def __init__(self, switch: float = GIL_SWITCH_INTERVAL):
        self.switch = switch
        self._executor: ThreadPoolExecutor | None = None
        self.closed = False

    def run_beside(self, engine_call, work) -> None:
        """Call ``engine_call(before_call=start)`` in this thread and ``work()`` in the worker.

        ``engine_call`` calls ``start`` right before its C call (``Liggghts.command``), which
        hands ``work`` to the worker; returns when both are done, raising what ``work`` raised.
        """
        if self.closed:
            raise RuntimeError("the overlap worker is closed")
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bedload-fluid")
        submitted = []
        with switch_interval(self.switch):
            engine_call(before_call=lambda: submitted.append(self._executor.submit(work)))
            if not submitted:
                raise RuntimeError("the engine call did not start the work beside it (before_call not called)")
            submitted[0].result()

    def close(self) -> None:
        """Stop the worker thread (waits for work in progress). Idempotent."""
        self.closed = True
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None

    def __enter__(self) -> "OverlapWorker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
