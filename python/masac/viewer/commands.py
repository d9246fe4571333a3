"""What ``masac view`` and ``masac render --format html|viser`` do (the command line in
:mod:`masac.cli` only parses their options): record the named controllers on one episode of the
robot ``--robot`` names (the Agile Eye by default; any robot of :mod:`masac.robots` by name or
robot file), then serve them in the browser or write them to a file, side by side or overlaid
(``--layout``).

A mistake is a :class:`masac.cli.UsageError` naming the option (one line on stderr, exit 2),
and a missing viser says how to install it, before any episode runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from masac.errors import InvalidValueError, MasacError, MasacIOError


def _usage(argument: str, exc: BaseException):
    from masac.cli import UsageError, _message

    text = _message(exc)
    prefix = f"{argument.lstrip('-').replace('-', '_')}: "
    return UsageError(argument, text[len(prefix) :] if text.startswith(prefix) else text)


def _recordings(args: argparse.Namespace, sources: list[str], argument: str):
    from masac.viewer.sources import record_sources

    options = {"perturb": "--perturb", "episode": "--episode", "robot": "--robot"}
    try:
        return record_sources(
            sources,
            seed=args.eval_seed,
            episode=getattr(args, "episode", 0),
            bed=not args.no_bed,
            perturb=getattr(args, "perturb", None),
            seconds=getattr(args, "seconds", None),
            robot=getattr(args, "robot", None),
        )
    except InvalidValueError as exc:
        text = str(exc)
        name = text.partition(": ")[0]
        raise _usage(options.get(name, argument), exc) from None
    except (MasacError, OSError) as exc:  # a file that is no model, a damaged run folder, ...
        raise _usage(argument, exc) from None


def add_layout_option(p: argparse.ArgumentParser, help: str) -> None:
    """``--layout`` of ``masac view`` and ``masac render``: :data:`masac.viewer.scene.LAYOUTS`."""
    from masac.viewer.scene import LAYOUTS

    p.add_argument("--layout", choices=LAYOUTS, default="side", help=help)


def _layout(args: argparse.Namespace) -> str:
    """``--layout`` (side by side when the command has none), checked before any episode runs."""
    from masac.viewer.scene import LAYOUTS

    layout = getattr(args, "layout", None) or "side"
    if layout not in LAYOUTS:
        raise _usage(
            "--layout", InvalidValueError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")
        )
    return layout


def view(args: argparse.Namespace) -> int:
    """``masac view``: records every controller on the episode, serves the viewer at
    ``--host``/``--port`` until Ctrl-C."""
    from masac.viewer import require_viser
    from masac.viewer.server import ViewerServer, check_port_free

    require_viser()
    try:
        check_port_free(args.host, args.port)  # before the episodes run
    except MasacIOError as exc:
        raise _usage("--port" if str(exc).startswith("port") else "--host", exc) from None
    layout = _layout(args)
    recordings = _recordings(args, args.controllers, "controllers")
    try:
        server = ViewerServer(recordings, host=args.host, port=args.port, layout=layout)
    except MasacIOError as exc:
        raise _usage("--port", exc) from None
    summary = ", ".join(f"{r.label}: {r.rmse.sum():.4f} rad" for r in recordings)
    print(f"masac view: {server.url} (episode {args.episode} of seed {args.eval_seed}; RMSE sum {summary})")
    print("Ctrl-C stops the viewer.", flush=True)
    if args.open:
        import webbrowser

        webbrowser.open(server.url)
    server.serve_forever()
    return 0


def render_file(args: argparse.Namespace, out: Path) -> int:
    """``masac render --format html|viser``: the episode as a file that opens without masac."""
    from masac.viewer import require_viser
    from masac.viewer.export import write_recording

    require_viser()
    layout = _layout(args)
    recordings = _recordings(args, [args.controller], "controller")
    try:
        path = write_recording(recordings, out, fps=args.fps, layout=layout)
    except (MasacError, OSError) as exc:
        raise _usage("--out", exc) from None
    r = recordings[0]
    print(f"wrote {path} ({r.steps} control steps; RMSE sum {r.rmse.sum():.4f} rad)", file=sys.stdout)
    return 0


def training_view(args: argparse.Namespace, config):
    """``masac train --view``: the viewer of the run's evaluations (a
    :class:`~masac.viewer.live.TrainingView`), or None without ``--view``. ``config``: the run's
    :class:`~masac.workflow.config.RunConfig`, or the path of its ``config.toml``."""
    if not getattr(args, "view", False):
        return None
    from masac.viewer import require_viser
    from masac.viewer.live import TrainingView
    from masac.viewer.server import check_port_free
    from masac.workflow.config import RunConfig

    require_viser()
    if not isinstance(config, RunConfig):
        config = RunConfig.load(config)
    t = config.training
    if not t.eval_interval:
        from masac.cli import UsageError

        raise UsageError("--view", "it shows the periodic evaluations: set training.eval_interval > 0")
    try:
        check_port_free(args.view_host, args.view_port)
        view = TrainingView(t.eval_seed, t.eval_episode_steps, host=args.view_host, port=args.view_port)
    except MasacIOError as exc:
        raise _usage("--view-port", exc) from None
    print(
        f"masac train: the evaluations (every {t.eval_interval:,} steps) appear at {view.url}",
        flush=True,
    )
    return view


def keep_viewing(view) -> None:
    """After a training with ``--view``: the viewer stays until Ctrl-C."""
    if view is None:
        return
    print(f"masac train: the viewer stays at {view.url}; Ctrl-C stops it", flush=True)
    view.server.serve_forever()
