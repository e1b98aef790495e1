"""`DroneSwarmEnv`: the PettingZoo parallel shell around the pure core (`tsymp_env.core`)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.utils import EzPickle, seeding
from pettingzoo import ParallelEnv

from tsymp_env.actions import actions_to_array
from tsymp_env.builtins import as_scenario
from tsymp_env.core import EnvState, StepOutput, SwarmCore
from tsymp_env.episode import EpisodeEvents, refusal
from tsymp_env.events import World
from tsymp_env.options import RENDER_MODES, EnvOptions, resolve_options
from tsymp_env.scenario import Scenario

__all__ = ["DroneSwarmEnv"]

# Columns of the packed per-drone output of one jitted call, after the observation.
_REWARD, _CLEARANCE, _COLLIDED, _GOAL, _COST, _TERM, _TRUNC = range(7)
_TRAIL_STEPS = 40  # steps of fading trail drawn behind each drone


def _pack(state: EnvState, out: StepOutput) -> jax.Array:
    """Observations and the per-drone scalars in one float32 array (one device transfer)."""
    # Only these columns: without events the compiled step stays the one it always was.
    cols = [out.reward, out.clearance, out.collided, out.goal_distance, state.running_cost,
            out.terminated, out.truncated]
    extra = jnp.stack([jnp.asarray(c, jnp.float32) for c in cols], axis=-1)
    return jnp.concatenate([out.obs, extra], axis=-1)


_COMPILED: dict[tuple, tuple[Any, Any]] = {}


def _compiled(core: SwarmCore) -> tuple[Any, Any]:
    """Jitted reset/step taking the core's numbers as a traced argument.

    Keyed by the core's static settings only, so every env with the same K, substeps,
    collision mode and array shapes reuses one compilation (jit caches per shape).
    """
    key = core.static_key
    if key not in _COMPILED:
        def reset(params: Any, positions: jax.Array, velocities: jax.Array,
                  events: Any) -> tuple[EnvState, jax.Array]:
            state, out = core.reset(positions, velocities, params, events)
            return state, _pack(state, out)

        def step(params: Any, state: EnvState, controls: jax.Array,
                 noise: jax.Array) -> tuple[EnvState, jax.Array]:
            state, out = core.step(state, controls, noise, params)
            return state, _pack(state, out)

        _COMPILED[key] = jax.jit(reset), jax.jit(step)
    return _COMPILED[key]


_DRAWS: dict[tuple, Any] = {}


def _compiled_draw(core: SwarmCore) -> Any:
    """The jitted random-event draw of `core` (None without random events).

    The draw holds the scenario's numbers as constants, so it is keyed by the scenario's
    content and the random-event settings: every env of the same scenario and options
    reuses one compilation (a new jit per env took seconds at each first reset).
    """
    r = core.random_events
    if not r.any:
        return None
    settings = tuple(getattr(r, f.name) for f in dataclasses.fields(r) if f.name != "scenario")
    key = (json.dumps(core.scenario.to_dict(), sort_keys=True), *settings)
    if key not in _DRAWS:
        _DRAWS[key] = jax.jit(core.draw_events)
    return _DRAWS[key]


class DroneSwarmEnv(ParallelEnv, EzPickle):
    """Point-mass drones with quadratic drag fly from their starts to their goals.

    ## Description

    M drones (agents ``drone_0 ... drone_{M-1}``) of radius C_d move in 2-D or 3-D
    according to a [`Scenario`][tsymp_env.scenario.Scenario] (a built-in such as
    ``"room_swap"``, ``"maze"`` or ``"swarm3d"``, or a JSON file). Each drone has a
    position w and a velocity v with dynamics w' = v, v' = u + wind + noise - k v|v|
    (|v| componentwise), integrated by RK4 over a zero-order-hold control
    ([`rk4_step`][tsymp_env.dynamics.rk4_step]). Collisions with other drones,
    obstacles and walls are checked with the signed clearances of
    [`tsymp_env.geometry`][tsymp_env.geometry], the same functions the planners use as
    constraints. Drones do not bounce: a collision is penalised (and, with
    ``on_collision="terminate"``, ends that drone's episode), so a planner's controls
    apply unchanged.

    One jitted call per step computes physics, observations and rewards together
    ([`SwarmCore.step`][tsymp_env.core.SwarmCore.step]); the same pure step runs
    batched in [`tsymp_env.batch`][tsymp_env.batch].

    ## Action Space

    Per agent ``Box(-a_max, a_max, (dim,), float32)`` with a_max the scenario's
    ``max_acceleration``:

    | index range | action |
    |---|---|
    | ``[0, d)`` | commanded acceleration u, physical units |

    Finite out-of-range actions are clipped to the box; NaN or inf actions, wrong
    shapes, unknown or departed agents and missing live agents raise (``ValueError``,
    ``KeyError``).

    ## Observation Space

    Per agent ``Box(low, high, (obs_dim,), float32)``, obs_dim = 4 d + 2 + 2 d K
    (d = dim, K = ``neighbours``); 2-D with K = 4: 26, 3-D with K = 4: 38.

    | index range | observation |
    |---|---|
    | ``[0, d)`` | own position w_i |
    | ``[d, 2d)`` | own velocity v_i |
    | ``[2d, 3d)`` | goal minus position g_i - w_i |
    | ``[3d]`` | time remaining over horizon (T - t) / T |
    | ``[3d+1+2dk, 3d+1+2dk+d)`` | k-th nearest live drone's position minus own |
    | ``[3d+1+2dk+d, 3d+1+2d(k+1))`` | k-th nearest live drone's velocity minus own |
    | ``[3d+1+2dK]`` | signed clearance to the nearest obstacle or wall |
    | ``[3d+2+2dK, 4d+2+2dK)`` | unit direction towards that obstacle or wall |

    Neighbours k = 0 .. K-1 are sorted nearest first and zero-padded when fewer than K
    other drones are alive. The bounds are finite and derived from the scenario
    (speed <= |v_0| + (a_max + |wind| + 10 noise std) t_end, positions accordingly);
    entries are clipped to them, so a clearance of +inf (no obstacle and no wall)
    reads as the upper bound and the direction is zero. Each step returns fresh
    arrays. The first 3 d + 1 entries of all drones together hold the exact global
    state and the time, which is what the plan policies read.

    ## State

    ``state()`` is the global state, float64 of size 2 M d + 1 (also ``positions``
    and ``velocities`` as copies, ``time``, ``dt``, ``n_steps``):

    | index range | state |
    |---|---|
    | ``[0, M d)`` | positions, agent-major (w_0, w_1, ...) |
    | ``[M d, 2 M d)`` | velocities, agent-major |
    | ``[2 M d]`` | time t |

    ## Rewards

    Per agent per step (u the clipped commanded action, without wind or noise)::

        r = -control_weight * (1/2 |u|^2 + 1/2 c (|v_t|^2 + |v_{t+dt}|^2) / 2) dt
            - collision_penalty * [clearance < 0]
            - [last step] * (terminal_position_weight * |w - g|^2
                             + terminal_velocity_weight * |v - v_g|^2)

    | term | when | weight (default) |
    |---|---|---|
    | running cost | every step | ``control_weight`` (1.0) |
    | collision | clearance < 0 after the step | ``collision_penalty`` (1.0 per step) |
    | terminal position error squared | last step | ``terminal_position_weight`` (10.0) |
    | terminal velocity error squared | last step | ``terminal_velocity_weight`` (1.0) |

    with c the scenario's ``velocity_cost`` and the clearance the smallest signed
    clearance to any live drone, obstacle or wall after the step. An agent's last step
    is the one that truncates it (at ``max_steps``) or terminates it (collision with
    ``on_collision="terminate"``), so crashing early never avoids the terminal term.
    With the defaults the summed rewards are minus the running cost of the
    optimal-control problem minus the penalties.

    ``infos[agent]`` holds ``clearance``, ``collided``, ``goal_distance``,
    ``running_cost`` (the agent's int 1/2|u|^2 + 1/2 c|v|^2 dt so far, unweighted),
    ``episode_running_cost`` (the sum of it over all drones, the episode's
    running cost), ``world_version`` (events fired so far) and ``events`` (the event
    dicts fired at this step, usually empty); a disabled drone's last info also has
    ``disabled: True``.

    ## Events

    | event | from the first step k with k dt >= t - 1e-9 |
    |---|---|
    | ``AddObstacle(time, obstacle)`` | it enters clearances and obstacle features |
    | ``SetGoal(time, agent, goal, ...)`` | goal features, terminal reward, goal_distance |
    | ``Disable(time, agent)`` | v = 0, no control, leaves with reward 0; stays an obstacle |

    Events come from the scenario (``"events"`` in its file), the ``events`` option
    and the random options (``random_obstacles``, ``random_goal_changes``,
    ``random_failures`` in ``random_event_window``), drawn at ``reset(seed=...)``. A
    user-given obstacle that would appear on top of a drone raises ``ValueError`` at
    that step (a random one is dropped). ``world()`` returns the world as it is now
    ([`World`][tsymp_env.events.World]: state, current goals, live and disabled drones,
    present obstacles; ``world().from_now()`` is the planning problem from here).

    ## Starting State

    Positions are the scenario's starts, each perturbed uniformly inside a ball of
    radius ``start_jitter`` (default 0); velocities are the start velocities; t = 0.
    Jitter and action noise are drawn from the generator seeded by
    ``reset(seed=...)``, so equal seeds give bit-for-bit equal rollouts.

    ## Episode End

    - Truncation: after ``max_steps`` steps (default ``n_steps`` = T / dt, so t = T),
      every remaining agent is truncated.
    - Termination: with ``on_collision="terminate"``, an agent whose clearance is
      negative after a step is terminated and leaves ``agents``; it stays frozen
      where it stopped and no longer counts as an obstacle or neighbour.
    - ``step`` before ``reset`` or after every agent has left raises ``RuntimeError``.

    ## Arguments

    - ``scenario``: a [`Scenario`][tsymp_env.scenario.Scenario], a built-in name or a
      JSON file path (passed to [`make_scenario`][tsymp_env.builtins.make_scenario]).
    - ``dt``: step length, default T / 200; must divide T.
    - ``n_substeps``: RK4 substeps per step (default 1).
    - ``render_mode``: ``None``, ``"human"`` or ``"rgb_array"``.
    - ``on_collision``: ``"continue"`` (default) or ``"terminate"``.
    - ``action_noise``: standard deviation of Gaussian noise added to each applied
      acceleration component per step (physical units, default 0).
    - ``wind``: constant acceleration, shape (dim,), added to every drone (default 0).
    - ``start_jitter``: radius of the uniform start perturbation (default 0).
    - ``neighbours``: K, nearest drones observed (default 4).
    - ``max_steps``: steps per episode (default ``n_steps``).
    - ``control_weight``: weight of the running cost (default 1.0).
    - ``collision_penalty``: penalty per step in collision (default 1.0).
    - ``terminal_position_weight``: weight of |w - g|^2 at the last step (default 10.0).
    - ``terminal_velocity_weight``: weight of |v - v_g|^2 at the last step (default 1.0).
    - ``events``, ``random_obstacles``, ``random_goal_changes``, ``random_failures``,
      ``random_event_window``, ``random_obstacle_radius``: see Events.
    - ``options``: all of the settings above at once, an
      [`EnvOptions`][tsymp_env.options.EnvOptions] (keyword arguments given beside it
      override its fields). Every setting is declared and validated there, once; the
      environment reads them back as ``env.options``.

    ## Version History

    - v0: initial version; events added without changing episodes that have none.
    """

    metadata = {"name": "drone_swarm_v0", "render_modes": list(RENDER_MODES),
                "render_fps": 20, "is_parallelizable": True}

    def __init__(self, scenario: Scenario | str | os.PathLike[str] = "room_swap", *,
                 options: EnvOptions | None = None, **kwargs: Any) -> None:
        options = resolve_options(options, **kwargs)  # validates every setting
        EzPickle.__init__(self, scenario, options=options)
        scenario = as_scenario(scenario)
        self.scenario: Scenario = scenario
        self.options: EnvOptions = options
        self.render_mode = options.render_mode
        self._core = SwarmCore(scenario=scenario, options=options)  # checks dt and wind
        self._reset_fn, self._step_fn = _compiled(self._core)
        self._params = jax.tree.map(jnp.asarray, self._core.params)  # on device once
        self._fixed_events = jax.tree.map(jnp.asarray, self._core.fixed_events)
        self._draw = _compiled_draw(self._core)
        self._world_scenario = (scenario.replace(events=self._core.events)
                                if options.events else scenario)
        self._episode: EpisodeEvents | None = None
        self._fired: list[dict] = []
        self._version = 0
        self._newly = self._disabled = np.zeros(scenario.n_agents, bool)

        m, d = scenario.n_agents, scenario.dim
        self.possible_agents = [f"drone_{i}" for i in range(m)]
        self.agent_name_mapping = {a: i for i, a in enumerate(self.possible_agents)}
        low, high = self._core.observation_bounds()
        a_max = np.float32(scenario.max_acceleration)
        self.observation_spaces = {a: gymnasium.spaces.Box(low, high, dtype=np.float32)
                                   for a in self.possible_agents}
        self.action_spaces = {a: gymnasium.spaces.Box(-a_max, a_max, (d,), dtype=np.float32)
                              for a in self.possible_agents}
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (2 * m * d + 1,),
                                                dtype=np.float64)
        self.agents: list[str] = []
        self._state: EnvState | None = None
        self._zero_noise = np.zeros((m, d), np.float32)
        self._renderer = None
        self._trail: list[np.ndarray] = []
        self.np_random, self._np_random_seed = seeding.np_random()

    # ----------------------------------------------------------------- API
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.action_spaces[agent]

    @property
    def dt(self) -> float:
        """Step length (the `dt` argument, or T / 200)."""
        return self._core.dt

    @property
    def n_substeps(self) -> int:
        """RK4 substeps per step (the `n_substeps` argument)."""
        return self.options.n_substeps

    @property
    def n_steps(self) -> int:
        """Steps from t = 0 to the horizon T (T / dt)."""
        return self._core.n_steps

    @property
    def max_steps(self) -> int:
        """Steps per episode (the `max_steps` argument, or `n_steps`)."""
        return self._core.max_steps

    @property
    def time(self) -> float:
        """Current time t = steps * dt (0 before the first reset)."""
        return 0.0 if self._state is None else int(self._state.step) * self.dt

    @property
    def positions(self) -> np.ndarray:
        """Copy of the drone positions, float64 (M, dim)."""
        self._require_reset("positions")
        return np.array(self._state.positions, dtype=np.float64)

    @property
    def velocities(self) -> np.ndarray:
        """Copy of the drone velocities, float64 (M, dim)."""
        self._require_reset("velocities")
        return np.array(self._state.velocities, dtype=np.float64)

    @property
    def running_cost(self) -> float:
        """The episode's running cost so far, summed over drones."""
        self._require_reset("running_cost")
        return float(np.sum(np.asarray(self._state.running_cost, np.float64)))

    def state(self) -> np.ndarray:
        """Global state: positions (M dim, agent-major), velocities, time; float64."""
        self._require_reset("state()")
        return np.concatenate([self.positions.ravel(), self.velocities.ravel(), [self.time]])

    def _require_reset(self, what: str) -> None:
        if self._state is None:
            raise RuntimeError(f"{what} needs the environment to be reset first; call reset()")

    def reset(self, seed: int | None = None,
              options: dict | None = None) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Starts an episode.

        Args:
            seed: Seeds the generator of the start jitter and action noise.
            options: Unused (accepted for API compatibility).

        Returns:
            (observations, infos) of the live agents.
        """
        if seed is not None:
            self.np_random, self._np_random_seed = seeding.np_random(seed)
        obs, _, _, _, infos = self._unpack(self._reset_arrays(), self._live)
        return obs, infos

    def _episode_schedule(self, rng: np.random.Generator) -> Any:
        """An episode's events: the fixed schedule, plus the random events drawn from a key
        taken from `rng` (without random events `rng` is not used, so nothing changes)."""
        if self._draw is None:
            return self._fixed_events
        return self._draw(jax.random.key(int(rng.integers(2**31))), self._fixed_events)

    def _reset_arrays(self) -> np.ndarray:
        """Resets the state (jitter from `self.np_random`); packed per-drone outputs."""
        s = self.scenario
        starts = np.array(s.starts, dtype=np.float64)
        jitter = self.options.start_jitter
        if jitter > 0:
            m, d = starts.shape
            direction = self.np_random.normal(size=(m, d))
            direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-300)
            r = jitter * self.np_random.uniform(size=(m, 1)) ** (1.0 / d)
            starts = starts + r * direction
        dtype = jnp.zeros(()).dtype  # float32, or float64 under jax x64
        events = self._episode_schedule(self.np_random)  # after the jitter
        self._state, packed = self._reset_fn(self._params, jnp.asarray(starts, dtype),
                                             jnp.asarray(s.start_velocities, dtype), events)
        self._episode = EpisodeEvents(self._core.events, events, self._fixed_events, self.dt,
                                      self._draw is not None)
        packed = np.array(packed)
        self._disabled = np.zeros(s.n_agents, bool)
        self._events_of_step(0)
        self._live = np.flatnonzero(~self._newly)
        self.agents = [self.possible_agents[i] for i in self._live]
        self._trail = []
        self._after_physics()
        return packed

    def _events_of_step(self, step: int) -> None:
        """The events fired at `step` (for the infos); raises on a dropped user obstacle."""
        if not self._core.has_events:
            return
        disabled = np.asarray(self._state.disabled)
        self._newly, self._disabled = disabled & ~self._disabled, disabled
        self._version = int(self._state.version)
        self._fired, refused = self._episode.fired(step, self._column_steps)
        if refused is not None:
            present = np.asarray(self._state.alive) | np.asarray(self._state.disabled)
            raise refusal(*refused, self.positions, present, self.scenario.radius, self.time)

    def _column_steps(self) -> np.ndarray:  # obstacle steps now (NEVER: dropped)
        return np.concatenate([np.asarray(s) for s in self._state.events.obstacle_steps])

    def world(self) -> World:
        """The world now ([`World`][tsymp_env.events.World]; ``from_now()`` plans from here)."""
        self._require_reset("world()")
        st = self._state
        step = int(st.step)
        appeared = self._episode.appeared(self._column_steps(), step)
        goals, goal_velocities = self._episode.goals(self.scenario.goals,
                                                     self.scenario.goal_velocities, step)
        return World(time=step * self.dt, step=step, version=int(st.version),
                     positions=self.positions, velocities=self.velocities,
                     goals=goals, goal_velocities=goal_velocities,
                     live=np.array(st.alive, bool), disabled=np.array(st.disabled, bool),
                     obstacles=tuple(self.scenario.obstacles) + appeared,
                     scenario=self._world_scenario, events=self._episode.events)

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Applies one action per live agent for `dt`.

        Args:
            actions: ``{agent: acceleration of shape (dim,)}`` for every live agent.

        Returns:
            (observations, rewards, terminations, truncations, infos), keyed by the agents
            that were live before the step.

        Raises:
            RuntimeError: Before `reset` or after the episode ended.
            KeyError: An unknown, departed or missing agent.
            ValueError: A wrong shape or a NaN/inf entry.
        """
        controls = self._actions_to_array(actions)
        live = self._live
        obs, rewards, terminations, truncations, infos = self._unpack(self._advance(controls),
                                                                      live)
        done = np.array([terminations[a] or truncations[a] for a in self.agents])
        if done.any():
            self._live = live[~done]
            self.agents = [self.possible_agents[i] for i in self._live]
        return obs, rewards, terminations, truncations, infos

    def _advance(self, controls: np.ndarray) -> np.ndarray:
        """One jitted step with validated controls float32 (M, dim); packed outputs."""
        sigma = self.options.action_noise
        noise = (self.np_random.normal(0.0, sigma, controls.shape).astype(np.float32)
                 if sigma > 0 else self._zero_noise)
        self._state, packed = self._step_fn(self._params, self._state, controls, noise)
        packed = np.array(packed)
        self._events_of_step(int(self._state.step))
        self._after_physics()
        return packed

    def _after_physics(self) -> None:
        if self.render_mode is not None:
            self._trail.append(self.positions)
            del self._trail[:-_TRAIL_STEPS]
            if self.render_mode == "human":
                self.render()

    def _actions_to_array(self, actions: Mapping[str, Any]) -> np.ndarray:
        if self._state is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        if not self.agents:
            raise RuntimeError("step() called after the episode ended (no live agents); "
                               "call reset() to start a new episode")
        return actions_to_array(actions, self.agents, self._live, self.scenario)

    def _unpack(self, packed: np.ndarray, live: np.ndarray) -> tuple[dict, ...]:
        od = self._core.obs_dim
        rows = packed if len(live) == packed.shape[0] else packed[live]
        names = [self.possible_agents[i] for i in live]
        extra = rows[:, od:].astype(np.float64)
        obs = dict(zip(names, rows[:, :od]))
        rewards = dict(zip(names, extra[:, _REWARD].tolist()))
        terminations = dict(zip(names, (extra[:, _TERM] > 0.5).tolist()))
        truncations = dict(zip(names, (extra[:, _TRUNC] > 0.5).tolist()))
        total = float(np.sum(packed[:, od + _COST], dtype=np.float64))
        version = self._version
        infos = {a: {"clearance": c, "collided": k, "goal_distance": g, "running_cost": r,
                     "episode_running_cost": total, "world_version": version,
                     "events": list(self._fired)}
                 for a, c, k, g, r in zip(names, extra[:, _CLEARANCE].tolist(),
                                          (extra[:, _COLLIDED] > 0.5).tolist(),
                                          extra[:, _GOAL].tolist(), extra[:, _COST].tolist())}
        for i in np.flatnonzero(self._newly[live]):
            infos[names[i]]["disabled"] = True
        return obs, rewards, terminations, truncations, infos

    # ------------------------------------------------------------- rendering
    def render(self) -> np.ndarray | None:
        """Draws the current frame: an RGB array for "rgb_array", None for "human"."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass "
                                  "render_mode='human' or 'rgb_array' to DroneSwarmEnv")
            return None
        self._require_reset("render()")
        if self._renderer is None:
            from tsymp_env.render import Renderer

            self._renderer = Renderer(self.scenario, human=self.render_mode == "human",
                                      fps=self.metadata["render_fps"])
        world = self.world()
        frame = self._renderer.draw(self.positions, self.time, trails=np.array(self._trail),
                                    goals=world.goals, disabled=world.disabled,
                                    obstacles=world.obstacles[len(self.scenario.obstacles):])
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
