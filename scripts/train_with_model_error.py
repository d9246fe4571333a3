"""Trains MASAC-EA with or without domain randomization and evaluates it under model error.

Periodic evaluation on the standard scenario (8 episodes, seed 2024) every ``--eval-every``
steps gives the curve of RMSE sum against training steps and training wall-clock (evaluation
time excluded), from which the time-to-beat of each baseline is read. At the end the learner and
every baseline are evaluated on the nominal robot and under each model-error preset
(:mod:`masac.robustness`).

    python scripts/train_with_model_error.py --randomize default --steps 100000 --seed 0
    python scripts/train_with_model_error.py --steps 100000 --seed 0          # nominal training

Writes ``--out``/<tag>_curve.csv, <tag>_model_error.md/.csv (the model itself to
``--model-dir``, which is not committed).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from masac.agents import MASAC
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv
from masac.evaluation import evaluate
from masac.robustness import baseline_entries, evaluate_model_error, format_model_error_table, model_entries
from masac.training import write_csv_atomic, write_text_atomic


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=100_000, help="training steps (summed over the robots)")
    p.add_argument("--envs", type=int, default=8, help="robots simulated side by side")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--randomize", default=None, help="domain randomization preset (default: none)")
    p.add_argument("--eval-every", type=int, default=20_000, help="steps between periodic evaluations")
    p.add_argument("--out", type=Path, default=Path("results/model_error"), help="results folder")
    p.add_argument("--model-dir", type=Path, default=Path("out/models"), help="where the model goes")
    a = p.parse_args()
    tag = f"masac_ea_{'randomized' if a.randomize else 'nominal'}_seed{a.seed}"
    env = AgileEyeBatchEnv(num_envs=a.envs, seed=a.seed, randomize=a.randomize)
    model = MASAC(env, ea=EAConfig(tolerance=0.01), seed=a.seed)
    eval_env = AgileEyeBatchEnv(num_envs=8, autoreset=False, seed=0)
    curve, clock = [], {"train": 0.0, "since": time.perf_counter()}

    def periodic(m) -> None:
        clock["train"] += time.perf_counter() - clock["since"]
        r = evaluate(m, eval_env, seed=2024).rmse_sum
        curve.append({"timesteps": m.num_timesteps, "train_wall_s": round(clock["train"], 1), "rmse_sum": r})
        print(f"{tag}: {m.num_timesteps} steps, {clock['train']:.0f} s of training: RMSE sum {r:.4f}", flush=True)
        write_csv_atomic(a.out / f"{tag}_curve.csv", curve)
        clock["since"] = time.perf_counter()

    a.out.mkdir(parents=True, exist_ok=True)
    model.learn(a.steps, callback=periodic, log_interval=a.eval_every)
    a.model_dir.mkdir(parents=True, exist_ok=True)
    model.save(a.model_dir / f"{tag}.pt")
    label = f"MASAC-EA, {'randomized' if a.randomize else 'nominal'} training ({a.steps:,} steps, seed {a.seed})"
    res = evaluate_model_error(model_entries([model], [label]) + baseline_entries(), episodes=8, seed=2024)
    write_csv_atomic(a.out / f"{tag}_model_error.csv", [r.row() for r in res])
    text = format_model_error_table(res)
    write_text_atomic(a.out / f"{tag}_model_error.md", text + "\n")
    print(text)


if __name__ == "__main__":
    main()
