"""What every command of the ``masac`` command line shares: the parser that answers a mistake
in one line, the argument types checked at parse time, :class:`UsageError` for the mistakes
found while a command runs, the option groups several commands take, and the run
configuration that ``--config``, ``--set`` and the training options make together."""

from __future__ import annotations

import argparse
import contextlib
import functools
from pathlib import Path

import numpy as np


class UsageError(Exception):
    """A mistake in the command line found while running a command: ``argument`` names the
    option or positional argument (as ``--help`` shows it), the message says what is wrong."""

    def __init__(self, argument: str, message: str):
        super().__init__(message)
        self.argument = argument


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser answering a mistake with one line on stderr (and exit code 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (see: {self.prog} --help)\n")


def add_command(sub, name: str, help: str, func) -> ArgumentParser:
    """The sub-parser of the command ``name``, which runs ``func(args)``."""
    p = sub.add_parser(name, help=help, description=help)
    p.set_defaults(func=func, parser=p)
    return p


def _integer(minimum: int):
    what = f"an integer >= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    return parse


#: argument types checked at parse time (argparse names the argument in its message)
count = _integer(1)
seed = _integer(0)


def seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text}")
    return value


def finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return value


def path_type(check):
    """An argument type of a path: what the file system says about it (a name too long, say)
    is a mistake in that argument too."""

    @functools.wraps(check)
    def parse(text: str) -> str:
        try:
            return check(text)
        except OSError as exc:
            raise argparse.ArgumentTypeError(
                f"{text[:60]}{'...' if len(text) > 60 else ''}: {exc.strerror or exc}"
            ) from None

    return parse


@path_type
def model_file(text: str) -> str:
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a file")
    return text


@path_type
def controller(text: str) -> str:
    from masac.training import CONTROLLERS

    if text in CONTROLLERS:
        return text
    if not Path(text).exists():
        raise argparse.ArgumentTypeError(
            f"expected a model file or one of {', '.join(CONTROLLERS)}; {text}: no such file"
        )
    return model_file(text)


def key_value(text: str) -> str:
    key, eq, _value = text.partition("=")
    if not eq or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. learner.batch_size=64), got {text!r}")
    return text


@path_type
def config_source(text: str) -> str:
    from masac.workflow.config import PRESETS

    if text in PRESETS:
        return text
    path = Path(text)
    if path.is_dir():
        if (path / "config.toml").is_file():
            return str(path / "config.toml")
        raise argparse.ArgumentTypeError(f"{text} is a folder without a config.toml")
    if not path.exists():
        raise argparse.ArgumentTypeError(
            f"expected a TOML file or a preset ({', '.join(PRESETS)}); {text}: no such file"
        )
    return text


@path_type
def run_folder(text: str) -> str:
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such folder")
    if not (path / "run.json").is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a masac run folder (it has no run.json)")
    return text


def parents_are_folders(text: str) -> None:
    """The closest existing ancestor of an output path must be a folder (else the outputs could
    only fail to be written once the work is done)."""
    for parent in Path(text).absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text}: {parent} is a file, not a folder")
            return


@path_type
def output_file(text: str) -> str:
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file name")
    parents_are_folders(text)
    return text


@path_type
def folder(text: str) -> str:
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    parents_are_folders(text)
    return text


@path_type
def robot(text: str) -> str:
    """A robot of :mod:`masac.robots` by name, or a robot file (its absolute path, so that a run
    folder's configuration names the same file from anywhere)."""
    import os

    from masac.robots import available_robots

    names = available_robots()
    if text in names:
        return text
    path = Path(text)
    if path.is_file():
        return str(path.resolve())
    if path.exists():
        raise argparse.ArgumentTypeError(f"{text} is not a file")
    if os.sep in text or path.suffix == ".toml":
        raise argparse.ArgumentTypeError(
            f"{text}: no such file (expected a robot file or one of {', '.join(names)})"
        )
    raise argparse.ArgumentTypeError(
        f"unknown robot {text!r}; expected one of {', '.join(names)} or a robot file"
    )


