"""`EnvOptions`: every setting of the drone-swarm environment, declared and validated once.

The PettingZoo env (:class:`~tsymp_env.env.DroneSwarmEnv`), its Gymnasium view
(:class:`~tsymp_env.gym_env.DroneSwarmGymEnv`), the batched core
(:class:`~tsymp_env.batch.BatchedDroneSwarm`), the pure core
(:class:`~tsymp_env.core.SwarmCore`) and the stable-baselines3 adapters all read this
one frozen type. Their keyword arguments are its fields::

    DroneSwarmEnv("maze", dt=0.05, action_noise=0.1)
    DroneSwarmEnv("maze", options=EnvOptions(dt=0.05, action_noise=0.1))   # the same

The settings that need the scenario (the default step T / 200, whether `dt` divides the
horizon, the length of `wind`) are resolved by :meth:`EnvOptions.step_length`,
:meth:`EnvOptions.wind_vector` and :meth:`EnvOptions.episode_steps`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tsymp_env.checks import check_choice, check_float, check_int

__all__ = ["DEFAULT_STEPS_PER_HORIZON", "ON_COLLISION", "RENDER_MODES", "EnvOptions",
           "resolve_options", "steps_to_horizon"]

#: Steps per horizon when `dt` is not given (dt = T / 200).
DEFAULT_STEPS_PER_HORIZON = 200
#: What a collision does: nothing but the penalty, or the drone leaves the episode.
ON_COLLISION = ("continue", "terminate")
#: Render modes of the PettingZoo env and the Gymnasium view.
RENDER_MODES = ("human", "rgb_array")


@dataclass(frozen=True, kw_only=True)
class EnvOptions:
    """Settings of the drone-swarm environment (reward weights, step, disturbances, ...).

    Args:
        dt: Step length; None for T / 200. Must divide the scenario's horizon T.
        n_substeps: RK4 substeps per step, >= 1.
        render_mode: None, ``"human"`` or ``"rgb_array"``.
        on_collision: ``"continue"`` (penalty only) or ``"terminate"`` (the drone leaves).
        action_noise: Standard deviation of the Gaussian noise added to each applied
            acceleration component per step (physical units), >= 0.
        wind: Constant acceleration added to every drone, shape (dim,), or None for zero;
            stored as a tuple of floats.
        start_jitter: Radius of the uniform perturbation of each start position, >= 0.
        neighbours: K, the nearest drones in each observation, >= 0.
        max_steps: Steps per episode, >= 1; None for T / dt (the episode ends at t = T).
        control_weight: Weight of the running cost in the reward, >= 0.
        collision_penalty: Penalty per step in collision, >= 0.
        terminal_position_weight: Weight of |w - g|^2 at a drone's last step, >= 0.
        terminal_velocity_weight: Weight of |v - v_g|^2 at a drone's last step, >= 0.
        events: Events added to the scenario's own (:mod:`tsymp_env.events`: `AddObstacle`,
            `SetGoal`, `Disable`, or their JSON objects); stored as a tuple of events.
        random_obstacles: Pop-up circles drawn at every reset, on or near a drone's
            straight start-goal path ahead of it, >= 0.
        random_goal_changes: Goal changes to free points of the room drawn at every
            reset, >= 0.
        random_failures: Distinct drones disabled at random times drawn at every reset,
            >= 0 (at most the number of drones).
        random_event_window: (first, last) fraction of the horizon T in which random
            events fire, 0 <= first <= last <= 1.
        random_obstacle_radius: Radius of the pop-up circles; None for 3 drone radii.

    Raises:
        TypeError: A value of the wrong type (a bool or a string for a number, ...).
        ValueError: A value outside what is allowed; the message names the parameter,
            the value and what is allowed.
    """

    dt: float | None = None
    n_substeps: int = 1
    render_mode: str | None = None
    on_collision: str = "continue"
    action_noise: float = 0.0
    wind: tuple[float, ...] | None = None
    start_jitter: float = 0.0
    neighbours: int = 4
    max_steps: int | None = None
    control_weight: float = 1.0
    collision_penalty: float = 1.0
    terminal_position_weight: float = 10.0
    terminal_velocity_weight: float = 1.0
    events: tuple[Any, ...] = ()
    random_obstacles: int = 0
    random_goal_changes: int = 0
    random_failures: int = 0
    random_event_window: tuple[float, float] = (0.25, 0.75)
    random_obstacle_radius: float | None = None

    def __post_init__(self) -> None:
        def normalise(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if self.dt is not None:
            normalise("dt", check_float("dt", self.dt, minimum=0.0, exclusive=True))
        normalise("n_substeps", check_int("n_substeps", self.n_substeps, minimum=1))
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(f"`render_mode` must be None or one of {list(RENDER_MODES)}, "
                             f"got {self.render_mode!r}")
        check_choice("on_collision", self.on_collision, ON_COLLISION)
        for name in ("action_noise", "start_jitter", "control_weight", "collision_penalty",
                     "terminal_position_weight", "terminal_velocity_weight"):
            normalise(name, check_float(name, getattr(self, name), minimum=0.0))
        if self.wind is not None:
            normalise("wind", _wind_tuple(self.wind))
        normalise("neighbours", check_int("neighbours", self.neighbours, minimum=0))
        if self.max_steps is not None:
            normalise("max_steps", check_int("max_steps", self.max_steps, minimum=1))
        from tsymp_env.events import events_from_list  # events build on the scenario

        if isinstance(self.events, (str, bytes, dict)) or not hasattr(self.events, "__iter__"):
            raise TypeError(f"`events` must be a sequence of events, got {self.events!r}")
        normalise("events", events_from_list(list(self.events)))
        for name in ("random_obstacles", "random_goal_changes", "random_failures"):
            normalise(name, check_int(name, getattr(self, name), minimum=0))
        normalise("random_event_window", _window(self.random_event_window))
        if self.random_obstacle_radius is not None:
            normalise("random_obstacle_radius",
                      check_float("random_obstacle_radius", self.random_obstacle_radius,
                                  minimum=0.0, exclusive=True))

    @property
    def terminate_on_collision(self) -> bool:
        """Whether a colliding drone leaves the episode."""
        return self.on_collision == "terminate"

    def step_length(self, horizon: float) -> float:
        """`dt`, or T / 200 when it is None; raises unless it divides `horizon`."""
        dt = horizon / DEFAULT_STEPS_PER_HORIZON if self.dt is None else self.dt
        steps_to_horizon(horizon, dt)
        return dt

    def episode_steps(self, horizon: float) -> int:
        """`max_steps`, or T / dt when it is None."""
        if self.max_steps is not None:
            return self.max_steps
        return steps_to_horizon(horizon, self.step_length(horizon))

    def wind_vector(self, dim: int) -> np.ndarray:
        """The wind as a float64 array of shape (dim,) (zeros when None)."""
        if self.wind is None:
            return np.zeros(dim)
        if len(self.wind) != dim:
            raise ValueError(f"`wind` must be a finite vector of shape ({dim},), "
                             f"got {list(self.wind)!r}")
        return np.array(self.wind, dtype=np.float64)


def _wind_tuple(wind: Any) -> tuple[float, ...]:
    try:
        arr = np.array(wind, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`wind` must be a numeric vector of shape (dim,), got {wind!r}") from err
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ValueError(f"`wind` must be a finite vector of shape (dim,), got {arr.tolist()!r}")
    return tuple(float(w) for w in arr)


def _window(window: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(w) for w in window)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`random_event_window` must be two fractions (first, last) of the "
                         f"horizon, got {window!r}") from err
    if not 0.0 <= lo <= hi <= 1.0:
        raise ValueError(f"`random_event_window` must satisfy 0 <= first <= last <= 1, "
                         f"got {window!r}")
    return lo, hi


_FIELDS = tuple(f.name for f in dataclasses.fields(EnvOptions))


def resolve_options(options: EnvOptions | None = None, **kwargs: Any) -> EnvOptions:
    """`options` (default ``EnvOptions()``) with the fields in `kwargs` replaced.

    This is how every environment class turns its keyword arguments into options.

    Raises:
        TypeError: If `options` is not an `EnvOptions` or `kwargs` names no field.
        ValueError: If a value is not allowed (see `EnvOptions`).
    """
    unknown = sorted(set(kwargs) - set(_FIELDS))
    if unknown:
        raise TypeError(f"unknown environment option(s) {unknown}; the options are "
                        f"{list(_FIELDS)}")
    if options is None:
        return EnvOptions(**kwargs)
    if not isinstance(options, EnvOptions):
        raise TypeError(f"`options` must be an EnvOptions or None, got {options!r}")
    return dataclasses.replace(options, **kwargs) if kwargs else options


def steps_to_horizon(horizon: float, dt: float) -> int:
    """Number of steps of length `dt` in [0, T]; raises unless `dt` divides T."""
    n = round(horizon / dt)
    if n < 1 or not math.isclose(n * dt, horizon, rel_tol=1e-9, abs_tol=0.0):
        raise ValueError(f"`dt` must divide the horizon T = {horizon} into whole steps, "
                         f"got dt={dt!r} (T / dt = {horizon / dt:.6g})")
    return int(n)
