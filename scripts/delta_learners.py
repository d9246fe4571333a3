"""The Delta's learned controllers against its baselines, every one on the same episodes.

Takes trained models (``masac train --robot delta ...`` run folders or model files; several
training seeds of a learner are grouped by the learner's name) and evaluates each, and the
named baselines of :mod:`masac.robots.controllers` (the four, and computed torque on the preview
of 10) driven through the same env
(:class:`~masac.robots.controllers.EnvPolicy`), on:

1. **Random references**, ``--episodes`` 8 episodes of the robot file's 20 s on ``--eval-seed``
   2024 (episodes no training or tuning step saw), nominal and under the presets ``--presets``
   (payload, mismatch, all). Each cell: the RMSE sum over the motors against the noise-free
   reference (rad) and the platform's position RMSE (mm), mean ± std over the training seeds.
2. **The Adept cycle** (25/305/25 mm) at the robot file's cycle time (0.5 s), ``--adept-episodes``
   4 episodes of ``--adept-cycles`` 4 cycles, the controllers shown the references with the
   task's IK noise, and the fastest cycle time of ``--cycle-times`` at which the platform's RMSE
   (mean over the episodes and seeds) stays within ``--bound-mm`` 2 mm with no episode failing.

Writes ``learners.md``, ``learners.csv`` (one row per controller, seed and scenario) and
``learners.png`` to ``--out`` (``results/delta``)::

    nohup .venv/bin/python scripts/delta_learners.py RUN_DIR [RUN_DIR ...] > /tmp/delta_learners.log 2>&1 &
"""

from __future__ import annotations

import argparse
import multiprocessing
import shlex
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from delta_baselines import cpu_line, cycle_time_of_file, robot_file_with_cycle
from masac.agents import MASAC
from masac.envs import RobotBatchEnv
from masac.evaluation import evaluate
from masac.files import write_csv_atomic, write_text_atomic
from masac.plots import save_figure, subplots
from masac.robots.controllers import NAMED_CONTROLLERS
from masac.training import BASELINE_LABELS, BASELINES, PREVIEW_BASELINES, env_for, make_controller

ROBOT = "delta"


def model_path(run: str) -> Path:
    """The model file of a run folder (``<algo>.pt``), or the file itself."""
    p = Path(run)
    if p.is_dir():
        found = sorted(p.glob("*.pt"))
        if len(found) != 1:
            sys.exit(f"{run}: expected one model file (<algo>.pt) in the run folder, found {len(found)}")
        return found[0]
    return p


def controllers(runs: list[str]) -> list[tuple[str, int | None, str]]:
    """``(group, seed, what)`` of every model and baseline; ``what``: a model file, or
    ``baseline:<algo>`` (its default gains, the tuned ones)."""
    out = []
    for run in runs:
        path = model_path(run)
        settings = MASAC.load_env_settings(str(path))
        if settings.get("robot") != ROBOT:
            sys.exit(f"{run}: a model of the {settings.get('robot') or 'agile_eye'}, not of the {ROBOT}")
        model = MASAC.load(str(path), buffer=False)
        # a residual or randomized learner is grouped apart from the plain one: its name says so
        on = f" on {settings['residual']}" if settings.get("residual") else ""
        randomized = ", randomized" if settings.get("randomize") not in (None, False) else ""
        shown = ", previous action" if settings.get("previous_action") else ""
        out.append(
            (
                f"{model.name}{on}{randomized}{shown} ({model.num_timesteps:,} steps)",
                model.config.seed,
                str(path),
            )
        )
    named = [a for a in BASELINES + PREVIEW_BASELINES if a in NAMED_CONTROLLERS]
    out += [(BASELINE_LABELS[a], None, f"baseline:{a}") for a in named]
    return out


def settings_and_policy(what: str):
    """The env settings a controller runs in and ``make(env)``, which returns it for an env."""
    if what.startswith("baseline:"):
        algo = what.split(":", 1)[1]
        return env_for(algo, 1, robot=ROBOT).spec_dict(), lambda env: make_controller(algo, env)
    # loaded once: a policy reads only its observations, normalised as in every env of its
    # settings, so one model serves each scenario's env
    model = MASAC.load(what, buffer=False)
    return MASAC.load_env_settings(what), lambda env: model


