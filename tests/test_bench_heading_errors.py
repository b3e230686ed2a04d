"""hil.bench.heading_errors: the slow/fast split and the per-element RMS, on hand-made samples."""

from __future__ import annotations

import math

import pytest

from hil.bench.heading_errors import Sample, moving_mean, split


def test_moving_mean_is_centred_and_shortens_at_the_ends() -> None:
    assert moving_mean([0.0, 0.0, 3.0, 0.0, 0.0], 2) == pytest.approx([0.0, 0.0, 1.5, 1.5, 0.0])
    assert moving_mean([1.0, 2.0, 3.0, 4.0], 100) == pytest.approx([2.5] * 4)
    assert moving_mean([1.0, 2.0, 3.0], 1) == [1.0, 2.0, 3.0]
    assert moving_mean([0.0, 3.0, 6.0, 9.0], 3) == pytest.approx([1.5, 3.0, 6.0, 7.5])


def test_a_steady_offset_is_slow_and_a_fast_oscillation_is_fast() -> None:
    offset = math.radians(3.0)
    wave = math.radians(4.0)
    # 100 Hz for 200 s: a 3 deg offset on the arcs (the second half), a 3.5 s wave everywhere
    samples = [Sample("line" if k < 10000 else "arc",
                      (offset if k >= 10000 else 0.0) + wave * math.sin(2 * math.pi * k * 0.01 / 3.5), 0.0, 0.0)
               for k in range(20000)]
    table = split(samples, 1000)
    assert table["line"]["slow_rms_deg"] < 0.4  # the arc's offset smeared over the line's last 5 s
    assert table["arc"]["slow_rms_deg"] == pytest.approx(3.0, abs=0.2)
    for kind in ("line", "arc"):
        assert table[kind]["fast_rms_deg"] == pytest.approx(4.0 / math.sqrt(2), abs=0.15)
        assert table[kind]["samples"] == 10000
    assert table["all"]["error_rms_deg"] == pytest.approx(math.sqrt(3.0**2 / 2 + 4.0**2 / 2), abs=0.05)


def test_wheel_share_and_estimate_error_per_kind() -> None:
    samples = [Sample("arc", 0.0, math.radians(1.0), 110.0), Sample("arc", 0.0, math.radians(-1.0), 50.0),
               Sample("line", 0.0, 0.0, -105.0), Sample("line", 0.0, 0.0, 0.0)]
    table = split(samples, 1)
    assert table["arc"]["wheel_near_lock_pct"] == 50.0
    assert table["line"]["wheel_near_lock_pct"] == 50.0  # either side of centre
    assert table["arc"]["estimate_error_rms_deg"] == pytest.approx(1.0)
    assert table["all"]["estimate_error_rms_deg"] == pytest.approx(math.sqrt(0.5))


def test_no_samples_of_a_kind_gives_nan_not_an_error() -> None:
    table = split([Sample("line", 0.01, 0.0, 0.0)], 1)
    assert table["arc"]["samples"] == 0
    assert math.isnan(table["arc"]["error_rms_deg"]) and math.isnan(table["arc"]["wheel_near_lock_pct"])
