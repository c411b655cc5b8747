"""Parameters of the simulated autopilot: PARAM_REQUEST_LIST, PARAM_REQUEST_READ and
PARAM_SET, each answered with PARAM_VALUE (``docs/spec/mavlink-notes.md``).

The parameters are live (take-off altitude, climb and landing speeds, offboard / guided
timeouts, disarm delay; see ``dialect.default_params``). A PARAM_SET outside the range,
or not finite, is refused and the unchanged value echoed; integer parameters are
rounded.
"""

from __future__ import annotations

import math
from dataclasses import replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from sitl_harness.autopilot.state import AutopilotState


class ParameterMixin(AutopilotState):
    """The PARAM_* protocol over the live parameter table."""

    def _on_param_request_list(self, msg: Message, now_s: float) -> None:
        if self._for_us(msg.target_system, msg.target_component):
            for i, name in enumerate(self._params):
                self._queue(self._param_value(name, i))

    def _on_param_request_read(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        names = list(self._params)
        if msg.param_index >= 0:
            if msg.param_index >= len(names):
                self._counters["params_unknown"] += 1
                return
            name = names[msg.param_index]
        else:
            name = msg.param_id
        if name not in self._params:
            self._counters["params_unknown"] += 1
            return
        self._queue(self._param_value(name))

    def _on_param_set(self, msg: Message, now_s: float) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        p = self._params.get(msg.param_id)
        if p is None:
            self._counters["params_unknown"] += 1
            return
        value = float(msg.param_value)
        if p.param_type != mavlink.MAV_PARAM_TYPE_REAL32 and math.isfinite(value):
            value = float(round(value))
        if not (math.isfinite(value) and p.lo <= value <= p.hi):
            self._counters["params_rejected"] += 1  # echo the unchanged value
        else:
            self._params[p.name] = replace(p, value=value)
            self._counters["params_set"] += 1
        self._queue(self._param_value(p.name))

    def _param_value(self, name: str, index: int | None = None) -> Message:
        names = list(self._params)
        p = self._params[name]
        return mavlink.MAVLink_param_value_message(
            name.encode(), p.value, p.param_type, len(names),
            names.index(name) if index is None else index)
