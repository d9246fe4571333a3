"""The periodic evaluations of training runs, drawn against the training steps.

Every run folder of ``masac train`` keeps ``evaluations.csv``: the RMSE sum over the motors on
the run's evaluation episodes (``training.eval_episodes`` episodes of
``training.eval_episode_steps`` steps on ``training.eval_seed``) at every ``eval_interval``.
This draws them, one group per ``--group LABEL FILE...`` (the files of one learner's training
seeds: run folders' ``evaluations.csv`` or copies of them), as the mean over the seeds with the
band between the best and the worst seed, on a log scale::

    python scripts/evaluation_curves.py --out results/delta/long/curves.png \\
        --group "MASAC" results/delta/long/training/masac_120k_seed*_evaluations.csv \\
        --group "SAC" results/delta/long/training/sac_120k_seed*_evaluations.csv
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from masac.plots import save_figure, subplots


def read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "rmse_sum" not in rows[0]:
        raise SystemExit(f"{path}: not an evaluations.csv (no rmse_sum column)")
    return np.array([int(r["timesteps"]) for r in rows]), np.array([float(r["rmse_sum"]) for r in rows])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--group", nargs="+", action="append", required=True, metavar=("LABEL", "FILE"))
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--title", default="Periodic evaluations during training (lower is better)")
    a = p.parse_args(argv)
    fig, ax = subplots(figsize=(7, 4))
    for label, *files in a.group:
        if not files:
            p.error(f"--group {label}: give its evaluations.csv files")
        curves = [read(Path(f)) for f in files]
        n = min(len(t) for t, _ in curves)
        t = curves[0][0][:n]
        if not all(np.array_equal(c[0][:n], t) for c in curves):
            p.error(f"--group {label}: the seeds were evaluated at different steps")
        r = np.stack([c[1][:n] for c in curves])
        line = ax.plot(t, r.mean(axis=0), marker="o", ms=3, label=f"{label} ({len(curves)} seeds)")
        ax.fill_between(t, r.min(axis=0), r.max(axis=0), color=line[0].get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("RMSE sum over the motors (rad)")
    ax.set_yscale("log")
    ax.set_title(a.title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    print(save_figure(fig, a.out))


if __name__ == "__main__":
    main()
