"""A training run in its own folder: configured, logged live, checkpointed, resumable.

:func:`train` runs one :class:`~masac.workflow.config.RunConfig` in a run directory (one
that holds no run yet: a run never silently replaces another; ``masac train`` makes a fresh
numbered one for each run); :func:`resume` goes on from the directory's last checkpoint. The
directory holds::

    config.toml              the resolved configuration (masac train --config RUN_DIR/config.toml
                             reruns it)
    run.json                 the run's status (running, stopped, interrupted, finished), its
                             steps, its latest checkpoint, the arithmetic and the CPU
    checkpoints/step_<N>/    the latest checkpoint (masac.workflow.checkpoints)
    <algo>.pt                the trained model, when the run has finished
    <algo>_training.csv      the learner's log entries, live
    evaluations.csv          the periodic evaluations, live
    tensorboard/             TensorBoard event files, live (masac.workflow.logging)

A run saves a checkpoint every ``training.checkpoint_interval`` steps, at its end, and when it
stops early. Ctrl-C (SIGINT, in the main thread) asks the run to stop at the next log entry
(at most ``training.log_interval`` steps later): it then saves a checkpoint there, from which
:func:`resume` goes on exactly, and raises ``KeyboardInterrupt``. A second Ctrl-C stops at
once; the run then saves what it has in the same way (resumable, but the episodes in progress
start anew and a partly done step is lost: :meth:`~masac.agents.MASAC.learn` warns about it on
resuming). A run with ``training.checkpoint_buffer = true`` (the default) resumes bit for bit
as if it had not stopped.

The signal handler is installed for the duration of the call only, and the previous one is
put back.
"""

from __future__ import annotations

import contextlib
import numbers
import os
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from masac.errors import InvalidValueError
from masac.machine import cpu_info
from masac.workflow import checkpoints as ckpt
from masac.workflow.config import RunConfig

__all__ = ["train", "resume", "run_status"]


def _crossed(before: int, after: int, every: int) -> bool:
    return every > 0 and after // every > before // every


class _Interrupt:
    """SIGINT while a run trains: the first asks it to stop at the next log entry, the second
    raises ``KeyboardInterrupt`` at once."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print(
            "\nmasac: stopping at the next log entry and saving a checkpoint (Ctrl-C again: stop now)",
            file=sys.stderr,
            flush=True,
        )

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def run_status(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The run directory's ``run.json``: ``status``, ``algo``, ``timesteps``, ``target``,
    ``checkpoint`` (the latest checkpoint folder, relative), ``precision`` and ``kernel`` (the
    arithmetic it trained in), ``cpu`` (the machine it last ran on,
    :meth:`masac.machine.CpuInfo.label`) and, when finished, ``model``."""
    return ckpt.read_run_state(run_dir)


def train(
    config: RunConfig,
    run_dir: str | os.PathLike,
    *,
    progress_bar: bool = False,
    callback: Callable[[Any], bool | None] | None = None,
    on_checkpoint: Callable[[Path, dict[str, Any]], None] | None = None,
    on_evaluation: Callable[[dict[str, float]], None] | None = None,
    overwrite: bool = False,
):
    """Trains ``config`` in ``run_dir`` (made if needed) and returns the learner.

    A run never silently replaces a run: a ``run_dir`` that holds one already (its
    ``run.json``) is refused with an :class:`~masac.errors.InvalidValueError` that says to
    :func:`resume` it, unless ``overwrite=True`` (then the earlier run's files are replaced).

    ``callback(model)`` runs at every log entry, after the run's own logging, evaluation and
    checkpoint; returning ``False`` stops the run there (with a checkpoint, status
    ``stopped``: :func:`resume` goes on). ``on_checkpoint(folder, run_state)`` runs after each
    checkpoint is in place and ``on_evaluation(row)`` after each evaluation (what a Ray Tune
    trial reports)."""
    if not isinstance(config, RunConfig):
        raise InvalidValueError(f"config: expected a RunConfig, got {type(config).__name__}")
    if not overwrite and (Path(run_dir) / ckpt.RUN_STATE).exists():
        raise InvalidValueError(
            f"run_dir: {run_dir} holds a run already ({ckpt.RUN_STATE}): go on with it with "
            "resume(), train in another folder, or pass overwrite=True to replace it"
        )
    config.check()  # a configuration built by hand too
    env = config.make_env()
    model = config.make_model(env)  # before anything is written: a bad setting leaves no run folder
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    config.save(run_dir / "config.toml")
    ckpt.write_run_state(
        run_dir,
        status="running",
        algo=config.training.algo,
        timesteps=0,
        target=config.training.steps,
        checkpoint=None,
        precision=model.precision,  # the arithmetic the updates run in ("auto" resolved)
        kernel=model.kernel,
        cpu=cpu_info().label(),  # the machine the run's wall-clock figures come from
    )
    state = {"target": config.training.steps, "evaluations": []}
    return _learn(model, config, run_dir, state, False, progress_bar, callback, on_checkpoint, on_evaluation)


