"""The state observers of Sec. 3.2-3.3 and 4.2, and the baselines they are held against.

* ``smo``: the sliding-mode observer; ``sto``: the self-tuning fuzzy sliding-mode observer;
  ``sliding``: the channel step they share (Eqs. 3-17a / 3-24a, 4-21a); ``common``: the state
  vector, the measurement policy, sat().
* ``nominal_models``: the nominal models fhat of their rate channels (Eq. 4-20).
* ``heading_reference``: the measured yaw angle, the gyro's rate integrated from the initial heading.
* ``baselines``: what a control engineer would use instead (Kalman filter, alpha-beta, Levant's
  differentiator, finite differences, the receiver's own velocity), in the same interface.

Each observer is a pure step, one tick at a time (docs/observers.md).
"""

from common.compiled import install as _choose_compiled_or_pure

_choose_compiled_or_pure()  # before any module of the packages is imported (common/compiled.py)
