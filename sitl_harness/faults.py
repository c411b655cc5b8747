"""Seeded, reproducible fault injection for one direction of a link (pure, no I/O).

A :class:`FaultInjector` maps a datagram and the time it was handed over,
``process(data, now_s)``, to the copies that should reach the other side as
``[(deliver_at_s, data), ...]``: none when the packet is lost, one normally, two when it
is duplicated. The asyncio shell (``sitl_harness.server``) schedules the delivery.

Per packet, in this order and with one draw each from ``np.random.default_rng``:

- lost with probability ``loss``;
- corrupted with probability ``corrupt``: 1 to 3 random bytes are XORed with a random
  non-zero value (the MAVLink CRC then rejects the frame, as on a noisy radio);
- delayed by ``latency_ms`` plus a uniform ``+-jitter_ms``, never negative, drawn
  independently for each copy, so reordering happens only through jitter;
- duplicated with probability ``duplicate`` (the copy has its own delay).

Draws come from one random stream per packet class, ``default_rng([seed, stream,
class])``: with ``classify`` (the shell passes the MAVLink message id), the fate of the
k-th heartbeat depends on the seed only, not on how much telemetry happened to be sent
between two heartbeats, so a run with wall-clock timing still repeats its faults.

``target_dropouts`` are windows of engagement time (seconds since the target started)
during which the target publisher sends no target data; the injector itself does not
know engagement time, so the publisher applies them (see ``target_publisher``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FaultConfig:
    """Link faults; the defaults are a perfect link."""

    loss: float = 0.0  # probability per packet
    latency_ms: float = 0.0
    jitter_ms: float = 0.0  # +- uniform around latency_ms
    duplicate: float = 0.0  # probability per packet
    corrupt: float = 0.0  # probability per packet
    target_dropouts: tuple[tuple[float, float], ...] = ()  # engagement seconds [start, end]
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "corrupt"):
            p = getattr(self, name)
            if not (isinstance(p, int | float) and 0.0 <= p <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], got {p!r}")
        for name in ("latency_ms", "jitter_ms"):
            x = getattr(self, name)
            if not (isinstance(x, int | float) and math.isfinite(x) and x >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {x!r}")
        object.__setattr__(self, "target_dropouts",
                           tuple((float(a), float(b)) for a, b in self.target_dropouts))
        for a, b in self.target_dropouts:
            if not (math.isfinite(a) and math.isfinite(b) and a <= b):
                raise ValueError(f"target dropout [{a}, {b}]: need finite start <= end")

    @property
    def link_faults(self) -> bool:
        """True when the injector changes anything on the wire."""
        return bool(self.loss or self.latency_ms or self.jitter_ms or self.duplicate
                    or self.corrupt)

    def in_target_dropout(self, t_s: float) -> bool:
        return any(a <= t_s <= b for a, b in self.target_dropouts)


@dataclass
class FaultCounters:
    packets: int = 0
    lost: int = 0
    corrupted: int = 0
    duplicated: int = 0
    delivered: int = 0  # copies handed back for delivery


@dataclass
class FaultInjector:
    """One direction of one link. ``stream`` separates the random streams of directions;
    ``classify(data) -> int >= 0`` separates packet classes (None: a single class)."""

    config: FaultConfig = field(default_factory=FaultConfig)
    stream: int = 0
    classify: Callable[[bytes], int] | None = None
    counters: FaultCounters = field(default_factory=FaultCounters)

    def __post_init__(self) -> None:
        self._rngs: dict[int, np.random.Generator] = {}

    def _rng_for(self, data: bytes) -> np.random.Generator:
        cls = max(int(self.classify(data)), 0) if self.classify is not None else 0
        rng = self._rngs.get(cls)
        if rng is None:
            rng = self._rngs[cls] = np.random.default_rng(
                [int(self.config.seed), int(self.stream), cls])
        return rng

    def process(self, data: bytes, now_s: float) -> list[tuple[float, bytes]]:
        """The copies of ``data`` to deliver and when (absolute times, >= ``now_s``)."""
        c = self.config
        self.counters.packets += 1
        if not c.link_faults:
            self.counters.delivered += 1
            return [(now_s, data)]
        rng = self._rng_for(data)
        u_loss, u_corrupt, u_dup, u_j1, u_j2 = rng.random(5)
        if u_loss < c.loss:
            self.counters.lost += 1
            return []
        if u_corrupt < c.corrupt and data:
            data = self._flip(data, rng)
            self.counters.corrupted += 1
        out = [(now_s + self._delay_s(u_j1), data)]
        if u_dup < c.duplicate:
            self.counters.duplicated += 1
            out.append((now_s + self._delay_s(u_j2), data))
        self.counters.delivered += len(out)
        return out

    def _delay_s(self, u: float) -> float:
        c = self.config
        return max(0.0, c.latency_ms + (2.0 * u - 1.0) * c.jitter_ms) / 1000.0

    @staticmethod
    def _flip(data: bytes, rng: np.random.Generator) -> bytes:
        buf = bytearray(data)
        n = int(rng.integers(1, 4))
        for i in rng.integers(0, len(buf), size=n):
            buf[int(i)] ^= int(rng.integers(1, 256))
        return bytes(buf)


def mavlink_message_id(data: bytes) -> int:
    """The message id in a MAVLink 1 or 2 frame's header (0 if it is not one)."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return 0
