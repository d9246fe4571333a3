"""``masac train``: one learner in a fresh run folder, or a run resumed."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from masac.cli.arguments import (
    UsageError,
    add_command,
    add_config_options,
    add_robot_option,
    add_training_options,
    error_message,
    folder,
    given_options,
    run_config,
    run_folder,
    seed,
    writing,
)
from masac.errors import MasacError


def add_parser(sub) -> None:
    from masac.training import LEARNERS

    p = add_command(
        sub,
        "train",
        "train one learner in a fresh run folder under --out (its configuration, live logs, "
        "checkpoints), which the command prints; see docs/workflow.md",
        run,
    )
    p.add_argument(
        "algo",
        nargs="?",
        choices=LEARNERS,
        help=f"the learner: {', '.join(LEARNERS)} (default: the configuration's training.algo)",
    )
    add_config_options(
        p,
        "a run configuration: a TOML file (a run folder's config.toml reruns that run) or a "
        "preset (masac configs lists them); default: the default preset",
        "override one setting of the configuration, e.g. learner.batch_size=64 or "
        "env.preview=5 (a TOML value; repeat for several; the options below apply last)",
    )
    add_robot_option(p, "trained", configured=True)
    p.add_argument(
        "--print-config", action="store_true", help="print the resolved configuration as TOML and stop"
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="show the periodic evaluations live in the 3D viewer, with the RMSE curve so far "
        "(needs masac[viewer]; it stays after the training until Ctrl-C; docs/viewer.md)",
    )
    p.add_argument("--view-host", default="127.0.0.1", help="with --view: the address (default 127.0.0.1)")
    p.add_argument(
        "--view-port", type=seed, default=8080, help="with --view: the port (default 8080; 0: any)"
    )
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        type=run_folder,
        default=None,
        help="go on with the run in RUN_DIR from its last checkpoint, in its own configuration; "
        "with --steps N: on to N steps (a finished run trains on, bit for bit the run trained to "
        "N at once)",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="with --resume: refuse to go on where this host cannot run the precision and kernel "
        "the run trained in (default: a warning naming both, and the run goes on)",
    )
    add_training_options(p, steps=200_000, envs=8, configured=True)
    p.add_argument(
        "--out",
        type=folder,
        default="runs",
        help="where the run folder goes: each run gets a fresh one, OUT/ALGO_N (N = 1, 2, ...: "
        "a run never replaces another), with config.toml, run.json, checkpoints/, the model, "
        "CSV and TensorBoard logs (default: runs)",
    )


def run(args: argparse.Namespace) -> int:
    """One learner in a fresh run folder under ``--out`` (:func:`new_run_folder`): the
    configuration, live logs, checkpoints; ``--resume`` goes on from a run folder's last
    checkpoint."""
    from masac.workflow import checkpoints
    from masac.workflow import run as workflow

    progress = not args.no_progress
    if args.resume is not None:
        given = [o for o in given_options(args) if o != "--steps"] + [
            o for o, v in (("--config", args.config), ("--set", args.set)) if v
        ]
        if given:
            raise UsageError(
                given[0],
                "a resumed run keeps its configuration but its steps (--steps goes on to a new "
                "target): leave it out with --resume",
            )
    elif args.strict:
        raise UsageError("--strict", "goes with --resume (a new run loads no model)")
    if args.resume is not None:
        from masac.errors import ConfigError, CorruptFileError, InvalidValueError

        out = Path(args.resume)
        try:
            status = checkpoints.read_run_state(out)
            if args.print_config:
                from masac.workflow.config import RunConfig

                config = RunConfig.load(out / "config.toml")
                if args.steps is not None:  # the configuration the run would go on in
                    config = config.with_overrides([f"training.steps={args.steps}"])
                print(config.to_toml(), end="")
                return 0
        except (MasacError, OSError) as exc:
            raise UsageError("--resume", error_message(exc)) from None
        longer = args.steps is not None and args.steps != status["target"]
        if status["status"] == "finished" and not longer:
            print(f"{out}: the run has finished ({status['timesteps']} steps) -> {status.get('model')}")
            return 0
        if longer:
            print(
                f"masac train: the run in {out} goes on from step {status['timesteps']} to "
                f"{args.steps} (was {status['target']})",
                flush=True,
            )
        from masac.viewer.commands import training_view

        view = training_view(args, out / "config.toml")
        t0 = time.perf_counter()
        try:
            hooks = view.hooks() if view else {}
            model = interruptible(
                lambda: workflow.resume(
                    out, progress_bar=progress, strict=args.strict, steps=args.steps, **hooks
                ),
                out,
            )
        except (CorruptFileError, ConfigError, InvalidValueError) as exc:
            # what the run folder holds cannot be resumed: no checkpoint, a damaged one, ...
            # (a failure of the training itself is reported as what it is, by main)
            text = str(exc)
            if text.startswith("steps: "):  # a target the run has passed already
                raise UsageError("--steps", text[len("steps: ") :]) from None
            raise UsageError("--resume", error_message(exc)) from None
    else:
        if args.algo is None and args.config is None:
            raise UsageError("algo", "name a learner (masac-ea, masac, sac-ea, sac) or give --config")
        config = run_config(args)
        if args.print_config:
            print(config.to_toml(), end="")
            return 0
        from masac.viewer.commands import training_view

        view = training_view(args, config)
        with writing():  # before the work: a folder that cannot be made fails now
            out = new_run_folder(Path(args.out), config.training.algo)
        print(f"masac train: {config.training.algo} in the run folder {out}", flush=True)
        t0 = time.perf_counter()  # a failure of the training is not one of --out: main reports it
        hooks = view.hooks() if view else {}
        model = interruptible(lambda: train_run(config, out, progress, **hooks), out)
    took = time.perf_counter() - t0
    status = checkpoints.read_run_state(out)
    where = out / status["model"] if status.get("model") else out / status["checkpoint"]
    print(
        f"{model.name}: {model.num_timesteps} steps, {model.num_updates} updates in {took:.0f} s -> {where}"
    )
    from masac.viewer.commands import keep_viewing

    keep_viewing(view)
    return 0


def new_run_folder(root: Path, algo: str) -> Path:
    """A fresh run folder for a run of ``algo`` under ``root``, made now: ``ROOT/<algo>_<N>``
    with ``N`` one more than the highest of the earlier runs of ``algo`` there (1 for the
    first), as SB3's RL zoo numbers its runs (and Lightning its ``version_<N>`` folders), so a
    new run never replaces an earlier one, and two commands started at once never share one."""
    root.mkdir(parents=True, exist_ok=True)
    numbers = [p.name[len(algo) + 1 :] for p in root.glob(f"{algo}_*")]
    n = max((int(s) for s in numbers if s.isdigit()), default=0) + 1
    while True:
        run_dir = root / f"{algo}_{n}"
        try:
            run_dir.mkdir()
            return run_dir
        except FileExistsError:
            n += 1


def train_run(config, run_dir: Path, progress: bool, **hooks):
    """Trains ``config`` in the new run folder ``run_dir`` (:func:`masac.workflow.run.train`,
    ``hooks`` its keywords) and returns the learner; a run that could not start (a learner that
    could not be built) leaves no folder."""
    from masac.workflow import run as workflow

    try:
        return workflow.train(config, run_dir, progress_bar=progress, **hooks)
    except BaseException:
        with contextlib.suppress(OSError):
            run_dir.rmdir()  # only where the run wrote nothing
        raise


def interruptible(work, out: Path):
    """Runs ``work()``; Ctrl-C ends the command with one line saying how to resume, exit 130."""
    try:
        return work()
    except KeyboardInterrupt:
        print(f"masac train: interrupted; resume with: masac train --resume {out}", file=sys.stderr)
        raise SystemExit(130) from None
