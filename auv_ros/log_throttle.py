"""One log throttle per key, shared by the nodes and the callback guard (issue 9).

rclpy's `throttle_duration_sec` throttles per call site and logger, so one line that logs
several kinds of event lets the first kind hide the others for the whole interval.
`KeyedThrottle` throttles each key (a rejection kind, an exception type, an event kind) on its
own: each key logs at most once per interval, and one key never hides another. It needs no
node (the clock is injected), so it is tested without DDS."""

from __future__ import annotations

import math
import time
from typing import Callable, Hashable


class KeyedThrottle:
    """`due(key)`: True at most once per `interval_s` s of `clock` per key, True the first
    time a key is seen. `suppressed(key)`: how many `due(key)` calls were refused since the
    last one that was granted (read it before `due` to say how many lines were held back)."""

    def __init__(self, interval_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval_s = float(interval_s)
        self._clock = clock
        self._last: dict[Hashable, float] = {}
        self._suppressed: dict[Hashable, int] = {}

    def due(self, key: Hashable, interval_s: float | None = None) -> bool:
        """True (and the key's interval starts again) if `key` last logged at least
        `interval_s` s ago (default: the throttle's), or never; else False, counted."""
        interval = self.interval_s if interval_s is None else interval_s
        now = self._clock()
        if now - self._last.get(key, -math.inf) < interval:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return False
        self._last[key] = now
        self._suppressed[key] = 0
        return True

    def suppressed(self, key: Hashable) -> int:
        """The `due(key)` calls refused since the last one granted."""
        return self._suppressed.get(key, 0)
