"""Checkpoints of a run: a complete, self-contained folder per save, swapped in atomically.

A run directory holds its checkpoints under ``checkpoints/``, one folder per save named by
the step it was taken at (``step_000000010000``)::

    checkpoints/step_000000010000/
        model.pt               the learner (MASAC.save): networks, optimisers, temperatures,
                               counters, logs, every random generator, the episodes in progress
        model.pt.buffer.eab    the replay buffer, when the run keeps it (checkpoint_buffer)
        state.json             the run's own state: its target, the evaluations so far
        config.toml            the run's configuration

A checkpoint is written into a hidden temporary folder, renamed to its final name when
complete, and only then named in ``run.json`` (written atomically), which always points to a
complete checkpoint: a crash at any point leaves the last one usable. Older checkpoints are
removed after the new one is in place (``keep`` of them remain).

Because the learner's checkpoint restores its generators, its buffer and its episodes in
progress, training resumed from a checkpoint with its buffer goes on bit for bit as if it had
not stopped (:func:`masac.workflow.run.resume`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from masac.errors import ConfigError, CorruptFileError, MasacIOError

__all__ = ["save_checkpoint", "latest_checkpoint", "load_checkpoint", "read_run_state", "write_run_state"]

CHECKPOINTS = "checkpoints"
RUN_STATE = "run.json"
MODEL = "model.pt"
STATE = "state.json"
CONFIG = "config.toml"


def _write_json(path: Path, obj: Any) -> Path:
    from masac.files import write_text_atomic

    return write_text_atomic(path, json.dumps(obj, indent=2) + "\n")


def _name(step: int) -> str:
    return f"step_{int(step):012d}"


def read_run_state(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The run directory's ``run.json`` (status, steps, latest checkpoint)."""
    path = Path(run_dir) / RUN_STATE
    if not Path(run_dir).is_dir():
        raise MasacIOError(f"{run_dir}: no such folder")
    if not path.is_file():
        raise MasacIOError(f"{run_dir} is not a masac run folder (it has no {RUN_STATE})")
    try:
        state = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CorruptFileError(f"{path} is not a masac run state ({exc})") from None
    if not isinstance(state, dict) or state.get("format") != "masac-run-v1":
        raise CorruptFileError(f"{path} is not a masac run state")
    return state


def write_run_state(run_dir: str | os.PathLike, **state: Any) -> Path:
    """Writes ``run.json`` atomically (``format`` added)."""
    return _write_json(Path(run_dir) / RUN_STATE, {"format": "masac-run-v1", **state})


def save_checkpoint(
    run_dir: str | os.PathLike,
    model,
    state: dict[str, Any],
    config,
    include_buffer: bool = True,
    keep: int = 1,
) -> Path:
    """Saves ``model``, the run's ``state`` (JSON data) and ``config`` (a
    :class:`~masac.workflow.config.RunConfig`) as the checkpoint of step
    ``model.num_timesteps`` and returns its folder; removes older checkpoints but the last
    ``keep``. Does not write ``run.json`` (the caller names the checkpoint there)."""
    root = Path(run_dir) / CHECKPOINTS
    root.mkdir(parents=True, exist_ok=True)
    name = _name(model.num_timesteps)
    final = root / name
    tmp = root / f".{name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        model.save(tmp / MODEL, include_buffer=include_buffer)
        _write_json(tmp / STATE, state)
        config.save(tmp / CONFIG)
        if final.exists():  # the same step saved again: the new one replaces it
            shutil.rmtree(final)
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def prune_checkpoints(run_dir: str | os.PathLike, current: Path, keep: int = 1) -> None:
    """Removes the checkpoints older than the ``keep`` newest (``current`` always stays)."""
    root = Path(run_dir) / CHECKPOINTS
    done = sorted(p for p in root.glob("step_*") if p.is_dir())
    for old in done[: max(0, len(done) - max(1, keep))]:
        if old != current:
            shutil.rmtree(old, ignore_errors=True)


def latest_checkpoint(run_dir: str | os.PathLike) -> Path | None:
    """The checkpoint folder ``run.json`` names, or None when the run has none yet."""
    state = read_run_state(run_dir)
    if not state.get("checkpoint"):
        return None
    path = Path(run_dir) / state["checkpoint"]
    if not (path / MODEL).is_file():
        raise CorruptFileError(f"{run_dir}: its checkpoint {state['checkpoint']} is missing")
    return path


def load_checkpoint(checkpoint: str | os.PathLike, strict: bool = False):
    """``(model, state, config)`` of a checkpoint folder: the learner (with its buffer, when
    it was saved), the run's state and its :class:`~masac.workflow.config.RunConfig`. The
    learner acts in the env its configuration builds (the training robots and seed).
    ``strict``: refuse a checkpoint whose arithmetic (precision, kernel) this host cannot run,
    instead of going on in another with a warning (:meth:`masac.agents.MASAC.load`)."""
    from masac.agents import MASAC
    from masac.workflow.config import RunConfig

    folder = Path(checkpoint)
    if not (folder / MODEL).is_file():
        raise MasacIOError(f"{checkpoint} is not a masac checkpoint (it has no {MODEL})")
    try:
        config = RunConfig.load(folder / CONFIG)
    except ConfigError as exc:
        raise CorruptFileError(f"{checkpoint}: {exc}") from None
    try:
        state = json.loads((folder / STATE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CorruptFileError(f"{folder / STATE}: not a run state ({exc})") from None
    model = MASAC.load(folder / MODEL, env=config.make_env(), strict=strict)
    return model, state, config
