"""Time-to-beat: when a learner's periodic evaluation first drops below each baseline.

Reads the curves that ``scripts/train_recipe.py`` writes (``<tag>_seed<s>_curve.csv``: RMSE sum
on the standard scenario against steps and training wall-clock) and the baselines' RMSE sums on
the same episodes (``results/model_error/baselines.csv``, nominal column), and writes:

- ``time_to_beat.md``: per recipe, the training wall-clock (and steps) at which each seed's
  curve first goes below the velocity PID, the torque PID and PD + gravity (``-``: not within
  its run), and the final RMSE sum, mean ± std over seeds;
- ``time_to_beat.png``: RMSE sum against training wall-clock and against steps, mean and
  best-to-worst band over seeds, with the baselines as lines.

With ``--minutes M`` each curve ends at its last evaluation within ``M`` minutes of training (a
run whose last interval overran its budget on a busy machine is reported at its last point
inside it). With ``--pair A B`` (recipe tags, repeatable) the final RMSE sums of ``A`` and ``B``
are compared by training seed (a paired t-test, :mod:`masac.evaluation`'s). ``--steps N`` cuts
each curve at its last evaluation within ``N`` training steps instead (runs compared at equal
data, whatever the machine's load did to their wall-clock); ``--name`` sets the output files'
stem (``time_to_beat``), so that several comparisons can sit in one folder.

    python scripts/time_to_beat.py results/recipes/fast results/recipes/default --out results/recipes
"""

from __future__ import annotations

import argparse
import csv
import re
from collections import defaultdict
from pathlib import Path

import numpy as np
from masac import plots
from masac.evaluation import PairedComparison, format_paired_table
from masac.files import write_text_atomic
from masac.training import BASELINE_LABELS
from masac.training import BASELINES as NOMINAL_BASELINES

#: the nominal comparison's baselines (the model-error table's tuned ones are not drawn)
BASELINES = tuple(BASELINE_LABELS[b] for b in NOMINAL_BASELINES)


def read_curves(prefixes: list[str]) -> dict[str, dict[int, list[dict]]]:
    """recipe tag -> seed -> curve rows, for every ``<prefix>_seed<s>_curve.csv``."""
    out: dict[str, dict[int, list[dict]]] = defaultdict(dict)
    for prefix in prefixes:
        p = Path(prefix)
        for f in sorted(p.parent.glob(p.name + "_seed*_curve.csv")):
            seed = int(re.search(r"_seed(\d+)_curve", f.name).group(1))
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f.open())]
            out[p.name][seed] = rows
    return out


