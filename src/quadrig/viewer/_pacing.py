"""Pacing of what the viewer sends the page: streaming rate, throttled refreshes, rate readout."""

from __future__ import annotations

import math
import threading
import time
from collections import deque

#: Animation streaming rate (updates/s), also the clips' baking rate; above 60 because viser
#: merges poses sent back to back after an event-loop stall (newest wins).
STREAM_HZ = 64.0
#: Shortest interval between two refreshes of the readout and the error table (seconds): each is
#: markdown the page re-renders, which at 60 Hz would compete with drawing the scene.
READOUT_INTERVAL = 0.25
#: Shortest pause between two streamed poses (seconds), so the sender runs between late ones.
MIN_STREAM_SLEEP = 0.002


class Rate:
    """Updates per second over the last ``window`` seconds (server side)."""

    def __init__(self, window: float = 2.0) -> None:
        self.window = window
        self.times: deque[float] = deque()

    def tick(self, now: float) -> float:
        """Count an update at ``now`` (seconds, perf_counter); returns `current`."""
        self.times.append(now)
        return self.current(now)

    def current(self, now: float) -> float:
        """Updates per second over the window ending at ``now``; 0 when fewer than two."""
        while self.times and now - self.times[0] > self.window:
            self.times.popleft()
        if len(self.times) < 2:
            return 0.0
        return (len(self.times) - 1) / max(self.times[-1] - self.times[0], 1e-9)


class Trailing:
    """Call ``fn`` at most once per ``interval`` seconds, always ending with a call.

    A request inside the interval schedules one call at its end (a timer thread),
    so the last state is always shown. ``fn`` reads the state when it runs.
    """

    def __init__(self, fn, interval: float) -> None:
        self.fn = fn
        self.interval = interval
        self._lock = threading.Lock()
        self._last = -math.inf
        self._timer: threading.Timer | None = None

    def __call__(self) -> None:
        with self._lock:
            if self._timer is not None:  # a trailing call is already due
                return
            wait = self._last + self.interval - time.monotonic()
            if wait > 0:
                self._timer = threading.Timer(wait, self._fire)
                self._timer.daemon = True
                self._timer.start()
                return
            self._last = time.monotonic()
        self.fn()

    def _fire(self) -> None:
        with self._lock:
            self._timer = None
            self._last = time.monotonic()
        self.fn()

    def cancel(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
