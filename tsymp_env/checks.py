"""Argument checks shared by the environment, the planners and the benchmarks.

Each helper validates one user-supplied value eagerly, in Python, and returns it
normalised (``int``, ``float``, ``bool``); a bad value raises an error whose message
names the parameter, the value received and what is allowed, in one house form::

    `n_agents` must be an int >= 1, got 0
    `dt` must be a finite number > 0.0, got -0.1
    `on_collision` must be one of ['continue', 'terminate'], got 'bounce'

A value of the wrong type raises :class:`ArgumentTypeError`, a ``TypeError`` that is
also a ``ValueError``: callers that caught ``ValueError`` for a non-integer count keep
working, and new code can catch ``TypeError`` as the house style asks.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["ArgumentTypeError", "check_bool", "check_choice", "check_float", "check_int"]


class ArgumentTypeError(TypeError, ValueError):
    """A user argument of the wrong type (both a ``TypeError`` and a ``ValueError``)."""


def _bounds(minimum: Any, maximum: Any, exclusive: bool) -> str:
    """`` >= 1``, `` > 0.0``, `` in [0, 1]`` or ``(0, 1]``; empty without bounds."""
    if minimum is not None and maximum is not None:
        return f" in {'(' if exclusive else '['}{minimum}, {maximum}]"
    if minimum is not None:
        return f" {'>' if exclusive else '>='} {minimum}"
    if maximum is not None:
        return f" <= {maximum}"
    return ""


def check_int(name: str, value: Any, *, minimum: int | None = None,
              maximum: int | None = None) -> int:
    """Returns `value` as an ``int``; it must be an integer (not a bool) in the bounds.

    Args:
        name: The parameter's name, as the user spells it.
        value: The value received; Python and NumPy integers are accepted.
        minimum: Smallest allowed value (inclusive), or None for no lower bound.
        maximum: Largest allowed value (inclusive), or None for no upper bound.

    Raises:
        ArgumentTypeError: If `value` is not an integer (bools and floats included).
        ValueError: If `value` lies outside the bounds.
    """
    allowed = f"an int{_bounds(minimum, maximum, False)}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ArgumentTypeError(f"`{name}` must be {allowed}, got {value!r}")
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise ValueError(f"`{name}` must be {allowed}, got {value!r}")
    return int(value)


def check_float(name: str, value: Any, *, minimum: float | None = None,
                maximum: float | None = None, exclusive: bool = False,
                finite: bool = True) -> float:
    """Returns `value` as a ``float``; it must be a real number (not a bool) in the bounds.

    Args:
        name: The parameter's name, as the user spells it.
        value: The value received; Python and NumPy integers and floats are accepted.
        minimum: Smallest allowed value, or None for no lower bound.
        maximum: Largest allowed value (inclusive), or None for no upper bound.
        exclusive: Whether `minimum` itself is excluded (``> minimum``).
        finite: Whether NaN and infinities are rejected. With ``finite=False`` NaN
            still fails any bound, and an infinity passes the bound it lies beyond.

    Raises:
        ArgumentTypeError: If `value` is not a real number.
        ValueError: If `value` is not finite (when required) or lies outside the bounds.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)):
        raise ArgumentTypeError(f"`{name}` must be a number, got {value!r}")
    number = float(value)
    allowed = f"{'a finite number' if finite else 'a number'}{_bounds(minimum, maximum, exclusive)}"
    ok = not (finite and not math.isfinite(number))
    if minimum is not None:
        ok = ok and (number > minimum if exclusive else number >= minimum)
    if maximum is not None:
        ok = ok and number <= maximum
    if not ok:
        raise ValueError(f"`{name}` must be {allowed}, got {value!r}")
    return number


def check_bool(name: str, value: Any) -> bool:
    """Returns `value` as a ``bool``; it must be a Python or NumPy bool (not 0 or 1).

    Raises:
        ArgumentTypeError: If `value` is not a bool.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise ArgumentTypeError(f"`{name}` must be a bool, got {value!r}")
    return bool(value)


def check_choice(name: str, value: Any, allowed: Iterable[Any]) -> Any:
    """Returns `value` unchanged if it is one of `allowed` (listed in the given order).

    Args:
        name: The parameter's name, as the user spells it.
        value: The value received.
        allowed: The allowed values (a tuple, a list, or a mapping's keys); pass
            ``sorted(...)`` for an alphabetical message.

    Raises:
        ValueError: If `value` is not one of `allowed` (an unhashable value included).
    """
    options = list(allowed)
    try:
        found = any(bool(value == option) and isinstance(value, bool) == isinstance(option, bool)
                    for option in options)
    except (TypeError, ValueError):  # an array compared with a string, and the like
        found = False
    if not found:
        raise ValueError(f"`{name}` must be one of {options}, got {value!r}")
    return value
