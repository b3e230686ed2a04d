"""Values compared as values, NaN equal to NaN: for tests that compare decoded samples.

Python's ``==`` on tuples, lists and dataclasses finds two NaNs equal only when they are the same
float object.  A compiled module (``common.compiled``) boxes a float anew each time it hands one
out, so a GpsFix with no projection (x = y = NaN) would not equal itself read twice.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

NAN = "NaN"


def same_values(value: Any) -> Any:
    """``value`` with each NaN float as ``NAN`` and each dataclass as (its type, its fields), through
    lists, tuples and dicts: ``same_values(a) == same_values(b)`` compares them as values."""
    if isinstance(value, float):
        return NAN if math.isnan(value) else value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value), tuple(same_values(getattr(value, f.name)) for f in dataclasses.fields(value)))
    if isinstance(value, (list, tuple)):
        return type(value)(same_values(v) for v in value)
    if isinstance(value, dict):
        return {k: same_values(v) for k, v in value.items()}
    return value
