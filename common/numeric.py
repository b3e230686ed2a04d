"""A float sum that gives the same double on every interpreter, compiled or not.

CPython 3.12 made the builtin ``sum()`` of floats compensated (Neumaier summation, gh-100425), so
the same floats sum to different doubles on 3.11 and on 3.12.  mypyc compiles a ``sum`` of a
generator expression to a plain loop and calls the builtin for any other iterable, so on 3.12 the
compiled modules and their pure Python differed too, and a log did not replay exactly across them.
``ordered_sum`` is that plain loop written out: left to right from 0.0, each addition rounded, the
same on every Python and under mypyc.  Every float sum of a run goes through it
(``tests/test_numeric.py`` fails on a builtin ``sum`` that is not clearly of integers).
"""

from __future__ import annotations

from collections.abc import Iterable


def ordered_sum(values: Iterable[float]) -> float:
    """The sum of ``values`` added left to right from 0.0, without compensation."""
    total = 0.0
    for value in values:
        total += value
    return total