def run(settings: dict, make, episodes: int, seed: int, **env_options) -> dict:
    # every controller on the same episodes: the robot file's length unless the scenario says
    # (a learner may have trained on shorter ones), each scenario's robot alone (a learner
    # trained with domain randomization draws no new robots here)
    env = RobotBatchEnv.from_spec_dict(
        settings,
        num_envs=episodes,
        autoreset=False,
        **{"randomize": None, "episode_steps": None, **env_options},
    )
    r = evaluate(make(env), env, seed=seed)
    return {
        "rmse_sum": r.rmse_sum,
        "platform_mm": float(np.mean(r.pose_rmse) * 1e3),
        "failed": int((~r.completed).sum()),
    }


def scenarios_of(job) -> list[dict]:
    """Every scenario of one controller (a worker process runs one controller)."""
    (group, seed, what), a = job
    settings, make = settings_and_policy(what)
    dt = 0.01
    file_cycle = cycle_time_of_file()
    rows = []

    def record(scenario, r, episodes, cycle_time=""):
        rows.append(
            {
                "controller": group,
                "seed": "" if seed is None else seed,
                "scenario": scenario,
                "cycle_time": cycle_time,
                "episodes": episodes,
                **r,
            }
        )
        print(f"{group} seed {seed} {scenario}: {r}", flush=True)

    for preset in ["nominal", *a.presets]:
        r = run(settings, make, a.episodes, a.eval_seed, perturb=None if preset == "nominal" else preset)
        record(preset, r, a.episodes)
    steps = int(round(a.adept_cycles * file_cycle / dt))
    r = run(settings, make, a.adept_episodes, a.eval_seed, reference="adept", episode_steps=steps)
    record(f"adept {file_cycle:g} s", r, a.adept_episodes)
    with tempfile.TemporaryDirectory() as tmp:
        for T in sorted(a.cycle_times):
            sweep = {**settings, "robot": str(robot_file_with_cycle(T, Path(tmp)))}
            steps = int(round(a.adept_cycles * T / dt))
            r = run(sweep, make, a.adept_episodes, a.eval_seed, reference="adept", episode_steps=steps)
            record(f"adept sweep {T:g} s", r, a.adept_episodes, cycle_time=T)
    return rows


def cell(rows: list[dict]) -> str:
    """Mean ± std over seeds of the RMSE sum / platform mm; 'falls k/n' where episodes failed."""
    s = np.array([r["rmse_sum"] for r in rows])
    mm = np.array([r["platform_mm"] for r in rows])
    spread = lambda v: f" ± {np.std(v, ddof=1):.4f}" if len(v) > 1 else ""  # noqa: E731
    text = f"{s.mean():.4f}{spread(s)} / {mm.mean():.2f} mm"
    failed = sum(r["failed"] for r in rows)
    return text + (f" (falls {failed}/{sum(r['episodes'] for r in rows)})" if failed else "")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", help="run folders or model files of learners trained on the Delta")
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--eval-seed", type=int, default=2024)
    p.add_argument("--presets", nargs="*", default=["payload", "mismatch", "all"])
    p.add_argument("--adept-episodes", type=int, default=4)
    p.add_argument("--adept-cycles", type=int, default=4)
    p.add_argument("--cycle-times", type=float, nargs="*", default=[0.4, 0.5, 0.8, 1.0, 1.5, 2.0, 3.0])
    p.add_argument("--bound-mm", type=float, default=2.0)
    p.add_argument("--out", default="results/delta")
    p.add_argument("--jobs", type=int, default=2, help="controllers evaluated side by side (processes)")
    p.add_argument(
        "--from-logs",
        nargs="*",
        default=[],
        help="logs of an earlier, interrupted run of this script: controllers whose every scenario "
        "a log holds are taken from it, not evaluated again",
    )
    a = p.parse_args()
    started = time.time()
    entries = controllers(a.runs)
    rows = rows_of_logs(a.from_logs, a) if a.from_logs else []
    done = {(r["controller"], r["seed"]) for r in rows}
    jobs = [(e, a) for e in entries if (e[0], "" if e[1] is None else e[1]) not in done]
    # spawned, not forked: a fork of a process whose torch has started its threads can hang
    with ProcessPoolExecutor(
        max_workers=max(1, a.jobs), mp_context=multiprocessing.get_context("spawn")
    ) as pool:
        rows += [row for rows in pool.map(scenarios_of, jobs) for row in rows]
    out = Path(a.out)
    file_cycle = cycle_time_of_file()
    write_csv_atomic(out / "learners.csv", rows)
    write_text_atomic(out / "learners.md", report(a, rows, file_cycle, time.time() - started))
    plot(rows, ["nominal", *a.presets], out / "learners.png")
    print(f"wrote {out / 'learners.md'} in {(time.time() - started) / 60:.1f} min")