def error_message(exc: BaseException) -> str:
    """An exception's message without the Python argument name masac puts first."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    text = str(exc)
    return text[len("path: ") :] if text.startswith("path: ") else text


@contextlib.contextmanager
def writing(argument: str = "--out"):
    """Outputs that cannot be written are a mistake in ``argument``."""
    try:
        yield
    except OSError as exc:
        raise UsageError(argument, error_message(exc)) from None


# ------------------------------------------------------------------------------------------
# option groups
# ------------------------------------------------------------------------------------------
def add_training_options(p, steps: int, envs: int, configured: bool = False, own_steps: bool = False):
    """The options of a training (:data:`TRAIN_OPTIONS`, and ``--no-progress``).
    ``configured``: the defaults are the run configuration's (these options override it);
    ``own_steps``: the command's own budget applies before ``--set`` (demo)."""

    def default(value, shown=None):
        if configured:
            return None, f"default: the configuration's; {shown or value} in the default one"
        return value, f"default {shown or value}"

    d, h = default(steps)
    if own_steps:
        h = f"default {steps}, or --set training.steps=N"
    p.add_argument("--steps", type=count, default=d, help=f"environment steps ({h})")
    d, h = default(envs)
    p.add_argument("--envs", type=count, default=d, help=f"robots simulated side by side ({h})")
    from masac.agents.config import MASACConfig

    d, h = default(MASACConfig.gradient_steps)
    p.add_argument(
        "--gradient-steps",
        type=count,
        default=d,
        help=f"gradient steps per batch step of the robots ({h})",
    )
    d, h = default(0)
    p.add_argument("--seed", type=seed, default=d, help=f"training seed ({h})")
    p.add_argument(
        "--episode-steps",
        type=count,
        default=None,
        help="control steps per training episode (default: the robot file's 2000)",
    )
    p.add_argument(
        "--target-entropy",
        type=finite_float,
        default=None,
        help="entropy target of each agent (default: -action dimension)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_config_options(p, config_help: str, set_help: str) -> None:
    """``--config`` (a file or preset) and ``--set`` (one setting on top, repeated)."""
    p.add_argument("--config", metavar="FILE_OR_PRESET", type=config_source, default=None, help=config_help)
    p.add_argument("--set", metavar="KEY=VALUE", action="append", type=key_value, default=None, help=set_help)


def add_robot_option(p, what: str, configured: bool = False) -> None:
    """``--robot``: which robot ``what``; ``configured``: it sets the run configuration's
    ``env.robot`` (:data:`TRAIN_OPTIONS`)."""
    default = "the configuration's env.robot; the Agile Eye in the presets" if configured else "the Agile Eye"
    p.add_argument(
        "--robot",
        metavar="NAME|FILE",
        type=robot,
        default=None,
        help=f"the robot {what}: agile_eye, delta or a robot file (default: {default})",
    )


def add_run_configuration(p, preset: str) -> None:
    """``--config`` and ``--set``, as ``masac train`` has them, for demo and reproduce."""
    add_config_options(
        p,
        "the run configuration of the trainings: a TOML file (a run folder's config.toml) "
        f"or a preset (masac configs lists them); default: the {preset} preset",
        'override one setting of the configuration, e.g. learner.precision="fp32" '
        "(a TOML value; repeat for several; the options below apply last)",
    )
    p.set_defaults(algo=None)


def add_scenario_options(p, episodes: bool = True) -> None:
    """The evaluation scenario's options (:class:`masac.evaluation.Scenario`)."""
    from masac.evaluation import Scenario

    if episodes:
        p.add_argument(
            "--episodes",
            type=count,
            default=Scenario.episodes,
            help=f"evaluation episodes, run side by side (default {Scenario.episodes})",
        )
    p.add_argument(
        "--eval-seed",
        type=seed,
        default=Scenario.seed,
        help=f"seed of the evaluation episodes (default {Scenario.seed})",
    )
    p.add_argument(
        "--no-bed",
        action="store_true",
        help="evaluate with the bed at rest (default: the bed moves, as in the paper); "
        "a model otherwise runs in the env settings it was trained in",
    )


# ------------------------------------------------------------------------------------------
# the run configuration of a command
# ------------------------------------------------------------------------------------------
#: the options of ``masac train`` (``demo`` and ``reproduce`` too) that set one key of its run
#: configuration
TRAIN_OPTIONS = {
    "algo": "training.algo",
    "--steps": "training.steps",
    "--envs": "training.envs",
    "--seed": "training.seed",
    "--episode-steps": "env.episode_steps",
    "--gradient-steps": "learner.gradient_steps",
    "--target-entropy": "learner.target_entropy",
    "--robot": "env.robot",
}


def given_options(args: argparse.Namespace) -> dict[str, object]:
    """The :data:`TRAIN_OPTIONS` given on the command line, with their values."""
    values = {
        "algo": args.algo,
        "--steps": args.steps,
        "--envs": args.envs,
        "--seed": args.seed,
        "--episode-steps": args.episode_steps,
        "--gradient-steps": args.gradient_steps,
        "--target-entropy": args.target_entropy,
        "--robot": args.robot,
    }
    return {k: v for k, v in values.items() if v is not None}


def config_mistake(exc: Exception, given: list[tuple[str, str]], fallback: str) -> UsageError:
    """A configuration's error (its message starts with the key: ``learner.batch_size:
    ...``) as a mistake in the argument that set the key: ``given`` holds the overrides of
    the command line and their arguments, ``(KEY=VALUE, argument)``, in order (a later one
    wins); a key none of them set is ``fallback``'s (the file or preset of ``--config``)."""
    from masac.errors import ConfigError
    from masac.workflow.config import override_key

    by_key = {}
    for item, argument in given:
        by_key[item.split("=", 1)[0].strip()] = argument
        try:
            by_key[override_key(item)] = argument
        except ConfigError:
            pass
    message = error_message(exc)
    key = message.split(":", 1)[0].split("[", 1)[0].strip().strip("'\"")
    key = key.split("=", 1)[0].strip()
    # "env.randomize.link_mass_scale" is a field of the value --set gave "env.randomize"
    while key not in by_key and "." in key:
        key = key.rsplit(".", 1)[0]
    if key not in by_key:
        # a rule between two keys ("a multiple of training.log_interval") is broken by the
        # one the command line changed, when the key it reports came from the file
        for other, argument in by_key.items():
            if "." in other and other in message:
                return UsageError(argument, message)
    return UsageError(by_key.get(key, fallback), message)


def run_config(args: argparse.Namespace, default: str = "default", own: list[str] | None = None):
    """The run configuration of a command: the preset or file of ``--config`` (default:
    ``default``), then the command's ``own`` overrides (demo's budget), every ``--set`` and
    the options (:data:`TRAIN_OPTIONS`) given, applied together and checked once
    (:meth:`masac.workflow.config.RunConfig.with_overrides`); a mistake names the argument
    that set its key (``--config`` where the file did)."""
    from masac.errors import ConfigError
    from masac.workflow.config import RunConfig, _toml_scalar

    try:
        config = RunConfig.load(args.config or default)
    except ConfigError as exc:
        raise UsageError("--config", error_message(exc)) from None
    given = [(item, "--config") for item in own or []]
    given += [(item, "--set") for item in args.set or []]
    given += [(f"{TRAIN_OPTIONS[o]}={_toml_scalar(v)}", o) for o, v in given_options(args).items()]
    try:
        return config.with_overrides([item for item, _ in given])
    except ConfigError as exc:
        fallback = "--config" if args.config else given[-1][1] if given else "--config"
        raise config_mistake(exc, given, fallback) from None
