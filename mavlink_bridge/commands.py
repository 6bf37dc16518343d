"""COMMAND_LONG with acknowledgement, timeout and retry, per vehicle.

:class:`CommandTracker` sends a command, waits for the COMMAND_ACK of the same command from the
same system, resends it (the same confirmation counter incremented, as MAVLink asks) when no
ack came within ``timeout`` seconds, and gives up after ``attempts`` sends with a clear state.
Nothing is assumed to have worked: a command is done only when its ack says ACCEPTED. On a
lossy link acks come twice (a resend answered, a duplicated datagram) or late: once ACCEPTED,
a repeat changes nothing; after a refusal or a give-up, only an ACCEPTED (an earlier send that
got through) does. :attr:`CommandTracker.counts` says how many were sent, resent, accepted,
refused and given up on.
It is driven by the caller's loop (:meth:`poll` with the current time, :meth:`on_ack` with each
ack), so it needs no thread and takes a simulated clock as readily as the wall clock.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Callable

from .dialect import GUIDED, MAV
from .telemetry import CommandAck, command_name, result_name

ARM, DISARM = 1.0, 0.0


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG: the command id and its seven parameters."""

    command: int
    params: tuple[float, ...] = ()

    def encode(self, codec: Any, target_system: int, confirmation: int = 0) -> Any:
        p = list(self.params) + [0.0] * (7 - len(self.params))
        return codec.command_long_encode(int(target_system), 1, int(self.command), int(confirmation) & 0xFF, *p[:7])

    @property
    def name(self) -> str:
        return command_name(self.command)


def arm() -> Command:
    return Command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (ARM,))


def disarm(force: bool = False) -> Command:
    return Command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, (DISARM, 21196.0 if force else 0.0))


def set_mode(custom_mode: int = GUIDED) -> Command:
    return Command(MAV.MAV_CMD_DO_SET_MODE, (float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(custom_mode)))


def takeoff(altitude: float) -> Command:
    """NAV_TAKEOFF to ``altitude`` metres above home (param7)."""
    return Command(MAV.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(altitude)))


def message_interval(message_id: int, rate_hz: float) -> Command:
    """SET_MESSAGE_INTERVAL: ``message_id`` at ``rate_hz`` (0 stops it)."""
    interval = -1.0 if rate_hz <= 0 else 1e6 / float(rate_hz)
    return Command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), interval))


def request_message(message_id: int) -> Command:
    return Command(MAV.MAV_CMD_REQUEST_MESSAGE, (float(message_id),))


def param_request_read(codec: Any, target_system: int, name: str) -> Any:
    """PARAM_REQUEST_READ of the parameter called ``name`` (answered by a PARAM_VALUE)."""
    return codec.param_request_read_encode(int(target_system), 1, name.encode(), -1)


PENDING, ACCEPTED, REJECTED, NO_ACK, QUEUED = "pending", "accepted", "rejected", "no ack", "queued"
DEFAULT_ATTEMPTS = 8
"""Sends before giving up: at 40 % loss each way 8 sends all miss the vehicle once in 1500
commands (5 would once in 100), and an ack is still missing after them for 3 % of commands."""
_PER_MESSAGE = {MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAV_CMD_REQUEST_MESSAGE}


def _subject(command: Command) -> float | None:
    """What a command is about beyond its id: the message id of SET_MESSAGE_INTERVAL and
    REQUEST_MESSAGE (two of those must not be in flight at once: an ack names only the command id)."""
    return command.params[0] if command.command in _PER_MESSAGE and command.params else None


@dataclass
class PendingCommand:
    system: int
    command: Command
    sent_at: float
    attempts: int = 1
    state: str = PENDING
    result: int | None = None
    history: list[tuple[float, int]] = field(default_factory=list)
    """(time, result) of every ack received for it."""

    @property
    def done(self) -> bool:
        return self.state not in (PENDING, QUEUED)

    def describe(self) -> str:
        what = f"{self.command.name} to system {self.system}"
        if self.state == ACCEPTED:
            return f"{what}: accepted"
        if self.state == REJECTED:
            return f"{what}: {result_name(self.result or 0)}"
        if self.state == NO_ACK:
            return f"{what}: no acknowledgement after {self.attempts} attempts"
        if self.state == QUEUED:
            return f"{what}: queued behind another {self.command.name}"
        return f"{what}: waiting (attempt {self.attempts})"