def resume(
    run_dir: str | os.PathLike,
    *,
    progress_bar: bool = False,
    callback: Callable[[Any], bool | None] | None = None,
    checkpoint: str | os.PathLike | None = None,
    on_checkpoint: Callable[[Path, dict[str, Any]], None] | None = None,
    on_evaluation: Callable[[dict[str, float]], None] | None = None,
    strict: bool = False,
    steps: int | None = None,
):
    """Goes on with the run in ``run_dir`` from its latest checkpoint (or from the checkpoint
    folder ``checkpoint``, e.g. one Ray Tune kept) to its target, and returns the learner. A
    finished run is returned as it is. ``strict``: refuse to go on where this host cannot run
    the arithmetic the run trained in (precision and kernel; otherwise a warning names both and
    the run goes on, no longer bit for bit). ``steps``: a new target (``training.steps``), at
    least the checkpoint's steps: a finished run trains on to it, and the run's
    ``config.toml`` says so. Nothing in a run depends on its target but where it stops, so a
    run trained to N steps and then on to M is bit for bit the run trained to M at once. The
    other arguments are :func:`train`'s."""
    run_dir = Path(run_dir)
    if steps is not None:
        steps = _new_target(steps)
    if checkpoint is None:
        folder = ckpt.latest_checkpoint(run_dir)
        if folder is None:
            raise InvalidValueError(
                f"run_dir: {run_dir} has no checkpoint yet (it stopped before its first): train it again"
            )
    else:
        folder = Path(checkpoint)
    model, state, config = ckpt.load_checkpoint(folder, strict=strict)
    run_dir.mkdir(parents=True, exist_ok=True)
    if steps is not None and steps != int(state["target"]):
        if steps < model.num_timesteps:
            raise InvalidValueError(
                f"steps: {steps} is fewer than the {model.num_timesteps} steps the run has trained "
                f"already (its checkpoint {folder.name}): give at least {model.num_timesteps}"
            )
        config = config.with_overrides([f"training.steps={steps}"])
        state = {**state, "target": steps}
        config.save(run_dir / "config.toml")  # before the training: a stop now resumes to steps
    elif not (run_dir / "config.toml").is_file():
        config.save(run_dir / "config.toml")
    return _learn(model, config, run_dir, state, True, progress_bar, callback, on_checkpoint, on_evaluation)


def _new_target(steps: Any) -> int:
    """``resume``'s ``steps``: a whole number of environment steps, at least 1."""
    if isinstance(steps, bool) or not isinstance(steps, numbers.Integral) or steps < 1:
        raise InvalidValueError(f"steps: a whole number of environment steps, at least 1 (got {steps!r})")
    return int(steps)


def _learn(model, config, run_dir, state, resumed, progress_bar, callback, on_checkpoint, on_evaluation):
    from masac.workflow.logging import Evaluator, RunLogger

    t = config.training
    target = int(state["target"])
    algo = t.algo
    logger = RunLogger(
        run_dir,
        algo,
        tensorboard=t.tensorboard,
        # the checkpoint holds its own step's entry: the events after it are the stale ones
        purge_step=model.num_timesteps + 1 if resumed else None,
        evaluations=state["evaluations"],
        logged=len(model.logs) if resumed else 0,
    )
    evaluator = (
        Evaluator(model, t.eval_episodes, t.eval_seed, t.eval_episode_steps) if t.eval_interval else None
    )
    saved = {"step": model.num_timesteps if resumed else None}

    def checkpoint(status: str, **extra: Any) -> Path:
        run_state = {"target": target, "evaluations": logger.evaluations}
        if saved["step"] == model.num_timesteps and saved.get("folder") is not None:
            folder = saved["folder"]
        else:
            folder = ckpt.save_checkpoint(
                run_dir, model, run_state, config, include_buffer=t.checkpoint_buffer
            )
        saved.update(step=model.num_timesteps, folder=folder)
        info = dict(
            status=status,
            algo=algo,
            timesteps=model.num_timesteps,
            target=target,
            checkpoint=str(folder.relative_to(run_dir)),
            precision=model.precision,
            kernel=model.kernel,
            cpu=cpu_info().label(),
            **extra,
        )
        ckpt.write_run_state(run_dir, **info)
        ckpt.prune_checkpoints(run_dir, folder)
        if on_checkpoint is not None:
            on_checkpoint(folder, info)
        return folder

    last = {"step": model.num_timesteps}
    stop = {"user": False}

    def at_log_entry(m) -> bool:
        before, now = last["step"], m.num_timesteps
        last["step"] = now
        logger.entries(m)
        if evaluator is not None and _crossed(before, now, t.eval_interval):
            row = evaluator(m)
            logger.evaluation(row)
            if progress_bar:
                from tqdm.auto import tqdm

                tqdm.write(f"step {now}: evaluation RMSE sum {row['rmse_sum']:.4f} rad")
            if on_evaluation is not None:
                on_evaluation(row)
        if _crossed(before, now, t.checkpoint_interval) and now < target:
            checkpoint("running")
        if callback is not None and callback(m) is False:
            stop["user"] = True
        return not (stop["user"] or interrupt.requested)

    remaining = target - model.num_timesteps
    try:
        with _Interrupt() as interrupt:
            try:
                if remaining > 0:
                    model.learn(
                        remaining,
                        callback=at_log_entry,
                        log_interval=t.log_interval,
                        reset_num_timesteps=not resumed,
                        progress_bar=progress_bar,
                    )
                logger.entries(model)
            except KeyboardInterrupt:
                checkpoint("interrupted")
                raise
            if model.num_timesteps < target:
                checkpoint("interrupted" if interrupt.requested else "stopped")
                if interrupt.requested:
                    raise KeyboardInterrupt
                return model
            model.save(run_dir / f"{algo}.pt")
            checkpoint("finished", model=f"{algo}.pt")
            return model
    finally:
        with contextlib.suppress(Exception):
            logger.close()
