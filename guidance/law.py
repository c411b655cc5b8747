"""The interface every guidance law implements.

A law maps the engagement (vehicle state, target estimate, time) to a commanded
inertial velocity. Laws are pure: whatever memory a law needs (PPN's current
direction of flight) is read from the vehicle's flown velocity in the input.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Engagement:
    """Inputs of one guidance evaluation, ENU, SI units.

    For a law's ``command_batch`` the vectors carry a leading batch axis ((B, 3): one
    row per engagement of a campaign flown in lockstep); ``speed_m_s``, ``Ts``, ``k``
    and ``t_s`` are shared by the batch."""

    p_V: np.ndarray  # vehicle position, m
    v_V: np.ndarray  # vehicle velocity as flown, m/s
    p_G: np.ndarray  # target position estimate, m
    v_G: np.ndarray  # target velocity estimate, m/s
    a_G: np.ndarray  # target acceleration estimate, m/s^2
    speed_m_s: float  # commanded speed |v_V| (physical, >= 0)
    Ts: float  # guidance step, s
    k: int = 0  # step index (the paper's varsigma)
    t_s: float = 0.0  # time since the engagement started, s


@dataclass(frozen=True)
class LawCommand:
    """What a law asks for, before the rate limits of eq (3)."""

    v_cmd: np.ndarray  # commanded inertial velocity, m/s
    feasible: bool = True  # False: no collision course exists, a fallback was used
    mode: str = ""  # which branch produced v_cmd (e.g. "vector", "case1", "pursuit_fallback")


class GuidanceLaw(Protocol):
    @property
    def name(self) -> str:
        """The law's name in the mission file and the logs."""
        ...

    def command(self, eng: Engagement) -> LawCommand: ...

    def command_batch(self, eng: Engagement) -> tuple[np.ndarray, np.ndarray]:
        """``command`` over a batch: ``(v_cmd (B, 3), feasible (B,))``, the same numbers
        row by row (tested)."""
        ...