class CommandTracker:
    """Outstanding commands, one in flight per (system, command id); resends until acked or
    given up. A new command of the same id replaces the one in flight (a newer mode, arm
    instead of disarm), except SET_MESSAGE_INTERVAL / REQUEST_MESSAGE for another message,
    which waits its turn (:data:`QUEUED`) and is sent once the one in flight is done."""

    def __init__(self, send: Callable[[Any, int], Any], codec: Any, *, timeout: float = 1.0,
                 attempts: int = DEFAULT_ATTEMPTS) -> None:
        self._send = send
        self._codec = codec
        self.timeout = float(timeout)
        self.attempts = int(attempts)
        self.pending: dict[tuple[int, int], PendingCommand] = {}
        """(system, command id) -> the command in flight (or the last one, done)."""
        self.queued: dict[tuple[int, int], deque[PendingCommand]] = {}
        self.log: list[tuple[float, str]] = []
        self.counts: Counter[str] = Counter()
        """``sent`` (first sends), ``resent``, ``accepted``, ``rejected``, ``given_up``, ``late_acks``."""

    def send(self, system: int, command: Command, now: float) -> PendingCommand:
        """Send ``command`` to ``system`` (replacing an outstanding one of the same id, or
        queued behind it: see the class)."""
        key = (int(system), int(command.command))
        current = self.pending.get(key)
        if current is not None and not current.done and _subject(current.command) != _subject(command):
            entry = PendingCommand(key[0], command, now, attempts=0, state=QUEUED)
            self.queued.setdefault(key, deque()).append(entry)
            return entry
        entry = PendingCommand(key[0], command, now)
        self._start(key, entry, now)
        return entry

    def _start(self, key: tuple[int, int], entry: PendingCommand, now: float) -> None:
        entry.state, entry.attempts, entry.sent_at = PENDING, 1, now
        self.pending[key] = entry
        self.counts["sent"] += 1
        self._send(entry.command.encode(self._codec, entry.system, 0), entry.system)

    def _next(self, key: tuple[int, int], now: float) -> None:
        """The command in flight is done: send the next one queued behind it."""
        waiting = self.queued.get(key)
        if waiting:
            self._start(key, waiting.popleft(), now)

    def on_ack(self, ack: CommandAck, now: float) -> PendingCommand | None:
        entry = self.pending.get((ack.system, ack.command))
        if entry is None:
            return None
        entry.history.append((now, ack.result))
        if entry.state == ACCEPTED:  # a repeat (a resend answered twice, a duplicated datagram)
            self.counts["late_acks"] += 1
            return entry
        if ack.result == MAV.MAV_RESULT_IN_PROGRESS:
            if not entry.done:
                entry.sent_at = now  # still working on it: wait again before resending
            return entry
        was_done = entry.done
        if was_done:  # after a refusal or a give-up: only an ACCEPTED from an earlier send changes it
            self.counts["late_acks"] += 1
            if not ack.accepted:
                return entry
        entry.result = ack.result
        entry.state = ACCEPTED if ack.accepted else REJECTED
        self.counts["accepted" if ack.accepted else "rejected"] += 1
        self.log.append((now, entry.describe()))
        if not was_done:
            self._next((ack.system, ack.command), now)
        return entry

    def poll(self, now: float) -> list[PendingCommand]:
        """Resend what timed out; returns the commands given up on in this call."""
        given_up = []
        for key, entry in list(self.pending.items()):
            if entry.done or now - entry.sent_at < self.timeout:
                continue
            if entry.attempts >= self.attempts:
                entry.state = NO_ACK
                self.counts["given_up"] += 1
                self.log.append((now, entry.describe()))
                given_up.append(entry)
                self._next(key, now)
                continue
            entry.attempts += 1
            self.counts["resent"] += 1
            entry.sent_at = now
            self._send(entry.command.encode(self._codec, entry.system, entry.attempts - 1), entry.system)
        return given_up

    def state(self, system: int, command: int) -> PendingCommand | None:
        return self.pending.get((int(system), int(command)))


