"""Each vehicle's state, built from its telemetry, in the scenario's z-up frame.

Positions come from GLOBAL_POSITION_INT (the one report that puts vehicles with different EKF
origins in one frame), converted through the scenario's :class:`~mavlink_bridge.frames.Site`.

The link may lose, delay, duplicate and reorder what the vehicles send, so:

* a fix is kept only when its ``time_boot`` is newer than the last one kept (a late, repeated
  or overtaken fix is counted in ``stale_fixes`` and ignored); a ``time_boot`` far behind the
  last (:data:`REBOOT_GAP`) is a vehicle that rebooted, and starts afresh;
* each fix is dated when the vehicle measured it, not when it arrived: the offset between the
  station's clock and the vehicle's boot clock is the least ``receive time - time_boot`` over
  the last :data:`OFFSET_WINDOW` seconds (the quickest delivery: a windowed minimum follows a
  vehicle whose clock slips), and ``fix_time = time_boot + offset``; dead reckoning
  (:meth:`VehicleState.position_at`) runs from that time;
* each vehicle's clock rate against the station's (:class:`ClockRate`: its ``time_boot``
  seconds per station second, 1 when both run at the same speed-up) is measured on the lower
  envelope of its fixes' delays, so that a fleet started at another ``--speedup`` than the
  station is told before it flies;
* a vehicle is *heard* while anything keeps coming from it (``lost_after`` seconds of
  silence: lost), not only its 1 Hz heartbeats: at 20 % loss three in a row go missing
  somewhere in a 9-vehicle minute;
* a STATUSTEXT repeated within :data:`TEXT_REPEAT` seconds is taken once (a duplicated datagram).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mavlink_bridge.dialect import mode_name
from mavlink_bridge.frames import Site, ned_to_enu
from mavlink_bridge.telemetry import Attitude, GlobalPosition, Heartbeat, HomePosition, ParamValue, StatusText, Telemetry

OFFSET_WINDOW = 1.0
"""Seconds of fixes over which the clock offset is the least receive-minus-boot time."""
REBOOT_GAP = 10.0
"""A ``time_boot`` this many seconds behind the last fix kept means the vehicle rebooted."""
MAX_SPEED = 30.0
"""m/s: a fix implying a faster move from the last one kept (or reporting a faster velocity) is
impossible for a multirotor of this kind (the Table 11 bound is 15 m/s) and is not used."""
CONFIRM = 5
"""Consecutive fixes, consistent with one another, that make a jump believed after all (the
vehicle really is elsewhere: a GPS glitch resolved, a vehicle carried by hand)."""
TEXT_REPEAT = 0.5
"""Seconds within which the same STATUSTEXT again is a duplicate, not a new message."""
RATE_WINDOW = 10.0
"""Station seconds of fixes over which a vehicle's clock rate is measured."""
RATE_BIN = 0.2
"""Station seconds per bin of the rate's lower envelope: the least delayed fix of each bin stands for it."""
RATE_LAGS = 3
"""Local rates from each bin's representative to the next this many."""
RATE_BAND = (0.8, 1.25)
"""A vehicle clock rate (its seconds per station second) inside this band is the station's own."""
RATE_MIN_SECONDS = 2.0
"""Station seconds of fixes before a rate outside :data:`RATE_BAND` is believed."""


class ClockOffset:
    """Station clock minus a vehicle's boot clock: the windowed minimum of ``receive - boot``."""

    def __init__(self, window: float = OFFSET_WINDOW) -> None:
        self.window = float(window)
        self._samples: deque[tuple[float, float]] = deque()  # (receive time, offset), offsets increasing

    def add(self, received: float, boot: float) -> float:
        """Take one sample; returns the offset now."""
        offset = received - boot
        while self._samples and self._samples[-1][1] >= offset:
            self._samples.pop()
        self._samples.append((received, offset))
        while self._samples[0][0] < received - self.window:
            self._samples.popleft()
        return self._samples[0][1]

    @property
    def value(self) -> float | None:
        return self._samples[0][1] if self._samples else None

    def reset(self) -> None:
        self._samples.clear()


