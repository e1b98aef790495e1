"""The `Plan` type and the ``plan.npz`` file (no pickle).

A plan file holds exactly the arrays ``times`` (K,), ``positions``,
``velocities``, ``controls`` (K, M, dim; u = B^T p), ``costates`` (K, M, 2 dim;
per drone the position then the velocity block of p) and ``meta``: a 0-d string
array of JSON with ``format`` ("tsymp-plan"), ``schema_version`` (1), the full
``scenario`` in the scenario-file format, ``planner``, ``config`` and ``metrics``
(optionally ``margin``, the radius inflation the plan was computed with).
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any, NamedTuple

import numpy as np

from tsymp_env.scenario import Scenario

__all__ = ["PLAN_FORMAT", "PLAN_SCHEMA_VERSION", "Plan", "load_plan", "save_plan"]

PLAN_FORMAT = "tsymp-plan"
PLAN_SCHEMA_VERSION = 1
_ARRAYS = ("times", "positions", "velocities", "controls", "costates")


class Plan(NamedTuple):
    """An open-loop plan on a time grid.

    Attributes:
        times: Shape (K,), from 0 to T.
        positions: Shape (K, n_agents, dim).
        velocities: Shape (K, n_agents, dim).
        controls: u = B^T p, shape (K, n_agents, dim).
        costates: Shape (K, n_agents, 2 dim).
        meta: JSON-serialisable dict (format, schema_version, scenario, planner, config,
            metrics, ...).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray
    costates: np.ndarray
    meta: dict[str, Any]

    @property
    def scenario(self) -> Scenario:
        """The scenario this plan solves."""
        return Scenario.from_dict(self.meta["scenario"], source="plan meta")

    @property
    def margin(self) -> float:
        """The safety margin the drones' radius was inflated by when planning."""
        return float(self.meta.get("margin", 0.0))


def _fail(source: str, message: str) -> ValueError:
    return ValueError(f"{source}: not a valid tsymp plan: {message}")


def validate_plan(plan: Plan, source: str = "plan") -> Plan:
    """Checks format, version, shapes and finiteness; returns the plan with float64 arrays."""
    meta = plan.meta
    if not isinstance(meta, dict):
        raise _fail(source, f"`meta` must be a dict, got {type(meta).__name__}")
    if meta.get("format") != PLAN_FORMAT:
        raise _fail(source, f"`meta.format` must be {PLAN_FORMAT!r}, got {meta.get('format')!r}")
    if meta.get("schema_version") != PLAN_SCHEMA_VERSION:
        raise _fail(source, f"`meta.schema_version` must be {PLAN_SCHEMA_VERSION}, got "
                            f"{meta.get('schema_version')!r}")
    if "scenario" not in meta:
        raise _fail(source, "`meta.scenario` is missing")
    try:
        scenario = Scenario.from_dict(meta["scenario"], source="meta.scenario")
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


def save_plan(plan: Plan, path: str | os.PathLike[str]) -> None:
    """Validates `plan` and writes it to `path` (``.npz``, atomically, no pickle)."""
    plan = validate_plan(plan, os.fspath(path))
    path = os.fspath(path)
    tmp = path + ".tmp.npz"
    np.savez(tmp, allow_pickle=False, meta=np.array(json.dumps(plan.meta)),
             **{k: getattr(plan, k) for k in _ARRAYS})
    os.replace(tmp, path)


def load_plan(path: str | os.PathLike[str]) -> Plan:
    """Reads and validates a ``plan.npz``.

    Raises:
        ValueError: If a key is missing or extra, the meta is not the tsymp-plan
            format of a known version, or an array has a wrong shape or non-finite
            values. The message names the file and the problem.
    """
    path = os.fspath(path)
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise _fail(path, f"cannot read as .npz: {err}") from err
    with data:
        keys = set(data.files)
        if keys != {*_ARRAYS, "meta"}:
            raise _fail(path, f"keys must be {sorted({*_ARRAYS, 'meta'})}, got {sorted(keys)}")
        meta_arr = data["meta"]
        if meta_arr.shape != () or meta_arr.dtype.kind != "U":
            raise _fail(path, "`meta` must be a 0-d string array of JSON")
        try:
            meta = json.loads(str(meta_arr))
        except json.JSONDecodeError as err:
            raise _fail(path, f"`meta` is not valid JSON: {err}") from err
        plan = Plan(**{k: data[k] for k in _ARRAYS}, meta=meta)
    return validate_plan(plan, path)
