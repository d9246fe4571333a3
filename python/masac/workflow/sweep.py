"""Sweeps on Ray Tune: learners x training seeds x a grid of settings, one trial each.

:func:`sweep` runs every combination of ``algos``, ``seeds`` and the points of ``grid`` (keys of a
run configuration, each with a list of values: ``{"learner.learning_rate": [1e-3, 3e-4]}``) as
Ray Tune trials of the base :class:`~masac.workflow.config.RunConfig`. Each trial is a run of
:func:`masac.workflow.run.train` in its own run folder under the sweep's folder; it reports
its periodic evaluations (``rmse_sum``) and its checkpoints to Tune (``tune.report``) and, at
its end, a final evaluation on the fixed evaluation episodes. The sweep then aggregates the
final evaluations over the training seeds with :func:`masac.evaluation.summarize_seeds` (mean
and standard deviation over seeds) and :func:`masac.evaluation.paired_comparisons` (paired
t-tests between the settings with common seeds)::

    OUT/NAME/                 Ray Tune's experiment folder (Tuner.restore reads it)
        runs/<trial>/         each trial's run folder (config.toml, run.json, logs, checkpoints)
        seeds.md, seeds.csv   mean ± std over seeds of every learner and grid point
        paired.csv            the paired comparisons (when some have >= 2 common seeds)
        trials.csv            every trial's final evaluation

Ray: a local Ray instance by default (started for the sweep with the given CPUs, bound to the
loopback address, and stopped at its end), or the cluster at ``address`` (``"auto"``: the one
this machine belongs to). On a cluster, ``out`` must be a path every node sees (shared
storage: NFS, a mounted bucket), since the trials write their run folders there. Each trial
takes ``cpus_per_trial`` CPUs (default 1) and torch runs on as many threads in it.

A sweep that stopped (a crash, Ctrl-C, a lost node) goes on with ``resume=True``:
``Tuner.restore`` runs the unfinished and failed trials again, and each resumes from its last
checkpoint (Tune's copy, or its run folder's); the finished trials stay as they are. A trial
whose run folder already holds a checkpoint of its very configuration goes on from it in a
fresh sweep too (a finished run is kept as it is); a run folder of another configuration is
trained anew.

:func:`run_trials` is the Ray part alone: the trials, each a run in its run folder, with or
without the final evaluation, and what became of each (``masac reproduce --ray`` trains its
learners with it, then evaluates them as it does its own trainings).
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from masac.errors import ConfigError, InvalidValueError
from masac.workflow.config import LEARNERS, RunConfig

__all__ = ["sweep", "SweepResult", "run_trials", "TrialOutcome", "grid_points"]

FINAL = "final_evaluation.json"
#: CPUs (and torch threads) of a trial, unless told otherwise
CPUS_PER_TRIAL = 1


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, as ``{key: value}`` overrides (``[{}]`` for an
    empty grid)."""
    keys = list(grid)
    for k in keys:
        if isinstance(grid[k], str) or not isinstance(grid[k], Sequence) or not grid[k]:
            raise ConfigError(f"{k}: expected a non-empty list of values, got {grid[k]!r}")
        twice = [v for i, v in enumerate(grid[k]) if v in list(grid[k])[:i]]
        if twice:
            raise ConfigError(
                f"{k}: the value {twice[0]!r} is given twice (each trial needs a run folder of its own)"
            )
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*(grid[k] for k in keys))]


def _overrides(point: Mapping[str, Any]) -> list[str]:
    from masac.workflow.config import _toml_scalar

    return [f"{k}={_toml_scalar(v)}" for k, v in point.items()]


def _label(algo: str, point: Mapping[str, Any]) -> str:
    """A trial group's name: the learner and its grid point."""
    return algo + "".join(f" {k.split('.')[-1]}={v}" for k, v in point.items())


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-.=" else "_" for c in text)


def trial_config(
    base: Mapping[str, Any], algo: str, seed: int, point: Mapping[str, Any], cpus: int
) -> RunConfig:
    """The run configuration of one trial (checked as a whole: a
    :class:`~masac.errors.ConfigError` names the first value out of its range)."""
    return RunConfig.from_dict(base).with_overrides(
        [
            *_overrides(point),
            f'training.algo="{algo}"',
            f"training.seed={seed}",
            f"learner.torch_threads={cpus}",
        ]
    )


def run_dir_of(runs: str | os.PathLike, algo: str, seed: int, point: Mapping[str, Any]) -> Path:
    """The run folder of one trial under the sweep's ``runs`` folder."""
    return Path(runs) / _slug(f"{_label(algo, point)}-seed{seed}")