@dataclass(frozen=True)
class RateEstimate:
    """A vehicle's clock rate: its ``time_boot`` seconds per station second."""

    rate: float
    error: float
    """About one standard error of ``rate`` (from the scatter of the local rates)."""
    seconds: float
    """Station seconds of fixes it was measured over."""
    samples: int

    @property
    def low(self) -> float:
        return self.rate - 2.0 * self.error

    @property
    def high(self) -> float:
        return self.rate + 2.0 * self.error

    def verdict(self, band: tuple[float, float] = RATE_BAND, min_seconds: float = RATE_MIN_SECONDS,
                final: bool = False) -> str | None:
        """``same`` when the rate is surely inside ``band``; ``off`` when, over at least
        ``min_seconds``, it is surely outside; None while it cannot be told yet. ``final``
        (no more waiting): what cannot be told goes by the rate itself, after ``min_seconds``."""
        if band[0] <= self.low and self.high <= band[1]:
            return "same"
        if self.seconds >= min_seconds and (self.high < band[0] or self.low > band[1]):
            return "off"
        if final and self.seconds >= min_seconds:
            return "same" if band[0] <= self.rate <= band[1] else "off"
        return None


class ClockRate:
    """How fast a vehicle's boot clock runs against the station's clock, from its fixes.

    A fix measured at station time ``m`` carries ``time_boot = rate * m + c`` and arrives at
    ``m + delay``: the link adds a delay that is never below some least value but jitters,
    repeats and reorders (and the station stamps a whole batch at once). So:

    * the fixes of the last :data:`RATE_WINDOW` station seconds are put in bins of
      :data:`RATE_BIN` by arrival; each bin is represented by its least delayed fix (the least
      ``received - time_boot / rate``: the lower envelope, where the jitter is smallest);
    * the local rates, ``d time_boot / d received`` between each bin's representative and the
      next :data:`RATE_LAGS`, have as median the rate (iterated from 1: the envelope depends on
      it). A median of local rates, not one slope over the window, so that a clock that stood
      still once (an overloaded simulator lets its time slip) spoils a few local rates, not the
      estimate;
    * its error is the scatter of the local rates (scaled median absolute deviation) over the
      square root of how many there are (divided by the lags: they share representatives), at
      least 1 %.

    A ``time_boot`` :data:`REBOOT_GAP` behind the latest is a reboot: the measure starts again.
    """

    def __init__(self, window: float = RATE_WINDOW, bin_seconds: float = RATE_BIN, lags: int = RATE_LAGS) -> None:
        self.window = float(window)
        self.bin_seconds = float(bin_seconds)
        self.lags = int(lags)
        self._samples: deque[tuple[float, float]] = deque()  # (received, time_boot) in arrival order
        self._latest_boot = -math.inf

    def add(self, received: float, boot: float) -> None:
        if not (math.isfinite(received) and math.isfinite(boot)):
            return
        if boot < self._latest_boot - REBOOT_GAP:
            self.reset()
        self._latest_boot = max(self._latest_boot, boot)
        self._samples.append((received, boot))
        while self._samples and self._samples[0][0] < received - self.window:
            self._samples.popleft()

    def reset(self) -> None:
        self._samples.clear()
        self._latest_boot = -math.inf

    @property
    def seconds(self) -> float:
        """Station seconds between the first and the last fix kept."""
        return self._samples[-1][0] - self._samples[0][0] if len(self._samples) > 1 else 0.0

    def estimate(self) -> RateEstimate | None:
        """The rate now; None before there are at least four local rates."""
        if len(self._samples) < 4:
            return None
        data = np.array(self._samples, dtype=float)
        t, b = data[:, 0], data[:, 1]
        bins = np.floor((t - t.min()) / self.bin_seconds).astype(int)
        rate, slopes = 1.0, np.empty(0)
        for _ in range(3):
            key = t - b / rate  # the delay, up to a constant, when ``rate`` is right
            order = np.lexsort((key, bins))  # by bin, least delay first
            first = order[np.r_[True, np.diff(bins[order]) != 0]]
            rt, rb = t[first], b[first]
            parts = []
            for lag in range(1, self.lags + 1):
                dt = rt[lag:] - rt[:-lag]
                ok = dt > 0.5 * self.bin_seconds
                parts.append((rb[lag:] - rb[:-lag])[ok] / dt[ok])
            slopes = np.concatenate(parts)
            if slopes.size < 4:
                return None
            new = float(np.median(slopes))
            if not new > 0:
                return None
            if abs(new - rate) <= 1e-6 * rate:
                rate = new
                break
            rate = new
        spread = 1.4826 * float(np.median(np.abs(slopes - rate)))
        error = max(0.01 * rate, 1.25 * spread / math.sqrt(slopes.size / self.lags))
        return RateEstimate(rate, error, float(t.max() - t.min()), int(t.size))


