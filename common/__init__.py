"""What every layer shares: the value types of a tick, how they are declared, and the map projection.

* ``common.signals``: the typed samples, estimates and commands that cross the ports (ENU frame,
  psi counter-clockwise from east) and the angle helpers (``wrap_pi``, compass <-> psi);
* ``common.records``: ``Record``, the base the value types built every tick are declared on;
* ``common.geo``: WGS-84 <-> UTM in the mission's fixed zone;
* ``common.numeric``: ``ordered_sum``, the float sum that gives the same double on every Python,
  compiled or not;
* ``common.history``: ``History``, a run's events kept in bounded memory (the refusals);
* ``common.generated_doc``: the command that writes, or checks, a document the code renders;
* ``common.user_input``: the one reader of a user's file (a pipe, a device, a loop refused in one
  line, never blocking) and how a user's value is shown in a message;
* ``common.compiled``: whether the loop's modules run compiled (mypyc) or as their Python.

Every package may import these; they import nothing of the project's.
"""

from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)
