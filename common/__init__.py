"""What every layer shares: the value types of a tick, how they are declared, and the map projection.

* ``common.signals``: the typed samples, estimates and commands that cross the ports (ENU frame,
  psi counter-clockwise from east) and the angle helpers (``wrap_pi``, compass <-> psi);
* ``common.records``: ``@record``, how the value types built every tick are declared;
* ``common.geo``: WGS-84 <-> UTM in the mission's fixed zone.

Every package may import these; they import nothing of the project's.
"""

from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)
