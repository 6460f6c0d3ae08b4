"""Signals as flags: SIGINT/SIGTERM stop long jobs at a safe point, not mid-write."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


class StopFlag:
    """SIGINT/SIGTERM set :attr:`signum` (in the main thread) instead of raising.

    The owner checks the flag at its safe points (the sweep between finished
    runs, ``formation-mj run`` between control steps), so a signal never cuts
    a file or the bookkeeping in the middle. Outside the main thread
    (where handlers cannot be installed) :meth:`armed` does nothing.
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        self.signum = signum

    def reason(self) -> str | None:
        """``"interrupted by SIGTERM"`` once a signal came, else None (a loop's stop test)."""
        if self.signum is None:
            return None
        return f"interrupted by {signal.Signals(self.signum).name}"

    @contextmanager
    def armed(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)
