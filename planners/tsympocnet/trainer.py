"""Training: Adam stages with the (eps, l) schedule, an L-BFGS polish per stage, the warm-up.

The run is a list of tasks (``ORIGINAL_CODE.md`` section 4): for each stage j a fresh
Adam for ``adam_steps`` steps at (eps_j, l_j) (keeping the best-loss parameters,
checked on a uniform time grid after every chunk of steps; with ``stop_rtol`` the stage
ends after a chunk that lowered the best loss by less than that fraction with no
constraint violated; with ``stop_when_clear`` a stage before the last ends, or is
skipped, at the first evaluation with no constraint violated), then ``lbfgs_steps``
iterations of ``optax.lbfgs`` on the loss at uniform times starting from the best
parameters; after the last stage, ``repair_stages`` Adam stages at a raised eps that run
only while a constraint is violated. With ``warmup`` the first-order problem w' = u is
solved first (same schedule, its own network); its boundary velocities u(0), u(T) seed
the Newtonian problem and move linearly to the scenario's over the stages (the last
stage is the true problem). The published 2-D code never fired this loading; here it runs
wherever ``warmup`` is set.

Each chunk of steps is one ``jax.lax.scan`` inside one jitted call whose inputs keep
their shapes and dtypes across steps, chunks and stages (stage data are traced
arrays), so the program compiles once per optimizer. The shell is small steps:
:func:`plan_tasks` lists the tasks, :func:`run_tasks` runs their chunks (the NaN guard
is its one check between chunks) and tells the observers of
:mod:`planners.tsympocnet.observers` (history, progress bar, checkpointer, callback)
after every chunk, and :func:`train` builds the trainers, restores a checkpoint (an
interrupted run resumes to the same result) and picks the observers.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from planners.problem import ControlProblem
from planners.tsympocnet.checkpoint import CHECKPOINT_NAME, load_checkpoint, read_checkpoint_meta
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.init_fit import initial_params
from planners.tsympocnet.latent import LatentTrajectory, solve_latent
from planners.tsympocnet.loss import Model, physics_loss, sample_times, uniform_times
from planners.tsympocnet.observers import (
    CallbackObserver,
    Checkpointer,
    ChunkDone,
    HistoryRecorder,
    ProgressBar,
    RunStart,
    TrainObserver,
)

__all__ = ["ResumePoint", "StageData", "TrainResult", "TrainState", "TrainTask", "Trainer",
           "TrainingDivergedError", "plan_tasks", "run_tasks", "task_data", "train",
           "warmup_problem"]


class TrainingDivergedError(RuntimeError):
    """The loss or its gradient became NaN or infinite."""


class StageData(NamedTuple):
    """Traced inputs of one stage: the latent solution and (eps, l)."""

    latent: LatentTrajectory
    eps: jax.Array
    l: jax.Array
    lr_scale: jax.Array  # Adam's step is scaled by this (``repair_lr_scale`` in a repair)


class TrainState(NamedTuple):
    """Runtime state of one task (an Adam stage or an L-BFGS polish)."""

    params: Any
    opt_state: Any
    key: jax.Array
    step: jax.Array
    best_params: Any
    best_loss: jax.Array
    loss: jax.Array
    h_min: jax.Array
    finite: jax.Array
    stopped: jax.Array  # ended before its last step (``stop_rtol``, ``stop_when_clear``)


class TrainResult(NamedTuple):
    """Outcome of :func:`train`."""

    params: Any
    model: Model
    problem: ControlProblem
    data: StageData
    history: list[dict[str, Any]]
    iterations: int  # training steps run (an early stop runs fewer than the budget)
    runtime_s: float
    warmup_velocities: list[Any] | None


class Trainer:
    """Compiled Adam and L-BFGS chunks of one model and problem (the stateful shell).

    Args:
        model: The trajectory model.
        problem: The control problem (its Hamiltonian; the boundary is stage data).
        config: The run's configuration.
    """

    def __init__(self, model: Model, problem: ControlProblem, config: TSympOCNetConfig):
        self.model, self.problem, self.config = model, problem, config
        self.dtype = jnp.dtype(config.dtype)
        steps = max(config.adam_steps, config.warmup_adam_steps, 1)
        lr = (config.learning_rate if config.lr_decay == 1.0 else
              optax.cosine_decay_schedule(config.learning_rate, steps, alpha=config.lr_decay))
        self.adam = optax.adam(lr)
        self.lbfgs = optax.lbfgs()
        self.adam_chunk_len = min(config.chunk, steps)
        self.lbfgs_chunk_len = min(config.chunk, max(config.lbfgs_steps, 1))
        self.eval_times = uniform_times(config.n_times, problem.horizon, self.dtype)
        self.step = jax.jit(self._adam_step)  # one Adam step alone (benchmarks/pair_profile.py)
        self.adam_chunk = jax.jit(self._adam_chunk)
        self.lbfgs_chunk = jax.jit(self._lbfgs_chunk)
        self.evaluate = jax.jit(self._evaluate)

    # -- pure pieces ---------------------------------------------------------------
    def _loss(self, params: Any, data: StageData, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        return physics_loss(self.model, self.problem, params, data.latent, t, data.eps, data.l,
                            self.config.boundary_weight, self.config.neighbours)

    def _evaluate(self, params: Any, data: StageData) -> tuple[jax.Array, jax.Array]:
        return self._loss(params, data, self.eval_times)

    def _adam_step(self, state: TrainState, data: StageData, active: jax.Array | bool = True,
                   evaluate: jax.Array | bool = False
                   ) -> tuple[TrainState, tuple[jax.Array, jax.Array]]:
        key, sub = jax.random.split(state.key)
        t = sample_times(sub, self.config.n_times, self.problem.horizon, self.dtype)
        t = jnp.where(evaluate, self.eval_times, t)
        (loss, h_min), grads = jax.value_and_grad(self._loss, has_aux=True)(state.params, data, t)
        updates, opt_state = self.adam.update(grads, state.opt_state, state.params)
        updates = jax.tree_util.tree_map(lambda u: u * data.lr_scale, updates)
        params = optax.apply_updates(state.params, updates)
        ok = jnp.isfinite(loss) & jnp.isfinite(optax.tree.norm(grads))
        return _commit(state, ok, active, params, opt_state, key, loss, h_min), (loss, h_min)

    def _lbfgs_step(self, state: TrainState, data: StageData, active: jax.Array | bool = True,
                    evaluate: jax.Array | bool = False
                    ) -> tuple[TrainState, tuple[jax.Array, jax.Array]]:
        # L-BFGS works on the uniform times: its value is the evaluation's loss.
        def f(params: Any) -> jax.Array:
            return self._loss(params, data, self.eval_times)[0]

        value, grad = optax.value_and_grad_from_state(f)(state.params, state=state.opt_state)
        updates, opt_state = self.lbfgs.update(grad, state.opt_state, state.params, value=value,
                                               grad=grad, value_fn=f)
        params = optax.apply_updates(state.params, updates)
        ok = jnp.isfinite(value) & jnp.isfinite(optax.tree.norm(grad))
        h_min = jax.lax.cond(evaluate, lambda: self._loss(state.params, data, self.eval_times)[1],
                             lambda: state.h_min)
        return _commit(state, ok, active, params, opt_state, state.key, value,
                       state.h_min), (value, h_min)

    def _chunk(self, step_fn: Callable, length: int, state: TrainState, data: StageData,
               n_active: jax.Array) -> TrainState:
        """`length` steps (the first `n_active` of them update), then the evaluation.

        The evaluation at the uniform times is one more pass of the same step body,
        inactive, so the compiled program holds the loss once (the evaluation's
        gradient is not used): a separate evaluation put a second copy of the loss in
        the program (13% more HLO at M = 8, about 1 s more compilation on 2 cores).
        """
        def body(st: TrainState, i: jax.Array) -> tuple[TrainState, tuple[jax.Array, ...]]:
            active = i < jnp.minimum(n_active, length)
            st, (loss, h_min) = step_fn(st, data, active, i == length)
            return st, (jnp.where(active, loss, 0.0), loss, h_min)

        state, (losses, raw, h_mins) = jax.lax.scan(body, state, jnp.arange(length + 1))
        count = jnp.maximum(jnp.minimum(n_active, length), 1)
        eval_loss, h_min = raw[-1], h_mins[-1]
        better = (eval_loss < state.best_loss) & jnp.isfinite(eval_loss)
        best = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), state.params,
                                      state.best_params)
        return state._replace(best_params=best, best_loss=jnp.where(better, eval_loss,
                                                                     state.best_loss),
                              loss=jnp.sum(losses) / count, h_min=h_min,
                              finite=state.finite & jnp.isfinite(eval_loss))

    def _adam_chunk(self, state: TrainState, data: StageData, n_active: jax.Array) -> TrainState:
        return self._chunk(self._adam_step, self.adam_chunk_len, state, data, n_active)

    def _lbfgs_chunk(self, state: TrainState, data: StageData, n_active: jax.Array) -> TrainState:
        return self._chunk(self._lbfgs_step, self.lbfgs_chunk_len, state, data, n_active)

    # -- shell ---------------------------------------------------------------------
    def init_state(self, params: Any, kind: str, key: jax.Array) -> TrainState:
        """A fresh state for an "adam" or "lbfgs" task starting from `params`."""
        opt = self.adam if kind == "adam" else self.lbfgs
        z = jnp.zeros((), self.dtype)
        return TrainState(params=params, opt_state=opt.init(params), key=key,
                          step=jnp.zeros((), jnp.int32), best_params=params,
                          best_loss=jnp.asarray(jnp.inf, self.dtype), loss=z,
                          h_min=jnp.asarray(jnp.inf, self.dtype), finite=jnp.asarray(True),
                          stopped=jnp.asarray(False))

    def stage_data(self, problem: ControlProblem, eps: float, l: float) -> StageData:
        """Stage inputs for `problem`'s boundary (same shapes for every stage)."""
        latent = solve_latent(problem, self.config.latent_grid, self.dtype)
        return StageData(latent, jnp.asarray(eps, self.dtype), jnp.asarray(l, self.dtype),
                         jnp.asarray(1.0, self.dtype))


