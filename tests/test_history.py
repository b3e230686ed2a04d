"""common.history.History: bounded memory, every entry counted, an event's own entries found after a flood."""

from __future__ import annotations

import pytest

from common.history import History


def test_it_keeps_the_first_and_the_last_and_counts_every_entry() -> None:
    h: History[int] = History(keep_first=3, keep_last=5)
    h.extend(range(20))
    assert h.total == 20
    assert h.first(10) == [0, 1, 2]
    assert list(h) == [15, 16, 17, 18, 19] and h[-1] == 19
    assert bool(h) and not History()


def test_since_gives_what_was_added_after_a_count_read_earlier() -> None:
    h: History[str] = History(keep_first=0, keep_last=4)
    h.extend("ab")
    before = h.total
    assert h.since(before) == []
    h.append("c")
    assert h.since(before) == ["c"]
    h.extend("defgh")  # more than it keeps since ``before``: what it still holds
    assert h.since(before) == ["e", "f", "g", "h"]
    assert h.since(h.total - 1) == ["h"]


@pytest.mark.parametrize("first,last", [(-1, 5), (3, 0)])
def test_a_history_that_keeps_nothing_is_refused(first: int, last: int) -> None:
    with pytest.raises(ValueError, match="History keeps"):
        History(keep_first=first, keep_last=last)
