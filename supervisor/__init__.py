"""The supervisory algorithm of Sec. 4.1 and the controllers, as pure steps (no I/O).

* ``supervisor``: the boat's supervisor: its chart, failsafes, guidance and controllers, one tick at a time.
* ``chart``: the Stateflow-like chart engine (the chart is data); ``diagram`` draws it.
* ``failsafe``: the failsafe rules (condition -> action, ranked); ``modes``: the operator's modes.
* ``mission``: QGroundControl ``.plan`` files -> waypoints; ``path_planner``: the turns the boat
  can make; ``guidance``: LOS guidance along the path (Sec. 4.1.2).
* ``initial_heading``: the least-squares initial-heading leg (Sec. 4.1.1, Fig. 4-1).
* ``controllers``: the sliding-mode controllers of Sec. 4.1.3-4.1.4 (surge, heading, the servo axes).
* ``beam_control`` (Ch. 2) and ``arm_control`` (Ch. 3): the other chapters' controllers.

docs/supervisor.md describes the chart, the modes and the failsafes.
"""

from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)
