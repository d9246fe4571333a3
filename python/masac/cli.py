"""The masac command line.

  masac demo        the main job on a small default: a short MASAC-EA training (the
                    fast-swept preset's recipe; --config, --set), then an evaluation against
                    the classic and model-based controllers; prints a table, writes plots
  masac train       train one learner (masac-ea, masac, sac-ea, sac) in a fresh run folder
                    (--out/ALGO_N): a configuration file or preset (--config, --set), live
                    logs, checkpoints, --resume
  masac configs     the shipped configuration presets (default, paper, fast, fast-swept,
                    robust), or one of them as TOML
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
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import sys
import time
from pathlib import Path

import numpy as np

from masac.errors import InternalError, MasacError
from masac.sim import PERTURBATION_PRESETS

DESCRIPTION = (
    "Multi-agent soft actor-critic with Experience Assembling (MASAC-EA) for torque "
    "control of the Agile Eye: train, evaluate against PID baselines, reproduce the "
    "paper's comparison, render episodes. Run 'masac COMMAND --help' for the options "
    "of each command. A mistake in the command line is answered by one line on stderr "
    "naming the argument, and exit code 2."
)

#: The paper's Table I (rad), for side-by-side printing.
PAPER_TABLE = {
    "MASAC-EA (torque)": [0.0208, 0.0173, 0.0171],
    "SAC-EA (torque)": [0.0669, 0.0245, 0.0191],
    "PID (velocity)": [0.0095, 0.0090, 0.0090],
}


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


def _path_type(check):
    """An argument type of a path: what the file system says about it (a name too long, say)
    is a mistake in that argument too."""
    import functools

    @functools.wraps(check)
    def parse(text: str) -> str:
        try:
            return check(text)
        except OSError as exc:
            raise argparse.ArgumentTypeError(
                f"{text[:60]}{'...' if len(text) > 60 else ''}: {exc.strerror or exc}"
            ) from None

    return parse


@_path_type
def model_file(text: str) -> str:
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a file")
    return text


@_path_type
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


@_path_type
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


@_path_type
def run_folder(text: str) -> str:
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: no such folder")
    if not (path / "run.json").is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a masac run folder (it has no run.json)")
    return text


def _parents_are_folders(text: str) -> None:
    """The closest existing ancestor of an output path must be a folder (else the outputs could
    only fail to be written once the work is done)."""
    for parent in Path(text).absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text}: {parent} is a file, not a folder")
            return


#: what ``masac render`` writes, by format: its files' suffix
RENDER_FORMATS = {"gif": ".gif", "mp4": ".mp4", "html": ".html", "viser": ".viser"}
RENDER_DEFAULT_OUT = "out/episode.gif"


@_path_type
def video_file(text: str) -> str:
    if Path(text).suffix.lower() not in RENDER_FORMATS.values():
        raise argparse.ArgumentTypeError(f"expected a .gif, .mp4, .html or .viser file name, got {text!r}")
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file name")
    _parents_are_folders(text)
    return text


@_path_type
def output_file(text: str) -> str:
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file name")
    _parents_are_folders(text)
    return text


@_path_type
def folder(text: str) -> str:
    if Path(text).exists() and not Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    _parents_are_folders(text)
    return text


def _message(exc: BaseException) -> str:
    """An exception's message without the Python argument name masac puts first."""
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    text = str(exc)
    return text[len("path: ") :] if text.startswith("path: ") else text


@contextlib.contextmanager
def _writing(argument: str = "--out"):
    """Outputs that cannot be written are a mistake in ``argument``."""
    try:
        yield
    except OSError as exc:
        raise UsageError(argument, _message(exc)) from None


def _table(headers: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=False))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=False)) for r in rows]
    return "\n".join(out)


def _print_results(results) -> None:
    rows = []
    for r in results:
        d = r.row()
        rows.append(
            [
                d["controller"],
                f"{d['motor1']:.4f}",
                f"{d['motor2']:.4f}",
                f"{d['motor3']:.4f}",
                f"{d['sum']:.4f}",
                d["completed"],
            ]
        )
    for name, v in PAPER_TABLE.items():
        rows.append([f"paper: {name}", *(f"{x:.4f}" for x in v), f"{sum(v):.4f}", ""])
    print(_table(["controller", "motor 1", "motor 2", "motor 3", "sum", "episodes"], rows))


def _train(config, out: Path, progress: bool):
    """Trains the learner of a run configuration (``training.algo``, ``.steps``, ``.envs``,
    ``.seed``; ``[learner]``, ``[ea]``, ``[env]``) as demo and reproduce do, a log entry every
    :func:`_log_interval` steps, and keeps it in ``out`` (:func:`_keep`)."""
    with _writing():
        out.mkdir(parents=True, exist_ok=True)  # before the work: a folder that cannot be made fails now
    t = config.training
    model = config.make_model()
    t0 = time.perf_counter()
    model.learn(t.steps, progress_bar=progress, log_interval=_log_interval(t.steps))
    took = time.perf_counter() - t0
    _keep(model, t.algo, t.steps, out, f"in {took:.0f} s")
    return model


