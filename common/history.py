"""``History``: an append-only record of a run's events that keeps its memory bounded.

The supervisor and the core keep every operator event they refused, and the cockpit's server and
the ground stations find an event's own refusals among those added since it was posted.  A client
that repeats a refused request (a ground-station library retrying a command in Recovery does it
thousands of times a second) must not grow the core's memory for as long as the run lasts, so a
``History`` keeps the first ``keep_first`` entries (what the run's summary reports) and the last
``keep_last`` (what the clients look back on); ``total`` counts every entry ever added, and
``since(n)`` gives the entries added after the first ``n`` that it still holds.  The field log
records every one of them (``/events/refusal``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from typing import Generic, TypeVar

T = TypeVar("T")


class History(Generic[T]):
    """The first ``keep_first`` and the last ``keep_last`` entries of an append-only sequence."""

    def __init__(self, keep_first: int = 100, keep_last: int = 1000) -> None:
        if keep_first < 0 or keep_last < 1:
            raise ValueError(f"History keeps the first {keep_first} and the last {keep_last}: need >= 0 and >= 1")
        self.keep_first = keep_first
        self._first: list[T] = []
        self._last: deque[T] = deque(maxlen=keep_last)
        self.total = 0  # every entry ever added

    def append(self, item: T) -> None:
        if len(self._first) < self.keep_first:
            self._first.append(item)
        self._last.append(item)
        self.total += 1

    def extend(self, items: Iterable[T]) -> None:
        for item in items:
            self.append(item)

    def first(self, n: int) -> list[T]:
        """The run's first ``n`` entries (at most ``keep_first``)."""
        return self._first[:n]

    def since(self, n: int) -> list[T]:
        """The entries added after the first ``n`` (``n`` a ``total`` read earlier), as many as are kept."""
        new = self.total - n
        if new <= 0:
            return []
        return list(self._last)[-new:]

    def __getitem__(self, i: int) -> T:
        """An entry among the last kept: ``[-1]`` the latest."""
        return self._last[i]

    def __iter__(self) -> Iterator[T]:
        """The last kept entries, oldest first."""
        return iter(self._last)

    def __bool__(self) -> bool:
        return self.total > 0
