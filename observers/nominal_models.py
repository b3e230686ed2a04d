"""Nominal models fhat for the observers' rate channels (Eq. 4-20: f_o = [X', Y', psi', f_o4, f_o5, f_o6]).

The dissertation sets every fhat to zero (Tables 4-2, 4-3) to show that the
observers need no model.  ``coordinated_turn`` is the "best available
approximation" a tracking filter would use instead: the velocity vector turns
with the boat, X'' = -psi' Y', Y'' = psi' X', psi'' = 0 (the constant-turn-rate
model of target tracking; it neglects the sway drift and the speed change).
"""

from __future__ import annotations

from collections.abc import Sequence


def coordinated_turn(positions: Sequence[float], rates: Sequence[float]) -> tuple[float, float, float]:
    """fhat for (X, Y, psi): the centripetal acceleration of a velocity turning at psi'."""
    vx, vy, r = rates[0], rates[1], rates[2]
    return (-r * vy, r * vx, 0.0)


NOMINAL_MODELS = {"zero": None, "coordinated_turn": coordinated_turn}