def _commit(state: TrainState, ok: jax.Array, active: jax.Array | bool, params: Any,
            opt_state: Any, key: jax.Array, loss: jax.Array, h_min: jax.Array) -> TrainState:
    """The updated state if the step is `active` and `ok` (finite); else the old state.

    A non-finite active step keeps the last finite parameters and clears ``finite``
    (the NaN guard); an inactive step (past the end of a task in the last chunk)
    changes nothing. One select per leaf.
    """
    take = ok & state.finite & active
    pick = lambda a, b: jax.tree_util.tree_map(lambda u, v: jnp.where(take, u, v), a, b)  # noqa: E731
    return state._replace(params=pick(params, state.params),
                          opt_state=pick(opt_state, state.opt_state),
                          key=jnp.where(active, key, state.key),
                          step=state.step + jnp.asarray(active, jnp.int32),
                          loss=jnp.where(active, loss, state.loss),
                          h_min=jnp.where(active, h_min, state.h_min),
                          finite=state.finite & (ok | ~jnp.asarray(active)))


class TrainTask(NamedTuple):
    """One task of a run: an Adam stage or an L-BFGS polish of one phase."""

    phase: str  # "warmup" or "main"
    stage: int
    kind: str  # "adam" or "lbfgs"
    steps: int


class ResumePoint(NamedTuple):
    """Where a checkpointed run continues: the task, its state, the warm-up velocities."""

    task: int
    state: TrainState
    warmup_velocities: list[Any] | None
    history: list[dict[str, Any]]


