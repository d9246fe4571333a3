"""``masac export``: a saved model's policy as ONNX or a torch.export program."""

from __future__ import annotations

import argparse
from pathlib import Path

from masac.cli.arguments import UsageError, add_command, error_message, model_file, output_file, writing
from masac.errors import MasacError


def add_parser(sub) -> None:
    p = add_command(
        sub,
        "export",
        "write a saved model's deterministic joint policy (observation normalisation inside) as "
        "ONNX or a torch.export program (.pt2), its input/output layout in the file's metadata",
        run,
    )
    p.add_argument("model", type=model_file, help="a saved model file (.pt) of masac train")
    p.add_argument(
        "--format",
        choices=("onnx", "pt2", "torchscript"),
        default="onnx",
        help="onnx (run by ONNX Runtime), pt2 (torch.export.load; AOTInductor's input) or "
        "torchscript (only on a torch < 2.16, which still has torch.jit); default onnx",
    )
    p.add_argument(
        "--out",
        type=output_file,
        default=None,
        help="the policy file (default: MODEL with .onnx, .pt2 or .torchscript.pt for its suffix)",
    )


def run(args: argparse.Namespace) -> int:
    """A saved model's deterministic joint policy, normalisation inside, as ONNX, a torch.export
    program or (on a torch that has it) TorchScript."""
    from masac.agents import MASAC
    from masac.workflow.export import SUFFIXES, available_formats, export_policy

    if args.format not in available_formats():
        raise UsageError(
            "--format",
            "torchscript needs torch.jit.trace, which the installed torch no longer has "
            "(removed in torch 2.16); use pt2 (torch.export) or onnx",
        )
    try:
        model = MASAC.load(args.model, buffer=False)
    except (MasacError, OSError) as exc:
        raise UsageError("model", error_message(exc)) from None
    out = Path(args.out) if args.out else Path(args.model).with_suffix(SUFFIXES[args.format])
    try:
        with writing():
            path = export_policy(model, out, args.format)
    except MasacError as exc:
        raise UsageError("model", error_message(exc)) from None
    print(
        f"wrote {path} ({args.format}: observations {model.env.agent_obs_dim} per agent -> actions, commands)"
    )
    return 0
