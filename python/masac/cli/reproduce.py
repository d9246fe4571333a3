"""``masac reproduce``: the paper's comparison, every learner trained and evaluated with the
baselines."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from masac.cli import report
from masac.cli.arguments import (
    TRAIN_OPTIONS,
    UsageError,
    add_command,
    add_robot_option,
    add_run_configuration,
    add_scenario_options,
    add_training_options,
    folder,
    run_config,
    seed,
    writing,
)
from masac.cli.ray_trials import RAY_OPTIONS, add_ray_options, distinct_trials, on_ray, ray_settings

#: the options of ``masac reproduce`` that set how its trainings run on Ray (with ``--ray``)
REPRODUCE_RAY_OPTIONS = (*RAY_OPTIONS, "--storage")


def add_parser(sub) -> None:
    from masac.training import LEARNERS

    p = add_command(
        sub,
        "reproduce",
        "the paper's comparison: train every learner (one after the other, or with --ray as Ray "
        "Tune trials), evaluate all with the baselines",
        run,
    )
    p.add_argument(
        "--algos",
        nargs="+",
        default=None,
        choices=LEARNERS,
        help=f"the learners to train (default: all of {', '.join(LEARNERS)})",
    )
    add_run_configuration(p, "default")
    add_robot_option(p, "trained and evaluated", configured=True)
    add_training_options(p, steps=200_000, envs=8, configured=True)
    p.add_argument(
        "--seeds",
        type=seed,
        nargs="+",
        default=None,
        help="several training seeds per learner (models in OUT/seed<N>/; the report adds "
        "mean ± std over seeds); default: --seed alone",
    )
    add_scenario_options(p)
    p.add_argument("--out", type=folder, default="results", help="output folder (default: results)")
    p.add_argument(
        "--ray",
        action="store_true",
        help="run the trainings as Ray Tune trials (a local Ray, or a cluster with --address), "
        "side by side, each in its run folder under --storage; the report is the same",
    )
    p.add_argument(
        "--storage",
        type=folder,
        default=None,
        help="with --ray: Ray Tune's experiment folder, with the trainings' run folders in "
        "STORAGE/runs/ (default: OUT/ray); rerunning the command goes on with it",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="with --ray: go on with the experiment in --storage (Tuner.restore: its trainings as "
        "they were started, so --config, --set, --algos, --seeds and the training options are "
        "refused with it); the report is then written as usual",
    )
    add_ray_options(p, "--storage")


def run(args: argparse.Namespace) -> int:
    """Train every learner with the same budget and hyper-parameters (for each training seed),
    one after the other here or, with ``--ray``, as Ray Tune trials; then evaluate all on the
    same episodes."""
    from masac.workflow.config import LEARNERS

    out = Path(args.out)
    if args.ray:
        models = train_on_ray(args, out)
        if models is None:
            return 1
    else:
        given = [o for o in REPRODUCE_RAY_OPTIONS if getattr(args, o[2:].replace("-", "_")) is not None]
        if args.resume:
            given.append("--resume")
        if given:
            raise UsageError(given[0], "it sets how the trainings run on Ray: add --ray")
        base = run_config(args)
        seeds = args.seeds or [base.training.seed]
        models = []
        for s in seeds:
            kept_in = out if len(seeds) == 1 else out / f"seed{s}"
            for algo in args.algos or list(LEARNERS):
                models.append(report.train_and_keep(base, algo, s, kept_in, not args.no_progress))
    results = report.evaluate_controllers(models, report.scenario_of(args))
    report.print_results(results)
    with writing():
        report.write_report(results, out, report.training_curves(models))
    return 0


def train_on_ray(args: argparse.Namespace, out: Path) -> list | None:
    """Reproduce's trainings, every learner for every seed as
    :func:`~masac.cli.report.train_and_keep` does them, as Ray Tune trials
    (:func:`masac.workflow.sweep.run_trials`, the experiment in ``--storage``); the trained
    learners, loaded back, are kept in OUT (OUT/seed<N>) as the trainings here keep theirs.
    None when a training failed (each is named on stderr)."""
    from masac.agents import MASAC
    from masac.workflow.config import LEARNERS
    from masac.workflow.sweep import run_trials

    distinct_trials(args)
    if args.resume:
        # Tuner.restore runs the trainings as they were started: these would be ignored
        ignored = ["--config", "--set", "--algos", "--seeds", *list(TRAIN_OPTIONS)[1:]]
        given = [o for o in ignored if getattr(args, o[2:].replace("-", "_")) is not None]
        if given:
            raise UsageError(
                given[0], "the resumed trainings keep their settings: leave it out with --resume"
            )
    base = run_config(args)  # with --resume: the defaults, which a restore does not read
    algos, seeds = args.algos or list(LEARNERS), args.seeds or [base.training.seed]
    settings = ray_settings(args)
    experiment = Path(args.storage if args.storage is not None else out / "ray").absolute()
    if args.resume and not experiment.is_dir():
        raise UsageError("--resume", f"{experiment}: no such folder (the experiment of --storage)")
    with writing():
        out.mkdir(parents=True, exist_ok=True)  # before the work: a folder that cannot be made fails now
    with writing("--storage"):
        experiment.mkdir(parents=True, exist_ok=True)
    config = report.training_config(base, algos[0], seeds[0])
    outcomes = on_ray(
        lambda: run_trials(
            config,
            experiment.parent,
            algos=algos,
            seeds=seeds,
            name=experiment.name,
            evaluate=False,
            resume=args.resume,
            **settings,
        ),
        "masac reproduce",
        "run the same command again, or with --resume (--ray --resume --storage "
        f"{experiment}): the finished trainings are kept and the others go on from their last "
        "checkpoints",
    )
    failed = [o for o in outcomes if o.error is not None]
    for o in failed:
        print(f"failed: {o.label} seed {o.seed}: {o.error}", file=sys.stderr)
    if failed:
        return None
    trained = {(o.algo, o.seed): o.run_dir for o in outcomes}
    if args.resume:  # the learners and seeds of the restored experiment
        algos = [a for a in LEARNERS if any(o.algo == a for o in outcomes)]
        seeds = sorted({o.seed for o in outcomes})
    models = []
    for s in seeds:
        kept_in = out if len(seeds) == 1 else out / f"seed{s}"
        for algo in algos:
            run_dir = trained[(algo, s)]
            model = MASAC.load(run_dir / f"{algo}.pt", buffer=False)
            report.keep(model, algo, model.num_timesteps, kept_in, f"on Ray (run folder {run_dir})")
            models.append(model)
    return models