def plan_tasks(config: TSympOCNetConfig, with_warmup: bool) -> list[TrainTask]:
    """The run's tasks in order: per phase (warm-up first) and stage, Adam then L-BFGS,
    then the main phase's repair stages (``repair_stages``)."""
    tasks = []
    phases = (("warmup", config.warmup_adam_steps),) if with_warmup else ()
    for phase, adam_steps in (*phases, ("main", config.adam_steps)):
        for j in range(config.stages):
            if adam_steps:
                tasks.append(TrainTask(phase, j, "adam", adam_steps))
            if config.lbfgs_steps:
                tasks.append(TrainTask(phase, j, "lbfgs", config.lbfgs_steps))
        if adam_steps and phase == "main":  # repairs: each runs only while violated
            tasks += [TrainTask(phase, config.stages + r, "adam", adam_steps)
                      for r in range(config.repair_stages)]
    return tasks


def _stage_problem(problem: ControlProblem, stage: int, stages: int,
                   warm: list[Any] | None) -> ControlProblem:
    """The main problem with boundary velocities moved from the warm-up's towards the target."""
    if warm is None:
        return problem
    frac = 1.0 - stage / (stages - 1) if stages > 1 else 0.0
    half = problem.state_dim // 2
    x0, xT = problem.x0.copy(), problem.xT.copy()
    x0[half:] += frac * (np.asarray(warm[0]) - x0[half:])
    xT[half:] += frac * (np.asarray(warm[1]) - xT[half:])
    return problem.with_boundary(x0, xT)


