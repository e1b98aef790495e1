"""Observers of a training run: progress bar, checkpoints, history, a user callback.

The training loop (:func:`planners.tsympocnet.trainer.run_tasks`) does one job: it
runs the compiled chunks of every task. Everything else that happens between chunks
is an observer with three methods, in the manner of diffrax's progress meters:

- ``start(run)`` once before the first chunk, with a :class:`RunStart` (how many
  steps the run has and how many a resumed run has already done);
- ``on_chunk(chunk)`` after every chunk, with a :class:`ChunkDone` (the task, the
  state, the history entry, the steps done so far); it may raise to stop the run;
- ``close()`` once at the end, also when the run stops on an exception.

Observers are called in the order given, so one that reads another's record (the
checkpointer reads the history) comes after it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from planners.tsympocnet.checkpoint import save_checkpoint

if TYPE_CHECKING:
    from planners.tsympocnet.trainer import TrainState, TrainTask

__all__ = ["CallbackObserver", "Checkpointer", "ChunkDone", "HistoryRecorder", "ProgressBar",
           "RunStart", "TrainObserver"]


class RunStart(NamedTuple):
    """What an observer learns before the first chunk.

    Attributes:
        tasks: Every task of the run, in order.
        first_task: Index of the task the run starts (or resumes) in.
        total_steps: Steps of all tasks together.
        done_steps: Steps already done (non-zero when resuming from a checkpoint).
    """

    tasks: tuple[TrainTask, ...]
    first_task: int
    total_steps: int
    done_steps: int


class ChunkDone(NamedTuple):
    """What an observer learns after one chunk.

    Attributes:
        index: Index of the current task in ``RunStart.tasks``.
        task: The current task.
        state: The task's state after the chunk.
        entry: The history entry of the chunk (phase, stage, kind, step, loss,
            best_loss, h_min, eps, l, time_s).
        ran: Steps this chunk ran.
        done_steps: Steps of the whole run done so far.
        finished: Whether the task is complete after this chunk.
        warmup_velocities: The warm-up's boundary velocities once known, else None.
    """

    index: int
    task: TrainTask
    state: TrainState
    entry: dict[str, Any]
    ran: int
    done_steps: int
    finished: bool
    warmup_velocities: list[Any] | None


class TrainObserver(Protocol):
    """Anything with ``start``, ``on_chunk`` and ``close`` (see the module)."""

    def start(self, run: RunStart) -> None: ...

    def on_chunk(self, chunk: ChunkDone) -> None: ...

    def close(self) -> None: ...


class HistoryRecorder:
    """Keeps the history entries of the run (those of a resumed run's first part first).

    Args:
        entries: Entries recorded before this call (from a checkpoint); copied.
    """

    def __init__(self, entries: list[dict[str, Any]] | None = None):
        self.entries: list[dict[str, Any]] = list(entries or [])

    def start(self, run: RunStart) -> None:
        pass

    def on_chunk(self, chunk: ChunkDone) -> None:
        self.entries.append(chunk.entry)

    def close(self) -> None:
        pass


class ProgressBar:
    """A tqdm bar over the run's steps with the stage, the loss and the least constraint value.

    Args:
        desc: The bar's label.
    """

    def __init__(self, desc: str = "tsympocnet"):
        self.desc = desc
        self.bar: Any = None

    def start(self, run: RunStart) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=run.total_steps, desc=self.desc, unit="step")
        self.bar.update(run.done_steps)

    def on_chunk(self, chunk: ChunkDone) -> None:
        entry = chunk.entry
        self.bar.update(chunk.ran)
        self.bar.set_postfix(stage=f"{chunk.task.phase[0]}{chunk.task.stage}",
                             loss=f"{entry['loss']:.3e}", h_min=f"{entry['h_min']:.2e}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class Checkpointer:
    """Writes the task state and the run's metadata to a checkpoint file.

    A checkpoint is written once at least `every` steps have run since the last one,
    and at the end of every task; the file is replaced atomically
    (:func:`planners.tsympocnet.checkpoint.save_checkpoint`). Its metadata (config,
    number of tasks, task index, warm-up velocities, history) is what
    :func:`planners.tsympocnet.trainer.train` reads to resume.

    Args:
        path: The ``.npz`` file.
        config: The run's configuration as a dict (``TSympOCNetConfig.to_dict()``).
        n_tasks: Number of tasks of the run.
        every: Steps between checkpoints.
        history: The run's history recorder (place it before this observer).
    """

    def __init__(self, path: str | os.PathLike[str], config: dict[str, Any], n_tasks: int,
                 every: int, history: HistoryRecorder):
        self.path, self.config, self.n_tasks = os.fspath(path), config, n_tasks
        self.every, self.history = every, history
        self.last_saved = 0

    def start(self, run: RunStart) -> None:
        self.last_saved = run.done_steps

    def on_chunk(self, chunk: ChunkDone) -> None:
        if chunk.done_steps - self.last_saved >= self.every or chunk.finished:
            save_checkpoint(self.path, chunk.state, {
                "config": self.config, "n_tasks": self.n_tasks, "task": chunk.index,
                "warmup_velocities": chunk.warmup_velocities,
                "history": self.history.entries})
            self.last_saved = chunk.done_steps

    def close(self) -> None:
        pass


class CallbackObserver:
    """Calls `fn(entry)` with each history entry (`fn` may raise to stop the run)."""

    def __init__(self, fn: Callable[[dict[str, Any]], None]):
        self.fn = fn

    def start(self, run: RunStart) -> None:
        pass

    def on_chunk(self, chunk: ChunkDone) -> None:
        self.fn(chunk.entry)

    def close(self) -> None:
        pass
