"""The simulated flight controller, :class:`SimulatedAutopilot`: its two verbs,
:meth:`~SimulatedAutopilot.receive` and :meth:`~SimulatedAutopilot.tick`, over the
mixins that do the work (see the ``sitl_harness.autopilot`` package docstring for what
it simulates, after ``docs/spec/mavlink-notes.md``)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import ClassVar

from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from sitl_harness.autopilot.commands import CommandMixin
from sitl_harness.autopilot.parameters import ParameterMixin
from sitl_harness.autopilot.physics import PhysicsMixin
from sitl_harness.autopilot.setpoints import SetpointMixin


class SimulatedAutopilot(CommandMixin, PhysicsMixin, SetpointMixin, ParameterMixin):
    """The simulated flight controller (see the ``sitl_harness.autopilot`` docstring)."""

    def receive(self, msg: Message, now_s: float) -> None:
        """Handle one decoded message that arrived at ``now_s``; never raises for bad input."""
        self._clock(now_s)
        self._counters["received"] += 1
        try:
            kind = msg.get_type()
        except Exception:  # not a pymavlink message at all
            self._counters["malformed"] += 1
            return
        self._rx_types[kind] += 1
        if kind in ("BAD_DATA", "UNKNOWN") or kind.startswith("UNKNOWN_"):
            self._counters["malformed" if kind == "BAD_DATA" else "ignored"] += 1
            return
        handler = self._HANDLERS.get(kind)
        if handler is None:
            self._counters["ignored"] += 1
            return
        try:
            handler(self, msg, now_s)
        except (AttributeError, TypeError, ValueError, OverflowError):
            self._counters["malformed"] += 1  # fields a peer filled in wrongly
        except Exception:  # a bug here must not take the vehicle down; tests watch it
            self._counters["handler_errors"] += 1

    def tick(self, now_s: float) -> list[Message]:
        """Advance the model to ``now_s`` and return every message to send since last time."""
        t = self._clock(now_s)
        dt = self.config.physics_dt_s
        n = math.floor((now_s - t) / dt + 1e-9)
        if n > self.config.max_steps_per_tick:
            skipped = n - self.config.max_steps_per_tick
            self._counters["physics_steps_skipped"] += skipped
            t += skipped * dt
            self._t = t
            n = self.config.max_steps_per_tick
        for _ in range(max(n, 0)):
            t += dt
            self._t = t
            self._step(t, dt)
        self._emit_streams(now_s)
        return self.take_outgoing()

    def take_outgoing(self) -> list[Message]:
        """Messages queued since the last call (replies to :meth:`receive`, telemetry)."""
        out, self._outbox = self._outbox, []
        return out

    _HANDLERS: ClassVar[dict[str, Callable[[SimulatedAutopilot, Message, float], None]]] = {
        "COMMAND_LONG": CommandMixin._on_command_long,
        "COMMAND_INT": CommandMixin._on_command_int,
        "SET_MODE": CommandMixin._on_set_mode,
        "SET_POSITION_TARGET_LOCAL_NED": SetpointMixin._on_setpoint,
        "PARAM_REQUEST_LIST": ParameterMixin._on_param_request_list,
        "PARAM_REQUEST_READ": ParameterMixin._on_param_request_read,
        "PARAM_SET": ParameterMixin._on_param_set,
        "TIMESYNC": CommandMixin._on_timesync,
        "PING": CommandMixin._on_ping,
        "HEARTBEAT": CommandMixin._on_heartbeat,
    }
