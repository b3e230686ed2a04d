"""The simulated boat and the dissertation's other plants.

* The boat: ``world`` (advanced in lockstep), ``hull`` (3-DOF), ``actuators`` (servo axes,
  outboard, encoders, DAC), ``disturbances`` (current, wind, waves by sea state), ``devices``
  (the sensors and the DAC node speaking the real wire formats), ``randomness`` (one seeded
  generator), ``config`` (its config sections).
* Runs: ``harness`` (the core wired to it), ``headless`` (lockstep missions), ``wire`` and
  ``wire_links``, ``slcan_adapter`` (its devices on real transports), ``faults`` (injection),
  ``metrics`` (against the truth), ``missions_gen`` (``hil missions generate``).
* Chapters 2 and 3: ``beams`` (the flexible beams), ``flexible_link`` and ``arm`` (the
  spherical arm with its flexible link).

docs/simulation.md describes the runs and the summary.
"""
