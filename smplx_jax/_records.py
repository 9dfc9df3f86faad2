"""Checks of the library's configuration records (frozen dataclasses): every field's type, finiteness and range.

A record calls :func:`check_record` from ``__post_init__`` with the ranges of its fields that have one; a field of
type ``float`` is then a finite real number (``int`` accepted, ``bool`` not) in its range (default: >= 0), ``int`` a
whole number (``bool`` not) in its range (default: >= 0), ``bool`` a bool, ``str`` a string, and ``tuple[...]``
fields tuples of such numbers. The error names the record, the field, the value seen and what was expected.
Sits beside the floors and imports nothing of smplx_jax.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

Range = tuple[float | None, float | None]
"""(low, high), inclusive; None: unbounded on that side."""
NON_NEGATIVE: Range = (0.0, None)


def _number(value: Any, integer: bool) -> bool:
    if isinstance(value, bool):
        return False
    if integer:
        return isinstance(value, int) or (hasattr(value, "dtype") and getattr(value, "ndim", 1) == 0
                                          and str(value.dtype).startswith(("int", "uint")))
    return isinstance(value, (int, float)) or (hasattr(value, "dtype") and getattr(value, "ndim", 1) == 0
                                               and str(value.dtype).startswith(("float", "int", "uint")))


def _expected(kind: str, bounds: Range) -> str:
    low, high = bounds
    span = ("" if low is None and high is None else f" >= {low:g}" if high is None
            else f" <= {high:g}" if low is None else f" in {low:g}..{high:g}")
    return f"a finite {'whole number' if kind == 'int' else 'number'}{span}"


def check_value(record: str, name: str, value: Any, kind: str, bounds: Range = NON_NEGATIVE) -> None:
    """Raise TypeError or ValueError unless ``value`` is of ``kind`` ("float", "int", "bool", "str") in ``bounds``."""
    where = f"{record}.{name}"
    if kind == "bool":
        if not isinstance(value, bool):
            raise TypeError(f"{where}: {value!r} ({type(value).__name__}) found, expected True or False")
        return
    if kind == "str":
        if not isinstance(value, str):
            raise TypeError(f"{where}: {value!r} ({type(value).__name__}) found, expected a string")
        return
    if not _number(value, kind == "int"):
        raise TypeError(f"{where}: {value!r} ({type(value).__name__}) found, expected {_expected(kind, bounds)}")
    number = float(value)
    low, high = bounds
    if not math.isfinite(number) or (low is not None and number < low) or (high is not None and number > high):
        raise ValueError(f"{where}: {value!r} found, expected {_expected(kind, bounds)}")


def check_record(record: Any, ranges: dict[str, Range] | None = None, optional: tuple[str, ...] = ()) -> None:
    """Check every field of a dataclass instance by its annotation (module docstring).

    Args:
        record: the dataclass instance.
        ranges: per field, its (low, high) when not the default >= 0.
        optional: fields that may also be None.
    """
    ranges = ranges or {}
    cls = type(record).__name__
    for field in dataclasses.fields(record):
        value = getattr(record, field.name)
        if field.name in optional and value is None:
            continue
        annotation = str(field.type).replace(" | None", "")
        bounds = ranges.get(field.name, NON_NEGATIVE)
        if annotation in ("float", "int", "bool", "str"):
            check_value(cls, field.name, value, annotation, bounds)
        elif annotation.startswith("tuple["):
            kind = "int" if annotation.startswith("tuple[int") else "float"
            if not isinstance(value, (tuple, list)):
                raise TypeError(f"{cls}.{field.name}: {value!r} ({type(value).__name__}) found, expected a tuple "
                                f"of numbers")
            for i, item in enumerate(value):
                check_value(cls, f"{field.name}[{i}]", item, kind, bounds)


def check_arguments(function: str, **arguments: tuple) -> None:
    """TypeError naming the argument, the type found and the one expected, for ``name=(value, types, wanted)``."""
    for name, (value, types, wanted) in arguments.items():
        if not isinstance(value, types):
            raise TypeError(f"{function}(): argument {name!r} is a {type(value).__name__}, expected {wanted}")
