"""The `Plan` type, its typed metadata `PlanMeta` and the ``plan.npz`` file (no pickle).

A plan file holds exactly the arrays ``times`` (K,), ``positions``,
``velocities``, ``controls`` (K, M, dim; u = B^T p), ``costates`` (K, M, 2 dim;
per drone the position then the velocity block of p) and ``meta``: a 0-d string
array of JSON, the fields of :class:`PlanMeta` that are set (a field that is None
is left out): ``format`` ("tsymp-plan"), ``schema_version`` (1), the full
``scenario`` in the scenario-file format, ``planner``, ``config``, ``preset``,
``metrics``, ``margin`` (the radius inflation the plan was computed with), ``eps``
and ``l`` (the final penalty of a network planner), ``seed``,
``warmup_velocities`` and ``rounds`` (the IPOPT baseline's lazy-constraint rounds).

A TSympOCNet plan may also carry its network's parameters as plain arrays named
``params.K``, ``params.b``, ``params.mlp.weights.i``, ``params.mlp.biases.i``
(``save_plan(plan, path, params=...)``; :func:`load_plan_params` reads them), so that a
re-planner can warm-start from a saved plan. :func:`load_plan` ignores them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from tsymp_env.atomic_io import write_npz
from tsymp_env.scenario import Scenario

__all__ = ["METRIC_KEYS", "PLAN_FORMAT", "PLAN_SCHEMA_VERSION", "Plan", "PlanMeta", "load_plan",
           "load_plan_params", "save_plan", "validate_plan"]

PLAN_FORMAT = "tsymp-plan"
PLAN_SCHEMA_VERSION = 1
_ARRAYS = ("times", "positions", "velocities", "controls", "costates")

# The names of `PlanMeta.metrics` that tools read, written down once: the scores of
# `tsymp_env.metrics.trajectory_metrics`, the run data of the planners, the IPOPT
# baseline's solver report and a verified pipeline's verdict and attempts.
# `PlanMeta.metric` refuses any other name.
METRIC_KEYS = (
    "cost", "cost_true", "cost_control", "cost_costate", "min_pair_clearance",
    "min_obstacle_clearance", "min_wall_clearance", "min_clearance", "collision_steps",
    "terminal_error", "terminal_velocity_error", "start_error", "start_velocity_error",
    "kinematic_error", "hamiltonian_residual", "runtime_s", "iterations", "steps", "seed",
    "status", "converged", "rounds", "lazy_constraints", "feasible", "attempts",
    "verification", "flight",
)


def _optional_number(name: str, value: Any, *, positive: bool) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"`meta.{name}` must be a number or None, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or (value <= 0 if positive else value < 0):
        raise ValueError(f"`meta.{name}` must be a finite number {'>' if positive else '>='} 0 "
                         f"or None, got {value!r}")
    return value


def _optional(name: str, value: Any, kind: type | tuple[type, ...], what: str) -> None:
    if value is not None and not isinstance(value, kind):
        raise TypeError(f"`meta.{name}` must be {what} or None, got {type(value).__name__}")


@dataclass(frozen=True, kw_only=True)
class PlanMeta:
    """What a plan records besides its arrays; saved as the JSON of ``plan.npz``.

    A field a planner does not set is None (and left out of the file).

    Args:
        scenario: The scenario in the scenario-file format (see :attr:`Plan.scenario`).
        planner: The method that made the plan ("tsympocnet", "pinn", "ipopt", ...).
        metrics: Scores and run data (the ``metrics.json`` payload; names in
            :data:`METRIC_KEYS`, read them with :meth:`metric`).
        config: The planner's full configuration as a dict.
        preset: The named preset of a network planner's config, if it was one.
        margin: The radius inflation >= 0 the plan was computed with.
        seed: The PRNG seed.
        eps: Final penalty weight eps of a network planner's schedule (> 0).
        l: Final penalty length l of a network planner's schedule (> 0).
        warmup_velocities: Velocities of the warm-up stage (nested lists).
        rounds: The IPOPT baseline's lazy-constraint rounds, one dict each.
        format: Always ``PLAN_FORMAT``.
        schema_version: Always ``PLAN_SCHEMA_VERSION``.

    Raises:
        ValueError: On a wrong format or version, or a negative or non-finite number.
        TypeError: On a field of the wrong type.
    """

    scenario: dict[str, Any]
    planner: str | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    config: dict[str, Any] | None = None
    preset: str | None = None
    margin: float | None = None
    seed: int | None = None
    eps: float | None = None
    l: float | None = None
    warmup_velocities: list[Any] | None = None
    rounds: list[dict[str, Any]] | None = None
    format: str = PLAN_FORMAT
    schema_version: int = PLAN_SCHEMA_VERSION

    def __post_init__(self) -> None:
        if self.format != PLAN_FORMAT:
            raise ValueError(f"`meta.format` must be {PLAN_FORMAT!r}, got {self.format!r}")
        if isinstance(self.schema_version, bool) or self.schema_version != PLAN_SCHEMA_VERSION:
            raise ValueError(f"`meta.schema_version` must be {PLAN_SCHEMA_VERSION}, got "
                             f"{self.schema_version!r}")
        if not isinstance(self.scenario, dict):
            raise TypeError(f"`meta.scenario` must be a dict in the scenario-file format, got "
                            f"{type(self.scenario).__name__}")
        if not isinstance(self.metrics, dict):
            raise TypeError(f"`meta.metrics` must be a dict, got {type(self.metrics).__name__}")
        _optional("planner", self.planner, str, "a str")
        _optional("preset", self.preset, str, "a str")
        _optional("config", self.config, dict, "a dict")
        _optional("warmup_velocities", self.warmup_velocities, list, "a list")
        _optional("rounds", self.rounds, list, "a list")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(
                self.seed, (int, np.integer)) or self.seed < 0):
            raise ValueError(f"`meta.seed` must be an int >= 0 or None, got {self.seed!r}")
        # Shallow copies: a plan's metadata does not change when its source dicts do.
        values = {"metrics": dict(self.metrics),
                  "seed": None if self.seed is None else int(self.seed),
                  "margin": _optional_number("margin", self.margin, positive=False),
                  "eps": _optional_number("eps", self.eps, positive=True),
                  "l": _optional_number("l", self.l, positive=True)}
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def replace(self, **changes: Any) -> PlanMeta:
        """A copy with `changes` (validated again)."""
        return dataclasses.replace(self, **changes)

    def metric(self, name: str, default: Any = None) -> Any:
        """``metrics[name]``, or `default` if the planner did not record it.

        Raises:
            ValueError: If `name` is not one of :data:`METRIC_KEYS`.
        """
        if name not in METRIC_KEYS:
            raise ValueError(f"unknown metric {name!r}; known are {list(METRIC_KEYS)}")
        return self.metrics.get(name, default)

    def to_dict(self) -> dict[str, Any]:
        """The JSON layout of ``plan.npz`` (fields that are None left out)."""
        return {f.name: getattr(self, f.name) for f in _FIELDS if getattr(self, f.name) is not None}

    @classmethod
    def from_dict(cls, data: Any, source: str = "meta") -> PlanMeta:
        """Reads the JSON layout of ``plan.npz`` (schema version 1).

        Raises:
            ValueError: If `data` is not a dict of known fields with valid values; the
                message names `source` and the problem.
        """
        if not isinstance(data, dict):
            raise _fail(source, f"`meta` must be a dict, got {type(data).__name__}")
        names = [f.name for f in _FIELDS]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise _fail(source, f"unknown `meta` fields {unknown}; allowed are {names}")
        if "scenario" not in data:
            raise _fail(source, "`meta.scenario` is missing")
        values = {k: v for k, v in data.items() if v is not None}
        values.setdefault("format", None)
        values.setdefault("schema_version", None)
        try:
            return cls(**values)
        except (TypeError, ValueError) as err:
            raise _fail(source, str(err)) from err


_FIELDS = (*(f for f in dataclasses.fields(PlanMeta) if f.name in ("format", "schema_version")),
           *(f for f in dataclasses.fields(PlanMeta) if f.name not in ("format",
                                                                        "schema_version")))


class Plan(NamedTuple):
    """An open-loop plan on a time grid.

    Attributes:
        times: Shape (K,), from 0 to T.
        positions: Shape (K, n_agents, dim).
        velocities: Shape (K, n_agents, dim).
        controls: u = B^T p, shape (K, n_agents, dim).
        costates: Shape (K, n_agents, 2 dim).
        meta: The :class:`PlanMeta` (scenario, planner, config, metrics, ...).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    costates: np.ndarray
    meta: PlanMeta

    @property
    def scenario(self) -> Scenario:
        """The scenario this plan solves."""
        return Scenario.from_dict(self.meta.scenario, source="plan meta")

    @property
    def margin(self) -> float:
        """The safety margin the drones' radius was inflated by when planning (0 if unset)."""
        return 0.0 if self.meta.margin is None else self.meta.margin


