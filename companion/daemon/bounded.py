"""Bounded in-memory records for long runs (a daemon may fly for hours).

:class:`Decimated` keeps at most ``capacity`` items of an unbounded stream: every item
until it is full, then every second one (the kept items are thinned by half and the
stride doubles), and so on, so the items stay evenly spread over the whole run and
memory stays O(capacity). Below capacity it is an ordinary list, so short runs (tests,
benchmarks) see every item. The last appended item is always available as ``last``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

DEFAULT_CAPACITY = 65_536


class Decimated:
    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 2:
            raise ValueError("capacity must be >= 2")
        self.capacity = int(capacity)
        self._items: list[Any] = []
        self._stride = 1
        self.count = 0  # items appended in all
        self.last: Any = None

    def append(self, item: Any) -> None:
        index = self.count  # kept items are exactly the indices that are multiples of stride
        self.count += 1
        self.last = item
        if index % self._stride == 0:
            self._items.append(item)
            if len(self._items) >= self.capacity:
                del self._items[1::2]  # keeps the multiples of 2 * stride
                self._stride *= 2

    @property
    def stride(self) -> int:
        """One item kept per ``stride`` appended (1 until the first thinning)."""
        return self._stride

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self) -> Iterator[Any]:
        return iter(self._items)

    def __getitem__(self, i: int) -> Any:
        return self._items[i]

    def __bool__(self) -> bool:
        return bool(self._items)
