"""Trainer: compiles once, solves the unconstrained LQR, resumes exactly, stops on NaN, warms up,
tells its observers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.observers import HistoryRecorder
from planners.tsympocnet.trainer import (
    StageData,
    Trainer,
    TrainingDivergedError,
    TrainState,
    TrainTask,
    _run_task,
    _task_result,
    plan_tasks,
    run_tasks,
    task_data,
    train,
)
from tsymp_env.builtins import make_scenario
from tsymp_env.scenario import Scenario

pytestmark = pytest.mark.usefixtures("jax_compile_cache")

TINY = TSympOCNetConfig(hidden=8, stages=2, adam_steps=40, lbfgs_steps=0, n_times=16,
                        latent_grid=101, chunk=10, checkpoint_every=10, learning_rate=1e-3)


def _resume_after(prob, cfg, key, tmp_path, stop_at):
    """Trains with a checkpoint, interrupted after the chunk where `stop_at(entry, count)`
    holds, then resumes from the checkpoint: the resumed run's result."""

    class Stop(Exception):
        pass

    count = 0

    def interrupt(entry):
        nonlocal count
        count += 1
        if stop_at(entry, count):
            raise Stop

    with pytest.raises(Stop):
        train(prob, cfg, tsympocnet_model, key=key, checkpoint_dir=str(tmp_path),
              callback=interrupt)
    assert (tmp_path / "checkpoint.npz").exists()
    return train(prob, cfg, tsympocnet_model, key=key, checkpoint_dir=str(tmp_path),
                 resume=True)


