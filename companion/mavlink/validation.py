"""Sanity gates for what a peer sends: finite values, physical ranges, text fields.

A peer's fault never raises (docs/spec/style-anchors.md §1): a message these gates
refuse becomes a :class:`~companion.mavlink.events.MessageRejected` event and counts
as ``invalid_values`` (docs/spec/cli.md ``link`` counters). The bounds are generous:
they only catch values no multirotor can have.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_POSITION_M", "MAX_SPEED_M_S", "all_finite", "local_position_problem",
           "text_field"]

MAX_POSITION_M = 1.0e6  # |local position| beyond this is impossible for a multirotor
MAX_SPEED_M_S = 500.0  # |velocity| beyond this is impossible


def all_finite(*values: float) -> bool:
    """No NaN and no infinity among ``values``."""
    return all(math.isfinite(v) for v in values)


def local_position_problem(p_ned_m: np.ndarray, v_ned_m_s: np.ndarray) -> str | None:
    """Why a LOCAL_POSITION_NED sample cannot be used, or None if it can."""
    if not (np.all(np.isfinite(p_ned_m)) and np.all(np.isfinite(v_ned_m_s))):
        return "non-finite LOCAL_POSITION_NED"
    if np.linalg.norm(p_ned_m) > MAX_POSITION_M or np.linalg.norm(v_ned_m_s) > MAX_SPEED_M_S:
        return "impossible LOCAL_POSITION_NED"
    return None


def text_field(raw: str | bytes, encoding: str) -> str:
    """A MAVLink ``char[]`` field as text: undecodable bytes replaced, NUL padding cut."""
    text = raw if isinstance(raw, str) else bytes(raw).decode(encoding, errors="replace")
    return text.rstrip("\x00")
