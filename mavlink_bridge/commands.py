"""COMMAND_LONG with acknowledgement, timeout and retry, per vehicle.

:class:`CommandTracker` sends a command, waits for the COMMAND_ACK of the same command from the
same system, resends it (the same confirmation counter incremented, as MAVLink asks) when no
ack came within ``timeout`` seconds, and gives up after ``attempts`` sends with a clear state.
Nothing is assumed to have worked: a command is done only when its ack says ACCEPTED.
It is driven by the caller's loop (:meth:`poll` with the current time, :meth:`on_ack` with each
ack), so it needs no thread and takes a simulated clock as readily as the wall clock.
"""

from __future__ import annotations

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


PENDING, ACCEPTED, REJECTED, NO_ACK = "pending", "accepted", "rejected", "no ack"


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
        return self.state != PENDING

    def describe(self) -> str:
        what = f"{self.command.name} to system {self.system}"
        if self.state == ACCEPTED:
            return f"{what}: accepted"
        if self.state == REJECTED:
            return f"{what}: {result_name(self.result or 0)}"
        if self.state == NO_ACK:
            return f"{what}: no acknowledgement after {self.attempts} attempts"
        return f"{what}: waiting (attempt {self.attempts})"


class CommandTracker:
    """Outstanding commands, one per (system, command id); resends until acked or given up."""

    def __init__(self, send: Callable[[Any, int], Any], codec: Any, *, timeout: float = 1.0,
                 attempts: int = 5) -> None:
        self._send = send
        self._codec = codec
        self.timeout = float(timeout)
        self.attempts = int(attempts)
        self.pending: dict[tuple[int, int], PendingCommand] = {}
        self.log: list[tuple[float, str]] = []

    def send(self, system: int, command: Command, now: float) -> PendingCommand:
        """Send ``command`` to ``system`` (replacing an outstanding one of the same id)."""
        entry = PendingCommand(int(system), command, now)
        self.pending[(entry.system, command.command)] = entry
        self._send(command.encode(self._codec, system, 0), entry.system)
        return entry

    def on_ack(self, ack: CommandAck, now: float) -> PendingCommand | None:
        entry = self.pending.get((ack.system, ack.command))
        if entry is None:
            return None
        entry.history.append((now, ack.result))
        if ack.result == MAV.MAV_RESULT_IN_PROGRESS:
            entry.sent_at = now  # still working on it: wait again before resending
            return entry
        entry.result = ack.result
        entry.state = ACCEPTED if ack.accepted else REJECTED
        self.log.append((now, entry.describe()))
        return entry

    def poll(self, now: float) -> list[PendingCommand]:
        """Resend what timed out; returns the commands given up on in this call."""
        given_up = []
        for entry in self.pending.values():
            if entry.done or now - entry.sent_at < self.timeout:
                continue
            if entry.attempts >= self.attempts:
                entry.state = NO_ACK
                self.log.append((now, entry.describe()))
                given_up.append(entry)
                continue
            entry.attempts += 1
            entry.sent_at = now
            self._send(entry.command.encode(self._codec, entry.system, entry.attempts - 1), entry.system)
        return given_up

    def state(self, system: int, command: int) -> PendingCommand | None:
        return self.pending.get((int(system), int(command)))


