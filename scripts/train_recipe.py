"""Trains one learner recipe under a wall-clock budget, with periodic evaluation.

A recipe is the learner (MASAC-EA by default, ``--no-ea`` for MASAC), its hyper-parameters
(``--learner key=value``, fields of :class:`masac.agents.MASACConfig`) and its env options
(``--env key=value``: keywords of :class:`masac.envs.AgileEyeBatchEnv`, e.g. ``preview=5``,
``residual=torque-pid``, ``randomize=default``). Training stops at ``--steps`` or after
``--minutes`` of training wall-clock, whichever comes first (it stops before an evaluation
interval that would end past the budget, at the last interval's pace). Every ``--eval-every`` steps the
learner is evaluated on the standard scenario (8 episodes of 20 s, seed 2024; evaluation time is
not counted as training time): the curve of RMSE sum against steps and training wall-clock, from
which the time-to-beat of each baseline is read (``scripts/time_to_beat.py``). The curve is for
reporting: no checkpoint is selected by it, the final model is the one reported. With
``--model-error`` the final model and the baselines are also evaluated under every model-error
preset (:mod:`masac.robustness`).

    python scripts/train_recipe.py --tag masac_ea_preview5 --env preview=5 --minutes 15 --seed 0
    python scripts/train_recipe.py --tag masac_ea_randomized --env randomize=default --model-error

Writes ``--out``/<tag>_seed<seed>_curve.csv (and _model_error.md/.csv); the model goes to
``--model-dir`` (not committed).
"""

from __future__ import annotations

import argparse
import ast
import time
from pathlib import Path

from masac.agents import MASAC
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv
from masac.evaluation import evaluate
from masac.files import write_csv_atomic, write_text_atomic
from masac.robustness import baseline_entries, evaluate_model_error, format_model_error_table, model_entries


def key_values(items: list[str], arg: str) -> dict:
    """``key=value`` pairs; values read as Python literals where they parse, else strings."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise SystemExit(f"train_recipe: error: argument {arg}: expected key=value, got {item!r}")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tag", required=True, help="name of the recipe in the output files")
    p.add_argument("--env", nargs="*", default=[], help="env options, key=value")
    p.add_argument("--learner", nargs="*", default=[], help="MASACConfig fields, key=value")
    p.add_argument("--no-ea", action="store_true", help="MASAC without Experience Assembling")
    p.add_argument("--steps", type=int, default=1_000_000, help="at most this many training steps")
    p.add_argument("--minutes", type=float, default=15.0, help="at most this much training wall-clock")
    p.add_argument("--envs", type=int, default=8, help="robots simulated side by side")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--eval-every", type=int, default=20_000, help="steps between periodic evaluations")
    p.add_argument("--model-error", action="store_true", help="evaluate the final model under model error")
    p.add_argument(
        "--no-baselines",
        action="store_true",
        help="with --model-error, the learner alone (the baselines' rows: results/model_error/baselines.md)",
    )
    p.add_argument("--out", type=Path, default=Path("results/recipes"), help="results folder")
    p.add_argument("--model-dir", type=Path, default=Path("out/models"), help="where the model goes")
    a = p.parse_args()
    env_kw, learner_kw = key_values(a.env, "--env"), key_values(a.learner, "--learner")
    tag = f"{a.tag}_seed{a.seed}"
    env = AgileEyeBatchEnv(num_envs=a.envs, seed=a.seed, **env_kw)
    model = MASAC(env, ea=None if a.no_ea else EAConfig(tolerance=0.01), seed=a.seed, **learner_kw)
    eval_kw = {k: v for k, v in env_kw.items() if k != "randomize"}
    eval_env = AgileEyeBatchEnv(num_envs=8, autoreset=False, seed=0, **eval_kw)
    curve, clock = [], {"train": 0.0, "since": time.perf_counter()}
    a.out.mkdir(parents=True, exist_ok=True)

    def periodic(m) -> bool:
        clock["train"] += time.perf_counter() - clock["since"]
        r = evaluate(m, eval_env, seed=2024).rmse_sum
        curve.append(
            {
                "timesteps": m.num_timesteps,
                "updates": m.num_updates,
                "train_wall_s": round(clock["train"], 1),
                "rmse_sum": r,
            }
        )
        print(
            f"{tag}: {m.num_timesteps} steps, {clock['train']:.0f} s of training: RMSE sum {r:.4f}",
            flush=True,
        )
        write_csv_atomic(a.out / f"{tag}_curve.csv", curve)
        clock["since"] = time.perf_counter()
        # stop before an interval that would end past the budget (the last one's pace)
        pace = clock["train"] - (curve[-2]["train_wall_s"] if len(curve) > 1 else 0.0)
        return clock["train"] + pace <= 60 * a.minutes

    model.learn(a.steps, callback=periodic, log_interval=a.eval_every)
    a.model_dir.mkdir(parents=True, exist_ok=True)
    model.save(a.model_dir / f"{tag}.pt")
    if a.model_error:
        label = f"{model.name} {a.tag} ({model.num_timesteps:,} steps, seed {a.seed})"
        res = evaluate_model_error(
            model_entries([model], [label]) + ([] if a.no_baselines else baseline_entries()),
            episodes=8,
            seed=2024,
        )
        write_csv_atomic(a.out / f"{tag}_model_error.csv", [r.row() for r in res])
        text = format_model_error_table(res)
        write_text_atomic(a.out / f"{tag}_model_error.md", text + "\n")
        print(text)


if __name__ == "__main__":
    main()