def resumable(run_dir: Path, config: RunConfig) -> bool:
    """Whether ``run_dir`` holds a checkpoint of a run of ``config`` itself (the trial then
    goes on from it rather than training anew)."""
    from masac.errors import MasacError
    from masac.workflow import run

    try:
        if not run.run_status(run_dir).get("checkpoint"):
            return False
        return RunConfig.load(run_dir / "config.toml").to_dict() == config.to_dict()
    except (MasacError, OSError, ValueError):
        return False


def _trial(params: dict[str, Any]) -> None:
    """One trial (runs in a Ray worker): train or resume its run, report to Tune and, unless
    ``params["evaluate"]`` is False, evaluate it on the fixed evaluation episodes."""
    import torch
    from ray import tune

    from masac.workflow import run
    from masac.workflow.logging import Evaluator

    cpus = int(params["cpus"])
    torch.set_num_threads(cpus)  # the worker's own process
    algo, seed, point = params["algo"], int(params["seed"]), params["point"]
    config = trial_config(params["base"], algo, seed, point, cpus)
    run_dir = run_dir_of(params["runs"], algo, seed, point)
    pending: dict[str, Any] = {}

    def on_evaluation(row):
        pending["row"] = row

    def on_checkpoint(folder, info):
        pending["folder"] = folder

    def report(model) -> None:
        if not pending:
            return
        metrics = {"timesteps": int(model.num_timesteps), **pending.get("row", {})}
        checkpoint = tune.Checkpoint.from_directory(str(pending["folder"])) if "folder" in pending else None
        tune.report(metrics, checkpoint=checkpoint)
        pending.clear()

    hooks = dict(callback=report, on_checkpoint=on_checkpoint, on_evaluation=on_evaluation)
    restored = tune.get_checkpoint()
    if restored is not None:
        with restored.as_directory() as folder:
            model = run.resume(run_dir, checkpoint=folder, **hooks)
    elif resumable(run_dir, config):
        model = run.resume(run_dir, **hooks)
    else:  # a trial's folder of another configuration (or none yet): the trial trains anew
        model = run.train(config, run_dir, overwrite=True, **hooks)
    pending.setdefault("row", {})["done"] = True
    if not params.get("evaluate", True):
        report(model)
        return
    t = config.training
    evaluator = Evaluator(model, t.eval_episodes, t.eval_seed, t.eval_episode_steps)
    from masac.evaluation import evaluate

    result = evaluate(model, evaluator.env, seed=t.eval_seed, name=model.name)
    final = {
        "label": _label(algo, point),
        "algo": algo,
        "seed": seed,
        "point": point,
        "rmse": result.rmse.tolist(),
        "completed": result.completed.tolist(),
        "steps": result.steps.tolist(),
        "run_dir": str(run_dir),
        # the arithmetic its updates ran in: nodes of one cluster may differ (AMX or not)
        "precision": model.precision,
        "kernel": model.kernel,
    }
    from masac.files import write_text_atomic

    write_text_atomic(run_dir / FINAL, json.dumps(final))
    pending["row"]["final_rmse_sum"] = result.rmse_sum
    report(model)


def _arithmetic(final: dict[str, Any]) -> str:
    """``bf16-fused on avx512-bf16``, ``fp32``, ...; ``unknown`` for a trial of an older
    masac, which did not record it."""
    precision, kernel = final.get("precision"), final.get("kernel")
    if precision is None:
        return "unknown"
    return precision + (f" on {kernel}" if kernel else "")


def mixed_arithmetic(finals: list[dict[str, Any]]) -> dict[str, list[str]]:
    """The trial groups (learner and grid point) whose seeds ran in different arithmetic, each
    with the arithmetics it mixes: a sweep over nodes with and without AMX, say."""
    kinds: dict[str, list[str]] = {}
    for f in finals:
        a = _arithmetic(f)
        if a not in kinds.setdefault(f["label"], []):
            kinds[f["label"]].append(a)
    return {label: k for label, k in kinds.items() if len(k) > 1}


@dataclass
class SweepResult:
    """A finished sweep: every trial's final evaluation (``results``, labelled by learner and
    grid point, with its training seed), their summaries over seeds and paired comparisons,
    and the files written."""

    path: Path
    results: list
    summaries: list
    comparisons: list
    errors: list[str]


