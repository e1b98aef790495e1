"""The shared argument checks accept what they document and name the value otherwise."""

import math

import numpy as np
import pytest

from tsymp_env.checks import ArgumentTypeError, check_bool, check_choice, check_float, check_int


@pytest.mark.parametrize("value", [0, 3, np.int64(3), np.int32(0)])
def test_check_int_accepts_integers_and_returns_int(value):
    out = check_int("n", value, minimum=0)
    assert out == int(value) and type(out) is int


@pytest.mark.parametrize(("kwargs", "value", "error", "match"), [
    ({"minimum": 1}, 0, ValueError, r"^`n_agents` must be an int >= 1, got 0$"),
    ({"minimum": 1}, 2.0, ArgumentTypeError, r"^`n_agents` must be an int >= 1, got 2.0$"),
    ({"minimum": 1}, True, ArgumentTypeError, r"must be an int >= 1, got True$"),
    ({"minimum": 1}, np.bool_(True), ArgumentTypeError, r"must be an int >= 1, got "),
    ({"minimum": 1}, "3", ArgumentTypeError, r"must be an int >= 1, got '3'$"),
    ({"minimum": 0, "maximum": 3}, 4, ValueError, r"must be an int in \[0, 3\], got 4$"),
    ({"maximum": 3}, 4, ValueError, r"must be an int <= 3, got 4$"),
    ({}, None, ArgumentTypeError, r"^`n_agents` must be an int, got None$"),
])
def test_check_int_rejects(kwargs, value, error, match):
    with pytest.raises(error, match=match):
        check_int("n_agents", value, **kwargs)


def test_wrong_type_is_both_type_and_value_error():
    with pytest.raises(TypeError):
        check_int("n", 1.5)
    with pytest.raises(ValueError):
        check_int("n", 1.5)


def test_check_int_unbounded_accepts_negative():
    assert check_int("k", -7) == -7


@pytest.mark.parametrize(("kwargs", "value"), [
    ({}, 1), ({}, -2.5), ({"minimum": 0.0}, 0.0), ({"minimum": 0.0, "exclusive": True}, 1e-9),
    ({"maximum": 1.0}, 1.0), ({"minimum": 0, "maximum": 1}, np.float32(0.5)),
    ({"finite": False}, math.inf), ({"minimum": 0.0, "finite": False}, math.inf),
])
def test_check_float_accepts_and_returns_float(kwargs, value):
    out = check_float("x", value, **kwargs)
    assert type(out) is float and out == float(value)


@pytest.mark.parametrize(("kwargs", "value", "error", "match"), [
    ({"minimum": 0.0, "exclusive": True}, -0.1, ValueError,
     r"^`dt` must be a finite number > 0.0, got -0.1$"),
    ({"minimum": 0.0, "exclusive": True}, 0.0, ValueError, r"must be a finite number > 0.0"),
    ({"minimum": 0.0}, -1, ValueError, r"^`dt` must be a finite number >= 0.0, got -1$"),
    ({"minimum": 0.0}, math.nan, ValueError, r"must be a finite number >= 0.0, got nan$"),
    ({}, math.inf, ValueError, r"^`dt` must be a finite number, got inf$"),
    ({"maximum": 1}, 2.0, ValueError, r"must be a finite number <= 1, got 2.0$"),
    ({"minimum": 0, "maximum": 1}, 2.0, ValueError, r"must be a finite number in \[0, 1\]"),
    ({"minimum": 0, "maximum": 1, "exclusive": True}, 0, ValueError,
     r"must be a finite number in \(0, 1\], got 0$"),
    ({"minimum": 0, "exclusive": True, "finite": False}, 0, ValueError,
     r"^`dt` must be a number > 0, got 0$"),
    ({"finite": False, "minimum": 0}, math.nan, ValueError, r"must be a number >= 0, got nan"),
    ({}, "1", ArgumentTypeError, r"^`dt` must be a number, got '1'$"),
    ({}, True, ArgumentTypeError, r"^`dt` must be a number, got True$"),
    ({}, [1.0], ArgumentTypeError, r"must be a number, got \[1.0\]$"),
])
def test_check_float_rejects(kwargs, value, error, match):
    with pytest.raises(error, match=match):
        check_float("dt", value, **kwargs)


@pytest.mark.parametrize("value", [True, False, np.bool_(True)])
def test_check_bool_accepts(value):
    out = check_bool("flag", value)
    assert type(out) is bool and out == bool(value)


@pytest.mark.parametrize("value", [0, 1, "yes", None])
def test_check_bool_rejects(value):
    with pytest.raises(ArgumentTypeError, match=rf"^`flag` must be a bool, got {value!r}$"):
        check_bool("flag", value)


def test_check_choice_returns_the_value():
    assert check_choice("mode", "shared", ("shared", "independent")) == "shared"
    assert check_choice("m", 2, {1: "a", 2: "b"}) == 2  # a mapping's keys


@pytest.mark.parametrize("value", ["bounce", None, ["shared"], np.zeros(2)])
def test_check_choice_rejects(value):
    with pytest.raises(ValueError, match=r"^`mode` must be one of \['shared', 'independent'\], "
                                         r"got "):
        check_choice("mode", value, ("shared", "independent"))


def test_check_choice_does_not_take_a_bool_for_an_int():
    with pytest.raises(ValueError, match=r"must be one of \[1, 2\], got True"):
        check_choice("n", True, (1, 2))
    with pytest.raises(ValueError, match=r"must be one of \[True\], got 1"):
        check_choice("n", 1, (True,))
