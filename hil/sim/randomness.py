"""One seeded random generator for the whole simulation.

Every random source of the simulated boat (disturbances, sensor noise, biases,
dropouts, spikes) draws from the single ``RandomSource`` of a run, so the same
seed and config give the same run bit for bit.  Draws are buffered in blocks
from a numpy ``Generator`` (PCG64) because a per-sample numpy call costs about a
microsecond; the buffering changes no value, only the cost.
"""

from __future__ import annotations

import numpy as np

_BLOCK = 4096


class RandomSource:
    """Standard normal and uniform draws from one seeded PCG64 stream."""

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self._gen = np.random.Generator(np.random.PCG64(seed))
        self._normals: list[float] = []
        self._uniforms: list[float] = []

    # A draw pops its buffer and refills it only when the pop finds it empty (once a block): the same
    # draws in the same order as testing the buffer before every pop (ten draws a control tick).

    def normal(self) -> float:
        """One draw from N(0, 1)."""
        try:
            return self._normals.pop()
        except IndexError:
            self._normals = self._gen.standard_normal(_BLOCK).tolist()
            self._normals.reverse()
            return self._normals.pop()

    def uniform(self, low: float = 0.0, high: float = 1.0) -> float:
        """One draw from U[low, high)."""
        try:
            u = self._uniforms.pop()
        except IndexError:
            self._uniforms = self._gen.random(_BLOCK).tolist()
            self._uniforms.reverse()
            u = self._uniforms.pop()
        return low + (high - low) * u
