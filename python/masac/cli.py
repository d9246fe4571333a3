"""The ``masac`` command line.

  masac demo        the main job on a small default: a short MASAC-EA training, then an
                    evaluation against the PID baselines; prints a table, writes plots
  masac train       train one learner (masac-ea, masac, sac-ea, sac) and save it
  masac evaluate    evaluate saved models and baselines on the paper's metric
  masac reproduce   the paper's comparison (Table I, Figs. 3-7) plus our torque-mode controllers
  masac render      an episode of a saved model or a PID as a GIF or MP4
  masac kinematics  the kinematics of a sample pointing trajectory (table and plot)

Run ``masac COMMAND --help`` for the options of each.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

#: The paper's Table I (rad), for side-by-side printing.
PAPER_TABLE = {
    "MASAC-EA (torque)": [0.0208, 0.0173, 0.0171],
    "SAC-EA (torque)": [0.0669, 0.0245, 0.0191],
    "PID (velocity)": [0.0095, 0.0090, 0.0090],
}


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
        rows.append([d["controller"], f"{d['motor1']:.4f}", f"{d['motor2']:.4f}", f"{d['motor3']:.4f}",
                     f"{d['sum']:.4f}", d["completed"]])
    for name, v in PAPER_TABLE.items():
        rows.append([f"paper: {name}", *(f"{x:.4f}" for x in v), f"{sum(v):.4f}", ""])
    print(_table(["controller", "motor 1", "motor 2", "motor 3", "sum", "episodes"], rows))


def _train(algo: str, steps: int, envs: int, seed: int, out: Path, episode_steps: int | None,
           progress: bool, **learner_kwargs):
    from masac.training import env_for, make_controller, write_csv_atomic

    env = env_for(algo, envs, seed=seed, episode_steps=episode_steps)
    model = make_controller(algo, env, seed=seed, **learner_kwargs)
    t0 = time.perf_counter()
    model.learn(steps, progress_bar=progress, log_every=max(1000, steps // 25))
    took = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / f"{algo}.pt")
    write_csv_atomic(out / f"{algo}_training.csv", model.logs)
    print(f"{model.name}: {steps} steps, {model.num_updates} updates in {took:.0f} s -> {out / f'{algo}.pt'}")
    return model


def _labels(models: list) -> list[tuple[str, str]]:
    """``(group, name)`` of every trained model. A group is one learner at one training budget
    (the budget joins the label when one learner comes with several); models of a group are named
    by their training seed, and a group whose seeds repeat is not a set of seeds: each of its
    models then stands alone, numbered."""
    from collections import Counter, defaultdict

    budgets = defaultdict(set)
    for m in models:
        budgets[m.name].add(m.num_timesteps)
    groups = [f"{m.name} (torque" + (f", {m.num_timesteps:,} steps" if len(budgets[m.name]) > 1 else "") + ")"
              for m in models]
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


def _evaluate(models: list, episodes: int, seed: int, episode_steps: int | None, baselines=True):
    """Evaluates trained learners (several training seeds of one learner are labelled by seed and
    grouped, see :func:`_labels`) and, optionally, the PID baselines, all on the same episodes."""
    from masac.evaluation import evaluate
    from masac.training import BASELINES, env_for, make_controller

    results = []
    for model, (group, name) in zip(models, _labels(models), strict=True):
        env = env_for(model.name.lower(), episodes, autoreset=False, episode_steps=episode_steps)
        results.append(evaluate(model, env, seed=seed, name=name, group=group,
                                training_seed=model.config.seed))
    if baselines:
        for algo in BASELINES:
            env = env_for(algo, episodes, autoreset=False, episode_steps=episode_steps)
            ctl = make_controller(algo, env)
            label = "PID (velocity)" if algo == "pid-velocity" else "PID (torque, ours)"
            results.append(evaluate(ctl, env, seed=seed, name=label))
    return results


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
            text += ("\n\nPaired by training seed (B - A > 0: A tracks better; a paired t-test):\n\n"
                     + format_paired_table(pairs))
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
    extra = (", training.png" if curves else "") + (", seeds.md, seeds.csv, seeds.png"
                                                     if several_seeds else "")
    print(f"wrote {out}/rmse.md, rmse.csv, rmse.png, euler_error.png, tracking_*.png{extra}")


def cmd_demo(args: argparse.Namespace) -> int:
    """A short MASAC-EA training and an evaluation against the PIDs (the README's main job)."""
    out = Path(args.out)
    model = _train("masac-ea", args.steps, args.envs, args.seed, out, args.episode_steps,
                   not args.no_progress, learning_starts=min(5000, args.steps // 4),
                   gradient_steps=args.gradient_steps, target_entropy=args.target_entropy)
    results = _evaluate([model], args.episodes, args.eval_seed, None)
    print()
    _print_results(results)
    _write_report(results, out, _curves([model]))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    _train(args.algo, args.steps, args.envs, args.seed, Path(args.out), args.episode_steps,
           not args.no_progress, gradient_steps=args.gradient_steps,
           target_entropy=args.target_entropy)
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from masac.agents import MASAC

    models = [MASAC.load(p) for p in args.models]
    results = _evaluate(models, args.episodes, args.eval_seed, None, baselines=not args.no_baselines)
    _print_results(results)
    curves = _curves(models)
    _write_report(results, Path(args.out), curves or None)
    return 0


def _curves(models: list) -> dict | None:
    """Training curves by group (:func:`_labels`): one learner's training seeds together, so the
    plot draws their mean and spread."""
    curves: dict[str, list] = {}
    for m, (group, _) in zip(models, _labels(models), strict=True):
        if m.logs:
            curves.setdefault(group, []).append(m.logs)
    return curves or None


def cmd_reproduce(args: argparse.Namespace) -> int:
    """Train every learner with the same budget and hyper-parameters (for each training seed),
    then evaluate all on the same episodes."""
    out = Path(args.out)
    seeds = args.seeds if args.seeds else [args.seed]
    models = []
    for seed in seeds:
        folder = out if len(seeds) == 1 else out / f"seed{seed}"
        for algo in args.algos:
            models.append(_train(algo, args.steps, args.envs, seed, folder, args.episode_steps,
                                 not args.no_progress, gradient_steps=args.gradient_steps,
                                 target_entropy=args.target_entropy))
    results = _evaluate(models, args.episodes, args.eval_seed, None)
    _print_results(results)
    _write_report(results, out, _curves(models))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """An episode of a saved model (or a PID) drawn frame by frame into a GIF or MP4."""
    from masac.agents import MASAC
    from masac.envs import frame_of, save_episode
    from masac.training import BASELINES, env_for, make_controller

    if args.controller in BASELINES:
        algo = args.controller
        env = env_for(algo, 1, autoreset=False)
        ctl = make_controller(algo, env)
    else:
        ctl = MASAC.load(args.controller)
        algo = ctl.name.lower()
        env = env_for(algo, 1, autoreset=False)
    steps = int(round(args.seconds / env.sim.control_period))
    every = max(1, int(round(1.0 / (args.fps * env.sim.control_period))))
    obs = env.reset(seed=args.eval_seed)
    if hasattr(ctl, "bind"):
        ctl.bind(env)
    frames = [frame_of(env)]
    for k in range(steps):
        obs, _, term, trunc, _ = env.step(ctl.predict(obs, deterministic=True))
        if (k + 1) % every == 0:
            frames.append(frame_of(env))
        if term[0] or trunc[0]:
            break
    path = save_episode(frames, args.out, fps=args.fps)
    print(f"wrote {path} ({len(frames)} frames)")
    return 0


def cmd_kinematics(args: argparse.Namespace) -> int:
    """Kinematics of a sample pointing trajectory: IK, the FK round trip, the singularity index."""
    from masac import kinematics as kin
    from masac.plots import save_figure, subplots

    t = np.linspace(0.0, 20.0, 2001)
    euler = np.stack([0.35 * np.sin(2 * np.pi * 0.1 * t),
                      0.5 * np.sin(2 * np.pi * 0.23 * t + 0.4),
                      0.5 * np.sin(2 * np.pi * 0.17 * t + 1.1)], axis=-1)
    R = kin.camera_euler_to_R(euler)
    theta = kin.ik(R)
    fk_err = np.abs(kin.fk(theta, R) - R).max()
    s2 = kin.singularity_index(R)
    cond = np.linalg.cond(kin.jacobian(theta, R))
    rows = [[f"motor {i + 1}", f"{theta[:, i].min():+.3f}", f"{theta[:, i].max():+.3f}"] for i in range(3)]
    print(_table(["", "min theta (rad)", "max theta (rad)"], rows))
    print(f"\nFK(IK(R)) max error {fk_err:.1e}; singularity index s2 in [{s2.min():.3f}, {s2.max():.3f}];"
          f" cond(J) <= {cond.max():.2f}")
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
    path = save_figure(fig, Path(args.out) / "kinematics_demo.png")
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from masac.training import ALGORITHMS, LEARNERS

    parser = argparse.ArgumentParser(prog="masac", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p, steps: int, envs: int):
        p.add_argument("--steps", type=int, default=steps, help=f"environment steps (default {steps})")
        p.add_argument("--envs", type=int, default=envs, help=f"robots simulated side by side (default {envs})")
        p.add_argument("--gradient-steps", type=int, default=4,
                       help="gradient steps per batch step of the robots (default 4)")
        p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
        p.add_argument("--episode-steps", type=int, default=None,
                       help="control steps per training episode (default: the robot file's 2000)")
        p.add_argument("--target-entropy", type=float, default=None,
                       help="entropy target of each agent (default: -action dimension)")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")

    def evaluation(p):
        p.add_argument("--episodes", type=int, default=4, help="evaluation episodes (default 4)")
        p.add_argument("--eval-seed", type=int, default=2024, help="evaluation seed (default 2024)")

    p = sub.add_parser("demo", help="the main job on a small default")
    common(p, steps=30_000, envs=8)
    evaluation(p)
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("train", help="train one learner")
    p.add_argument("algo", choices=LEARNERS)
    common(p, steps=200_000, envs=8)
    p.add_argument("--out", default="runs", help="output folder (default: runs)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="evaluate saved models and the baselines")
    p.add_argument("models", nargs="*",
                   help="saved model files (.pt); several training seeds of one learner are grouped "
                        "(seeds.md/csv/png: mean ± std over seeds; paired.csv: paired t-tests)")
    evaluation(p)
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--out", default="out", help="output folder (default: out)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("reproduce", help="the paper's comparison")
    p.add_argument("--algos", nargs="+", default=list(LEARNERS), choices=LEARNERS)
    common(p, steps=200_000, envs=8)
    p.add_argument("--seeds", type=int, nargs="+", default=None,
                   help="several training seeds per learner (models in OUT/seed<N>/; the report adds "
                        "mean ± std over seeds); default: --seed alone")
    evaluation(p)
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("render", help="an episode of a model or a PID as a GIF/MP4")
    p.add_argument("controller", help="a saved model (.pt) or pid-velocity / pid-torque")
    p.add_argument("--out", default="out/episode.gif", help="output file (.gif or .mp4)")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds (default 5)")
    p.add_argument("--fps", type=int, default=20, help="frames per second (default 20)")
    p.add_argument("--eval-seed", type=int, default=2024)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("kinematics", help="kinematics of a sample trajectory")
    p.add_argument("--out", default="out")
    p.set_defaults(func=cmd_kinematics)

    args = parser.parse_args(argv)
    del ALGORITHMS
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
