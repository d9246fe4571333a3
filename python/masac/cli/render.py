"""``masac render``: an episode as a GIF or MP4, or as a page of the 3D viewer."""

from __future__ import annotations

import argparse
from pathlib import Path

from masac.cli import report
from masac.cli.arguments import (
    UsageError,
    add_command,
    add_robot_option,
    add_scenario_options,
    controller,
    count,
    error_message,
    parents_are_folders,
    path_type,
    seconds,
)
from masac.errors import MasacError

#: what ``masac render`` writes, by format: its files' suffix
RENDER_FORMATS = {"gif": ".gif", "mp4": ".mp4", "html": ".html", "viser": ".viser"}
RENDER_DEFAULT_OUT = "out/episode.gif"


@path_type
def video_file(text: str) -> str:
    if Path(text).suffix.lower() not in RENDER_FORMATS.values():
        raise argparse.ArgumentTypeError(f"expected a .gif, .mp4, .html or .viser file name, got {text!r}")
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file name")
    parents_are_folders(text)
    return text


def add_parser(sub) -> None:
    from masac.training import CONTROLLERS
    from masac.viewer.commands import add_layout_option

    p = add_command(
        sub,
        "render",
        "an episode of a saved model or a PID as a GIF or MP4, or as a self-contained HTML page of "
        "the 3D viewer (--format html; see docs/viewer.md)",
        run,
    )
    p.add_argument(
        "controller",
        type=controller,
        help=f"a saved model file (.pt, run in the env settings it was trained in) or "
        f"one of {', '.join(CONTROLLERS)}",
    )
    p.add_argument(
        "--out",
        type=video_file,
        default=RENDER_DEFAULT_OUT,
        help=f"output file, .gif, .mp4, .html or .viser (default: {RENDER_DEFAULT_OUT}, with the "
        "suffix of --format)",
    )
    p.add_argument(
        "--format",
        choices=list(RENDER_FORMATS),
        default=None,
        help="gif or mp4 (frames drawn flat), html (a self-contained page of the 3D viewer: "
        "rotate, play, scrub; opens in any browser, offline) or viser (viser's recording "
        "file); default: the suffix of --out",
    )
    p.add_argument("--seconds", type=seconds, default=5.0, help="simulated seconds (default 5)")
    p.add_argument("--fps", type=count, default=20, help="frames per second (default 20)")
    add_layout_option(
        p, "--format html|viser: side by side (default) or overlaid on one base (docs/viewer.md)"
    )
    add_robot_option(p, "of a named controller (a model runs on the one it was trained on)")
    add_scenario_options(p, episodes=False)


def run(args: argparse.Namespace) -> int:
    """An episode of a saved model (in its own env settings, the scenario's bed on top) or of a
    PID, drawn frame by frame into a GIF or MP4, or recorded as the 3D viewer's HTML page or
    ``.viser`` file (:mod:`masac.viewer.commands`)."""
    from masac.envs import frame_of, save_episode
    from masac.training import CONTROLLERS, env_for, make_controller

    if args.format is not None:
        suffix = RENDER_FORMATS[args.format]
        if args.out == RENDER_DEFAULT_OUT:
            args.out = str(Path(args.out).with_suffix(suffix))
        elif Path(args.out).suffix.lower() != suffix:
            raise UsageError(
                "--out", f"{args.out} is not a {suffix} file, which --format {args.format} writes"
            )
    if Path(args.out).suffix.lower() in (".html", ".viser"):
        from masac.viewer.commands import render_file

        return render_file(args, Path(args.out))

    scenario = report.scenario_of(args, episodes=1)
    if args.controller in CONTROLLERS:
        env = scenario.env(env_for(args.controller, 1, robot=args.robot).spec_dict())
        ctl = make_controller(args.controller, env)
    else:
        ctl, env = report.load_model(args.controller, scenario, "controller")
        report.check_robot([env], args.robot, "controller")
    steps = int(round(args.seconds / env.sim.control_period))
    every = max(1, int(round(1.0 / (args.fps * env.sim.control_period))))
    obs = env.reset(seed=args.eval_seed)
    if hasattr(ctl, "bind"):
        ctl.bind(env)
    frames = [frame_of(env)]
    for k in range(steps):
        obs, _, term, trunc, _ = env.step(ctl.predict(obs, deterministic=True)[0])
        if (k + 1) % every == 0:
            frames.append(frame_of(env))
        if term[0] or trunc[0]:
            break
    try:
        path = save_episode(frames, args.out, fps=args.fps)
    except (MasacError, OSError) as exc:
        raise UsageError("--out", error_message(exc)) from None
    print(f"wrote {path} ({len(frames)} frames)")
    return 0