def task_data(trainer: Trainer, task: TrainTask, warm: list[Any] | None) -> StageData:
    """The stage inputs of `task`: the warm-up problem as is, the main one's moved boundary."""
    eps, l = trainer.config.task_schedule()[task.stage]
    data = trainer.stage_data(_task_problem(trainer, task.phase, task.stage, warm), eps, l)
    if task.stage < trainer.config.stages:
        return data
    return data._replace(lr_scale=jnp.asarray(trainer.config.repair_lr_scale, trainer.dtype))


def _task_problem(trainer: Trainer, phase: str, stage: int,
                  warm: list[Any] | None) -> ControlProblem:
    stages = trainer.config.stages  # a repair stage keeps the last stage's boundary
    return (trainer.problem if phase == "warmup" else
            _stage_problem(trainer.problem, min(stage, stages - 1), stages, warm))


def _history_entry(task: TrainTask, state: TrainState, config: TSympOCNetConfig,
                   start: float) -> dict[str, Any]:
    eps, l = config.task_schedule()[task.stage]
    return {"phase": task.phase, "stage": task.stage, "kind": task.kind,
            "step": int(state.step), "stopped_early": bool(state.stopped),
            "loss": float(state.loss),
            "best_loss": float(state.best_loss), "h_min": float(state.h_min),
            "eps": eps, "l": l, "time_s": time.perf_counter() - start}


def _check_finite(state: TrainState, task: TrainTask, config: TSympOCNetConfig) -> None:
    """The NaN guard: raises TrainingDivergedError once a step was not finite."""
    if not bool(state.finite):
        raise TrainingDivergedError(
            f"training diverged: the loss became NaN or infinite in the {task.phase} "
            f"phase, stage {task.stage} ({task.kind}), near step {int(state.step)}; "
            f"lower `learning_rate` (now {config.learning_rate}), use dtype "
            f"float64, or check the initial parameters")


def _stop_early(best_before: float, best_after: float, h_min: float, rtol: float) -> bool:
    """The stopping rule of ``stop_rtol``: no constraint violated at the evaluation times,
    and the last chunk lowered the best evaluated loss by less than `rtol` of it."""
    return (h_min >= 0.0 and np.isfinite(best_before) and np.isfinite(best_after)
            and best_before - best_after < rtol * best_before)


