"""``masac sweep``: learners x seeds x a grid of settings as Ray Tune trials."""

from __future__ import annotations

import argparse
import itertools
import sys

from masac.cli.arguments import (
    UsageError,
    add_command,
    add_config_options,
    add_robot_option,
    config_mistake,
    error_message,
    folder,
    run_config,
    seed,
)
from masac.cli.ray_trials import add_ray_options, distinct_trials, on_ray, ray_settings


def grid_axis(text: str) -> tuple[str, list]:
    from masac.workflow.config import _toml_value

    key, eq, values = text.partition("=")
    if not eq or not key.strip() or not values.strip():
        raise argparse.ArgumentTypeError(
            f"expected KEY=V1,V2,... (e.g. learner.batch_size=64,256), got {text!r}"
        )
    value = _toml_value(values)
    if not isinstance(value, list):
        value = [_toml_value(v.strip()) for v in values.split(",")]
    return key.strip(), value


def add_parser(sub) -> None:
    from masac.training import LEARNERS

    p = add_command(
        sub,
        "sweep",
        "run learners x training seeds x a grid of settings as Ray Tune trials (a local Ray, or a "
        "cluster with --address) and aggregate them over seeds",
        run,
    )
    add_config_options(
        p,
        "the run configuration every trial starts from (default: the default preset)",
        "override one setting of the configuration (repeat for several)",
    )
    add_robot_option(p, "every trial trains", configured=True)
    p.add_argument(
        "--algos", nargs="+", choices=LEARNERS, default=None, help="the learners (default: training.algo)"
    )
    p.add_argument(
        "--seeds",
        type=seed,
        nargs="+",
        default=None,
        help="training seeds of every learner (default: training.seed)",
    )
    p.add_argument(
        "--grid",
        metavar="KEY=V1,V2",
        action="append",
        type=grid_axis,
        default=None,
        help="one axis of the grid: a setting and its values, e.g. learner.learning_rate=1e-3,3e-4 "
        "(repeat for more axes: every combination is a trial)",
    )
    p.add_argument(
        "--out", type=folder, default="sweeps", help="where the sweep's folder goes (default: sweeps)"
    )
    p.add_argument("--name", default="sweep", help="the sweep's folder name under --out (default: sweep)")
    add_ray_options(p, "--out")
    p.add_argument(
        "--resume",
        action="store_true",
        help="go on with the sweep --out/--name (Tuner.restore: its trials as they were started, "
        "so --config, --set, --grid, --algos and --seeds are refused with it)",
    )
    for name in ("steps", "envs", "seed", "episode_steps", "gradient_steps", "target_entropy", "algo"):
        p.set_defaults(**{name: None})


def run(args: argparse.Namespace) -> int:
    """Learners x seeds x grid points as Ray Tune trials; the table over seeds at the end."""
    from masac.errors import ConfigError
    from masac.workflow.config import RunConfig
    from masac.workflow.sweep import CPUS_PER_TRIAL, grid_points, sweep, trial_config

    if args.resume:
        # Tuner.restore runs the trials as they were started: these would be ignored
        ignored = ("--config", "--set", "--grid", "--algos", "--seeds")
        given = [o for o in ignored if getattr(args, o[2:])]
        if given:
            raise UsageError(
                given[0], "a resumed sweep keeps its trials' settings: leave it out with --resume"
            )
        config, grid = RunConfig.preset("default"), {}  # not read by a restore
    else:
        config = run_config(args)
        distinct_trials(args)
        grid = dict(args.grid or [])
        try:
            points = grid_points(grid)
        except ConfigError as exc:
            raise UsageError("--grid", error_message(exc)) from None
        # every trial's configuration is valid (its learner settings fit its learner)
        given = [(f"{k}=", "--grid") for k in grid] + [(item, "--set") for item in args.set or []]
        for algo, point in itertools.product(args.algos or [config.training.algo], points):
            try:
                trial_config(config.to_dict(), algo, 0, point, args.cpus_per_trial or CPUS_PER_TRIAL)
            except ConfigError as exc:
                fallback = "--algos" if args.algos else "--config"
                raise config_mistake(exc, given, fallback) from None
    settings = ray_settings(args)
    result = on_ray(
        lambda: sweep(
            config,
            args.out,
            algos=args.algos or [config.training.algo],
            seeds=args.seeds or [config.training.seed],
            grid=grid,
            name=args.name,
            resume=args.resume,
            **settings,
        ),
        "masac sweep",
        f"resume with: masac sweep --resume --out {args.out} --name {args.name}",
    )
    from masac.evaluation import format_seed_table

    if result.summaries:
        print(format_seed_table(result.summaries))
    for e in result.errors:
        print(f"failed: {e}", file=sys.stderr)
    print(
        f"wrote {result.path}/seeds.md, seeds.csv, trials.csv"
        + (", paired.csv" if result.comparisons else "")
    )
    return 1 if result.errors else 0
