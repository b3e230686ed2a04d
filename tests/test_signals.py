"""The angle helpers of ``common.signals``: the same doubles as the ``math`` functions they stand in
for (``math.degrees``, ``math.radians``, ``math.isfinite``, the ``math.fmod`` form of wrap_pi), on
hand-picked edges and on drawn values, compiled and as pure Python alike."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.signals import DEG_PER_RAD, RAD_PER_DEG, compass_deg_to_psi, finite, psi_to_compass_deg, wrap_pi

TWO_PI = 2.0 * math.pi


def _wrap_pi_by_fmod(angle: float) -> float:
    """wrap_pi as math.fmod gives it: the reference."""
    wrapped = math.fmod(angle + math.pi, TWO_PI)
    if wrapped <= 0.0:
        wrapped += TWO_PI
    return wrapped - math.pi


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


EDGES = [0.0, -0.0, math.pi, -math.pi, TWO_PI, -TWO_PI, 3 * math.pi, -3 * math.pi, 1e-300, -1e-300,
         5e-324, -5e-324, math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0),
         math.nextafter(-math.pi, -4.0), 1e6, -1e6, 1e300, -1e300, 7.0, -7.0, 100 * math.pi]


@pytest.mark.parametrize("angle", EDGES)
def test_wrap_pi_gives_fmods_double_on_the_edges(angle: float) -> None:
    assert _bits(wrap_pi(angle)) == _bits(_wrap_pi_by_fmod(angle))
    assert -math.pi < wrap_pi(angle) <= math.pi


@settings(max_examples=2000, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_wrap_pi_gives_fmods_double(angle: float) -> None:
    assert _bits(wrap_pi(angle)) == _bits(_wrap_pi_by_fmod(angle))


def test_wrap_pi_of_nan_is_nan_and_of_an_infinity_an_error() -> None:
    assert math.isnan(wrap_pi(math.nan))
    for angle in (math.inf, -math.inf):
        with pytest.raises(ValueError, match="math domain error"):
            wrap_pi(angle)
        with pytest.raises(ValueError, match="math domain error"):
            _wrap_pi_by_fmod(angle)


@settings(max_examples=2000, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_the_constants_give_math_degrees_and_radians(x: float) -> None:
    assert _bits(x * DEG_PER_RAD) == _bits(math.degrees(x))
    assert _bits(x * RAD_PER_DEG) == _bits(math.radians(x))


@pytest.mark.parametrize("x", [0.0, -0.0, 1.5, -1e308, 5e-324, math.inf, -math.inf, math.nan, -math.nan])
def test_finite_is_math_isfinite(x: float) -> None:
    assert finite(x) is math.isfinite(x)


@pytest.mark.parametrize("compass", [0.0, 45.0, 90.0, 180.0, 270.0, 359.999, -90.0, 720.5])
def test_compass_and_psi_as_the_math_functions_give_them(compass: float) -> None:
    assert _bits(compass_deg_to_psi(compass)) == _bits(_wrap_pi_by_fmod(math.radians(90.0 - compass)))
    psi = compass_deg_to_psi(compass)
    assert _bits(psi_to_compass_deg(psi)) == _bits((90.0 - math.degrees(psi)) % 360.0)
