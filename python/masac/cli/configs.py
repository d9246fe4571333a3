"""``masac configs``: the shipped run configurations."""

from __future__ import annotations

import argparse

from masac.cli.arguments import add_command


def add_parser(sub) -> None:
    from masac.workflow.config import PRESETS

    p = add_command(
        sub,
        "configs",
        f"list the shipped run configurations ({', '.join(PRESETS)}), or print one as TOML",
        run,
    )
    p.add_argument("name", nargs="?", choices=list(PRESETS), help=f"a preset to print: {', '.join(PRESETS)}")


def run(args: argparse.Namespace) -> int:
    """The shipped presets, or one of them resolved (every setting, as TOML)."""
    from masac.workflow.config import PRESETS, RunConfig

    if args.name is not None:
        print(RunConfig.preset(args.name).to_toml(), end="")
        return 0
    width = max(map(len, PRESETS))
    for name, preset in PRESETS.items():
        print(f"{name.ljust(width)}  {preset['description']}")
    print("\nmasac configs NAME prints one; masac train --config NAME trains it (--set KEY=VALUE on top)")
    return 0
