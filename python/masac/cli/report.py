"""What demo, evaluate and reproduce share: the trained learners they keep, the evaluation of
learners and baselines in one scenario, the printed table beside the paper's and the report
(tables and figures) they write."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from masac.cli.arguments import UsageError, error_message, writing
from masac.errors import MasacError

#: The paper's Table I (rad), for side-by-side printing.
PAPER_TABLE = {
    "MASAC-EA (torque)": [0.0208, 0.0173, 0.0171],
    "SAC-EA (torque)": [0.0669, 0.0245, 0.0191],
    "PID (velocity)": [0.0095, 0.0090, 0.0090],
}


def text_table(headers: list[str], rows: list[list[str]]) -> str:
    """Right-aligned columns under a header line."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=False))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=False)) for r in rows]
    return "\n".join(out)


def print_results(results) -> None:
    """The RMSE of every controller (and the platform's position RMSE, mm, for a robot whose
    platform moves in position), then, for the Agile Eye, the paper's Table I."""
    dof = max((r.rmse.shape[1] for r in results), default=3)
    platform = bool(results) and all(r.pose_unit == "m" and r.pose_rmse is not None for r in results)
    rows = []
    for r in results:
        d = r.row()
        rows.append(
            [
                d["controller"],
                *(f"{d[f'motor{i + 1}']:.4f}" for i in range(dof)),
                *([f"{r.pose_rmse_display[0]:.2f}"] if platform else []),
                f"{d['sum']:.4f}",
                d["completed"],
            ]
        )
    if all(r.pose_name == "camera_euler" for r in results):
        for name, v in PAPER_TABLE.items():
            rows.append([f"paper: {name}", *(f"{x:.4f}" for x in v), f"{sum(v):.4f}", ""])
    headers = [
        "controller",
        *(f"motor {i + 1}" for i in range(dof)),
        *(["platform (mm)"] if platform else []),
    ]
    print(text_table([*headers, "sum", "episodes"], rows))


def train_and_keep(base, algo: str, seed: int, out: Path, progress: bool):
    """Trains ``algo`` with training seed ``seed`` in the run configuration ``base``
    (``training.steps``, ``.envs``; ``[learner]``, ``[ea]``, ``[env]``) as demo and reproduce
    do: as ``masac train`` does (:func:`masac.workflow.run.train`), in a fresh run folder
    ``OUT/runs/<algo>_<N>`` (its configuration, ``run.json``, a checkpoint to go on from with
    ``masac train --resume``), with the settings of :func:`training_config`; then keeps it in
    ``out`` (:func:`keep`)."""
    from masac.cli.train import new_run_folder, train_run

    with writing():  # before the work: a folder that cannot be made fails now
        out.mkdir(parents=True, exist_ok=True)
        run_dir = new_run_folder(out / "runs", algo)
    t0 = time.perf_counter()
    model = train_run(training_config(base, algo, seed), run_dir, progress)
    took = time.perf_counter() - t0
    keep(model, algo, base.training.steps, out, f"in {took:.0f} s (run folder {run_dir})")
    return model


def training_config(base, algo: str, seed: int):
    """The run configuration of one of demo's and reproduce's trainings: ``base`` (the
    configuration of ``--config``, ``--set`` and the options) for ``algo`` and ``seed``, a log
    entry every :func:`log_interval` steps, no periodic evaluation, a checkpoint at about every
    ``TrainingSettings.checkpoint_interval`` steps (on a log entry; the trainings of
    ``reproduce --ray`` too)."""
    from masac.workflow.config import TrainingSettings

    log = log_interval(base.training.steps)
    every = log * max(1, round(TrainingSettings.checkpoint_interval / log))
    return base.with_overrides(
        [
            f'training.algo="{algo}"',
            f"training.seed={seed}",
            f"training.log_interval={log}",
            "training.eval_interval=0",
            f"training.checkpoint_interval={every}",
        ]
    )