def _task_result(state: TrainState) -> Any:
    """A finished task's parameters: the best evaluated ones if any was finite (a task
    skipped because its start was clear evaluated none: its entry parameters)."""
    return state.best_params if bool(jnp.isfinite(state.best_loss)) else state.params


def _run_task(tr: Trainer, index: int, task: TrainTask, state: TrainState,
              warm: list[Any] | None, observers: Sequence[TrainObserver], done: int,
              start: float) -> tuple[TrainState, int]:
    """Runs the chunks of one task to its end; returns its state and the run's steps done."""
    data = task_data(tr, task, warm)
    chunk, chunk_len = ((tr.adam_chunk, tr.adam_chunk_len) if task.kind == "adam"
                        else (tr.lbfgs_chunk, tr.lbfgs_chunk_len))
    rtol = tr.config.stop_rtol if task.kind == "adam" else None
    stages = tr.config.stages
    until_clear = task.kind == "adam" and (task.stage >= stages or (
        tr.config.stop_when_clear and task.stage < stages - 1))

    def tell(ran: int) -> None:
        report = ChunkDone(index, task, state, _history_entry(task, state, tr.config, start),
                           ran, done, int(state.step) >= task.steps or bool(state.stopped),
                           warm)
        for obs in observers:
            obs.on_chunk(report)

    if until_clear and int(state.step) == 0 and not bool(state.stopped):
        loss, h_min = tr.evaluate(state.params, data)  # clear on entry: skip the stage
        if float(h_min) >= 0.0:
            state = state._replace(stopped=jnp.asarray(True), loss=loss, h_min=h_min)
            tell(0)
    while int(state.step) < task.steps and not bool(state.stopped):
        before, best_before = int(state.step), float(state.best_loss)
        state = chunk(state, data, jnp.asarray(min(chunk_len, task.steps - before), jnp.int32))
        _check_finite(state, task, tr.config)
        more = int(state.step) < task.steps
        if until_clear and float(state.h_min) >= 0.0:
            # the evaluation (h_min) was of the current parameters: they are the result,
            # also after the task's last chunk (not an earlier best-loss one that overlaps)
            state = state._replace(stopped=jnp.asarray(more), best_params=state.params)
        elif more and rtol is not None and _stop_early(best_before, float(state.best_loss),
                                                       float(state.h_min), rtol):
            state = state._replace(stopped=jnp.asarray(True))
        ran = int(state.step) - before
        done += ran
        tell(ran)
    return state, done