def _assert_same_params(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _free_scenario():
    """One drone, no walls, no obstacles: no constraint at all, k = 0."""
    return Scenario(name="free", dim=2, horizon=10.0, radius=0.02, starts=[[-0.5, 0.2]],
                    goals=[[0.5, -0.3]], start_velocities=[[0.05, 0.0]])


def test_chunk_does_not_recompile_and_evaluates_its_last_parameters():
    s = make_scenario("room_swap", n_agents=4)
    prob = ControlProblem.from_scenario(s)
    tr = Trainer(tsympocnet_model(prob, TINY), prob, TINY)
    state = tr.init_state(tr.model.init(jax.random.PRNGKey(0)), "adam", jax.random.PRNGKey(1))
    d1 = tr.stage_data(prob, 1e-5, 1e-3)
    other = prob.with_boundary(prob.x0 + 0.01, prob.xT)  # a warm-up stage moves the boundary
    d2 = tr.stage_data(other, 2e-5, 5e-4)
    n = jnp.asarray(10, jnp.int32)
    state = tr.adam_chunk(state, d1, n)
    # The chunk's evaluation pass (inside its scan) is the loss at the uniform times of
    # the parameters after its steps; the first one is the best so far.
    loss, h_min = tr.evaluate(state.params, d1)
    np.testing.assert_allclose(float(state.best_loss), float(loss), rtol=1e-6)
    np.testing.assert_allclose(float(state.h_min), float(h_min), rtol=1e-6)
    for a, b in zip(jax.tree_util.tree_leaves(state.best_params),
                    jax.tree_util.tree_leaves(state.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    state = tr.adam_chunk(state, d2, jnp.asarray(3, jnp.int32))
    state = tr.adam_chunk(state, d1, jnp.asarray(3, jnp.int32))
    assert tr.adam_chunk._cache_size() == 1
    assert int(state.step) == 10 + 3 + 3


def test_stop_rtol_ends_a_stage_at_the_first_chunk_that_meets_the_rule(tmp_path):
    """Every chunk before the stop lowered the best loss by at least rtol (or violated a
    constraint); the stopping one did not; the next stage starts; a run interrupted
    after the stop resumes to the same parameters."""
    prob = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
    rtol = 0.5
    cfg = TINY.replace(adam_steps=400, stop_rtol=rtol, learning_rate=1e-2)
    full = train(prob, cfg, tsympocnet_model, key=jax.random.PRNGKey(5))
    stopped_stages = set()
    for stage in range(cfg.stages):
        entries = [h for h in full.history if h["stage"] == stage]
        best_before = [np.inf] + [h["best_loss"] for h in entries[:-1]]
        meets = [h["h_min"] >= 0 and np.isfinite(b) and b - h["best_loss"] < rtol * b
                 for h, b in zip(entries, best_before)]
        flags = [h["stopped_early"] for h in entries]
        if flags[-1]:
            stopped_stages.add(stage)
            assert meets[-1] and not any(meets[:-1]) and entries[-1]["step"] < cfg.adam_steps
        else:
            assert not any(meets[:-1]) and entries[-1]["step"] == cfg.adam_steps
        assert not any(flags[:-1])
    assert stopped_stages, "no stage stopped early: the rule was not exercised"
    assert full.iterations == sum(max(h["step"] for h in full.history if h["stage"] == j)
                                  for j in range(cfg.stages)) < cfg.stages * cfg.adam_steps

    first_stop = next(i for i, h in enumerate(full.history) if h["stopped_early"])
    # interrupted one chunk after the first stop
    resumed = _resume_after(prob, cfg, jax.random.PRNGKey(5), tmp_path,
                            lambda entry, count: count == first_stop + 2)
    _assert_same_params(full.params, resumed.params)
    assert [h["step"] for h in resumed.history] == [h["step"] for h in full.history]


@pytest.mark.slow  # the L-BFGS program takes 20-50 s to compile on 2 shared cores
@pytest.mark.slow_ci
def test_unconstrained_plan_equals_analytic_lqr():
    """No constraints, k = 0: the optimum is the latent LQR (cubic + start velocity) itself.

    The network starts far from the identity (K scaled up), so training must bring it back.
    """
    s = _free_scenario()
    prob = ControlProblem.from_scenario(s)
    # T^4 amplifies costate residuals into position errors: polish with L-BFGS
    cfg = TINY.replace(stages=1, adam_steps=200, lbfgs_steps=200, learning_rate=3e-3,
                       chunk=100, n_times=32)
    model = tsympocnet_model(prob, cfg)
    init = model.init(jax.random.PRNGKey(0))
    up = jnp.asarray([30.0, 0.0, 30.0, 0.0])[:, None]  # push the up (position) modules only
    biases = init.mlp.biases[:-1] + (init.mlp.biases[-1] + up,)
    init = init._replace(K=init.K * 30.0, b=init.b + 1.0, mlp=init.mlp._replace(biases=biases))
    t = jnp.linspace(0.0, 10.0, 201)
    lat = Trainer(model, prob, cfg.replace(latent_grid=201)).stage_data(prob, 1.0, 1.0).latent
    traj = jax.jit(lambda p: model.trajectory(p, lat, t))
    exact = np.asarray(lat.z)[:, :2]  # the latent LQR positions on the same 201 times
    before = np.max(np.abs(np.asarray(traj(init)[0])[:, :2] - exact))
    result = train(prob, cfg, tsympocnet_model, key=jax.random.PRNGKey(0), init_params=init)
    after = np.max(np.abs(np.asarray(traj(result.params)[0])[:, :2] - exact))
    assert before > 1e-2
    assert after < before / 10 and after < 2e-3, (before, after)


def test_resume_after_interruption_equals_uninterrupted(tmp_path):
    s = make_scenario("room_swap", n_agents=4)
    prob = ControlProblem.from_scenario(s)
    full = train(prob, TINY, tsympocnet_model, key=jax.random.PRNGKey(5))
    resumed = _resume_after(prob, TINY, jax.random.PRNGKey(5), tmp_path,
                            lambda entry, count: count == 6)  # inside the second stage
    _assert_same_params(full.params, resumed.params)
    assert [h["loss"] for h in resumed.history] == [h["loss"] for h in full.history]
    # a checkpoint of another config is refused
    with pytest.raises(ValueError, match="another config"):
        train(prob, TINY.replace(learning_rate=2e-3), tsympocnet_model,
              key=jax.random.PRNGKey(5), checkpoint_dir=str(tmp_path), resume=True)


def test_nan_guard_stops_with_message():
    s = make_scenario("room_swap", n_agents=4)
    prob = ControlProblem.from_scenario(s)
    init = tsympocnet_model(prob, TINY).init(jax.random.PRNGKey(0))
    init = init._replace(b=init.b.at[0, 0].set(jnp.nan))
    with pytest.raises(TrainingDivergedError, match="diverged.*NaN or infinite.*learning_rate"):
        train(prob, TINY, tsympocnet_model, key=jax.random.PRNGKey(0), init_params=init)


def test_init_params_of_another_size_rejected():
    prob4 = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
    prob8 = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=8))
    init = tsympocnet_model(prob8, TINY).init(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="init_params"):
        train(prob4, TINY, tsympocnet_model, key=jax.random.PRNGKey(0), init_params=init)


@pytest.mark.slow  # about 25 s (compiles the first-order and the main program)
@pytest.mark.slow_ci  # the only check of the paper presets' warm-up phase
def test_warmup_runs_and_seeds_boundary_velocities():
    s = make_scenario("four_agents")
    prob = ControlProblem.from_scenario(s)
    cfg = TINY.replace(warmup=True, warmup_steps=20, stages=3, adam_steps=10)
    result = train(prob, cfg, tsympocnet_model, key=jax.random.PRNGKey(0))
    phases = [h["phase"] for h in result.history]
    assert phases.count("warmup") == 3 * 2 and phases[-1] == "main"
    v0, vT = (np.asarray(v) for v in result.warmup_velocities)
    # the first-order solution heads from each corner towards the opposite one
    direction = (s.goals - s.starts).ravel()
    assert np.all(v0 * direction > 0) and np.all(vT * direction > 0)
    # the last stage is the true problem: zero end velocities
    np.testing.assert_allclose(np.asarray(result.data.latent.x0)[8:], 0.0)


@pytest.mark.slow  # compiles the L-BFGS program
def test_resume_inside_lbfgs_polish_equals_uninterrupted(tmp_path):
    prob = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
    cfg = TINY.replace(stages=1, adam_steps=20, lbfgs_steps=20)
    full = train(prob, cfg, tsympocnet_model, key=jax.random.PRNGKey(1))
    resumed = _resume_after(prob, cfg, jax.random.PRNGKey(1), tmp_path,
                            lambda entry, count: entry["kind"] == "lbfgs" and entry["step"] == 10)
    _assert_same_params(full.params, resumed.params)


class _Recorder:
    """An observer that logs its calls; raises in on_chunk number `stop_at` if given."""

    def __init__(self, stop_at: int | None = None):
        self.calls, self.stop_at = [], stop_at

    def start(self, run):
        self.calls.append(("start", run.total_steps, run.done_steps))

    def on_chunk(self, chunk):
        self.calls.append(("chunk", chunk.index, chunk.ran, chunk.done_steps, chunk.finished))
        if len(self.calls) - 1 == self.stop_at:
            raise KeyboardInterrupt

    def close(self):
        self.calls.append(("close",))


def test_observers_see_start_every_chunk_and_close_even_when_stopped():
    prob = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
    cfg = TINY.replace(adam_steps=25)  # chunks of 10, 10, 5 per stage
    tr = Trainer(tsympocnet_model(prob, cfg), prob, cfg)
    tasks = plan_tasks(cfg, with_warmup=False)
    rec = _Recorder()
    params, warm = run_tasks({"main": tr}, tasks, key=jax.random.PRNGKey(0), observers=[rec])
    assert warm is None and params is not None
    assert rec.calls[0] == ("start", 50, 0) and rec.calls[-1] == ("close",)
    chunks = rec.calls[1:-1]
    assert [c[1:3] for c in chunks] == [(0, 10), (0, 10), (0, 5), (1, 10), (1, 10), (1, 5)]
    assert [c[3] for c in chunks] == [10, 20, 25, 35, 45, 50]  # steps done of the run
    assert [c[4] for c in chunks] == [False, False, True] * 2  # the last chunk ends a task
    stopping = _Recorder(stop_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_tasks({"main": tr}, tasks, key=jax.random.PRNGKey(0), observers=[stopping])
    assert len(stopping.calls) == 4 and stopping.calls[-1] == ("close",)


@pytest.mark.parametrize("bad, match", [(0.0, "stop_rtol.*> 0"), (-0.1, "stop_rtol.*> 0"),
                                        (1.0, r"stop_rtol.*\(0, 1\), got 1.0"),
                                        ("0.3", "stop_rtol"), (True, "stop_rtol")])
def test_bad_stop_rtol_is_refused(bad, match):
    with pytest.raises((TypeError, ValueError), match=match):
        TINY.replace(stop_rtol=bad)
    assert TINY.replace(stop_rtol=0.25).stop_rtol == 0.25
    assert TSympOCNetConfig.from_dict(TINY.replace(stop_rtol=0.25).to_dict()).stop_rtol == 0.25


def _clear(entry):
    return entry["h_min"] >= 0.0


# 33 evaluation times include t = T/2, where the straight lines of the four drones meet
# (TINY's 16 miss it, and the start would look clear).
CROSSING = TINY.replace(n_times=33)


class _Scripted:
    """A trainer stand-in: its evaluations and chunks report scripted least clearances (a
    chunk adds 1 to the parameter), so the stopping rules are checked step by step."""

    def __init__(self, config, entry, chunks):
        self.config, self.problem, self.adam_chunk_len = config, None, config.chunk
        self.dtype = jnp.float32
        self.entry, self.chunks, self.evaluations = list(entry), list(chunks), 0

    def stage_data(self, problem, eps, l):
        return StageData(None, jnp.asarray(eps), jnp.asarray(l), jnp.asarray(1.0))

    def evaluate(self, params, data):
        self.evaluations += 1
        return jnp.asarray(1.0), jnp.asarray(self.entry.pop(0))

    def adam_chunk(self, state, data, n_active):
        return state._replace(params=state.params + 1.0, step=state.step + n_active,
                              loss=jnp.asarray(1.0), best_loss=jnp.asarray(1.0),
                              h_min=jnp.asarray(self.chunks.pop(0)))


def _scripted_run(cfg, stage, entry=(), chunks=()):
    """(steps run, stopped, result parameter, evaluations, chunks left) of one Adam task."""
    fake = _Scripted(cfg, entry, chunks)
    z = jnp.asarray(0.0)
    state = TrainState(params=z, opt_state=None, key=jax.random.PRNGKey(0),
                       step=jnp.asarray(0), best_params=z, best_loss=jnp.asarray(jnp.inf),
                       loss=z, h_min=jnp.asarray(jnp.inf), finite=jnp.asarray(True),
                       stopped=jnp.asarray(False))
    task = TrainTask("main", stage, "adam", cfg.adam_steps)
    state, done = _run_task(fake, 0, task, state, None, [], 0, 0.0)
    return (int(state.step), bool(state.stopped), float(_task_result(state)),
            fake.evaluations, len(fake.chunks))


def test_stop_when_clear_ends_an_early_stage_at_its_first_clear_evaluation():
    cfg = TINY.replace(stages=2, adam_steps=50, chunk=10, stop_when_clear=True)
    # violated on entry and after the first chunk, clear after the second: stops there,
    # and hands on the clear parameters (two chunks: 2.0), not the best-loss ones
    assert _scripted_run(cfg, 0, [-0.1], [-0.05, 0.01, 0.02, 0.03, 0.04]) == (20, True, 2.0, 1, 3)
    # clear on entry: skipped, no chunk run, the entry parameters handed on
    assert _scripted_run(cfg, 0, [0.0], [-1.0] * 5) == (0, True, 0.0, 1, 5)
    # the last stage is not affected: every chunk runs, no entry evaluation
    assert _scripted_run(cfg, 1, [], [0.01] * 5)[:2] == (50, False)
    # without the option the first stage runs to its end too
    off = cfg.replace(stop_when_clear=False)
    assert _scripted_run(off, 0, [], [0.01] * 5)[:2] == (50, False)


def test_a_repair_stage_runs_only_while_violated_with_or_without_stop_when_clear():
    for flag in (False, True):
        cfg = TINY.replace(stages=2, adam_steps=30, chunk=10, repair_stages=2,
                           stop_when_clear=flag)
        assert _scripted_run(cfg, 2, [0.001], [-1.0] * 3) == (0, True, 0.0, 1, 3)
        assert _scripted_run(cfg, 2, [-0.1], [-0.1, 0.0, 0.1]) == (20, True, 2.0, 1, 1)
        # still violated after its budget: it ends there, like any stage
        assert _scripted_run(cfg, 3, [-0.1], [-0.1] * 3)[:2] == (30, False)
        # clear only after its last chunk: those parameters (3.0) are its result
        assert _scripted_run(cfg, 2, [-0.1], [-0.1, -0.1, 0.0]) == (30, False, 3.0, 1, 0)


def test_stop_when_clear_skips_a_stage_whose_start_is_clear():
    """No constraint at all: every start is clear, so each stage before the last is skipped
    (one entry at step 0) and the last stage runs; the skipped stage hands on its start."""
    prob = ControlProblem.from_scenario(_free_scenario())
    cfg = TINY.replace(stages=3, stop_when_clear=True)
    result = train(prob, cfg, tsympocnet_model, key=jax.random.PRNGKey(0))
    assert [(h["stage"], h["step"], h["stopped_early"]) for h in result.history[:2]] == [
        (0, 0, True), (1, 0, True)]
    assert [h["step"] for h in result.history[2:]] == [10, 20, 30, 40]
    assert result.iterations == 40


def test_repair_stages_follow_the_last_stage_at_raised_eps_and_run_only_while_violated():
    prob = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
    cfg = CROSSING.replace(stages=2, adam_steps=100, eps0=1e-5, n1=0.1, repair_stages=2,
                       learning_rate=1e-2, repair_lr_scale=0.5)
    tasks = plan_tasks(cfg, with_warmup=False)
    assert [(t.stage, t.kind, t.steps) for t in tasks] == [
        (0, "adam", 100), (1, "adam", 100), (2, "adam", 100), (3, "adam", 100)]
    warm = plan_tasks(cfg.replace(warmup=True), with_warmup=True)
    assert [(t.phase, t.stage) for t in warm if t.stage >= cfg.stages] == [("main", 2),
                                                                          ("main", 3)]
    eps_last = cfg.schedule()[-1][0]
    assert cfg.task_schedule()[2:] == [(eps_last * 10, cfg.l0), (eps_last * 100, cfg.l0)]
    assert cfg.total_steps == 400
    tr = Trainer(tsympocnet_model(prob, cfg), prob, cfg)
    repair = tasks[2:]
    # a violated start (the straight lines): the first repair runs until clear
    init = tr.model.init(jax.random.PRNGKey(0))
    history = HistoryRecorder()
    run_tasks({"main": tr}, repair, key=jax.random.PRNGKey(1), init_params=init,
              observers=[history])
    rec = history.entries
    first = [h for h in rec if h["stage"] == 2]
    assert first[0]["step"] > 0 and first[0]["eps"] == pytest.approx(eps_last * 10)
    assert not any(_clear(h) for h in first[:-1])
    if _clear(first[-1]):  # it cleared: the second repair is skipped at its start
        assert [(h["stage"], h["step"]) for h in rec if h["stage"] == 3] == [(3, 0)]
    else:
        assert first[-1]["step"] == 100 and any(h["stage"] == 3 and h["step"] > 0 for h in rec)
    # a clear start: every repair is skipped and hands on its start unchanged
    free = ControlProblem.from_scenario(_free_scenario())
    tr_free = Trainer(tsympocnet_model(free, cfg), free, cfg)
    init = tr_free.model.init(jax.random.PRNGKey(0))
    history = HistoryRecorder()
    params, _ = run_tasks({"main": tr_free}, repair, key=jax.random.PRNGKey(1),
                          init_params=init, observers=[history])
    rec = history.entries
    assert [(h["stage"], h["step"], h["stopped_early"]) for h in rec] == [
        (2, 0, True), (3, 0, True)]
    _assert_same_params(params, init)


def test_a_repair_step_is_the_adam_step_scaled_by_repair_lr_scale():
    with jax.enable_x64(True):  # float64: the parameter update is far above rounding
        prob = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
        cfg = TINY.replace(repair_stages=1, repair_lr_scale=0.25, dtype="float64")
        tr = Trainer(tsympocnet_model(prob, cfg), prob, cfg)
        state = tr.init_state(tr.model.init(jax.random.PRNGKey(0)), "adam",
                              jax.random.PRNGKey(1))
        tasks = plan_tasks(cfg, with_warmup=False)
        stage, repair = task_data(tr, tasks[-2], None), task_data(tr, tasks[-1], None)
        assert float(stage.lr_scale) == 1.0 and float(repair.lr_scale) == 0.25
        full, _ = tr.step(state, stage)
        scaled, _ = tr.step(state, repair._replace(eps=stage.eps))
        moved = 0.0
        for p0, a, b in zip(*(jax.tree_util.tree_leaves(x) for x in
                              (state.params, full.params, scaled.params))):
            step = np.asarray(a) - np.asarray(p0)
            np.testing.assert_allclose(np.asarray(b) - np.asarray(p0), 0.25 * step,
                                       rtol=1e-9, atol=1e-15)
            moved = max(moved, float(np.abs(step).max()))
        assert moved > 1e-6


def test_resume_inside_a_repair_stage_equals_uninterrupted(tmp_path):
    prob = ControlProblem.from_scenario(make_scenario("room_swap", n_agents=4))
    cfg = CROSSING.replace(stages=1, adam_steps=30, eps0=1e-9, repair_stages=2)
    full = train(prob, cfg, tsympocnet_model, key=jax.random.PRNGKey(2))
    assert any(h["stage"] == 1 and h["step"] > 10 for h in full.history), \
        "the first repair ended within one chunk: no interruption inside it to test"
    resumed = _resume_after(prob, cfg, jax.random.PRNGKey(2), tmp_path,
                            lambda entry, count: entry["stage"] == 1 and entry["step"] == 10)
    _assert_same_params(full.params, resumed.params)
    assert [h["step"] for h in resumed.history] == [h["step"] for h in full.history]


@pytest.mark.parametrize("field, bad, match", [
    ("stop_when_clear", 1, "stop_when_clear.*bool"),
    ("repair_stages", -1, "repair_stages"), ("repair_stages", 1.5, "repair_stages"),
    ("repair_lr_scale", 0.0, "repair_lr_scale"), ("repair_lr_scale", 1.5, "repair_lr_scale"),
    ("repair_lr_scale", "0.1", "repair_lr_scale")])
def test_bad_stop_when_clear_and_repair_fields_are_refused(field, bad, match):
    with pytest.raises((TypeError, ValueError), match=match):
        TINY.replace(**{field: bad})
    good = TINY.replace(stop_when_clear=True, repair_stages=2, repair_lr_scale=0.5)
    assert TSympOCNetConfig.from_dict(good.to_dict()) == good