def log_interval(steps: int) -> int:
    """How often a training of demo and reproduce makes a log entry (at least 25 in all)."""
    return max(1000, steps // 25)


def keep(model, algo: str, steps: int, out: Path, how: str) -> None:
    """Writes a trained learner (``OUT/<algo>.pt``) and its log entries (``<algo>_training.csv``)
    and says so."""
    from masac.files import write_csv_atomic

    with writing():
        out.mkdir(parents=True, exist_ok=True)
        model.save(out / f"{algo}.pt")
        write_csv_atomic(out / f"{algo}_training.csv", model.logs)
    print(f"{model.name}: {steps} steps, {model.num_updates} updates {how} -> {out / f'{algo}.pt'}")


def labels(models: list) -> list[tuple[str, str]]:
    """``(group, name)`` of every trained model. A group is one learner at one training budget
    (the budget joins the label when one learner comes with several); models of a group are named
    by their training seed, and a group whose seeds repeat is not a set of seeds: each of its
    models then stands alone, numbered."""
    from collections import Counter, defaultdict

    budgets = defaultdict(set)
    for m in models:
        budgets[m.name].add(m.num_timesteps)
    groups = [
        f"{m.name} ({m.env.control_mode}"
        + (f", {m.num_timesteps:,} steps" if len(budgets[m.name]) > 1 else "")
        + ")"
        for m in models
    ]
    size = Counter(groups)
    pairs = Counter(zip(groups, (m.config.seed for m in models), strict=True))
    repeated = {g for (g, _seed), k in pairs.items() if k > 1}
    out, numbered = [], Counter()
    for g, m in zip(groups, models, strict=True):
        if g in repeated:
            numbered[g] += 1
            out.append((f"{g} #{numbered[g]}",) * 2)
        elif size[g] == 1:
            out.append((g, g))
        else:
            out.append((g, f"{g} seed {m.config.seed}"))
    return out


def load_model(path: str, scenario, argument: str, strict: bool = False):
    """A saved model and its env in ``scenario`` (the model's own settings with the scenario's
    on top); a file that is no model, or a model that cannot run in the scenario (``strict``:
    or in the arithmetic it was trained in), is a :class:`UsageError` of ``argument``."""
    from masac.agents import MASAC

    try:
        settings = MASAC.load_env_settings(path)
    except (MasacError, OSError) as exc:
        raise UsageError(argument, error_message(exc)) from None
    try:
        env = scenario.env(settings)
        return MASAC.load(path, env=env, buffer=False, strict=strict), env
    except MasacError as exc:
        raise UsageError(
            argument, f"{path}: the model cannot run in this evaluation scenario ({error_message(exc)})"
        ) from None


def check_robot(envs: list, robot: str | None, argument: str) -> None:
    """Saved models run on the robot they were trained on: with ``--robot`` given, that robot
    (by kind: the Agile Eye or the Delta, by name or robot file); without, one robot for all
    (the baselines run on it too). Otherwise a :class:`UsageError` (of ``--robot``, or of
    ``argument``, the models)."""
    from masac.robots import robot_kind

    kinds = sorted({robot_kind(e.spec_dict().get("robot")) for e in envs})
    if robot is not None and kinds and kinds != [robot_kind(robot)]:
        raise UsageError(
            "--robot",
            f"{robot}: the models were trained on the {' and the '.join(kinds)}, and run on it",
        )
    if len(kinds) > 1:
        raise UsageError(argument, f"the models were trained on different robots ({', '.join(kinds)})")


def evaluate_controllers(
    models: list, scenario, envs: list | None = None, baselines: bool = True, robot: str | None = None
):
    """Evaluates trained learners (several training seeds of one learner are labelled by seed and
    grouped, see :func:`labels`) and, optionally, the PID baselines, all in ``scenario`` (a
    :class:`masac.evaluation.Scenario`): each learner in its own env settings, or in
    ``envs[i]`` when given, with the scenario's on top; the baselines on ``robot`` (default:
    the robot the first learner ran on; the Agile Eye without learners)."""
    from masac.evaluation import evaluate
    from masac.training import BASELINE_LABELS, BASELINES, env_for, make_controller

    envs = envs or [scenario.env(m.env.spec_dict()) for m in models]
    results = []
    for model, env, (group, name) in zip(models, envs, labels(models), strict=True):
        results.append(
            evaluate(model, env, seed=scenario.seed, name=name, group=group, training_seed=model.config.seed)
        )
    if baselines:
        if robot is None and envs:
            robot = envs[0].spec_dict().get("robot")
        for algo in BASELINES:
            env = scenario.env(env_for(algo, 1, robot=robot).spec_dict())
            ctl = make_controller(algo, env)
            results.append(evaluate(ctl, env, seed=scenario.seed, name=BASELINE_LABELS[algo]))
    return results


def scenario_of(args: argparse.Namespace, episodes: int | None = None):
    """The evaluation scenario of the command line's options (:func:`add_scenario_options
    <masac.cli.arguments.add_scenario_options>`)."""
    from masac.evaluation import Scenario

    return Scenario(
        episodes=args.episodes if episodes is None else episodes, seed=args.eval_seed, bed=not args.no_bed
    )


def training_curves(models: list) -> dict | None:
    """Training curves by group (:func:`labels`): one learner's training seeds together, so the
    plot draws their mean and spread."""
    out: dict[str, list] = {}
    for m, (group, _) in zip(models, labels(models), strict=True):
        if m.logs:
            out.setdefault(group, []).append(m.logs)
    return out or None


def write_report(results, out: Path, curves: dict | None = None) -> None:
    """The RMSE table (rmse.md/csv/png), Fig. 7, one tracking plot per controller, the
    training curves and, with several training seeds, the table over seeds."""
    from masac import plots
    from masac.evaluation import (
        format_paired_table,
        format_seed_table,
        format_table,
        paired_comparisons,
        summarize_seeds,
    )
    from masac.files import write_csv_atomic, write_text_atomic

    out.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(out / "rmse.csv", [r.row() for r in results])
    write_text_atomic(out / "rmse.md", format_table(results) + "\n")
    plots.plot_rmse(results, out / "rmse.png", paper=PAPER_TABLE)
    # Fig. 7 overlays one trajectory per controller: the first training seed of each learner
    first = {}
    for r in results:
        first.setdefault(r.learner, r)
    plots.plot_euler_error(list(first.values()), out / "euler_error.png")
    summaries = summarize_seeds(results)
    several_seeds = any(len(s.sums) > 1 for s in summaries)
    if several_seeds:
        pairs = paired_comparisons(summaries)
        text = format_seed_table(summaries)
        if pairs:
            write_csv_atomic(out / "paired.csv", [c.row() for c in pairs])
            text += (
                "\n\nPaired by training seed (B - A > 0: A tracks better; a paired t-test):\n\n"
                + format_paired_table(pairs)
            )
        write_csv_atomic(out / "seeds.csv", [s.row() for s in summaries])
        write_text_atomic(out / "seeds.md", text + "\n")
        plots.plot_seeds(summaries, out / "seeds.png")
        print()
        print(text)
    for r in results:
        slug = "".join(c if c.isalnum() else "_" for c in r.name).strip("_").lower()
        plots.plot_tracking(r, out / f"tracking_{slug}.png")
    if curves:
        plots.plot_training(curves, out / "training.png")
    extra = (", training.png" if curves else "") + (
        ", seeds.md, seeds.csv, seeds.png" if several_seeds else ""
    )
    print(f"wrote {out}/rmse.md, rmse.csv, rmse.png, euler_error.png, tracking_*.png{extra}")
