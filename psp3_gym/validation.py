"""Argument checks shared by the whole package: one message format, booleans are not numbers."""

from __future__ import annotations

import math
import numbers

import numpy as np


def _accepted(low: float, high: float, low_open: bool, high_open: bool) -> str:
    """``in [0, 1]``, ``> 0``, ``>= 0`` or ``finite``: the accepted values in words."""
    if math.isinf(high) and math.isinf(low):
        return "finite"
    if math.isinf(high):
        return f"{'>' if low_open else '>='} {low:g}"
    if math.isinf(low):
        return f"{'<' if high_open else '<='} {high:g}"
    return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def number(name: str, value, low: float = -math.inf, high: float = math.inf, *,
           low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float, checked to be a finite real number in the interval from ``low``
    to ``high`` (closed unless ``low_open`` / ``high_open``).

    Raises:
        ValueError: naming ``name`` and the accepted interval; booleans, strings, complex
            numbers and non-finite values are rejected.
    """
    accepted = _accepted(low, high, low_open, high_open)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number{'' if accepted == 'finite' else ' ' + accepted}, "
                         f"got {value!r}")
    value = float(value)
    too_low = value <= low if low_open else value < low
    too_high = value >= high if high_open else value > high
    if not math.isfinite(value) or too_low or too_high:
        raise ValueError(f"{name} must be a finite number{'' if accepted == 'finite' else ' ' + accepted}, "
                         f"got {value!r}")
    return value


def integer(name: str, value, low: int = 0, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]`` (no upper bound when ``high`` is None).

    Raises:
        ValueError: naming ``name`` and the accepted range; booleans and floats are rejected.
    """
    accepted = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    return int(value)


def vector(name: str, value, size: int, low: float = -math.inf, *, low_open: bool = False):
    """``value`` (a number, or ``size`` numbers) as a float array of shape (size,), each entry
    finite and above ``low`` (strictly with ``low_open``): a diagonal gain.

    Raises:
        ValueError: naming ``name``, the accepted shapes and range.
    """
    accepted = _accepted(low, math.inf, low_open, False)
    array = np.asarray(value) if not isinstance(value, bool) else np.asarray(value, dtype=object)
    if array.dtype.kind not in "iuf" or array.shape not in ((), (size,)):
        raise ValueError(f"{name} must be a number or {size} numbers {accepted}, got {value!r}")
    array = np.broadcast_to(array.astype(np.float64), (size,)).copy()
    bad = ~np.isfinite(array) | ((array <= low) if low_open else (array < low))
    if bad.any():
        raise ValueError(f"{name} must be a number or {size} numbers {accepted}, got {value!r}")
    return array