def _fail(source: str, message: str) -> ValueError:
    return ValueError(f"{source}: not a valid tsymp plan: {message}")


def _open_npz(path: str) -> Any:
    """`np.load` of a plan file without pickles (ValueError naming the file on failure)."""
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise _fail(path, f"cannot read as .npz: {err}") from err


def validate_plan(plan: Plan, source: str = "plan") -> Plan:
    """Checks meta, shapes and finiteness; returns the plan with float64 arrays.

    A `meta` given as a dict in the file's JSON layout is read with
    :meth:`PlanMeta.from_dict`.
    """
    meta = plan.meta
    if isinstance(meta, dict):
        meta = PlanMeta.from_dict(meta, source)
    elif not isinstance(meta, PlanMeta):
        raise _fail(source, f"`meta` must be a PlanMeta, got {type(meta).__name__}")
    try:
        scenario = Scenario.from_dict(meta.scenario, source="meta.scenario")
    except (TypeError, ValueError) as err:
        raise _fail(source, str(err)) from err
    arrays = {k: np.asarray(getattr(plan, k), dtype=np.float64) for k in _ARRAYS}
    t = arrays["times"]
    k, m, d = t.shape[0] if t.ndim == 1 else -1, scenario.n_agents, scenario.dim
    expected = {"times": (k,), "positions": (k, m, d), "velocities": (k, m, d),
                "controls": (k, m, d), "costates": (k, m, 2 * d)}
    if t.ndim != 1 or k < 2:
        raise _fail(source, f"`times` must have shape (K,) with K >= 2, got {t.shape}")
    for key, shape in expected.items():
        if arrays[key].shape != shape:
            raise _fail(source, f"`{key}` must have shape {shape}, got {arrays[key].shape}")
        if not np.all(np.isfinite(arrays[key])):
            raise _fail(source, f"`{key}` holds non-finite values")
    if np.any(np.diff(t) <= 0) or abs(t[0]) > 1e-9 or abs(t[-1] - scenario.horizon) > 1e-6:
        raise _fail(source, f"`times` must increase strictly from 0 to T = {scenario.horizon}, "
                            f"got [{t[0]}, ..., {t[-1]}]")
    return Plan(**arrays, meta=meta)