@dataclass
class VehicleState:
    system: int
    last_heartbeat: float | None = None
    last_heard: float | None = None
    """Station time of the last message of any kind from it."""
    mode: int | None = None
    armed: bool = False
    system_status: int | None = None
    position: np.ndarray | None = None
    """Scenario frame (m, z up)."""
    velocity: np.ndarray | None = None
    """Scenario frame (m/s, z up)."""
    fix_time: float | None = None
    """Station time the fix was measured (its ``time_boot`` through the clock offset)."""
    fix_received: float | None = None
    """Station time the fix arrived."""
    time_boot: float | None = None
    """The vehicle's time since boot of the fix (s)."""
    relative_altitude: float | None = None
    yaw: float | None = None
    home: tuple[float, float, float] | None = None
    texts: list[tuple[float, int, str]] = field(default_factory=list)
    fixes: int = 0
    stale_fixes: int = 0
    """Fixes ignored: not newer than the one kept (late, duplicated or reordered on the link)."""
    reboots: int = 0
    implausible_fixes: int = 0
    """Fixes ignored as impossible: a jump or a speed no copter of this kind can make, or not finite."""
    params: dict[str, float] = field(default_factory=dict)
    _jump: tuple[np.ndarray, float, int] | None = field(default=None, repr=False)
    """A run of fixes elsewhere: (last position, its time_boot, how many in a row)."""
    clock: ClockOffset = field(default_factory=ClockOffset, repr=False)
    rate: ClockRate = field(default_factory=ClockRate, repr=False)
    """How fast its boot clock runs against the station's (every fix that carries one counts)."""

    @property
    def mode_name(self) -> str:
        return mode_name(self.mode) if self.mode is not None else "?"

    @property
    def clock_rate(self) -> RateEstimate | None:
        """Its boot clock's seconds per station second (1 at the station's speed-up), None until measured."""
        return self.rate.estimate()

    @property
    def clock_offset(self) -> float | None:
        """Station clock minus the vehicle's boot clock (s), None before its first fix."""
        return self.clock.value

    def position_at(self, t: float) -> np.ndarray:
        """The last fix moved on by its velocity to time ``t`` (dead reckoning over the age of the fix)."""
        assert self.position is not None and self.velocity is not None and self.fix_time is not None
        return self.position + self.velocity * max(0.0, t - self.fix_time)


