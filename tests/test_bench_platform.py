"""The platform bench reads cyclictest's histogram output: quantiles, the max, the late wake-ups."""

from __future__ import annotations

import pytest

from hil.bench.platform import parse_cyclictest, percentile_us

# The shape of `cyclictest --quiet --histogram=N` (rt-tests 2.4): "bin count" lines, then the summary.
OUTPUT = """\
# /dev/cpu_dma_latency set to 0us
000010 000050
000011 000040
000020 000005
001500 000002
001600 000000
# Total: 000000099
# Min Latencies: 00010
# Avg Latencies: 00013
# Max Latencies: 25000
# Histogram Overflows: 00002
# Histogram Overflow at cycle number:
# Thread 0: 00017 00042
"""


def test_the_quantiles_max_and_late_wakeups_come_from_the_histogram() -> None:
    r = parse_cyclictest(OUTPUT)
    assert r["wakeups"] == 99  # 97 in the bins and 2 overflows
    assert r["median"] == 10.0 and r["p99"] is None  # the 99th of 99 is an overflow: beyond the histogram
    assert r["p99_9"] is None and r["max"] == 25000.0
    assert r["over_1ms"] == 4  # the two at 1.5 ms and the two overflows


def test_a_quantile_inside_the_bins() -> None:
    assert percentile_us({10: 90, 30: 9, 900: 1}, 0, 0.9) == 10.0
    assert percentile_us({10: 90, 30: 9, 900: 1}, 0, 0.99) == 30.0
    assert percentile_us({10: 90, 30: 9, 900: 1}, 0, 1.0) == 900.0
    assert percentile_us({}, 0, 0.5) is None


def test_output_without_its_summary_is_an_error() -> None:
    with pytest.raises(ValueError, match="Max Latencies"):
        parse_cyclictest("000010 000050\n")