def save_plan(plan: Plan, path: str | os.PathLike[str], *, params: Any = None) -> None:
    """Validates `plan` and writes it to `path` (``.npz``, atomically, no pickle).

    Args:
        plan: The plan.
        path: The ``.npz`` file.
        params: A TSympOCNet's network parameters to store with it (None: none).

    Raises:
        TypeError: If `params` is not a TSympOCNet's parameters.
    """
    from planners.tsympocnet.checkpoint import params_to_arrays

    plan = validate_plan(plan, os.fspath(path))
    extra = {} if params is None else params_to_arrays(params)
    write_npz(path, meta=np.array(json.dumps(plan.meta.to_dict())),
              **{k: getattr(plan, k) for k in _ARRAYS}, **extra)


def load_plan_params(path: str | os.PathLike[str]) -> Any:
    """The network parameters stored in a ``plan.npz``, or None if it holds none.

    Raises:
        ValueError: If the file cannot be read or its ``params.*`` arrays do not form a
            TSympOCNet's parameters.
    """
    from planners.tsympocnet.checkpoint import PARAMS_PREFIX, params_from_arrays

    path = os.fspath(path)
    data = _open_npz(path)
    with data:
        names = [k for k in data.files if k.startswith(PARAMS_PREFIX)]
        if not names:
            return None
        try:
            arrays = {k: data[k] for k in names}
        except ValueError as err:
            raise _fail(path, "a `params.*` entry is an object array (pickled data is not "
                              "loaded)") from err
    return params_from_arrays(arrays, path)


def load_plan(path: str | os.PathLike[str]) -> Plan:
    """Reads and validates a ``plan.npz``.

    Raises:
        ValueError: If a key is missing or extra, the meta is not the tsymp-plan
            format of a known version, or an array has a wrong shape or non-finite
            values. The message names the file and the problem.
    """
    path = os.fspath(path)
    data = _open_npz(path)
    with data:
        keys = {k for k in data.files if not k.startswith("params.")}  # load_plan_params's
        if keys != {*_ARRAYS, "meta"}:
            raise _fail(path, f"keys must be {sorted({*_ARRAYS, 'meta'})}, got {sorted(keys)}")
        arrays = {}
        for key in ("meta", *_ARRAYS):
            try:
                arrays[key] = data[key]
            except ValueError as err:  # an object array: np.load never unpickles
                raise _fail(path, f"`{key}` is an object array (pickled data is not loaded); "
                                  "a plan holds numeric arrays and a JSON string") from err
        meta_arr = arrays.pop("meta")
        if meta_arr.shape != () or meta_arr.dtype.kind != "U":
            raise _fail(path, "`meta` must be a 0-d string array of JSON")
        try:
            meta = json.loads(str(meta_arr))
        except json.JSONDecodeError as err:
            raise _fail(path, f"`meta` is not valid JSON: {err}") from err
        plan = Plan(**arrays, meta=PlanMeta.from_dict(meta, path))
    return validate_plan(plan, path)