class FleetState:
    """The scenario's vehicles (system ids ``systems``), updated by :meth:`update`."""

    def __init__(self, systems: list[int], site: Site, *, lost_after: float = 3.0) -> None:
        self.systems = [int(s) for s in systems]
        self.site = site
        self.lost_after = float(lost_after)
        self.vehicles = {s: VehicleState(s) for s in self.systems}
        self.flags: list[tuple[float, int, str]] = []
        """(time, system, what) of every fix set aside as impossible; the mission reports them."""
        self.ignored: dict[int, int] = {}
        """Messages from systems not in the scenario, by system id."""

    def update(self, record: Telemetry, now: float) -> VehicleState | None:
        """Take one record received at station time ``now``; the vehicle's state, or None when
        the record was not taken (another system, a stale fix, a repeated text)."""
        v = self.vehicles.get(record.system)
        if v is None:
            if not (isinstance(record, Heartbeat) and record.is_gcs):
                self.ignored[record.system] = self.ignored.get(record.system, 0) + 1
            return None
        if isinstance(record, Heartbeat):
            if record.component != 1 or record.is_gcs:
                return v
            v.last_heartbeat, v.mode, v.armed, v.system_status = now, record.custom_mode, record.armed, record.system_status
        v.last_heard = now if v.last_heard is None else max(v.last_heard, now)
        if isinstance(record, GlobalPosition):
            return v if self._fix(v, record, now) else None
        if isinstance(record, Attitude):
            if math.isfinite(record.yaw):  # a NaN yaw would reach the attitude encoder
                v.yaw = record.yaw
        elif isinstance(record, HomePosition):
            v.home = (record.latitude, record.longitude, record.altitude)
        elif isinstance(record, ParamValue):
            v.params[record.name] = record.value
        elif isinstance(record, StatusText):
            if any(t >= now - TEXT_REPEAT and sev == record.severity and text == record.text
                   for t, sev, text in reversed(v.texts[-8:])):
                return None
            v.texts.append((now, record.severity, record.text))
        return v

    def _fix(self, v: VehicleState, record: GlobalPosition, now: float) -> bool:
        if record.latitude == 0.0 and record.longitude == 0.0:
            return False  # no position yet (as gcs.flight_log reads it)
        if not (-90.0 <= record.latitude <= 90.0 and -180.0 <= record.longitude <= 180.0
                and math.isfinite(record.altitude)):
            return self._reject(v, now, f"latitude {record.latitude:g}, longitude {record.longitude:g}, "
                                        f"altitude {record.altitude:g}")
        boot = float(record.time_boot)
        v.rate.add(now, boot)  # late, repeated or implausible, its time_boot is still the vehicle's clock
        if v.time_boot is not None and boot <= v.time_boot:
            if boot >= v.time_boot - REBOOT_GAP:
                v.stale_fixes += 1
                return False
            v.reboots += 1  # its boot clock started again: so does the offset
            v.clock.reset()
        position = self.site.from_geodetic(record.latitude, record.longitude, record.altitude)
        velocity = ned_to_enu(np.asarray(record.velocity_ned))
        if not self._plausible(v, position, velocity, boot, now):
            return False
        offset = v.clock.add(now, boot)
        v.position, v.velocity = position, velocity
        v.time_boot, v.fix_time, v.fix_received = boot, boot + offset, now
        v.relative_altitude = record.relative_altitude
        v.fixes += 1
        return True

    def _plausible(self, v: VehicleState, position: np.ndarray, velocity: np.ndarray, boot: float, now: float) -> bool:
        """Whether a fix can be true given the last one kept; a run of :data:`CONFIRM` fixes
        that agree with one another is believed even so (and said)."""
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            v.implausible_fixes += 1
            self.flags.append((now, v.system, "a fix that is not finite: ignored"))
            return False
        speed = float(np.linalg.norm(velocity))
        if v.position is None or v.time_boot is None:
            return speed <= MAX_SPEED or self._reject(v, now, f"a reported speed of {speed:.0f} m/s")
        # Time between the two fixes on the vehicle's clock; across a reboot, on ours.
        dt = max(boot - v.time_boot if boot > v.time_boot else now - (v.fix_received or now), 1e-3)
        jump = float(np.linalg.norm(position - v.position))
        if speed <= MAX_SPEED and jump <= MAX_SPEED * dt + 0.5:
            v._jump = None
            return True
        if v._jump is not None:
            last, last_boot, count = v._jump
            if float(np.linalg.norm(position - last)) <= MAX_SPEED * max(boot - last_boot, 1e-3) + 0.5 and speed <= MAX_SPEED:
                v._jump = (position, boot, count + 1)
                if count + 1 >= CONFIRM:
                    v._jump = None
                    self.flags.append((now, v.system, f"{CONFIRM} fixes in a row {jump:.1f} m from the last one "
                                       "believed: taken as its position"))
                    return True
                v.implausible_fixes += 1
                return False
        v._jump = (position, boot, 1)
        return self._reject(v, now, f"a jump of {jump:.1f} m in {dt:.2f} s" if speed <= MAX_SPEED
                            else f"a reported speed of {speed:.0f} m/s")

    def _reject(self, v: VehicleState, now: float, what: str) -> bool:
        v.implausible_fixes += 1
        self.flags.append((now, v.system, f"impossible fix ({what}): ignored"))
        return False

    # ------------------------------------------------------------------ views
    def heard(self, now: float) -> list[int]:
        return [s for s, v in self.vehicles.items()
                if v.last_heard is not None and now - v.last_heard <= self.lost_after]

    def missing(self, now: float) -> list[int]:
        heard = set(self.heard(now))
        return [s for s in self.systems if s not in heard]

    def have_positions(self) -> bool:
        return all(v.position is not None for v in self.vehicles.values())

    def positions(self, t: float | None = None) -> np.ndarray:
        """``(N, 3)`` in system order; at ``t``, each fix dead-reckoned to that time."""
        if t is None:
            return np.stack([self.vehicles[s].position for s in self.systems])
        return np.stack([self.vehicles[s].position_at(t) for s in self.systems])

    def velocities(self) -> np.ndarray:
        return np.stack([self.vehicles[s].velocity for s in self.systems])

    def fix_ages(self, now: float) -> np.ndarray:
        """Seconds since each vehicle's last fix was measured."""
        return np.array([now - (self.vehicles[s].fix_time if self.vehicles[s].fix_time is not None else -np.inf)
                         for s in self.systems])

    def clock_rates(self, systems: list[int] | None = None, final: bool = False) -> dict[int, tuple[RateEstimate | None, str | None]]:
        """Each vehicle's clock rate and its verdict (``same``, ``off`` or None: not known yet;
        ``final``: see :meth:`RateEstimate.verdict`)."""
        out = {}
        for s in self.systems if systems is None else systems:
            est = self.vehicles[s].clock_rate
            out[s] = (est, est.verdict(final=final) if est is not None else None)
        return out

    def last_text(self, system: int) -> str | None:
        texts = self.vehicles[system].texts
        return texts[-1][2] if texts else None