def first_below(rows: list[dict], level: float) -> dict | None:
    return next((r for r in rows if r["rmse_sum"] < level), None)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("prefixes", nargs="+", help="curve file prefixes (folder/tag)")
    p.add_argument("--baselines", type=Path, default=Path("results/model_error/baselines.csv"))
    p.add_argument("--out", type=Path, default=Path("results/recipes"))
    p.add_argument("--minutes", type=float, default=None, help="training budget the curves are cut at")
    p.add_argument("--steps", type=int, default=None, help="training steps the curves are cut at")
    p.add_argument("--name", default="time_to_beat", help="stem of the .md and .png written")
    p.add_argument("--pair", nargs=2, action="append", default=[], metavar=("A", "B"), help="recipes to pair")
    a = p.parse_args()
    base = {r["controller"]: float(r["nominal"]) for r in csv.DictReader(a.baselines.open())}
    curves = read_curves(a.prefixes)
    if not curves:
        p.error("prefixes: no curve files found")
    if a.minutes is not None and a.steps is not None:
        p.error("--steps: cut the curves at --minutes or at --steps, not both")
    if a.steps is not None and a.steps < 1:
        p.error(f"--steps: expected an integer >= 1, got {a.steps}")
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", a.name):
        p.error(f"--name: expected a file stem (letters, digits, _ . -), got {a.name!r}")
    for key, limit in (
        ("train_wall_s", None if a.minutes is None else 60 * a.minutes),
        ("timesteps", a.steps),
    ):
        if limit is None:
            continue
        for seeds in curves.values():
            for seed, rows in seeds.items():
                seeds[seed] = [r for r in rows if r[key] <= limit] or rows[:1]
    beat = [b for b in BASELINES[:3] if b in base]
    head = ["recipe", "seeds", "final RMSE sum (mean ± std)", "final steps", "training min"]
    head += [f"time to beat {b} ({base[b]:.4f})" for b in beat]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for tag, seeds in curves.items():
        finals = np.array([rows[-1]["rmse_sum"] for rows in seeds.values()])
        steps = np.mean([rows[-1]["timesteps"] for rows in seeds.values()])
        minutes = np.mean([rows[-1]["train_wall_s"] for rows in seeds.values()]) / 60
        cells = [
            tag,
            str(len(seeds)),
            f"{finals.mean():.4f} ± {finals.std(ddof=1) if len(finals) > 1 else 0:.4f}",
            f"{steps:,.0f}",
            f"{minutes:.1f}",
        ]
        for b in beat:
            hits = [first_below(rows, base[b]) for rows in seeds.values()]
            got = [h for h in hits if h is not None]
            if not got:
                cells.append("-")
                continue
            t = np.mean([h["train_wall_s"] for h in got]) / 60
            cells.append(f"{t:.1f} min ({len(got)}/{len(hits)} seeds)")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "Per seed (final RMSE sum): "
        + "; ".join(
            f"{tag}: " + ", ".join(f"{s} {rows[-1]['rmse_sum']:.4f}" for s, rows in sorted(seeds.items()))
            for tag, seeds in curves.items()
        )
    )
    if a.pair:
        comparisons = []
        for ta, tb in a.pair:
            if ta not in curves or tb not in curves:
                p.error(f"--pair: unknown recipe {ta if ta not in curves else tb!r}")
            common = sorted(set(curves[ta]) & set(curves[tb]))
            if len(common) < 2:
                p.error(
                    f"--pair: {ta} and {tb} have {len(common)} training seed(s) in common, a paired test needs 2"
                )
            diffs = np.array([curves[tb][s][-1]["rmse_sum"] - curves[ta][s][-1]["rmse_sum"] for s in common])
            comparisons.append(PairedComparison(ta, tb, common, diffs))
        lines += ["", format_paired_table(comparisons)]
    text = "\n".join(lines)
    write_text_atomic(a.out / f"{a.name}.md", text + "\n")
    print(text)

    fig, axes = plots.subplots(1, 2, figsize=(11, 4))
    for tag, seeds in curves.items():
        n = min(len(r) for r in seeds.values())
        y = np.array([[r["rmse_sum"] for r in rows[:n]] for rows in seeds.values()])
        for ax, key, scale in ((axes[0], "train_wall_s", 1 / 60), (axes[1], "timesteps", 1.0)):
            x = np.mean([[r[key] * scale for r in rows[:n]] for rows in seeds.values()], axis=0)
            line = ax.plot(x, y.mean(0), label=f"{tag} ({len(seeds)} seeds)")[0]
            ax.fill_between(x, y.min(0), y.max(0), color=line.get_color(), alpha=0.2)
    for ax in axes:
        for b in BASELINES:
            if b in base:
                ax.axhline(base[b], ls="--", lw=1, color="gray")
                ax.text(ax.get_xlim()[0], base[b], " " + b, va="bottom", fontsize=7, color="gray")
        ax.set_yscale("log")
        ax.set_ylabel("RMSE sum (rad), 8 episodes, seed 2024")
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("training wall-clock (min, evaluation excluded)")
    axes[1].set_xlabel("training steps")
    from matplotlib.ticker import FuncFormatter  # after plots.subplots chose the backend

    axes[1].xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k"))  # no crowded labels
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    plots.save_figure(fig, a.out / f"{a.name}.png")
    print(f"wrote {a.out}/{a.name}.md, {a.name}.png")


if __name__ == "__main__":
    main()
