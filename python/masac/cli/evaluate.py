"""``masac evaluate``: saved models and the baselines on the paper's metric."""

from __future__ import annotations

import argparse
from pathlib import Path

from masac.cli import report
from masac.cli.arguments import (
    UsageError,
    add_command,
    add_robot_option,
    add_scenario_options,
    folder,
    model_file,
    writing,
)
from masac.robots.agile_eye.sim import PERTURBATION_PRESETS


def add_parser(sub) -> None:
    p = add_command(sub, "evaluate", "evaluate saved models and the PID baselines on the paper's metric", run)
    p.add_argument(
        "models",
        nargs="*",
        type=model_file,
        help="saved model files (.pt), each run in the env settings it was trained in; "
        "several training seeds of one learner are grouped (seeds.md/csv/png: "
        "mean ± std over seeds; paired.csv: paired t-tests)",
    )
    add_scenario_options(p)
    add_robot_option(p, "of the baselines (the models run on the one they were trained on)")
    p.add_argument("--no-baselines", action="store_true", help="leave out the PID baselines")
    p.add_argument(
        "--strict",
        action="store_true",
        help="refuse a model trained in a precision or kernel this host cannot run (default: a "
        "warning naming both, and the model is evaluated in this host's arithmetic)",
    )
    p.add_argument(
        "--perturb",
        nargs="+",
        choices=PERTURBATION_PRESETS,
        metavar="PRESET",
        help="also evaluate every controller under these model-error presets, beside the nominal "
        f"robot (model_error.md/csv; presets: {', '.join(PERTURBATION_PRESETS)}; see docs/model_error.md)",
    )
    p.add_argument("--out", type=folder, default="out", help="output folder (default: out)")


def run(args: argparse.Namespace) -> int:
    """Saved models (each in its own env settings) and the baselines in one scenario."""
    if not args.models and args.no_baselines:
        raise UsageError("models", "nothing to evaluate: give model files or drop --no-baselines")
    scenario = report.scenario_of(args)
    loaded = [report.load_model(p, scenario, "models", strict=args.strict) for p in args.models]
    models, envs = [m for m, _ in loaded], [e for _, e in loaded]
    report.check_robot(envs, args.robot, "models")
    robot = args.robot or (envs[0].spec_dict().get("robot") if envs else None)
    results = report.evaluate_controllers(
        models, scenario, envs, baselines=not args.no_baselines, robot=robot
    )
    report.print_results(results)
    curves = report.training_curves(models)
    with writing():
        report.write_report(results, Path(args.out), curves or None)
    if args.perturb:
        model_error_report(models, args, scenario, robot)
    return 0


def model_error_report(models: list, args: argparse.Namespace, scenario, robot: str | None) -> None:
    """Every controller on the nominal robot and under the ``--perturb`` presets, side by side
    (model_error.md/csv); the baselines on ``robot``."""
    from masac.files import write_csv_atomic, write_text_atomic
    from masac.robustness import (
        baseline_entries,
        evaluate_model_error,
        format_model_error_table,
        model_entries,
    )

    entries = model_entries(models, [name for _, name in report.labels(models)])
    if not args.no_baselines:
        entries += baseline_entries(robot=robot)
    results = evaluate_model_error(entries, args.perturb, scenario.episodes, scenario.seed, bed=scenario.bed)
    text = format_model_error_table(results)
    print()
    print("RMSE sum (rad) on the nominal robot and under model error (change from nominal):")
    print()
    print(text)
    out = Path(args.out)
    with writing():
        write_csv_atomic(out / "model_error.csv", [r.row() for r in results])
        write_text_atomic(out / "model_error.md", text + "\n")
    print(f"wrote {out}/model_error.md, model_error.csv")
