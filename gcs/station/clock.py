"""Time is an input: the ground station asks a :class:`Clock`, never ``time.time()`` directly.

With ``speedup`` K the clock runs K times faster than the wall clock, matching vehicles
simulated at the same speed-up (``python -m vehicle_sim --speedup K``): every duration the
ground station uses (horizon, timeouts, setpoint rate) is in these simulated seconds.
"""

from __future__ import annotations

import time


class Clock:
    """Seconds since the epoch, scaled by ``speedup`` from the moment the clock was made."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = float(speedup)
        self._wall0 = time.time()
        self._mono0 = time.monotonic()

    def now(self) -> float:
        return self._wall0 + (time.monotonic() - self._mono0) * self.speedup

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.speedup)

    def wall(self, seconds: float) -> float:
        """Wall-clock seconds that ``seconds`` of this clock take."""
        return seconds / self.speedup
