"""``masac demo``: the main job on a small default."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from masac.cli import report
from masac.cli.arguments import (
    add_command,
    add_robot_option,
    add_run_configuration,
    add_scenario_options,
    add_training_options,
    folder,
    run_config,
    writing,
)

#: the training budget of ``masac demo`` (environment steps), unless told otherwise
DEMO_STEPS = 40_000


def demo_threads() -> int:
    """The threads of the demo's learner (``learner.torch_threads``) unless ``--set`` says
    otherwise: both cores of a laptop, at most two (the native update spreads 9 networks; a
    third thread gains little). Any count gives the same bits; on the native path two made the
    demo's training 1.6x faster on an idle 2-core Zen 3 (BENCHMARKS.md). The library's own
    default stays one thread, which suits a machine shared with other jobs."""
    return min(2, os.cpu_count() or 1)


def add_parser(sub) -> None:
    p = add_command(
        sub,
        "demo",
        "the main job on a small default: a short MASAC-EA training with the fast-swept "
        "preset's recipe on both cores (--config and --set change it, as in masac train), then "
        "an evaluation against the classic and model-based controllers",
        run,
    )
    add_run_configuration(p, "fast-swept")
    add_robot_option(p, "trained and evaluated", configured=True)
    add_training_options(p, steps=DEMO_STEPS, envs=8, configured=True, own_steps=True)
    add_scenario_options(p)
    p.add_argument("--out", type=folder, default="out", help="output folder (default: out)")


def run(args: argparse.Namespace) -> int:
    """A short training of MASAC-EA with the ``fast-swept`` preset's recipe (the one that learns
    fastest per step), and an evaluation against the classic and model-based controllers (the
    README's main job). ``--config``/``--set`` change the recipe as in ``masac train``
    (``--set learner.precision="fp32"``, say); the budget is the demo's own
    (:data:`DEMO_STEPS`) unless ``--steps`` or ``--set training.steps=N`` says otherwise, its
    threads :func:`demo_threads` unless ``--set learner.torch_threads=N`` says, and the
    warm-up at most a quarter of the budget unless ``--set learner.learning_starts=N`` says."""
    own = [f"training.steps={DEMO_STEPS}", f"learner.torch_threads={demo_threads()}"]
    config = run_config(args, default="fast-swept", own=own)
    set_keys = {k.split("=", 1)[0].strip() for k in args.set or []}
    if not set_keys & {"learner.learning_starts", "learning_starts"}:
        warm_up = min(config.learner["learning_starts"], config.training.steps // 4)
        config = config.with_overrides([f"learner.learning_starts={warm_up}"])
    out = Path(args.out)
    model = report.train_and_keep(
        config, config.training.algo, config.training.seed, out, not args.no_progress
    )
    results = report.evaluate_controllers([model], report.scenario_of(args))
    print()
    report.print_results(results)
    with writing():
        report.write_report(results, out, report.training_curves([model]))
    return 0