def _aggregate(path: Path, finals: list[dict[str, Any]], errors: list[str]) -> SweepResult:
    from masac.evaluation import (
        EvalResult,
        format_paired_table,
        format_seed_table,
        paired_comparisons,
        summarize_seeds,
    )
    from masac.files import write_csv_atomic, write_text_atomic

    empty = np.zeros((0, 3))
    order = {}
    finals = sorted(finals, key=lambda f: (order.setdefault(f["label"], len(order)), f["seed"]))
    results = [
        EvalResult(
            f["label"],
            np.asarray(f["rmse"]),
            np.asarray(f["completed"], dtype=bool),
            np.asarray(f["steps"]),
            np.zeros(0),
            empty,
            empty,
            empty,
            empty,
            group=f["label"],
            seed=f["seed"],
        )
        for f in finals
    ]
    summaries = summarize_seeds(results)
    comparisons = paired_comparisons(summaries)
    text = format_seed_table(summaries) if summaries else "(no trial finished)"
    mixed = mixed_arithmetic(finals)
    if mixed:
        text += "\n\n" + "\n".join(
            f"Note: the seeds of {label} ran in different arithmetic ({', '.join(kinds)}): their "
            "spread mixes the kernels' rounding with the seeds'."
            for label, kinds in mixed.items()
        )
    if comparisons:
        text += "\n\nPaired by training seed (B - A > 0: A tracks better; a paired t-test):\n\n"
        text += format_paired_table(comparisons)
        write_csv_atomic(path / "paired.csv", [c.row() for c in comparisons])
    write_text_atomic(path / "seeds.md", text + "\n")
    write_csv_atomic(path / "seeds.csv", [s.row() for s in summaries])
    write_csv_atomic(
        path / "trials.csv",
        [
            {
                "trial": f["label"],
                "seed": f["seed"],
                **r.row(),
                "arithmetic": _arithmetic(f),
                "run_dir": f["run_dir"],
            }
            for f, r in zip(finals, results, strict=True)
        ],
    )
    return SweepResult(path, results, summaries, comparisons, errors)


@dataclass
class TrialOutcome:
    """What became of one trial of :func:`run_trials`: its learner, training seed and grid
    point, its run folder, and Tune's error (None: the trial finished)."""

    algo: str
    seed: int
    point: dict[str, Any]
    run_dir: Path
    error: str | None

    @property
    def label(self) -> str:
        """The trial's group: its learner and grid point."""
        return _label(self.algo, self.point)


def ray_address_problem(address: str, timeout: float = 3.0) -> str | None:
    """Why nothing answers at the Ray cluster ``address``, or ``None`` when something does (or
    when ``address`` is ``"auto"``/``"local"``, which Ray resolves itself). ``ray.init`` waits
    minutes for an address where no cluster runs; a TCP connection tells in seconds.
    ``host:port`` is a cluster's GCS (port 6379 if none is given), ``ray://host:port`` a Ray
    client server (port 10001)."""
    import socket

    if not isinstance(address, str) or not address.strip():
        return f"expected 'auto' or HOST:PORT, got {address!r}"
    if address in ("auto", "local"):
        return None
    rest, default_port = address, 6379
    if rest.startswith("ray://"):
        rest, default_port = rest[len("ray://") :], 10001
    host, colon, port_text = rest.rpartition(":")
    if not colon:
        host, port_text = rest, str(default_port)
    try:
        port = int(port_text)
    except ValueError:
        return f"expected HOST:PORT with a numeric port, got {address!r}"
    try:
        with socket.create_connection((host.strip("[]"), port), timeout=timeout):
            return None
    except OSError as exc:
        return f"no Ray cluster answers at {address} ({exc.strerror or type(exc).__name__})"