def _log_interval(steps: int) -> int:
    """How often a training of demo and reproduce makes a log entry (at least 25 in all)."""
    return max(1000, steps // 25)


def _keep(model, algo: str, steps: int, out: Path, how: str) -> None:
    """Writes a trained learner (``OUT/<algo>.pt``) and its log entries (``<algo>_training.csv``)
    and says so."""
    from masac.training import write_csv_atomic

    with _writing():
        out.mkdir(parents=True, exist_ok=True)
        model.save(out / f"{algo}.pt")
        write_csv_atomic(out / f"{algo}_training.csv", model.logs)
    print(f"{model.name}: {steps} steps, {model.num_updates} updates {how} -> {out / f'{algo}.pt'}")


def _labels(models: list) -> list[tuple[str, str]]:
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


def _load(path: str, scenario, argument: str, strict: bool = False):
    """A saved model and its env in ``scenario`` (the model's own settings with the scenario's
    on top); a file that is no model, or a model that cannot run in the scenario (``strict``:
    or in the arithmetic it was trained in), is a :class:`UsageError` of ``argument``."""
    from masac.agents import MASAC

    try:
        settings = MASAC.load_env_settings(path)
    except (MasacError, OSError) as exc:
        raise UsageError(argument, _message(exc)) from None
    try:
        env = scenario.env(settings)
        return MASAC.load(path, env=env, buffer=False, strict=strict), env
    except MasacError as exc:
        raise UsageError(
            argument, f"{path}: the model cannot run in this evaluation scenario ({_message(exc)})"
        ) from None


def _evaluate(models: list, scenario, envs: list | None = None, baselines: bool = True):
    """Evaluates trained learners (several training seeds of one learner are labelled by seed and
    grouped, see :func:`_labels`) and, optionally, the PID baselines, all in ``scenario`` (a
    :class:`masac.evaluation.Scenario`): each learner in its own env settings, or in
    ``envs[i]`` when given, with the scenario's on top."""
    from masac.evaluation import evaluate
    from masac.training import BASELINE_LABELS, BASELINES, env_for, make_controller

    envs = envs or [scenario.env(m.env.spec_dict()) for m in models]
    results = []
    for model, env, (group, name) in zip(models, envs, _labels(models), strict=True):
        results.append(
            evaluate(model, env, seed=scenario.seed, name=name, group=group, training_seed=model.config.seed)
        )
    if baselines:
        for algo in BASELINES:
            env = scenario.env(env_for(algo, 1).spec_dict())
            ctl = make_controller(algo, env)
            results.append(evaluate(ctl, env, seed=scenario.seed, name=BASELINE_LABELS[algo]))
    return results


def _scenario(args: argparse.Namespace, episodes: int | None = None):
    from masac.evaluation import Scenario

    return Scenario(
        episodes=args.episodes if episodes is None else episodes, seed=args.eval_seed, bed=not args.no_bed
    )


def _write_report(results, out: Path, curves: dict | None = None) -> None:
    from masac import plots
    from masac.evaluation import (
        format_paired_table,
        format_seed_table,
        format_table,
        paired_comparisons,
        summarize_seeds,
    )
    from masac.training import write_csv_atomic, write_text_atomic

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


def cmd_demo(args: argparse.Namespace) -> int:
    """A short training of MASAC-EA with the ``fast-swept`` preset's recipe (the one that learns
    fastest per step), and an evaluation against the classic and model-based controllers (the
    README's main job). ``--config``/``--set`` change the recipe as in ``masac train``
    (``--set learner.precision="fp32"``, say); the budget is the demo's own
    (:data:`DEMO_STEPS`) unless ``--steps`` or ``--set training.steps=N`` says otherwise, and
    the warm-up at most a quarter of it unless ``--set learner.learning_starts=N`` says."""
    config = _run_config(args, default="fast-swept", own=[f"training.steps={DEMO_STEPS}"])
    set_keys = {k.split("=", 1)[0].strip() for k in args.set or []}
    if not set_keys & {"learner.learning_starts", "learning_starts"}:
        warm_up = min(config.learner["learning_starts"], config.training.steps // 4)
        config = config.with_overrides([f"learner.learning_starts={warm_up}"])
    out = Path(args.out)
    model = _train(config, out, not args.no_progress)
    results = _evaluate([model], _scenario(args))
    print()
    _print_results(results)
    with _writing():
        _write_report(results, out, _curves([model]))
    return 0


#: the training budget of ``masac demo`` (environment steps), unless told otherwise
DEMO_STEPS = 40_000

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
}


def _given_options(args: argparse.Namespace) -> dict[str, object]:
    """The :data:`TRAIN_OPTIONS` given on the command line, with their values."""
    values = {
        "algo": args.algo,
        "--steps": args.steps,
        "--envs": args.envs,
        "--seed": args.seed,
        "--episode-steps": args.episode_steps,
        "--gradient-steps": args.gradient_steps,
        "--target-entropy": args.target_entropy,
    }
    return {k: v for k, v in values.items() if v is not None}


def _config_mistake(exc: Exception, given: list[tuple[str, str]], fallback: str) -> UsageError:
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
    message = _message(exc)
    key = message.split(":", 1)[0].split("[", 1)[0].strip().strip("'\"")
    key = key.split("=", 1)[0].strip()
    return UsageError(by_key.get(key, fallback), message)


def _run_config(args: argparse.Namespace, default: str = "default", own: list[str] | None = None):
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
        raise UsageError("--config", _message(exc)) from None
    given = [(item, "--config") for item in own or []]
    given += [(item, "--set") for item in args.set or []]
    given += [(f"{TRAIN_OPTIONS[o]}={_toml_scalar(v)}", o) for o, v in _given_options(args).items()]
    try:
        return config.with_overrides([item for item, _ in given])
    except ConfigError as exc:
        fallback = "--config" if args.config else given[-1][1] if given else "--config"
        raise _config_mistake(exc, given, fallback) from None


def cmd_train(args: argparse.Namespace) -> int:
    """One learner in a fresh run folder under ``--out`` (:func:`_new_run_folder`): the
    configuration, live logs, checkpoints; ``--resume`` goes on from a run folder's last
    checkpoint."""
    from masac.workflow import checkpoints
    from masac.workflow import run as workflow

    progress = not args.no_progress
    if args.resume is not None:
        given = list(_given_options(args)) + [
            o for o, v in (("--config", args.config), ("--set", args.set)) if v
        ]
        if given:
            raise UsageError(given[0], "a resumed run keeps its configuration: leave it out with --resume")
    elif args.strict:
        raise UsageError("--strict", "goes with --resume (a new run loads no model)")
    if args.resume is not None:
        from masac.errors import ConfigError, CorruptFileError, InvalidValueError

        out = Path(args.resume)
        try:
            status = checkpoints.read_run_state(out)
            if args.print_config:
                from masac.workflow.config import RunConfig

                print(RunConfig.load(out / "config.toml").to_toml(), end="")
                return 0
        except (MasacError, OSError) as exc:
            raise UsageError("--resume", _message(exc)) from None
        if status["status"] == "finished":
            print(f"{out}: the run has finished ({status['timesteps']} steps) -> {status.get('model')}")
            return 0
        from masac.viewer.commands import training_view

        view = training_view(args, out / "config.toml")
        t0 = time.perf_counter()
        try:
            hooks = view.hooks() if view else {}
            model = _interruptible(
                lambda: workflow.resume(out, progress_bar=progress, strict=args.strict, **hooks), out
            )
        except (CorruptFileError, ConfigError, InvalidValueError) as exc:
            # what the run folder holds cannot be resumed: no checkpoint, a damaged one, ...
            # (a failure of the training itself is reported as what it is, by main)
            raise UsageError("--resume", _message(exc)) from None
    else:
        if args.algo is None and args.config is None:
            raise UsageError("algo", "name a learner (masac-ea, masac, sac-ea, sac) or give --config")
        config = _run_config(args)
        if args.print_config:
            print(config.to_toml(), end="")
            return 0
        from masac.viewer.commands import training_view

        view = training_view(args, config)
        with _writing():  # before the work: a folder that cannot be made fails now
            out = _new_run_folder(Path(args.out), config.training.algo)
        print(f"masac train: {config.training.algo} in the run folder {out}", flush=True)
        t0 = time.perf_counter()  # a failure of the training is not one of --out: main reports it
        try:
            hooks = view.hooks() if view else {}
            model = _interruptible(lambda: workflow.train(config, out, progress_bar=progress, **hooks), out)
        except BaseException:
            with contextlib.suppress(OSError):
                out.rmdir()  # only where the run wrote nothing (a learner that could not be built)
            raise
    took = time.perf_counter() - t0
    status = checkpoints.read_run_state(out)
    where = out / status["model"] if status.get("model") else out / status["checkpoint"]
    print(
        f"{model.name}: {model.num_timesteps} steps, {model.num_updates} updates in {took:.0f} s -> {where}"
    )
    from masac.viewer.commands import keep_viewing

    keep_viewing(view)
    return 0


def _new_run_folder(root: Path, algo: str) -> Path:
    """A fresh run folder for a run of ``algo`` under ``root``, made now: ``ROOT/<algo>_<N>``
    with ``N`` one more than the highest of the earlier runs of ``algo`` there (1 for the
    first), as SB3's RL zoo numbers its runs (and Lightning its ``version_<N>`` folders), so a
    new run never replaces an earlier one, and two commands started at once never share one."""
    root.mkdir(parents=True, exist_ok=True)
    numbers = [p.name[len(algo) + 1 :] for p in root.glob(f"{algo}_*")]
    n = max((int(s) for s in numbers if s.isdigit()), default=0) + 1
    while True:
        folder = root / f"{algo}_{n}"
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            n += 1


def _interruptible(work, out: Path):
    """Runs ``work()``; Ctrl-C ends the command with one line saying how to resume, exit 130."""
    try:
        return work()
    except KeyboardInterrupt:
        print(f"masac train: interrupted; resume with: masac train --resume {out}", file=sys.stderr)
        raise SystemExit(130) from None


def cmd_export(args: argparse.Namespace) -> int:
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
        raise UsageError("model", _message(exc)) from None
    out = Path(args.out) if args.out else Path(args.model).with_suffix(SUFFIXES[args.format])
    try:
        with _writing():
            path = export_policy(model, out, args.format)
    except MasacError as exc:
        raise UsageError("model", _message(exc)) from None
    print(
        f"wrote {path} ({args.format}: observations {model.env.agent_obs_dim} per agent -> actions, commands)"
    )
    return 0


def grid_axis(text: str) -> tuple[str, list]:
    from masac.workflow.config import _toml_value

    key, eq, values = text.partition("=")
    if not eq or not key.strip() or not values.strip():
        raise argparse.ArgumentTypeError(
            f"expected KEY=V1,V2,... (e.g. learner.batch_size=64,256), got {text!r}"
        )
    value = _toml_value(values)
    if not isinstance(value, list):
        value = [_toml_value(v.strip()) for v in values.split(",")]
    return key.strip(), value


def _on_ray(work, command: str, how_to_resume: str):
    """Runs ``work()``, which runs Ray Tune trials (on a Ray this process starts, without usage
    reports, unless told otherwise); Ctrl-C ends ``command`` with one line saying how to go
    on, exit 130."""
    import os

    from masac.errors import InvalidValueError

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        return work()
    except KeyboardInterrupt:
        print(f"{command}: interrupted; {how_to_resume}", file=sys.stderr)
        raise SystemExit(130) from None
    except InvalidValueError as exc:
        # what run_trials refuses before any trial runs names its keyword: name the option
        keyword, _, rest = str(exc).partition(": ")
        option = {"address": "--address", "resume": "--resume"}.get(keyword)
        if option is None:
            raise
        raise UsageError(option, rest) from None


#: the Ray options of ``masac sweep`` and ``masac reproduce --ray`` (``ray_options`` in
#: :func:`build_parser`), by the keyword of :func:`masac.workflow.sweep.run_trials` each sets
RAY_OPTIONS = {"--address": "address", "--cpus-per-trial": "cpus_per_trial", "--num-cpus": "num_cpus"}


def _ray_settings(args: argparse.Namespace) -> dict:
    """The :data:`RAY_OPTIONS` given in ``args``, as keywords of
    :func:`masac.workflow.sweep.run_trials` (those not given keep its defaults)."""
    from masac.workflow.sweep import ray_address_problem

    values = {k: getattr(args, k) for k in RAY_OPTIONS.values()}
    if values["address"] is not None and (problem := ray_address_problem(values["address"])):
        raise UsageError("--address", problem)
    return {k: v for k, v in values.items() if v is not None}


def _distinct(args: argparse.Namespace) -> None:
    """Every trial of a sweep needs a run folder of its own: no learner or seed twice."""
    for option in ("--algos", "--seeds"):
        values = getattr(args, option[2:]) or []
        twice = sorted({str(v) for v in values if values.count(v) > 1})
        if twice:
            raise UsageError(
                option, f"{', '.join(twice)} given twice: each trial needs a run folder of its own"
            )


def cmd_sweep(args: argparse.Namespace) -> int:
    """Learners x seeds x grid points as Ray Tune trials; the table over seeds at the end."""
    from masac.errors import ConfigError
    from masac.workflow.config import RunConfig
    from masac.workflow.sweep import CPUS_PER_TRIAL, grid_points, sweep, trial_config

    if args.resume:
        # Tuner.restore runs the trials as they were started: these would be ignored
        ignored = ("--config", "--set", "--grid", "--algos", "--seeds")
        given = [o for o in ignored if getattr(args, o[2:])]
        if given:
            raise UsageError(
                given[0], "a resumed sweep keeps its trials' settings: leave it out with --resume"
            )
        config, grid = RunConfig.preset("default"), {}  # not read by a restore
    else:
        config = _run_config(args)
        _distinct(args)
        grid = dict(args.grid or [])
        try:
            points = grid_points(grid)
        except ConfigError as exc:
            raise UsageError("--grid", _message(exc)) from None
        # every trial's configuration is valid (its learner settings fit its learner)
        given = [(f"{k}=", "--grid") for k in grid] + [(item, "--set") for item in args.set or []]
        for algo, point in itertools.product(args.algos or [config.training.algo], points):
            try:
                trial_config(config.to_dict(), algo, 0, point, args.cpus_per_trial or CPUS_PER_TRIAL)
            except ConfigError as exc:
                fallback = "--algos" if args.algos else "--config"
                raise _config_mistake(exc, given, fallback) from None
    ray_settings = _ray_settings(args)
    result = _on_ray(
        lambda: sweep(
            config,
            args.out,
            algos=args.algos or [config.training.algo],
            seeds=args.seeds or [config.training.seed],
            grid=grid,
            name=args.name,
            resume=args.resume,
            **ray_settings,
        ),
        "masac sweep",
        f"resume with: masac sweep --resume --out {args.out} --name {args.name}",
    )
    from masac.evaluation import format_seed_table

    if result.summaries:
        print(format_seed_table(result.summaries))
    for e in result.errors:
        print(f"failed: {e}", file=sys.stderr)
    print(
        f"wrote {result.path}/seeds.md, seeds.csv, trials.csv"
        + (", paired.csv" if result.comparisons else "")
    )
    return 1 if result.errors else 0


def cmd_configs(args: argparse.Namespace) -> int:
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


def cmd_evaluate(args: argparse.Namespace) -> int:
    """Saved models (each in its own env settings) and the baselines in one scenario."""
    if not args.models and args.no_baselines:
        raise UsageError("models", "nothing to evaluate: give model files or drop --no-baselines")
    scenario = _scenario(args)
    loaded = [_load(p, scenario, "models", strict=args.strict) for p in args.models]
    models = [m for m, _ in loaded]
    results = _evaluate(models, scenario, [e for _, e in loaded], baselines=not args.no_baselines)
    _print_results(results)
    curves = _curves(models)
    with _writing():
        _write_report(results, Path(args.out), curves or None)
    if args.perturb:
        _model_error_report(models, args, scenario)
    return 0


def _model_error_report(models: list, args: argparse.Namespace, scenario) -> None:
    """Every controller on the nominal robot and under the ``--perturb`` presets, side by side
    (model_error.md/csv)."""
    from masac.robustness import (
        baseline_entries,
        evaluate_model_error,
        format_model_error_table,
        model_entries,
    )
    from masac.training import write_csv_atomic, write_text_atomic

    entries = model_entries(models, [name for _, name in _labels(models)])
    if not args.no_baselines:
        entries += baseline_entries()
    results = evaluate_model_error(entries, args.perturb, scenario.episodes, scenario.seed, bed=scenario.bed)
    text = format_model_error_table(results)
    print()
    print("RMSE sum (rad) on the nominal robot and under model error (change from nominal):")
    print()
    print(text)
    out = Path(args.out)
    with _writing():
        write_csv_atomic(out / "model_error.csv", [r.row() for r in results])
        write_text_atomic(out / "model_error.md", text + "\n")
    print(f"wrote {out}/model_error.md, model_error.csv")


def _curves(models: list) -> dict | None:
    """Training curves by group (:func:`_labels`): one learner's training seeds together, so the
    plot draws their mean and spread."""
    curves: dict[str, list] = {}
    for m, (group, _) in zip(models, _labels(models), strict=True):
        if m.logs:
            curves.setdefault(group, []).append(m.logs)
    return curves or None


#: the options of ``masac reproduce`` that set how its trainings run on Ray (with ``--ray``)
REPRODUCE_RAY_OPTIONS = (*RAY_OPTIONS, "--storage")


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Train every learner with the same budget and hyper-parameters (for each training seed),
    one after the other here or, with ``--ray``, as Ray Tune trials; then evaluate all on the
    same episodes."""
    from masac.workflow.config import LEARNERS

    out = Path(args.out)
    if args.ray:
        models = _train_on_ray(args, out)
        if models is None:
            return 1
    else:
        given = [o for o in REPRODUCE_RAY_OPTIONS if getattr(args, o[2:].replace("-", "_")) is not None]
        if args.resume:
            given.append("--resume")
        if given:
            raise UsageError(given[0], "it sets how the trainings run on Ray: add --ray")
        base = _run_config(args)
        seeds = args.seeds or [base.training.seed]
        models = []
        for seed in seeds:
            folder = out if len(seeds) == 1 else out / f"seed{seed}"
            for algo in args.algos or list(LEARNERS):
                models.append(_train(_training_config(base, algo, seed), folder, not args.no_progress))
    results = _evaluate(models, _scenario(args))
    _print_results(results)
    with _writing():
        _write_report(results, out, _curves(models))
    return 0


def _training_config(base, algo: str, seed: int):
    """The run configuration of one of reproduce's trainings: ``base`` (the configuration of
    ``--config``, ``--set`` and the options) for ``algo`` and ``seed``, a log entry every
    :func:`_log_interval` steps (as :func:`_train` makes them), no periodic evaluation, a
    checkpoint at about every ``TrainingSettings.checkpoint_interval`` steps (on a log entry,
    for the trainings on Ray)."""
    from masac.workflow.config import TrainingSettings

    log = _log_interval(base.training.steps)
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


def _train_on_ray(args: argparse.Namespace, out: Path) -> list | None:
    """Reproduce's trainings, every learner for every seed as :func:`_train` does them, as Ray
    Tune trials (:func:`masac.workflow.sweep.run_trials`, the experiment in ``--storage``); the
    trained learners, loaded back, are kept in OUT (OUT/seed<N>) as the trainings here keep
    theirs. None when a training failed (each is named on stderr)."""
    from masac.agents import MASAC
    from masac.workflow.config import LEARNERS
    from masac.workflow.sweep import run_trials

    _distinct(args)
    if args.resume:
        # Tuner.restore runs the trainings as they were started: these would be ignored
        ignored = ["--config", "--set", "--algos", "--seeds", *list(TRAIN_OPTIONS)[1:]]
        given = [o for o in ignored if getattr(args, o[2:].replace("-", "_")) is not None]
        if given:
            raise UsageError(
                given[0], "the resumed trainings keep their settings: leave it out with --resume"
            )
    base = _run_config(args)  # with --resume: the defaults, which a restore does not read
    algos, seeds = args.algos or list(LEARNERS), args.seeds or [base.training.seed]
    ray_settings = _ray_settings(args)
    experiment = Path(args.storage if args.storage is not None else out / "ray").absolute()
    if args.resume and not experiment.is_dir():
        raise UsageError("--resume", f"{experiment}: no such folder (the experiment of --storage)")
    with _writing():
        out.mkdir(parents=True, exist_ok=True)  # before the work: a folder that cannot be made fails now
    with _writing("--storage"):
        experiment.mkdir(parents=True, exist_ok=True)
    config = _training_config(base, algos[0], seeds[0])
    outcomes = _on_ray(
        lambda: run_trials(
            config,
            experiment.parent,
            algos=algos,
            seeds=seeds,
            name=experiment.name,
            evaluate=False,
            resume=args.resume,
            **ray_settings,
        ),
        "masac reproduce",
        "run the same command again, or with --resume (--ray --resume --storage "
        f"{experiment}): the finished trainings are kept and the others go on from their last "
        "checkpoints",
    )
    failed = [o for o in outcomes if o.error is not None]
    for o in failed:
        print(f"failed: {o.label} seed {o.seed}: {o.error}", file=sys.stderr)
    if failed:
        return None
    trained = {(o.algo, o.seed): o.run_dir for o in outcomes}
    if args.resume:  # the learners and seeds of the restored experiment
        algos = [a for a in LEARNERS if any(o.algo == a for o in outcomes)]
        seeds = sorted({o.seed for o in outcomes})
    models = []
    for seed in seeds:
        folder = out if len(seeds) == 1 else out / f"seed{seed}"
        for algo in algos:
            run_dir = trained[(algo, seed)]
            model = MASAC.load(run_dir / f"{algo}.pt", buffer=False)
            _keep(model, algo, model.num_timesteps, folder, f"on Ray (run folder {run_dir})")
            models.append(model)
    return models


def cmd_render(args: argparse.Namespace) -> int:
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

    scenario = _scenario(args, episodes=1)
    if args.controller in CONTROLLERS:
        env = scenario.env(env_for(args.controller, 1).spec_dict())
        ctl = make_controller(args.controller, env)
    else:
        ctl, env = _load(args.controller, scenario, "controller")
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
        raise UsageError("--out", _message(exc)) from None
    print(f"wrote {path} ({len(frames)} frames)")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """The 3D viewer of controllers on one episode (:func:`masac.viewer.commands.view`)."""
    from masac.viewer.commands import view

    return view(args)


def cmd_kinematics(args: argparse.Namespace) -> int:
    """Kinematics of a sample pointing trajectory: IK, the FK round trip, the singularity index."""
    from masac import kinematics as kin
    from masac.plots import save_figure, subplots

    t = np.linspace(0.0, 20.0, 2001)
    euler = np.stack(
        [
            0.35 * np.sin(2 * np.pi * 0.1 * t),
            0.5 * np.sin(2 * np.pi * 0.23 * t + 0.4),
            0.5 * np.sin(2 * np.pi * 0.17 * t + 1.1),
        ],
        axis=-1,
    )
    R = kin.camera_euler_to_R(euler)
    theta = kin.ik(R)
    fk_err = np.abs(kin.fk(theta, R) - R).max()
    s2 = kin.singularity_index(R)
    cond = np.linalg.cond(kin.jacobian(theta, R))
    rows = [[f"motor {i + 1}", f"{theta[:, i].min():+.3f}", f"{theta[:, i].max():+.3f}"] for i in range(3)]
    print(_table(["", "min theta (rad)", "max theta (rad)"], rows))
    print(
        f"\nFK(IK(R)) max error {fk_err:.1e}; singularity index s2 in [{s2.min():.3f}, {s2.max():.3f}];"
        f" cond(J) <= {cond.max():.2f}"
    )
    fig, ax = subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, name in enumerate(["yaw", "pitch", "roll"]):
        ax[0].plot(t, euler[:, i], label=name)
        ax[1].plot(t, theta[:, i], label=f"theta{i + 1}")
    ax[0].set_ylabel("camera Euler (rad)")
    ax[1].set_ylabel("motor angle (rad)")
    ax[1].set_xlabel("t (s)")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle("Agile Eye: a pointing trajectory and its motor angles (IK)")
    fig.tight_layout()
    with _writing():
        path = save_figure(fig, Path(args.out) / "kinematics_demo.png")
    print(f"wrote {path}")
    return 0


def build_parser() -> ArgumentParser:
    """The parser of the ``masac`` command (every subcommand, every option with its help)."""
    from masac.evaluation import Scenario
    from masac.training import BASELINES, CONTROLLERS, LEARNERS

    parser = ArgumentParser(prog="masac", description=DESCRIPTION)
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", help="one of the commands below"
    )

    def command(name: str, help: str, func) -> ArgumentParser:
        p = sub.add_parser(name, help=help, description=help)
        p.set_defaults(func=func, parser=p)
        return p

    def common(p, steps: int, envs: int, configured: bool = False, own_steps: bool = False):
        # configured: the defaults are the run configuration's (these options override it);
        # own_steps: the command's own budget applies before --set (demo)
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

    def ray_options(p, storage: str):
        # storage: the option that names where the trials write (on a cluster: shared storage)
        from masac.workflow.sweep import CPUS_PER_TRIAL

        p.add_argument(
            "--address",
            default=None,
            help=f"a Ray cluster to run on ('auto': the one this machine belongs to; {storage} must "
            "then be on storage every node sees); default: a local Ray started for this command",
        )
        p.add_argument(
            "--cpus-per-trial",
            type=count,
            default=None,
            help=f"CPUs (and torch threads) of each trial (default {CPUS_PER_TRIAL})",
        )
        p.add_argument(
            "--num-cpus",
            type=count,
            default=None,
            help="CPUs of the local Ray (default: all of this machine)",
        )

    def run_configuration(p, preset: str):
        # --config and --set, as masac train has them, for demo and reproduce
        p.add_argument(
            "--config",
            metavar="FILE_OR_PRESET",
            type=config_source,
            default=None,
            help="the run configuration of the trainings: a TOML file (a run folder's config.toml) "
            f"or a preset (masac configs lists them); default: the {preset} preset",
        )
        p.add_argument(
            "--set",
            metavar="KEY=VALUE",
            action="append",
            type=key_value,
            default=None,
            help='override one setting of the configuration, e.g. learner.precision="fp32" '
            "(a TOML value; repeat for several; the options below apply last)",
        )
        p.set_defaults(algo=None)

    def scenario(p, episodes: bool = True):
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

    p = command(
        "demo",
        "the main job on a small default: a short MASAC-EA training with the fast-swept "
        "preset's recipe (--config and --set change it, as in masac train), then an evaluation "
        "against the classic and model-based controllers",
        cmd_demo,
    )
    run_configuration(p, "fast-swept")
    common(p, steps=DEMO_STEPS, envs=8, configured=True, own_steps=True)
    scenario(p)
    p.add_argument("--out", type=folder, default="out", help="output folder (default: out)")

    p = command(
        "train",
        "train one learner in a fresh run folder under --out (its configuration, live logs, "
        "checkpoints), which the command prints; see docs/workflow.md",
        cmd_train,
    )
    p.add_argument(
        "algo",
        nargs="?",
        choices=LEARNERS,
        help=f"the learner: {', '.join(LEARNERS)} (default: the configuration's training.algo)",
    )
    p.add_argument(
        "--config",
        metavar="FILE_OR_PRESET",
        type=config_source,
        default=None,
        help="a run configuration: a TOML file (a run folder's config.toml reruns that run) or a "
        "preset (masac configs lists them); default: the default preset",
    )
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        type=key_value,
        default=None,
        help="override one setting of the configuration, e.g. learner.batch_size=64 or "
        "env.preview=5 (a TOML value; repeat for several; the options below apply last)",
    )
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
        help="go on with the run in RUN_DIR from its last checkpoint, in its own configuration",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="with --resume: refuse to go on where this host cannot run the precision and kernel "
        "the run trained in (default: a warning naming both, and the run goes on)",
    )
    common(p, steps=200_000, envs=8, configured=True)
    p.add_argument(
        "--out",
        type=folder,
        default="runs",
        help="where the run folder goes: each run gets a fresh one, OUT/ALGO_N (N = 1, 2, ...: "
        "a run never replaces another), with config.toml, run.json, checkpoints/, the model, "
        "CSV and TensorBoard logs (default: runs)",
    )

    p = command(
        "export",
        "write a saved model's deterministic joint policy (observation normalisation inside) as "
        "ONNX or a torch.export program (.pt2), its input/output layout in the file's metadata",
        cmd_export,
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

    p = command(
        "sweep",
        "run learners x training seeds x a grid of settings as Ray Tune trials (a local Ray, or a "
        "cluster with --address) and aggregate them over seeds",
        cmd_sweep,
    )
    p.add_argument(
        "--config",
        metavar="FILE_OR_PRESET",
        type=config_source,
        default=None,
        help="the run configuration every trial starts from (default: the default preset)",
    )
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        type=key_value,
        default=None,
        help="override one setting of the configuration (repeat for several)",
    )
    p.add_argument(
        "--algos", nargs="+", choices=LEARNERS, default=None, help="the learners (default: training.algo)"
    )
    p.add_argument(
        "--seeds",
        type=seed,
        nargs="+",
        default=None,
        help="training seeds of every learner (default: training.seed)",
    )
    p.add_argument(
        "--grid",
        metavar="KEY=V1,V2",
        action="append",
        type=grid_axis,
        default=None,
        help="one axis of the grid: a setting and its values, e.g. learner.learning_rate=1e-3,3e-4 "
        "(repeat for more axes: every combination is a trial)",
    )
    p.add_argument(
        "--out", type=folder, default="sweeps", help="where the sweep's folder goes (default: sweeps)"
    )
    p.add_argument("--name", default="sweep", help="the sweep's folder name under --out (default: sweep)")
    ray_options(p, "--out")
    p.add_argument(
        "--resume",
        action="store_true",
        help="go on with the sweep --out/--name (Tuner.restore: its trials as they were started, "
        "so --config, --set, --grid, --algos and --seeds are refused with it)",
    )
    for name in ("steps", "envs", "seed", "episode_steps", "gradient_steps", "target_entropy", "algo"):
        p.set_defaults(**{name: None})

    from masac.workflow.config import PRESETS

    p = command(
        "configs",
        f"list the shipped run configurations ({', '.join(PRESETS)}), or print one as TOML",
        cmd_configs,
    )

    p.add_argument("name", nargs="?", choices=list(PRESETS), help=f"a preset to print: {', '.join(PRESETS)}")

    p = command("evaluate", "evaluate saved models and the PID baselines on the paper's metric", cmd_evaluate)
    p.add_argument(
        "models",
        nargs="*",
        type=model_file,
        help="saved model files (.pt), each run in the env settings it was trained in; "
        "several training seeds of one learner are grouped (seeds.md/csv/png: "
        "mean ± std over seeds; paired.csv: paired t-tests)",
    )
    scenario(p)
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

    p = command(
        "reproduce",
        "the paper's comparison: train every learner (one after the other, or with --ray as Ray "
        "Tune trials), evaluate all with the baselines",
        cmd_reproduce,
    )
    p.add_argument(
        "--algos",
        nargs="+",
        default=None,
        choices=LEARNERS,
        help=f"the learners to train (default: all of {', '.join(LEARNERS)})",
    )
    run_configuration(p, "default")
    common(p, steps=200_000, envs=8, configured=True)
    p.add_argument(
        "--seeds",
        type=seed,
        nargs="+",
        default=None,
        help="several training seeds per learner (models in OUT/seed<N>/; the report adds "
        "mean ± std over seeds); default: --seed alone",
    )
    scenario(p)
    p.add_argument("--out", type=folder, default="results", help="output folder (default: results)")
    p.add_argument(
        "--ray",
        action="store_true",
        help="run the trainings as Ray Tune trials (a local Ray, or a cluster with --address), "
        "side by side, each in its run folder under --storage; the report is the same",
    )
    p.add_argument(
        "--storage",
        type=folder,
        default=None,
        help="with --ray: Ray Tune's experiment folder, with the trainings' run folders in "
        "STORAGE/runs/ (default: OUT/ray); rerunning the command goes on with it",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="with --ray: go on with the experiment in --storage (Tuner.restore: its trainings as "
        "they were started, so --config, --set, --algos, --seeds and the training options are "
        "refused with it); the report is then written as usual",
    )
    ray_options(p, "--storage")

    p = command(
        "render",
        "an episode of a saved model or a PID as a GIF or MP4, or as a self-contained HTML page of "
        "the 3D viewer (--format html; see docs/viewer.md)",
        cmd_render,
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
    scenario(p, episodes=False)

    p = command(
        "view",
        "the 3D viewer in the browser: saved models, run folders and baselines side by side on one "
        "episode, the reference as a ghost, torques, a timeline and plots (needs masac[viewer]; "
        "see docs/viewer.md)",
        cmd_view,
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
    scenario(p, episodes=False)

    p = command(
        "kinematics", "the kinematics of a sample pointing trajectory (table and plot)", cmd_kinematics
    )
    p.add_argument("--out", type=folder, default="out", help="output folder (default: out)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the ``masac`` command line; returns its exit code. A mistake in the arguments, or a
    file or value that masac refuses, ends with one line on stderr and exit code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UsageError as exc:
        args.parser.error(f"argument {exc.argument}: {exc}")
    except InternalError:
        raise
    except (MasacError, OSError) as exc:
        args.parser.error(_message(exc))
    return 2  # not reached: error() exits


if __name__ == "__main__":
    sys.exit(main())