def rows_of_logs(paths: list[str], a) -> list[dict]:
    """The rows of the controllers whose every scenario the logs of an earlier run hold (the
    lines ``scenarios_of`` prints)."""
    import ast
    import re

    line = re.compile(
        r"^(?P<group>.*) seed (?P<seed>\S+) (?P<scenario>adept sweep (?P<T>[\d.]+) s|adept [\d.]+ s|\w+): "
        r"(?P<r>\{.*\})$"
    )
    found: dict[tuple, list[dict]] = defaultdict(list)
    for path in paths:
        for text in Path(path).read_text().splitlines():
            m = line.match(text)
            if not m:
                continue
            seed = "" if m["seed"] == "None" else int(m["seed"])
            adept = m["scenario"].startswith("adept")
            found[(m["group"], seed)].append(
                {
                    "controller": m["group"],
                    "seed": seed,
                    "scenario": m["scenario"],
                    "cycle_time": float(m["T"]) if m["T"] else "",
                    "episodes": a.adept_episodes if adept else a.episodes,
                    **ast.literal_eval(m["r"]),
                }
            )
    wanted = 1 + len(a.presets) + 1 + len(a.cycle_times)
    return [r for rs in found.values() if len({x["scenario"] for x in rs}) == wanted for r in rs]


def report(a, rows: list[dict], file_cycle: float, elapsed: float) -> str:
    by = defaultdict(list)
    for r in rows:
        by[(r["controller"], r["scenario"])].append(r)
    names = list(dict.fromkeys(r["controller"] for r in rows))
    presets = ["nominal", *a.presets]
    seeds = {n: sorted({r["seed"] for r in rows if r["controller"] == n and r["seed"] != ""}) for n in names}
    lines = [
        "# The Delta: learned controllers against the baselines",
        "",
        f"Made by `python scripts/delta_learners.py {' '.join(shlex.quote(x) for x in sys.argv[1:])}` in "
        f"{elapsed / 60:.1f} min on {cpu_line()} (shared with other jobs).",
        "",
        f"Each cell: the RMSE sum over the three motors against the noise-free reference (rad) / the "
        f"platform's position RMSE (mm), mean ± std over the training seeds (the learners; the "
        f"baselines are deterministic), on {a.episodes} episodes of 20 s of random references on "
        f"seed {a.eval_seed}, every controller on the same episodes and shown the references with "
        "their IK noise. The learners were trained on other seeds' episodes; the baselines' gains "
        "were tuned on training seeds by `scripts/delta_baselines.py`.",
        "",
        "| controller | seeds | "
        + " | ".join(presets)
        + f" | Adept {file_cycle:g} s | fastest cycle within {a.bound_mm:g} mm |",
        "|---|---:|" + "---:|" * (len(presets) + 2),
    ]
    for n in names:
        fastest = [
            T
            for T in sorted(a.cycle_times)
            if (rs := by[(n, f"adept sweep {T:g} s")])
            and not any(r["failed"] for r in rs)
            and np.mean([r["platform_mm"] for r in rs]) <= a.bound_mm
        ]
        cells = [cell(by[(n, p)]) for p in presets] + [cell(by[(n, f"adept {file_cycle:g} s")])]
        cells.append(f"{fastest[0]:g} s" if fastest else f"> {max(a.cycle_times):g} s")
        lines.append(f"| {n} | {len(seeds[n]) or '-'} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Per seed (RMSE sum, nominal): "
        + "; ".join(
            f"{n}: " + ", ".join(f"{r['seed']}: {r['rmse_sum']:.4f}" for r in by[(n, "nominal")])
            for n in names
            if seeds[n]
        )
        + ".",
    ]
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], presets: list[str], path: Path) -> None:
    names = list(dict.fromkeys(r["controller"] for r in rows))
    fig, ax = subplots(figsize=(8.5, 4.2))
    width = 0.8 / len(names)
    for i, n in enumerate(names):
        for j, p in enumerate(presets):
            vals = [r["platform_mm"] for r in rows if r["controller"] == n and r["scenario"] == p]
            x = j + (i - (len(names) - 1) / 2) * width
            ax.bar(x, np.mean(vals), width * 0.9, color=f"C{i}", label=n if j == 0 else None)
            if len(vals) > 1:
                ax.plot([x] * len(vals), vals, "k.", ms=4)
    ax.set_xticks(range(len(presets)), presets)
    ax.set_yscale("log")
    ax.set_ylabel("platform position RMSE (mm, log)")
    ax.set_title("The Delta: learned (dots: seeds) and model-based controllers")
    ax.legend(fontsize=7, ncol=2)
    save_figure(fig, path)


if __name__ == "__main__":
    main()
