"""The preparation phase on a thread of its own (ROS-free).

A real-time iteration splits each tick into feedback (state in, torque out: the round trip) and
preparation (shift and linearize for the next tick: ~0.85 ms here, after the torque is sent).
Inline, the preparation shares the round trip's CPU with the plant; on its own thread it can
run on the other core (the launcher moves threads by name: ``THREAD_NAME``) while the plant
finishes its tick. :class:`PreparationThread` runs one preparation per :meth:`submit`;
:meth:`wait` returns once it is done, so the next feedback always starts from a finished
preparation (the same computation in the same order as inline: results are identical).
"""

import threading
from typing import Callable, Optional

THREAD_NAME = 'mpc.prepare'
"""OS thread name (Linux ``comm``, at most 15 characters) of the preparation thread."""


def set_thread_name(name: str) -> bool:
    """Give the calling thread the OS name ``name`` (Linux /proc/self/task/<tid>/comm);
    False where that is not possible (other systems): the thread keeps its inherited name."""
    try:
        with open(f'/proc/self/task/{threading.get_native_id()}/comm', 'w') as f:
            f.write(name[:15])
        return True
    except OSError:
        return False


class PreparationThread:
    """Runs ``prepare`` (a callable doing one preparation phase) on a daemon thread.

    Use: ``submit()`` after the command is sent; ``wait()`` before the next feedback (and before
    reading what the preparation writes). One preparation at a time.
    """

    def __init__(self, prepare: Callable[[], None], name: str = THREAD_NAME) -> None:
        self._prepare = prepare
        self._cv = threading.Condition()
        self._pending = False
        self._stop = False
        self._error: Optional[Exception] = None
        self.named = False
        """True once the thread has its OS name (False: not on Linux)."""
        started = threading.Event()

        def run() -> None:
            self.named = set_thread_name(name)
            started.set()
            self._run()

        self._thread = threading.Thread(target=run, name=name, daemon=True)
        self._thread.start()
        started.wait()

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._pending or self._stop)
                if self._stop:
                    return
            try:
                self._prepare()
            except Exception as exc:   # handed to the caller by wait()
                with self._cv:
                    self._error = exc
            with self._cv:
                self._pending = False
                self._cv.notify_all()

    @property
    def busy(self) -> bool:
        """A submitted preparation has not finished."""
        with self._cv:
            return self._pending

    def submit(self) -> None:
        """Start one preparation.

        Raises:
            RuntimeError: the previous one has not finished (call :meth:`wait` first).
        """
        with self._cv:
            if self._pending:
                raise RuntimeError('preparation submitted while the previous one runs')
            if self._stop:
                raise RuntimeError('preparation thread closed')
            self._pending = True
            self._cv.notify_all()

    def wait(self, timeout: float) -> None:
        """Block until the submitted preparation (if any) is done.

        Raises:
            TimeoutError: not done within ``timeout`` s.
            Exception: what the preparation raised (once).
        """
        with self._cv:
            if not self._cv.wait_for(lambda: not self._pending, timeout):
                raise TimeoutError(f'preparation not done after {timeout} s')
            error, self._error = self._error, None
        if error is not None:
            raise error

    def close(self, timeout: float = 1.0) -> None:
        """Stop the thread (after the running preparation, if any)."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(timeout)
