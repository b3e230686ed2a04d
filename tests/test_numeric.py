"""``common.numeric.ordered_sum`` adds left to right without compensation (CPython 3.12's builtin
``sum`` compensates, gh-100425)."""

from __future__ import annotations

import functools
import math
import operator

import pytest

from common.numeric import ordered_sum

# Plain and compensated summation give different doubles on these.
DIFFERING = ([1e16, 1.0, -1e16], [0.1] * 10, [1.0, 1e100, 1.0, -1e100])


@pytest.mark.parametrize("values", DIFFERING)
def test_ordered_sum_adds_left_to_right_without_compensation(values: list[float]) -> None:
    plain = functools.reduce(operator.add, values, 0.0)
    assert plain != math.fsum(values)  # the case tells the two apart
    assert ordered_sum(values) == plain
    assert ordered_sum(iter(values)) == plain


def test_ordered_sum_of_nothing_is_a_float_zero() -> None:
    total = ordered_sum([])
    assert total == 0.0 and isinstance(total, float) and math.copysign(1.0, total) == 1.0
