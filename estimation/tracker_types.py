"""The tracker's parameters and outcomes: keyword types, their checks, ``UpdateOutcome``.

:class:`estimation.tracker.TargetTracker` validates its keywords here (and so
:class:`estimation.batch_tracker.BatchIMMTracker`, which builds one); the mission's
``MeasurementSpec`` (docs/spec/mission-format.md) supplies the default measurement
sigmas through :class:`MeasurementSigmas`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, TypedDict

import numpy as np

from estimation.mode_chain import floored

__all__ = [
    "ACCEL_PSD_DEFAULT",
    "MODELS",
    "MeasurementSigmas",
    "TrackerOptions",
    "UpdateOutcome",
    "check_parameters",
    "mode_parameters",
]

MODELS = ("cv", "ca", "imm")
ACCEL_PSD_DEFAULT = {"cv": 1.0, "ca": 1.0, "imm": 0.05}  # [m^2/s^3]; unused by "ca"

class MeasurementSigmas(Protocol):
    """What :meth:`TargetTracker.from_measurement_spec` reads of a mission
    ``MeasurementSpec`` (docs/spec/mission-format.md)."""

    @property
    def position_sigma_m(self) -> float: ...

    @property
    def velocity_sigma_m_s(self) -> float: ...


class TrackerOptions(TypedDict, total=False):
    """The keywords of :class:`TargetTracker` (for ``**kwargs`` pass-through)."""

    model: str
    accel_psd: float | None
    jerk_psd: float
    position_sigma_m: float
    velocity_sigma_m_s: float
    gate_prob: float | None
    max_consecutive_gated: int
    manoeuvre_run: int | None
    reinit_gap_s: float | None
    init_velocity_sigma_m_s: float
    init_accel_sigma_m_s2: float
    mode_prob: tuple[float, ...] | np.ndarray
    mode_transition: np.ndarray | None
    mode_transition_dt_s: float


@dataclass(frozen=True)
class UpdateOutcome:
    """What :meth:`TargetTracker.update` did with one measurement.

    ``status`` is one of ``"initialised"``, ``"accepted"``, ``"faded"`` (a manoeuvre:
    fused with an inflated prior), ``"reinitialised"`` (``accepted`` is True for these
    four), ``"gated"``, ``"invalid"``,
    ``"out_of_order"``. ``nis`` is the normalised innovation squared against the
    threshold ``gate`` (both None when no innovation was formed).
    """

    accepted: bool
    status: str
    nis: float | None = None
    gate: float | None = None
    reason: str = ""


def check_parameters(model: str, accel_psd: float, jerk_psd: float,
                      position_sigma_m: float, velocity_sigma_m_s: float,
                      gate_prob: float | None, max_consecutive_gated: int,
                      manoeuvre_run: int | None, reinit_gap_s: float | None,
                      init_velocity_sigma_m_s: float, init_accel_sigma_m_s2: float) -> None:
    """ValueError unless the tracker's scalar parameters are usable."""
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, not {model!r}")
    for name, value in (("accel_psd", accel_psd), ("jerk_psd", jerk_psd),
                        ("init_velocity_sigma_m_s", init_velocity_sigma_m_s),
                        ("init_accel_sigma_m_s2", init_accel_sigma_m_s2)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be finite and > 0, not {value}")
    for name, value in (("position_sigma_m", position_sigma_m),
                        ("velocity_sigma_m_s", velocity_sigma_m_s)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{name} must be finite and >= 0, not {value}")
    if gate_prob is not None and not 0.0 < gate_prob < 1.0:
        raise ValueError(f"gate_prob must be in (0, 1) or None, not {gate_prob}")
    if max_consecutive_gated < 1:
        raise ValueError("max_consecutive_gated must be >= 1")
    if reinit_gap_s is not None and not reinit_gap_s > 0.0:
        raise ValueError(f"reinit_gap_s must be > 0 or None, not {reinit_gap_s}")
    if manoeuvre_run is not None and manoeuvre_run < 1:
        raise ValueError("manoeuvre_run must be >= 1 or None")


def mode_parameters(mode_prob: tuple[float, ...] | np.ndarray,
                     mode_transition: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(floored initial mode probabilities, 2x2 Markov matrix), checked."""
    p0 = np.asarray(mode_prob, dtype=float)
    if p0.shape != (2,) or np.any(p0 < 0.0) or not np.all(np.isfinite(p0)) \
            or p0.sum() <= 0.0:
        raise ValueError("mode_prob must be two non-negative probabilities (CV, CA)")
    M = (np.array([[0.9, 0.1], [0.1, 0.9]]) if mode_transition is None
         else np.array(mode_transition, dtype=float))
    if M.shape != (2, 2):
        raise ValueError(f"mode_transition must be 2x2 (CV, CA), not {M.shape}")
    return floored(p0), M
