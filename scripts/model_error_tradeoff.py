"""The nominal/robust trade-off: each controller's RMSE on the nominal robot against its RMSE
under each model-error preset, one point per controller (per training seed for a learner).

Reads the baselines' model-error table (``masac evaluate --perturb ...``'s ``model_error.csv``,
committed as ``results/model_error/baselines.csv``: every named baseline on the standard
evaluation episodes, 8 episodes of evaluation seed 2024) and the learned recipes' per-seed
tables (``results/recipes/<tag>_seed<s>_model_error.csv``, whose first rows are the trained
models, same episodes), and writes to ``--out``:

- ``tradeoff.csv``: one row per point (controller, family, training seed, the RMSE sums, the
  episodes that fell where the table records them);
- ``tradeoff.md``: the same as a table, and per preset the front: the points no other point
  beats both on the nominal robot and under the preset;
- ``tradeoff.png``: one panel per preset, nominal RMSE sum (x) against the preset's (y), log
  scales, a line through each family's points (its trade-off), hollow markers where episodes
  fell.

    python scripts/model_error_tradeoff.py      # after the baselines' table, in seconds
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

from masac import plots
from masac.files import write_csv_atomic, write_text_atomic
from masac.robots.agile_eye.sim import PERTURBATION_PRESETS
from masac.training import BASELINE_LABELS

#: the learned recipes drawn, as ``(label, tag)``: their rows are ``<learner> <tag> (...)``
LEARNED = (
    ("MASAC `preview-residual`", "masac_preview_residual"),
    ("MASAC `robust-residual`", "masac_residual_ct_robust"),
    ("MASAC `robust-residual`, fitted reference", "masac_robust_residual_fit"),
    ("MASAC-EA `robust`", "masac_ea_fast_prevact_randomized"),
    ("MASAC-EA `fast`", "masac_ea_fast"),
)
PRESETS = [p for p in PERTURBATION_PRESETS if p != "nominal"]
#: a baseline's family, by its name's start (the nominal- and the robust-tuned variants alike)
FAMILIES = (
    ("pid-velocity", "velocity PID"),
    ("pid-torque", "torque PID"),
    ("pd-gravity", "PD + gravity"),
    ("computed-torque", "computed torque"),
)


def family_of(algo: str) -> str:
    return next(f for prefix, f in FAMILIES if algo.startswith(prefix))


def baseline_points(path: Path) -> list[dict]:
    """Every named baseline's row of the baselines' table, with its family."""
    labels = {label: algo for algo, label in BASELINE_LABELS.items()}
    points = []
    with path.open() as f:
        for r in csv.DictReader(f):
            if r["controller"] in labels:
                algo = labels[r["controller"]]
                points.append(point(r, family_of(algo), None, variant(algo)))
    return points


def variant(algo: str) -> str:
    return (
        "robust" if algo.endswith("-robust") else "predictive" if algo.endswith("-predictive") else "nominal"
    )


def learned_points(folder: Path) -> list[dict]:
    """The trained models' rows of each recipe's per-seed model-error tables."""
    points = []
    for label, tag in LEARNED:
        for path in sorted(folder.glob("*_model_error.csv")):
            with path.open() as f:
                for r in csv.DictReader(f):
                    m = re.match(rf"(?:MA)?SAC(?:-EA)? {re.escape(tag)} \(.*seed (\d+)\)$", r["controller"])
                    if m:
                        points.append(point(r, label, int(m.group(1)), "learned"))
    # one point per seed (a seed's model may appear in two tables)
    unique = {(p["family"], p["seed"]): p for p in points}
    return sorted(unique.values(), key=lambda p: (p["family"], p["seed"]))


def point(row: dict, family: str, seed: int | None, kind: str) -> dict:
    out = {"controller": row["controller"], "family": family, "variant": kind, "seed": seed}
    for p in ["nominal", *PRESETS]:
        out[p] = float(row[p])
    for p in PRESETS:
        out[p + "_fell"] = int(row[p + "_fell"]) if row.get(p + "_fell") not in (None, "") else None
    return out


def front(points: list[dict], preset: str) -> list[dict]:
    """The points that no other point beats (at least as good on both axes, nominal and
    ``preset``, better on one), by nominal RMSE; a point whose episodes fell under ``preset``
    is never on it."""
    up = [p for p in points if not p[preset + "_fell"]]

    def beats(q, p):
        a, b = (q["nominal"], q[preset]), (p["nominal"], p[preset])
        return a[0] <= b[0] and a[1] <= b[1] and a != b

    return sorted((p for p in up if not any(beats(q, p) for q in up)), key=lambda p: p["nominal"])


def name(p: dict) -> str:
    return p["controller"] if p["seed"] is None else f"{p['family']}, seed {p['seed']}"


def markdown(points: list[dict]) -> str:
    head = "| controller | nominal | " + " | ".join(PRESETS) + " |"
    lines = [
        "# Nominal RMSE against RMSE under model error, one point per controller (and seed)",
        "",
        "RMSE sum (rad) on the standard evaluation episodes (8 episodes, evaluation seed 2024); "
        "`n/8 fell`: episodes that reached the position limit (counted until then; blank where "
        "the table does not record it). Made by `python scripts/model_error_tradeoff.py`.",
        "",
        head,
        "|---|" + "---:|" * (1 + len(PRESETS)),
    ]
    for p in points:
        cells = [name(p), f"{p['nominal']:.4f}"]
        for q in PRESETS:
            fell = p[q + "_fell"]
            cells.append(f"{p[q]:.4f}" + (f" ({fell}/8 fell)" if fell else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## The front under each preset", ""]
    lines.append(
        "Points no other point beats both on the nominal robot and under the preset (none whose "
        "episodes fell), by nominal RMSE: (nominal, preset)"
    )
    lines.append("")
    for q in PRESETS:
        items = ", ".join(f"{name(p)} ({p['nominal']:.4f}, {p[q]:.4f})" for p in front(points, q))
        lines.append(f"- **{q}**: {items}")
    return "\n".join(lines) + "\n"


def plot(points: list[dict], path: Path) -> Path:
    fig, axes = plots.subplots(2, 3, figsize=(15, 9))
    families = list(dict.fromkeys(p["family"] for p in points))
    colors = {f: f"C{i}" for i, f in enumerate(families)}
    markers = {"nominal": "o", "robust": "s", "predictive": "^", "learned": "D"}
    flat = axes.ravel()
    for ax, q in zip(flat, PRESETS, strict=False):
        for f in families:
            mine = sorted((p for p in points if p["family"] == f), key=lambda p: p["nominal"])
            if len(mine) > 1 and mine[0]["variant"] != "learned":
                ax.plot(
                    [p["nominal"] for p in mine], [p[q] for p in mine], color=colors[f], lw=0.8, alpha=0.6
                )
            for p in mine:
                fell = bool(p[q + "_fell"])
                ax.scatter(
                    p["nominal"],
                    p[q],
                    marker=markers[p["variant"]],
                    s=45,
                    facecolors="none" if fell else colors[f],
                    edgecolors=colors[f],
                )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{q}: better is lower left")
        ax.set_xlabel("nominal robot: RMSE sum (rad)")
        ax.set_ylabel(f"{q}: RMSE sum (rad)")
        ax.grid(alpha=0.3, which="both")
    legend = flat[-1]
    legend.axis("off")
    for f in families:
        legend.scatter([], [], color=colors[f], marker="o", label=f)
    for v, m in markers.items():
        text = {
            "nominal": "gains tuned on the nominal robot",
            "robust": "gains tuned for model error",
            "predictive": "predicts one period of delay",
            "learned": "learned, one point per seed",
        }[v]
        legend.scatter([], [], color="gray", marker=m, label=text)
    legend.scatter([], [], facecolors="none", edgecolors="gray", marker="o", label="some episodes fell")
    legend.legend(loc="center", fontsize=10, frameon=False)
    fig.suptitle(
        "Standard evaluation episodes (8, seed 2024): nominal tracking against tracking under model error"
    )
    fig.tight_layout()
    return plots.save_figure(fig, path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--baselines", type=Path, default=Path("results/model_error/baselines.csv"))
    p.add_argument(
        "--recipes", type=Path, default=Path("results/recipes"), help="the per-seed tables' folder"
    )
    p.add_argument("--out", type=Path, default=Path("results/model_error"))
    a = p.parse_args()
    points = baseline_points(a.baselines) + learned_points(a.recipes)
    write_csv_atomic(a.out / "tradeoff.csv", points)
    write_text_atomic(a.out / "tradeoff.md", markdown(points))
    plot(points, a.out / "tradeoff.png")
    print(markdown(points))
    print(f"wrote {a.out}/tradeoff.csv, tradeoff.md, tradeoff.png")


if __name__ == "__main__":
    main()
