"""Static configuration of a TSympOCNet (or PINN) training run, and the named presets.

:class:`TSympOCNetConfig` is a frozen keyword-only dataclass validated in
``__post_init__``; derived values are properties. It loads from JSON or TOML
(:func:`load_config`, ``tsymp plan --config FILE``) and round-trips through
:meth:`TSympOCNetConfig.to_dict`.

Presets (:func:`preset`):

- ``published-<scenario>``: the published hyper-parameters of
  ``ORIGINAL_CODE.md`` section 4 (network sizes of section 1, float32, no warm-up in
  2-D except ``four_agents``, where the paper used it; the 3-D swarm used it).
- ``fast``: the default of ``tsymp plan``, tuned on this machine for room_swap
  (see ``docs/planner.md`` for the measured numbers).
- ``fast-maze``: the maze's default (a route initial guess, :mod:`planners.tsympocnet.init_fit`).
- ``fast-large``: the default from :data:`LARGE_SWARM` drones (the optimised bump guess,
  per-drone blocks, the cut-off "sum" penalty over each drone's nearest drones);
  ``fast-large-roundabout`` the previous one (roundabout guess, full K, all pairs).
- ``fast-swarm3d``: the default where boxes or spheres block the straight lines (slot
  initial guess, :func:`planners.guesses.slot_offsets`); ``fast-swarm3d-large`` the same from
  :data:`LARGE_SWARM` drones, the 3-D swarm's default (the slots improved by the optimised
  guess, per-drone blocks, the penalty over each drone's nearest drones).
- ``fast-four_agents``: the four-agent default (the published four-agent settings at half
  the steps, roundabout initial guess instead of the warm-up, the "sum" penalty);
  :func:`default_preset` picks among the six.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tomllib
from dataclasses import dataclass
from typing import Any

from planners.problem import PENALTIES
from tsymp_env.checks import check_bool, check_choice, check_float, check_int

__all__ = ["TSympOCNetConfig", "load_config"]

_ACTIVATIONS = ("swish", "tanh", "sigmoid", "gelu", "softplus")
_DTYPES = ("float32", "float64")
INITIAL_GUESSES = ("latent", "routes", "roundabout", "slots", "optimised")


def _int(config: Any, name: str, minimum: int = 1) -> None:
    """Checks an int field (stored as a Python int, so `to_dict` stays JSON-ready)."""
    object.__setattr__(config, name, check_int(name, getattr(config, name), minimum=minimum))


@dataclass(frozen=True, kw_only=True)
class TSympOCNetConfig:
    """Hyper-parameters of one planning run (TSympOCNet or the PINN baseline).

    Args:
        n_modules: Number of TL-SympNet modules (alternating up, low; up first).
        width: Rows l of each module's K; None means the state dimension n (= 4 M in
            2-D, as published for the room swap). Not used with `drone_width`.
        drone_width: None (published) lets every row of K act on every state entry, so a
            module costs O(l n) = O(M^2) per time; w >= 1 makes K block-diagonal by
            drone, w rows per drone acting on its own positions and velocities (and the
            time MLPs end with M w outputs), so a module costs O(M w)
            (:mod:`planners.tsympocnet.network`; the PINN baseline ignores it).
        hidden: Width S of the time MLPs; None means max(100, n) (as published).
        hidden_layers: Hidden layers of each time MLP (2 as published).
        activation: Activation of the time MLPs: one of swish, tanh, sigmoid, gelu,
            softplus.
        stages: Number of (eps, l) stages.
        adam_steps: Adam steps per stage.
        learning_rate: Constant Adam learning rate (a fresh Adam every stage).
        lr_decay: Factor the learning rate decays to (cosine) over each stage;
            1.0 keeps it constant as published.
        eps0: Initial penalty weight eps.
        l0: Initial penalty width l.
        n1: eps <- n1 eps between stages.
        n2: l <- n2 l between stages.
        lbfgs_steps: L-BFGS iterations polishing each stage (0 disables it).
        n_times: Time samples per step, both ends included (200 as published).
        latent_grid: Points of the uniform grid the latent solution is stored on.
        boundary_weight: Weight of the mean squared boundary error (600 as published).
        warmup: Solve the first-order problem w' = u first and move its boundary
            velocities to the scenario's over the stages.
        warmup_steps: Adam steps per stage of the warm-up problem (None: `adam_steps`).
        dtype: "float32" (as published) or "float64".
        chunk: Steps compiled into one `lax.scan` call (progress, checkpoints and the
            best-loss check happen between chunks).
        checkpoint_every: Steps between checkpoints when a checkpoint directory is given
            (rounded up to whole chunks).
        pinn_width: Hidden width of the PINN's MLPs; None means max(100, n).
        pinn_depth: Hidden layers of the PINN's MLPs.
        penalty: "max" (published: the max over all constraints) or "sum" (a C^1
            barrier summed over every constraint closer than `penalty_cutoff`; see
            :mod:`planners.problem`).
        penalty_cutoff: Clearance from which the "sum" penalty vanishes (> every l).
        neighbours: Pairs of the penalty: None (published) every pair at every time
            sample; k >= 1 each drone's k nearest drones at each time sample, found from
            the current positions at every step (:mod:`planners.tsympocnet.neighbours`;
            the same loss for "max", and for "sum" wherever no drone has more than k
            others closer than `penalty_cutoff`).
        initial_guess: "latent" (published: the network starts near the identity, so the
            plan starts on the latent straight lines) or "routes" (the network is first
            fitted to collision-free grid routes, :mod:`planners.tsympocnet.init_fit`;
            2-D scenarios with a room only, no warm-up) or "roundabout" (fitted to the
            IPOPT baseline's roundabout guess, :mod:`planners.guesses`; no warm-up) or
            "slots" (fitted to the prioritised slot guess,
            :func:`planners.guesses.slot_offsets`; no warm-up) or "optimised" (fitted to
            the least-cost bump paths that keep clear, from the roundabout,
            :mod:`planners.guesses.optimised`; no warm-up; made for open rooms: on the 3-D
            swarm its paths end inside the boxes, so use "slots" there).
        guess_fit_steps: Adam steps fitting the network to the "optimised" guess.
        stop_rtol: None (published) runs every Adam step of every stage; a fraction in
            (0, 1) ends an Adam stage early after a chunk that lowered the best evaluated
            loss by less than this fraction of it while no constraint is violated at the
            evaluation times (the next stage starts from the best parameters).
        stop_when_clear: False (published) runs every Adam stage to its end; True ends
            each Adam stage before the last at the first evaluation at the uniform times
            where no constraint is violated: before its first step (the stage is then
            skipped) and after each chunk; the next stage starts from those parameters.
            For schedules whose early stages only push the drones apart.
        repair_stages: Adam stages (of `adam_steps` each) run after the last stage only
            while a constraint is violated: repair stage r has eps = 10^(r+1) x the last
            stage's eps and the last stage's l, and, like `stop_when_clear`, is skipped if
            its start violates nothing and ends at the first evaluation that violates
            nothing. 0 (published) runs none.
        repair_lr_scale: The repair stages' Adam step as a fraction of the stages' (in
            (0, 1]): a fresh Adam's first steps move every parameter by about the learning
            rate, which at the stages' rate undoes much of a converged plan.
    """

    n_modules: int = 4
    width: int | None = None
    drone_width: int | None = None
    hidden: int | None = None
    hidden_layers: int = 2
    activation: str = "swish"
    stages: int = 5
    adam_steps: int = 20_000
    learning_rate: float = 1e-2
    lr_decay: float = 1.0
    eps0: float = 1e-5
    l0: float = 1e-3
    n1: float = 1.0
    n2: float = 1.0
    lbfgs_steps: int = 1000
    n_times: int = 200
    latent_grid: int = 1000
    boundary_weight: float = 600.0
    warmup: bool = False
    warmup_steps: int | None = None
    dtype: str = "float32"
    chunk: int = 500
    checkpoint_every: int = 5000
    pinn_width: int | None = None
    pinn_depth: int = 3
    penalty: str = "max"
    penalty_cutoff: float = 0.1
    neighbours: int | None = None
    initial_guess: str = "latent"
    guess_fit_steps: int = 4000
    stop_rtol: float | None = None
    stop_when_clear: bool = False
    repair_stages: int = 0
    repair_lr_scale: float = 0.1

    def __post_init__(self) -> None:
        _int(self, "n_modules")
        for name in ("width", "drone_width", "hidden", "pinn_width"):
            if getattr(self, name) is not None:
                _int(self, name)
        _int(self, "hidden_layers")
        _int(self, "pinn_depth")
        check_choice("activation", self.activation, _ACTIVATIONS)
        _int(self, "stages")
        _int(self, "adam_steps", 0)
        _int(self, "lbfgs_steps", 0)
        if self.warmup_steps is not None:
            _int(self, "warmup_steps", 0)
        for name in ("learning_rate", "eps0", "l0", "n1", "n2"):
            check_float(name, getattr(self, name), minimum=0, exclusive=True)
        check_float("boundary_weight", self.boundary_weight, minimum=0)
        check_float("lr_decay", self.lr_decay, minimum=0, exclusive=True)
        if self.lr_decay > 1:
            raise ValueError(f"`lr_decay` must be in (0, 1], got {self.lr_decay!r}")
        _int(self, "n_times", 3)
        _int(self, "latent_grid", 2)
        object.__setattr__(self, "warmup", check_bool("warmup", self.warmup))
        check_choice("dtype", self.dtype, _DTYPES)
        _int(self, "chunk")
        check_choice("penalty", self.penalty, PENALTIES)
        check_float("penalty_cutoff", self.penalty_cutoff, minimum=0, exclusive=True)
        if self.neighbours is not None:
            _int(self, "neighbours")
        check_choice("initial_guess", self.initial_guess, INITIAL_GUESSES)
        _int(self, "guess_fit_steps")
        if self.stop_rtol is not None:
            object.__setattr__(self, "stop_rtol", check_float(
                "stop_rtol", self.stop_rtol, minimum=0, exclusive=True))
            if self.stop_rtol >= 1:
                raise ValueError(f"`stop_rtol` must be None or in (0, 1), got "
                                 f"{self.stop_rtol!r}")
        object.__setattr__(self, "stop_when_clear",
                           check_bool("stop_when_clear", self.stop_when_clear))
        _int(self, "repair_stages", 0)
        object.__setattr__(self, "repair_lr_scale", check_float(
            "repair_lr_scale", self.repair_lr_scale, minimum=0, maximum=1, exclusive=True))
        if self.drone_width is not None and self.width is not None:
            raise ValueError(f"`width` ({self.width!r}) and `drone_width` "
                             f"({self.drone_width!r}) cannot both be set: `width` is the rows "
                             f"of a full K, `drone_width` the rows per drone of a blocked one")
        if self.initial_guess != "latent" and self.warmup:
            raise ValueError(f"`warmup=True` cannot be combined with `initial_guess="
                             f"{self.initial_guess!r}` (the guess replaces the warm-up's "
                             f"start); set one of them")
        if self.penalty == "sum" and self.penalty_cutoff <= max(l for _, l in self.schedule()):
            raise ValueError(f"`penalty_cutoff` ({self.penalty_cutoff!r}) must exceed every "
                             f"stage's l (l0 = {self.l0!r}) for penalty 'sum'")
        _int(self, "checkpoint_every")

    @property
    def warmup_adam_steps(self) -> int:
        """Adam steps per stage of the warm-up problem."""
        return self.adam_steps if self.warmup_steps is None else self.warmup_steps

    @property
    def total_steps(self) -> int:
        """Adam plus L-BFGS steps of the whole run (warm-up included)."""
        main = self.stages * (self.adam_steps + self.lbfgs_steps) + (
            self.repair_stages * self.adam_steps)
        warm = self.stages * (self.warmup_adam_steps + self.lbfgs_steps) if self.warmup else 0
        return main + warm

    def schedule(self) -> list[tuple[float, float]]:
        """(eps, l) of every stage: eps_j = eps0 n1^j, l_j = l0 n2^j."""
        return [(self.eps0 * self.n1**j, self.l0 * self.n2**j) for j in range(self.stages)]

    def task_schedule(self) -> list[tuple[float, float]]:
        """(eps, l) of every stage and then of every repair stage (index stages + r)."""
        stages = self.schedule()
        eps, l = stages[-1]
        return stages + [(eps * 10.0 ** (r + 1), l) for r in range(self.repair_stages)]

    def network_width(self, n: int) -> int:
        """l for state dimension n."""
        return n if self.width is None else self.width

    def mlp_hidden(self, n: int) -> int:
        """S for state dimension n."""
        return max(100, n) if self.hidden is None else self.hidden

    def pinn_hidden(self, n: int) -> int:
        """PINN hidden width for state dimension n."""
        return max(100, n) if self.pinn_width is None else self.pinn_width

    def problem_options(self) -> dict[str, Any]:
        """Keyword arguments of :meth:`planners.problem.ControlProblem.from_scenario`."""
        return {"penalty_kind": self.penalty, "cutoff": self.penalty_cutoff}

    def replace(self, **changes: Any) -> TSympOCNetConfig:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def scaled(self, factor: float) -> TSympOCNetConfig:
        """A copy with Adam, warm-up and L-BFGS steps multiplied by `factor` (> 0)."""
        check_float("steps scale", factor, minimum=0, exclusive=True)

        def scale(v: int | None) -> int | None:
            return None if v is None else max(1, round(v * factor)) if v else 0

        return self.replace(adam_steps=scale(self.adam_steps), lbfgs_steps=scale(self.lbfgs_steps),
                            warmup_steps=scale(self.warmup_steps))

    def to_dict(self) -> dict[str, Any]:
        """All fields, JSON-serialisable."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "config",
                  base: TSympOCNetConfig | None = None) -> TSympOCNetConfig:
        """A config from a dict of fields; missing fields come from `base` (or defaults).

        Raises:
            ValueError: On an unknown key or an invalid value (the message names `source`).
        """
        if not isinstance(data, dict):
            raise ValueError(f"{source}: must be a mapping of config fields, got "
                             f"{type(data).__name__}")
        if "preset" in data:
            from planners.tsympocnet.presets import preset  # presets import this module

            data = dict(data)
            base = preset(data.pop("preset"))
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"{source}: unknown config key(s) {unknown}; allowed are "
                             f"{sorted(names)}")
        try:
            return (base or cls()).replace(**data)
        except (TypeError, ValueError) as err:
            raise type(err)(f"{source}: {err}") from err


def load_config(path: str | os.PathLike[str],
                base: TSympOCNetConfig | None = None) -> TSympOCNetConfig:
    """Reads a JSON (``.json``) or TOML (``.toml``) config file.

    The file holds config fields (a TOML file may put them in a ``[tsympocnet]``
    table); a ``preset`` key starts from that preset, else from `base`.

    Raises:
        FileNotFoundError: If `path` does not exist.
        ValueError: On an unknown suffix, a parse error, an unknown key or a bad value.
    """
    path = os.fspath(path)
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in (".json", ".toml"):
        raise ValueError(f"config file must end in .json or .toml, got {path!r}")
    with open(path, "rb") as f:
        try:
            data = json.load(f) if suffix == ".json" else tomllib.load(f)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: cannot parse {suffix[1:].upper()}: {err}") from err
    if suffix == ".toml" and set(data) == {"tsympocnet"}:
        data = data["tsympocnet"]
    return TSympOCNetConfig.from_dict(data, source=path, base=base)
