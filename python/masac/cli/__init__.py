"""The masac command line.

  masac demo        the main job on a small default: a short MASAC-EA training (the
                    fast-swept preset's recipe; --config, --set), then an evaluation against
                    the classic and model-based controllers; prints a table, writes plots
  masac train       train one learner (masac-ea, masac, sac-ea, sac) in a fresh run folder
                    (--out/ALGO_N): a configuration file or preset (--config, --set), live
                    logs, checkpoints, --resume
  masac configs     the shipped configuration presets (default, paper, fast, fast-swept,
                    robust, robust-residual, preview-residual, pd-preview-residual), or
                    one of them as TOML
  masac export      a saved model's deterministic joint policy as ONNX or a torch.export program
  masac sweep       learners x seeds x a grid of settings as Ray Tune trials, aggregated
  masac evaluate    evaluate saved models and baselines on the paper's metric
  masac reproduce   the paper's comparison (Table I, Figs. 3-7) plus our torque-mode controllers
  masac render      an episode of a saved model or a PID as a GIF or MP4, or as an HTML page
                    of the 3D viewer (--format html)
  masac view        the 3D viewer in the browser: controllers side by side on one episode
  masac kinematics  the kinematics of a sample pointing trajectory (table and plot)

Run "masac COMMAND --help" for the options of each. A mistake in the command line is
answered by one line on stderr naming the argument, and exit code 2.

Each command is a module of this package (:mod:`masac.cli.train`, ...) with its sub-parser
(``add_parser``) beside what it runs (``run``); :mod:`masac.cli.arguments` holds the argument
types, the option groups and :class:`UsageError`, :mod:`masac.cli.report` the evaluation and
report of demo, evaluate and reproduce, :mod:`masac.cli.ray_trials` the Ray options of sweep
and reproduce.
"""

from __future__ import annotations

from masac.cli.arguments import ArgumentParser, UsageError, error_message
from masac.errors import InternalError, MasacError

# the viewer's commands import the CLI's error and its message from here
_message = error_message

__all__ = ["main", "build_parser", "UsageError"]

DESCRIPTION = (
    "Multi-agent soft actor-critic with Experience Assembling (MASAC-EA) for torque "
    "control of the Agile Eye: train, evaluate against PID baselines, reproduce the "
    "paper's comparison, render episodes. Run 'masac COMMAND --help' for the options "
    "of each command. A mistake in the command line is answered by one line on stderr "
    "naming the argument, and exit code 2."
)

#: the commands' modules, in the order ``masac --help`` lists them
COMMANDS = (
    "demo",
    "train",
    "export",
    "sweep",
    "configs",
    "evaluate",
    "reproduce",
    "render",
    "view",
    "kinematics",
)


def build_parser() -> ArgumentParser:
    """The parser of the ``masac`` command (every subcommand, every option with its help)."""
    import importlib

    parser = ArgumentParser(prog="masac", description=DESCRIPTION)
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", help="one of the commands below"
    )
    for name in COMMANDS:
        importlib.import_module(f"masac.cli.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the ``masac`` command line; returns its exit code. A mistake in the arguments, or a
    file or value that masac refuses, ends with one line on stderr and exit code 2."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # the command's own parser names it: "masac configs: error: unrecognized arguments"
        args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return int(args.func(args))
    except UsageError as exc:
        args.parser.error(f"argument {exc.argument}: {exc}")
    except InternalError:
        raise
    except (MasacError, OSError) as exc:
        args.parser.error(error_message(exc))
    return 2  # not reached: error() exits
