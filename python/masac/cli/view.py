"""``masac view``: the 3D viewer of controllers on one episode."""

from __future__ import annotations

import argparse

from masac.cli.arguments import add_command, add_robot_option, add_scenario_options, seed
from masac.robots.agile_eye.sim import PERTURBATION_PRESETS


def add_parser(sub) -> None:
    from masac.training import BASELINES
    from masac.viewer.commands import add_layout_option

    p = add_command(
        sub,
        "view",
        "the 3D viewer in the browser: saved models, run folders and baselines side by side on one "
        "episode, the reference as a ghost, torques, a timeline and plots (needs masac[viewer]; "
        "see docs/viewer.md)",
        run,
    )
    p.add_argument(
        "controllers",
        nargs="+",
        metavar="MODEL|RUN_DIR|CONTROLLER",
        help=f"saved model files (.pt), run folders of masac train (their model, or latest "
        f"checkpoint) or baselines ({', '.join(BASELINES)}), shown side by side",
    )
    p.add_argument(
        "--episode",
        type=seed,
        default=0,
        help="which episode of the evaluation scenario (robot K of masac evaluate's batch; default 0)",
    )
    p.add_argument(
        "--perturb",
        choices=PERTURBATION_PRESETS,
        metavar="PRESET",
        default=None,
        help=f"simulate the robot with this model error ({', '.join(PERTURBATION_PRESETS)}; "
        "docs/model_error.md)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="the address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 shares "
        "the viewer on the network)",
    )
    p.add_argument(
        "--port", type=seed, default=8080, help="the port to listen on (default 8080; 0: any free one)"
    )
    p.add_argument("--open", action="store_true", help="open the viewer in the default web browser")
    add_layout_option(
        p, "several controllers side by side (default) or overlaid on one base, later ones translucent"
    )
    add_robot_option(p, "driven by the baselines (a model runs on the one it was trained on)")
    add_scenario_options(p, episodes=False)


def run(args: argparse.Namespace) -> int:
    """The 3D viewer of controllers on one episode (:func:`masac.viewer.commands.view`)."""
    from masac.viewer.commands import view

    return view(args)
