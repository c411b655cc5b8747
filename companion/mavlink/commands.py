"""COMMAND_LONG and PARAM_SET requests waiting for their answer, and their retries.

docs/spec/mavlink-notes.md "Modes": a COMMAND_LONG is sent up to
:data:`~companion.mavlink.protocol.COMMAND_TRIES` times
:data:`~companion.mavlink.protocol.COMMAND_RETRY_S` apart (``confirmation`` counts
the retries) until its COMMAND_ACK; MAV_RESULT_IN_PROGRESS stops the retries and waits
:data:`~companion.mavlink.protocol.IN_PROGRESS_WAIT_S`. A PARAM_SET is retried the
same way until the PARAM_VALUE echo of its name. :class:`PendingRequests` keeps the
book (sans-I/O: it returns the messages to send and the events to report).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.mavlink.events import (
    CommandAcked,
    CommandTimedOut,
    Event,
    ParamSetResolved,
    ParamSetTimedOut,
)
from companion.mavlink.protocol import (
    COMMAND_RETRY_S,
    COMMAND_TRIES,
    IN_PROGRESS_WAIT_S,
    RESULT_NAMES,
)

__all__ = ["PendingCommand", "PendingParam", "PendingRequests"]


@dataclass
class PendingCommand:
    """A COMMAND_LONG not yet acknowledged."""

    command_id: int
    command: int
    params: tuple[float, ...]  # 7
    target: tuple[int, int]
    attempts: int
    next_s: float
    in_progress: bool = False

    def message(self, confirmation: int) -> mavlink2.MAVLink_command_long_message:
        return mavlink2.MAVLink_command_long_message(
            self.target[0], self.target[1], self.command, min(confirmation, 255), *self.params)


@dataclass
class PendingParam:
    """A PARAM_SET whose PARAM_VALUE echo has not come back yet."""

    request_id: int
    name: str
    value: float
    param_type: int
    target: tuple[int, int]
    attempts: int
    next_s: float

    def message(self) -> mavlink2.MAVLink_param_set_message:
        return mavlink2.MAVLink_param_set_message(
            self.target[0], self.target[1], self.name.encode("ascii"), self.value,
            self.param_type)


class PendingRequests:
    """The commands (by MAV_CMD: acks carry no id) and parameters still waiting."""

    def __init__(self) -> None:
        self.commands: dict[int, PendingCommand] = {}
        self.params: dict[str, PendingParam] = {}

    def next_s(self, t: float) -> float:
        """The earliest of ``t`` and every pending retry or deadline."""
        for cmd in self.commands.values():
            t = min(t, cmd.next_s)
        for p in self.params.values():
            t = min(t, p.next_s)
        return t

    def add_command(self, cmd: PendingCommand) -> CommandTimedOut | None:
        """Track ``cmd``; a command with the same MAV_CMD still waiting is superseded
        (COMMAND_ACK does not say which one it answers): its event is returned."""
        old = self.commands.pop(cmd.command, None)
        self.commands[cmd.command] = cmd
        if old is None:
            return None
        return CommandTimedOut(old.command_id, old.command, old.attempts, "superseded")

    def add_param(self, p: PendingParam) -> None:
        self.params[p.name] = p

    def on_command_ack(self, command: int, result: int, now_s: float) -> CommandAcked | None:
        """The event a COMMAND_ACK resolves its command with, or None (an answer to a
        retry of a command already resolved, or IN_PROGRESS: wait longer)."""
        cmd = self.commands.get(command)
        if cmd is None:
            return None
        if result == mavlink2.MAV_RESULT_IN_PROGRESS:
            cmd.in_progress, cmd.next_s = True, now_s + IN_PROGRESS_WAIT_S
            return None
        del self.commands[command]
        return CommandAcked(cmd.command_id, cmd.command, result,
                            RESULT_NAMES.get(result, str(result)), cmd.attempts)

    def on_param_value(self, name: str, value: float) -> ParamSetResolved | None:
        """The event the PARAM_VALUE echo of ``name`` resolves its PARAM_SET with."""
        pending = self.params.pop(name, None)
        if pending is None:
            return None
        return ParamSetResolved(pending.request_id, name, value, pending.value)

    def retry(self, now_s: float) -> tuple[list[mavlink2.MAVLink_message], list[Event]]:
        """The retries due at ``now_s`` and the timeouts of the requests out of tries."""
        messages: list[mavlink2.MAVLink_message] = []
        events: list[Event] = []
        for cmd in list(self.commands.values()):
            if now_s < cmd.next_s:
                continue
            if cmd.attempts >= COMMAND_TRIES or cmd.in_progress:
                del self.commands[cmd.command]
                events.append(CommandTimedOut(cmd.command_id, cmd.command, cmd.attempts))
            else:
                messages.append(cmd.message(confirmation=cmd.attempts))
                cmd.attempts += 1
                cmd.next_s = now_s + COMMAND_RETRY_S
        for p in list(self.params.values()):
            if now_s < p.next_s:
                continue
            if p.attempts >= COMMAND_TRIES:
                del self.params[p.name]
                events.append(ParamSetTimedOut(p.request_id, p.name, p.attempts))
            else:
                messages.append(p.message())
                p.attempts += 1
                p.next_s = now_s + COMMAND_RETRY_S
        return messages, events