def run_trials(
    base: RunConfig,
    out: str | os.PathLike,
    *,
    algos: Sequence[str] = ("masac-ea",),
    seeds: Sequence[int] = (0,),
    grid: Mapping[str, Sequence[Any]] | None = None,
    name: str = "sweep",
    address: str | None = None,
    cpus_per_trial: int = CPUS_PER_TRIAL,
    num_cpus: int | None = None,
    resume: bool = False,
    evaluate: bool = True,
) -> list[TrialOutcome]:
    """Runs ``algos`` x ``seeds`` x :func:`grid_points` of ``grid``, each a run of ``base`` in
    its run folder ``out/name/runs/<learner and grid point>-seed<N>/``, as Ray Tune trials,
    and returns what became of each. ``evaluate``: each trial ends with an evaluation on its
    configuration's fixed evaluation episodes (``final_evaluation.json`` in its run folder).
    The other arguments are :func:`sweep`'s; ``resume`` restores the trials of ``out/name``
    as they were started (their configurations, their ``evaluate``)."""
    import ray
    from ray import tune

    if not isinstance(base, RunConfig):
        raise InvalidValueError(f"base: expected a RunConfig, got {type(base).__name__}")
    bad = [a for a in algos if a not in LEARNERS]
    if bad or not algos:
        raise InvalidValueError(f"algos: expected some of {', '.join(LEARNERS)}, got {list(algos)}")
    if not seeds or any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise InvalidValueError(f"seeds: expected integers >= 0, got {list(seeds)}")
    for what, values in (("algos", list(algos)), ("seeds", list(seeds))):
        if len(set(values)) < len(values):
            raise InvalidValueError(
                f"{what}: expected each once (each trial needs a run folder of its own), got {values}"
            )
    if isinstance(cpus_per_trial, bool) or not isinstance(cpus_per_trial, int) or cpus_per_trial < 1:
        raise InvalidValueError(f"cpus_per_trial: expected an integer >= 1, got {cpus_per_trial!r}")
    points = grid_points(grid or {})
    for algo, point in itertools.product(algos, points):  # every trial's configuration is valid
        trial_config(base.to_dict(), algo, seeds[0], point, cpus_per_trial)  # checked as it is made
    storage = Path(out).absolute()
    path = storage / name
    if resume and not tune.Tuner.can_restore(str(path)):
        raise InvalidValueError(f"resume: {path} holds no Ray Tune experiment to resume")
    # a wrong address is named before any work, whether or not a Ray is running already
    problem = None if address is None else ray_address_problem(address)
    if problem is not None:
        raise InvalidValueError(f"address: {problem}")
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1")
        else:
            try:
                ray.init(address=address)
            except (ConnectionError, RuntimeError, TimeoutError, ValueError) as exc:
                # 'auto' where no cluster runs, say (ray_address_problem leaves it to Ray)
                raise InvalidValueError(f"address: no Ray cluster to join at {address!r} ({exc})") from None
        started = True
    try:
        trainable = tune.with_resources(_trial, {"cpu": cpus_per_trial})
        if resume:
            tuner = tune.Tuner.restore(str(path), trainable, resume_unfinished=True, resume_errored=True)
        else:
            param_space = {
                "algo": tune.grid_search(list(algos)),
                "seed": tune.grid_search(list(seeds)),
                "point": tune.grid_search(points),
                "base": base.to_dict(),
                "cpus": cpus_per_trial,
                "runs": str(path / "runs"),
                "evaluate": bool(evaluate),
            }
            tuner = tune.Tuner(
                trainable,
                param_space=param_space,
                run_config=tune.RunConfig(
                    name=name,
                    storage_path=str(storage),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
                    verbose=0,
                ),
            )
        grid_result = tuner.fit()
    finally:
        if started:
            ray.shutdown()
    outcomes = []
    for r in grid_result:
        params = r.config
        algo, seed, point = params["algo"], int(params["seed"]), params["point"]
        run_dir = run_dir_of(params["runs"], algo, seed, point)
        outcomes.append(TrialOutcome(algo, seed, point, run_dir, None if r.error is None else str(r.error)))
    return outcomes


def sweep(
    base: RunConfig,
    out: str | os.PathLike,
    *,
    algos: Sequence[str] = ("masac-ea",),
    seeds: Sequence[int] = (0,),
    grid: Mapping[str, Sequence[Any]] | None = None,
    name: str = "sweep",
    address: str | None = None,
    cpus_per_trial: int = CPUS_PER_TRIAL,
    num_cpus: int | None = None,
    resume: bool = False,
) -> SweepResult:
    """Runs the sweep (see the module docs) and returns its aggregated result.

    ``base``: the run configuration every trial starts from; ``algos`` x ``seeds`` x
    :func:`grid_points` of ``grid`` are the trials. ``address``: a Ray cluster to join (None:
    a local instance with ``num_cpus`` CPUs, default all; an instance this process already
    started is used as it is). ``resume``: go on with the sweep ``out/name`` instead."""
    outcomes = run_trials(
        base,
        out,
        algos=algos,
        seeds=seeds,
        grid=grid,
        name=name,
        address=address,
        cpus_per_trial=cpus_per_trial,
        num_cpus=num_cpus,
        resume=resume,
    )
    finals, errors = [], []
    for o in outcomes:
        if o.error is not None or not (o.run_dir / FINAL).is_file():
            errors.append(f"{o.label} seed {o.seed}: {o.error}")
            continue
        finals.append(json.loads((o.run_dir / FINAL).read_text()))
    return _aggregate(Path(out).absolute() / name, finals, errors)