def run_tasks(trainers: dict[str, Trainer], tasks: Sequence[TrainTask], *, key: jax.Array,
              init_params: Any = None, observers: Sequence[TrainObserver] = (),
              resume: ResumePoint | None = None,
              start: float | None = None) -> tuple[Any, list[Any] | None]:
    """Runs `tasks` chunk by chunk, telling `observers` after every chunk.

    Parameters carry from task to task within a phase; the first task of a phase
    starts from `init_params` (main phase) or the network's initialisation
    ``fold_in(key, 1000 + task index)``; task i draws its times from
    ``fold_in(key, i)``. After the last warm-up task its boundary velocities are
    taken (they move the main phase's boundary).

    Args:
        trainers: The compiled trainer of each phase ("warmup", "main") in `tasks`.
        tasks: The tasks (:func:`plan_tasks`).
        key: PRNG key of the run.
        init_params: Parameters of the main phase's first task (None: initialise).
        observers: Called with ``start``, ``on_chunk`` and ``close``
            (:mod:`planners.tsympocnet.observers`), in this order.
        resume: Continue inside a task from a checkpoint.
        start: ``time.perf_counter()`` of the run's start (for ``time_s``); default now.

    Returns:
        (parameters of the last task, warm-up boundary velocities or None).

    Raises:
        TrainingDivergedError: If the loss or gradient becomes non-finite.
    """
    start = time.perf_counter() if start is None else start
    first, state, warm = (0, None, None) if resume is None else resume[:3]
    done = sum(t.steps for t in tasks[:first]) + (int(state.step) if state is not None else 0)
    run = RunStart(tuple(tasks), first, sum(t.steps for t in tasks), done)
    params: Any = None
    try:
        for obs in observers:
            obs.start(run)
        for index in range(first, len(tasks)):
            task, tr = tasks[index], trainers[tasks[index].phase]
            if state is None:
                if index == 0 or tasks[index - 1].phase != task.phase:
                    params = (init_params if task.phase == "main" and init_params is not None
                              else tr.model.init(jax.random.fold_in(key, 1_000 + index)))
                state = tr.init_state(params, task.kind, jax.random.fold_in(key, index))
            state, done = _run_task(tr, index, task, state, warm, observers, done, start)
            params, state = _task_result(state), None
            if task.phase == "warmup" and (index + 1 == len(tasks)
                                           or tasks[index + 1].phase != "warmup"):
                warm = _boundary_velocities(tr, params)
    finally:
        for obs in observers:
            obs.close()
    return params, warm


def _restore(path: str, config: TSympOCNetConfig, tasks: Sequence[TrainTask],
             trainers: dict[str, Trainer]) -> ResumePoint:
    """The resume point stored in the checkpoint `path` of a run of `config`."""
    meta = read_checkpoint_meta(path)
    if meta.get("config") != config.to_dict() or meta.get("n_tasks") != len(tasks):
        raise ValueError(f"{path}: the checkpoint was written with another config; "
                         f"delete it or run without --resume")
    task = tasks[meta["task"]]
    tr = trainers[task.phase]
    template = tr.init_state(tr.model.init(jax.random.PRNGKey(0)), task.kind,
                             jax.random.PRNGKey(0))
    state, _ = load_checkpoint(path, template)
    return ResumePoint(meta["task"], state, meta["warmup_velocities"], meta["history"])


def _observers(history: HistoryRecorder, progress: bool, checkpoint: str | None,
               config: TSympOCNetConfig, n_tasks: int,
               callback: Callable[[dict[str, Any]], None] | None) -> list[TrainObserver]:
    """The observers of :func:`train`: history, bar, checkpointer, callback (in this order)."""
    observers: list[TrainObserver] = [history]
    if progress:
        observers.append(ProgressBar())
    if checkpoint:
        observers.append(Checkpointer(checkpoint, config.to_dict(), n_tasks,
                                      config.checkpoint_every, history))
    if callback is not None:
        observers.append(CallbackObserver(callback))
    return observers


