"""The hardware-in-the-loop stack: the core that runs on the boat, the simulated boat, the field
log, the cockpit, and the ``hil`` command (``hil/cli.py``; ``hil/launch.py`` starts a core).

* ``core``: the control loop and the core (drivers -> observers -> supervisor -> drivers).
* ``sim``: the simulated boat and the dissertation's other plants; headless and wire runs.
* ``record``: field logs (MCAP), replay, reports, export, imports of other tools' recordings.
* ``ui``: the terminal cockpit (Textual).
* ``sweep``: ``hil sweep``, many headless runs on Dask.
* ``bench``: the benchmark commands; ``reproduce``: the dissertation's chapters reproduced.

docs/layout.md says what is where.
"""

from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)
