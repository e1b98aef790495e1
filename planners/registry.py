"""One registry of planning methods: :func:`make_planner` and :data:`PLANNERS`.

Every method sits behind one interface, ``plan(scenario, warm_start=None) ->
(Plan, warm_start)`` (:class:`Planner`), and is built by name from a frozen,
typed options object::

    planner = make_planner("ipopt", n_intervals=50, time_limit=30.0)
    plan, warm = planner.plan(make_scenario("room_swap", n_agents=8))

The command line (``tsymp plan --method``), the re-planning policies
(:mod:`planners.policies.replanners`), :func:`planners.pipeline.plan_scenario` and the
benchmarks read this one list. Adding a method is one :class:`PlannerSpec` entry in
:data:`PLANNERS`.

- ``auto`` (the default of ``tsymp plan``): :class:`planners.auto.AutoPlanner` with
  :class:`planners.auto.AutoOptions`: the preset chosen from what the scenario contains,
  every plan verified and flown, an escalation ladder until one passes.
- ``tsympocnet``: TSympOCNet, :class:`planners.pipeline.TSympOCNetPlanner` with
  :class:`TSympOCNetOptions`.
- ``pinn``: the PINN baseline, the same planner class and options.
- ``ipopt``: direct multiple shooting with CasADi + IPOPT,
  :class:`planners.baselines.collocation.CollocationPlanner` with
  :class:`planners.baselines.collocation.CollocationConfig` as its options
  (``guess="slots"`` is the benchmarks' "ipopt-slots" variant).

The IPOPT baseline needs CasADi (the optional extra ``ipopt``); it is imported only
when an ``ipopt`` planner is made.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from planners.baselines.pinn import pinn_model
from planners.plan import Plan
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.presets import preset as get_preset
from tsymp_env.checks import check_bool, check_int
from tsymp_env.scenario import Scenario

__all__ = ["PLANNERS", "Planner", "PlannerSpec", "TSympOCNetOptions", "make_options",
           "make_planner", "option_names", "planner_names", "planner_spec"]


class Planner(Protocol):
    """Anything that plans a scenario, warm-started from its previous answer."""

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]: ...


@dataclass(frozen=True, kw_only=True)
class TSympOCNetOptions:
    """Options of the network planners ("tsympocnet", "pinn").

    Args:
        config: Hyper-parameters; overrides `preset`.
        preset: A preset name (see :data:`planners.tsympocnet.presets.PRESETS`); with
            neither, each scenario's :func:`~planners.tsympocnet.presets.default_preset`.
        seed: PRNG seed of the initialisation and the time samples.
        margin: Safety margin >= 0 added to the drones' radius in the constraints.
        n_times: Points of the plan's uniform time grid (>= 3).
        progress: Show a progress bar.
        checkpoint_dir: Directory for the training checkpoint.
        resume: Resume from the checkpoint in `checkpoint_dir`.
        fly: Also replay the plan in the environment for its verdict
            (:func:`planners.verdict.judge_plan`).

    Raises:
        ValueError: On an unknown preset, a bad seed, margin or `n_times`, or `resume`
            without a `checkpoint_dir`.
        TypeError: If `config` is not a TSympOCNetConfig.
    """

    config: TSympOCNetConfig | None = None
    preset: str | None = None
    seed: int = 0
    margin: float = 0.0
    n_times: int = 1001
    progress: bool = False
    checkpoint_dir: str | None = None
    resume: bool = False
    fly: bool = True

    def __post_init__(self) -> None:
        if self.config is not None and not isinstance(self.config, TSympOCNetConfig):
            raise TypeError(f"`config` must be a TSympOCNetConfig, got "
                            f"{type(self.config).__name__}")
        if self.preset is not None:
            get_preset(self.preset)  # raises on an unknown name
        check_int("seed", self.seed, minimum=0)
        if isinstance(self.margin, bool) or not isinstance(self.margin, (int, float, np.number)) \
                or not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"`margin` must be >= 0 and finite, got {self.margin!r}")
        check_int("n_times", self.n_times, minimum=3)
        if self.resume and not self.checkpoint_dir:
            raise ValueError("`resume=True` needs a `checkpoint_dir`")
        check_bool("fly", self.fly)


def make_options(options_type: type, options: Mapping[str, Any], *, planner: str) -> Any:
    """``options_type(**options)``, with unknown names refused by a clear ValueError.

    Raises:
        ValueError: If a name is not a field of `options_type` (the message names it, the
            planner and the allowed names), or the options type rejects a value.
    """
    allowed = [f.name for f in dataclasses.fields(options_type) if f.init]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for planner {planner!r}; allowed are "
                         f"{allowed}")
    return options_type(**options)


def _fields_of(options: Any) -> dict[str, Any]:
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options) if f.init}


def _network_options() -> type:
    return TSympOCNetOptions


def _network_planner(method: str) -> Callable[[Any], Planner]:
    def build(options: TSympOCNetOptions) -> Planner:
        from planners.pipeline import TSympOCNetPlanner

        return TSympOCNetPlanner(method=method, **_fields_of(options))

    return build


def _collocation_options() -> type:
    from planners.baselines.collocation.config import CollocationConfig

    return CollocationConfig


def _collocation_planner(options: Any) -> Planner:
    from planners.baselines.collocation.planner import CollocationPlanner

    return CollocationPlanner(options)


@dataclass(frozen=True, kw_only=True)
class PlannerSpec:
    """One entry of the registry.

    Args:
        summary: One line for ``--help`` and the docs.
        label: The method's name in tables ("TSympOCNet").
        options: Returns the frozen options type (imported on first use).
        build: Makes the planner from a validated options object.
        model: The network model of :func:`planners.pipeline.plan_scenario`, for the
            methods it trains (None for the others).
        extra: The optional dependency group the method needs, if any.
        replayable: Whether its plans fly open loop: their controls re-integrate to their
            positions (the PINN's need not, see ``kinematic_error``, so comparisons only
            track them).
    """

    summary: str
    label: str
    options: Callable[[], type]
    build: Callable[[Any], Planner]
    model: Any = None
    extra: str | None = None
    replayable: bool = True


def _auto_options() -> type:
    from planners.auto import AutoOptions

    return AutoOptions


def _auto_planner(options: Any) -> Planner:
    from planners.auto import AutoPlanner

    return AutoPlanner(options, log=print if options.progress else None)


PLANNERS: dict[str, PlannerSpec] = {
    "auto": PlannerSpec(summary="the pipeline chosen from the scenario, verified, escalated "
                                "until feasible (default)", label="TSympOCNet (auto)",
                        options=_auto_options, build=_auto_planner),
    "tsympocnet": PlannerSpec(summary="TSympOCNet (symplectic network + latent LQR)",
                              label="TSympOCNet",
                              options=_network_options, build=_network_planner("tsympocnet"),
                              model=tsympocnet_model),
    "pinn": PlannerSpec(summary="the PINN baseline (same training, plain MLP)", label="PINN",
                        options=_network_options, build=_network_planner("pinn"),
                        model=pinn_model, replayable=False),
    "ipopt": PlannerSpec(summary="direct multiple shooting with CasADi + IPOPT", label="IPOPT",
                         options=_collocation_options, build=_collocation_planner,
                         extra="ipopt"),
}


def planner_names() -> tuple[str, ...]:
    """The registered method names, in registry order."""
    return tuple(PLANNERS)


def planner_spec(name: str) -> PlannerSpec:
    """The registry entry `name`.

    Raises:
        ValueError: If `name` is not registered (the message lists the names).
    """
    if not isinstance(name, str) or name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; registered are {list(PLANNERS)}")
    return PLANNERS[name]


def option_names(name: str) -> tuple[str, ...]:
    """The option names :func:`make_planner` accepts for planner `name`."""
    return tuple(f.name for f in dataclasses.fields(planner_spec(name).options()) if f.init)


def make_planner(name: str, **options: Any) -> Planner:
    """The planner `name` with `options` (fields of its options type).

    Args:
        name: A registered name (see :data:`PLANNERS`).
        **options: Fields of the entry's options type, e.g. ``seed=1, margin=0.005``.

    Returns:
        An object with ``plan(scenario, warm_start=None) -> (Plan, warm_start)``.

    Raises:
        ValueError: On an unknown name, an unknown option or a bad option value.
        TypeError: On an option of the wrong type where the options type says so.
        ImportError: If the method's optional extra is not installed.
    """
    spec = planner_spec(name)
    return spec.build(make_options(spec.options(), options, planner=name))
