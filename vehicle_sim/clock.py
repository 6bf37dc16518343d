"""The simulation clock: simulated seconds = wall seconds x speedup, counted from start()."""

from __future__ import annotations

import time


class SimClock:
    """Simulated time that runs ``speedup`` times faster than the wall clock.

    ``now()`` is simulated seconds since :meth:`start` (0 before it); ``wall_delay(sim_s)`` is
    how many wall seconds ``sim_s`` simulated seconds take. Rates in this package are per
    simulated second.
    """

    def __init__(self, speedup: float = 1.0, wall: "callable[[], float]" = time.monotonic) -> None:
        if not (speedup > 0.0 and speedup < float("inf")):
            raise ValueError(f"speedup must be a positive number, got {speedup}")
        self.speedup = float(speedup)
        self._wall = wall
        self._t0: float | None = None

    def start(self) -> None:
        """Simulated time 0 is now."""
        self._t0 = self._wall()

    @property
    def started(self) -> bool:
        return self._t0 is not None

    def now(self) -> float:
        """Simulated seconds since :meth:`start`."""
        if self._t0 is None:
            return 0.0
        return (self._wall() - self._t0) * self.speedup

    def rebase(self, sim_time: float) -> None:
        """Make :meth:`now` read ``sim_time`` (simulated time slips when a loop cannot keep up)."""
        self._t0 = self._wall() - sim_time / self.speedup

    def wall_delay(self, sim_seconds: float) -> float:
        """Wall-clock seconds that ``sim_seconds`` of simulated time take."""
        return max(0.0, sim_seconds) / self.speedup