def train(problem: ControlProblem, config: TSympOCNetConfig,
          model_fn: Callable[[ControlProblem, TSympOCNetConfig], Model], *, key: jax.Array,
          init_params: Any = None, progress: bool = False, checkpoint_dir: str | None = None,
          resume: bool = False, callback: Callable[[dict[str, Any]], None] | None = None
          ) -> TrainResult:
    """Trains `model_fn(problem, config)` on `problem` through every stage.

    Builds the trainers and tasks, restores a checkpoint if asked, and runs
    :func:`run_tasks` with the observers that the arguments ask for
    (:mod:`planners.tsympocnet.observers`).

    Args:
        problem: The (second-order) control problem of the scenario.
        config: Hyper-parameters.
        model_fn: Builds the model (TSympOCNet or PINN) for a problem.
        key: PRNG key (``jax.random.PRNGKey(seed)``).
        init_params: Parameters to start the main phase from (warm start; skips the
            warm-up).
        progress: Show a tqdm progress bar with the loss and the least constraint value.
        checkpoint_dir: Write ``checkpoint.npz`` there every ``checkpoint_every`` steps.
        resume: Continue from the checkpoint in `checkpoint_dir` if there is one.
        callback: Called with each history entry after every chunk (may raise to stop).

    Raises:
        TrainingDivergedError: If the loss or gradient becomes non-finite.
        ValueError: If the checkpoint does not match this run.
    """
    if problem.first_order:
        raise ValueError("`problem` must be the second-order problem; the warm-up one is "
                         "built from it")
    start = time.perf_counter()
    ckpt = os.path.join(checkpoint_dir, CHECKPOINT_NAME) if checkpoint_dir else None
    main_model = model_fn(problem, config)
    resuming = bool(resume and ckpt and os.path.exists(ckpt))
    if init_params is None and not resuming:
        init_params = initial_params(problem, config, main_model,
                                     key=jax.random.fold_in(key, 2_000))
    with_warmup = config.warmup and init_params is None
    tasks = plan_tasks(config, with_warmup)
    trainers: dict[str, Trainer] = {"main": Trainer(main_model, problem, config)}
    if with_warmup:
        warm_problem = warmup_problem(problem)
        trainers["warmup"] = Trainer(model_fn(warm_problem, config), warm_problem, config)
    if init_params is not None:
        _check_like(init_params, trainers["main"].model.init, "init_params")
    point = _restore(ckpt, config, tasks, trainers) if resuming else None
    history = HistoryRecorder(point.history if point is not None else None)
    params, warm = run_tasks(
        trainers, tasks, key=key, init_params=init_params, resume=point, start=start,
        observers=_observers(history, progress, ckpt, config, len(tasks), callback))
    main = trainers["main"]
    eps, l = config.schedule()[-1]
    data = main.stage_data(_task_problem(main, "main", config.stages - 1, warm), eps, l)
    return TrainResult(params=params, model=main.model, problem=problem, data=data,
                       history=history.entries, iterations=_steps_run(history.entries),
                       runtime_s=time.perf_counter() - start, warmup_velocities=warm)


def _steps_run(history: Sequence[dict[str, Any]]) -> int:
    """Steps the run made: each task's last step (less than its budget if it stopped early)."""
    last = {(h["phase"], h["stage"], h["kind"]): h["step"] for h in history}
    return int(sum(last.values()))


def warmup_problem(problem: ControlProblem) -> ControlProblem:
    """The first-order warm-up problem w' = u of a second-order `problem` (positions only)."""
    half = problem.state_dim // 2
    return ControlProblem(**{**problem.__dict__, "first_order": True,
                             "x0": problem.x0[:half], "xT": problem.xT[:half]})


def _check_like(params: Any, init: Callable[[jax.Array], Any], name: str) -> None:
    """Raises ValueError unless `params` has the structure and shapes `init` produces."""
    expected = jax.eval_shape(init, jax.random.PRNGKey(0))
    got_leaves, got_def = jax.tree_util.tree_flatten(params)
    exp_leaves, exp_def = jax.tree_util.tree_flatten(expected)
    shapes = [tuple(np.shape(a)) for a in got_leaves]
    if got_def != exp_def or shapes != [tuple(e.shape) for e in exp_leaves]:
        raise ValueError(f"`{name}` must be parameters of the same model and problem size "
                         f"(another method, config or number of drones?); expected leaf shapes "
                         f"{[tuple(e.shape) for e in exp_leaves][:4]}..., got {shapes[:4]}...")


def _boundary_velocities(trainer: Trainer, params: Any) -> list[list[float]]:
    """u(0), u(T) = p(0), p(T) of the first-order solution (w' = u = p)."""
    t = jnp.asarray([0.0, trainer.problem.horizon], trainer.dtype)
    latent = trainer.stage_data(trainer.problem, 1.0, 1.0).latent
    _, p, _, _ = trainer.model.trajectory(params, latent, t)
    p = np.asarray(p, np.float64)
    return [p[0].tolist(), p[1].tolist()]
