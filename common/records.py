"""``Record``: the base of the immutable value types the core and the simulator build every tick.

A record means what ``@dataclass(frozen=True, slots=True)`` means: fields set once by the
constructor, compared and hashed by value, never assigned afterwards.  It is written as a plain
class because of what mypyc makes of each (``common.compiled``):

* a dataclass compiled by mypyc keeps the ``__init__`` that ``dataclasses`` writes, which runs in
  the interpreter: 1.1 us for 25 fields, against 55 ns for a class's own ``__init__`` (microbench
  on this machine); a frozen one costs more again (``object.__setattr__`` per field);
* a class that a decorator of its own builds (``@record`` was one) is not even a native class:
  each attribute read is a dictionary lookup.

Measured with callgrind (instructions per tick, ticks 500-2500 of ``hil sim --headless --seed 1
--sea-state 2 --no-log``): 286 k with the records as decorated dataclasses, 239 k as classes of
this base; a replay of a 60 s log (ticks 1000-6000), 327 k and 276 k.

How a record is written::

    class ServoCommand(Record):
        _fields = ("throttle_volts", "steering_volts")
        throttle_volts: Final[float]
        steering_volts: Final[float]

        def __init__(self, throttle_volts: float, steering_volts: float) -> None:
            self.throttle_volts = throttle_volts
            self.steering_volts = steering_volts

* ``Final`` makes mypy refuse any assignment outside ``__init__``; compiled, the attribute is
  read-only (an assignment raises ``AttributeError``).
* ``_fields`` names the fields, in the constructor's order: ``Record`` compares, hashes and
  shows a record by them, and ``replace`` copies one with some fields changed.  ``tests/test_records.py`` checks each record's ``_fields`` against
  its declared attributes and its constructor.

Configuration and the types built rarely (events, transitions, fits) stay
``@dataclass(frozen=True, slots=True)``.
"""

from __future__ import annotations

from typing import Any, ClassVar, Final, TypeVar

from mypy_extensions import mypyc_attr

_R = TypeVar("_R", bound="Record")
_NAN: Final = object()  # a NaN field's stand-in when records are compared and hashed


@mypyc_attr(allow_interpreted_subclasses=True)  # the records of modules not compiled (supervisor.arm_control)
class Record:
    """Compared, hashed and shown by the fields ``_fields`` names.  A NaN field equals a NaN field
    (a compiled record holds a float unboxed, so the identity a dataclass's tuple comparison
    relies on is not kept)."""

    _fields: ClassVar[tuple[str, ...]] = ()

    def _values(self) -> tuple[Any, ...]:
        values = []
        for name in self._fields:
            value = getattr(self, name)
            values.append(_NAN if isinstance(value, float) and value != value else value)
        return tuple(values)

    def replace(self: _R, **changes: Any) -> _R:
        """A copy with ``changes`` (field: value), as ``dataclasses.replace`` makes one."""
        unknown = set(changes) - set(self._fields)
        if unknown:
            raise TypeError(f"{type(self).__name__} has no field {', '.join(sorted(unknown))}")
        return type(self)(**{name: changes[name] if name in changes else getattr(self, name)
                             for name in self._fields})

    def __eq__(self, other: object) -> bool:
        """Equal to a record of the same type with equal fields; to nothing else."""
        return type(other) is type(self) and isinstance(other, Record) and self._values() == other._values()

    def __ne__(self, other: object) -> bool:
        return not self.__eq__(other)

    def __hash__(self) -> int:
        return hash(self._values())

    def __repr__(self) -> str:
        values = ", ".join(f"{name}={getattr(self, name)!r}" for name in self._fields)
        return f"{type(self).__name__}({values})"
