"""The command line end to end: the main job on a tiny budget, rendering, kinematics."""

from __future__ import annotations

import os

from masac.cli import main


def test_demo_trains_evaluates_prints_and_writes_plots(tmp_path, capsys):
    assert main(["demo", "--steps", "1200", "--episodes", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "MASAC-EA (torque)" in out and "PID (velocity)" in out and "paper: MASAC-EA" in out
    # the demo trains the fast-swept preset's recipe
    from masac.agents import MASAC

    model = MASAC.load(tmp_path / "masac-ea.pt")
    assert model.config.actor_prior == "pd" and model.config.gamma == 0.8
    assert model.config.learning_rate == 1e-3
    assert model.env.preview == tuple(range(1, 11)) and model.env.reward_target == "clean"
    for name in [
        "rmse.md",
        "rmse.csv",
        "rmse.png",
        "training.png",
        "masac-ea.pt",
        "tracking_masac_ea__torque.png",
    ]:
        assert (tmp_path / name).stat().st_size > 0, name


def test_render_writes_a_gif_of_a_pid_episode(tmp_path):
    path = tmp_path / "ep.gif"
    assert main(["render", "pid-torque", "--seconds", "0.5", "--out", str(path)]) == 0
    assert path.stat().st_size > 1000


def test_kinematics_command_writes_its_plot(tmp_path):
    assert main(["kinematics", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "kinematics_demo.png").stat().st_size > 1000


def test_reproduce_with_several_seeds_reports_mean_and_spread_over_seeds(tmp_path, capsys):
    import csv

    import numpy as np

    assert (
        main(
            [
                "reproduce",
                "--algos",
                "sac",
                "sac-ea",
                "--seeds",
                "0",
                "1",
                "--steps",
                "600",
                "--envs",
                "2",
                "--episodes",
                "1",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "SAC (torque) seed 0" in out and "SAC (torque) seed 1" in out
    for name in [
        "seed0/sac.pt",
        "seed1/sac.pt",
        "seeds.md",
        "seeds.png",
        "paired.csv",
        "tracking_sac__torque__seed_1.png",
    ]:
        assert (tmp_path / name).stat().st_size > 0, name
    rows = {r["controller"]: r for r in csv.DictReader(open(tmp_path / "rmse.csv"))}
    seeds = {r["controller"]: r for r in csv.DictReader(open(tmp_path / "seeds.csv"))}
    per_seed = [float(rows[f"SAC (torque) seed {s}"]["sum"]) for s in (0, 1)]
    assert per_seed[0] != per_seed[1]  # two seeds, two different controllers
    sac = seeds["SAC (torque)"]
    assert int(sac["seeds"]) == 2
    assert np.isclose(float(sac["sum_mean"]), np.mean(per_seed))
    assert np.isclose(float(sac["sum_std_over_seeds"]), np.std(per_seed, ddof=1))
    # the baselines have one "seed" each and no spread
    assert int(seeds["PID (velocity)"]["seeds"]) == 1
    assert float(seeds["PID (velocity)"]["sum_std_over_seeds"]) == 0.0
    # one paired comparison: the two learners over their two shared seeds
    (pair,) = list(csv.DictReader(open(tmp_path / "paired.csv")))
    assert (pair["a"], pair["b"], pair["seeds"]) == ("SAC (torque)", "SAC-EA (torque)", "2")
    ea = [float(rows[f"SAC-EA (torque) seed {s}"]["sum"]) for s in (0, 1)]
    assert np.isclose(float(pair["mean_diff"]), np.mean(np.subtract(ea, per_seed)))


def test_fig7_compares_controllers_on_one_trajectory(tmp_path):
    """Fig. 7 overlays the controllers' Euler errors: that only means something if episode 0 is
    the same reference for every controller, single- or multi-agent, torque or velocity."""
    import numpy as np
    from masac import plots
    from masac.evaluation import evaluate
    from masac.training import env_for, make_controller

    results = []
    for algo in ["pid-velocity", "pid-torque"]:
        env = env_for(algo, 1, autoreset=False, episode_steps=200)
        results.append(evaluate(make_controller(algo, env), env, seed=7, name=algo))
    for algo in ["sac", "masac"]:
        env = env_for(algo, 1, autoreset=False, episode_steps=200)
        results.append(evaluate(make_controller(algo, env, seed=0), env, seed=7, name=algo))
    for r in results[1:]:  # untrained learners may leave the workspace early: compare the prefix
        k = len(r.euler_ref)
        assert k > 5
        np.testing.assert_array_equal(r.euler_ref, results[0].euler_ref[:k])
    e = plots.euler_error(results[1])
    assert e.shape == (200,)
    np.testing.assert_allclose(e, np.abs(results[1].euler - results[1].euler_ref).sum(-1), atol=1e-12)
    assert plots.plot_euler_error(results, tmp_path / "fig7.png").stat().st_size > 5000


def test_models_are_grouped_as_seeds_only_at_one_budget_and_with_distinct_seeds():
    """Evaluating a 100k and a 300k model of one learner, or the same file twice, must not be
    reported as two training seeds of one learner."""
    from types import SimpleNamespace as NS

    from masac.cli.report import labels

    def model(name, steps, seed, mode="torque"):
        return NS(name=name, num_timesteps=steps, config=NS(seed=seed), env=NS(control_mode=mode))

    assert labels([model("MASAC-EA", 100_000, 0)]) == [("MASAC-EA (torque)",) * 2]
    seeds = labels([model("MASAC-EA", 100_000, 0), model("MASAC-EA", 100_000, 1), model("SAC", 100_000, 0)])
    assert seeds == [
        ("MASAC-EA (torque)", "MASAC-EA (torque) seed 0"),
        ("MASAC-EA (torque)", "MASAC-EA (torque) seed 1"),
        ("SAC (torque)",) * 2,
    ]
    budgets = labels([model("MASAC-EA", 100_000, 0), model("MASAC-EA", 300_000, 0)])
    assert budgets == [("MASAC-EA (torque, 100,000 steps)",) * 2, ("MASAC-EA (torque, 300,000 steps)",) * 2]
    assert labels([model("SAC", 100_000, 0, "velocity")]) == [("SAC (velocity)",) * 2]
    twice = labels([model("MASAC-EA", 100_000, 0), model("MASAC-EA", 100_000, 0)])
    assert twice == [("MASAC-EA (torque) #1",) * 2, ("MASAC-EA (torque) #2",) * 2]


def test_training_plot_draws_mean_and_spread_of_seeds(tmp_path):
    import pytest
    from masac import plots

    def logs(scale, steps=(1000, 2000, 3000)):
        return [{"timesteps": t, "reward_per_step": -scale / (1 + i)} for i, t in enumerate(steps)]

    path = plots.plot_training({"MASAC-EA": [logs(1.0), logs(2.0)], "SAC": [logs(3.0)]}, tmp_path / "t.png")
    assert path.stat().st_size > 5000
    with pytest.raises(ValueError, match="different steps"):
        plots.plot_training({"A": [logs(1.0), logs(1.0, steps=(1000, 2500, 3000))]}, tmp_path / "u.png")


def test_demo_and_reproduce_take_a_configuration_and_settings_like_train(tmp_path, capsys, monkeypatch):
    """``--config``/``--set`` (precision included) reach the trainings of demo and reproduce,
    so any recipe, in any precision, can be rerun through them on any CPU. (The trainings
    alone: their evaluation and report are the tests above.)"""
    from masac.agents import MASAC
    from masac.cli import report

    for name in ("evaluate_controllers", "print_results", "write_report"):
        monkeypatch.setattr(report, name, lambda *args, **kwargs: [])

    tiny = ["--steps", "400", "--envs", "2", "--episodes", "1", "--no-progress"]
    settings = ["--config", "fast", "--set", 'learner.precision="bf16"', "--set", "learner.hidden=[16, 16]"]
    assert main(["demo", *settings, *tiny, "--out", str(tmp_path / "demo")]) == 0
    demo = MASAC.load(tmp_path / "demo" / "masac-ea.pt")
    assert (demo.config.precision, demo.precision, demo.config.hidden) == ("bf16", "bf16", (16, 16))
    assert demo.config.gamma == 0.9 and demo.config.learning_rate == 3e-4  # fast, not fast-swept
    assert demo.config.learning_starts == 100  # the demo's warm-up: at most a quarter of its steps
    from masac.cli.demo import demo_threads

    assert demo.config.torch_threads == demo_threads() == min(2, os.cpu_count())  # both cores
    # trained as masac train trains: in a run folder of its own, which masac train --resume knows
    from masac.workflow.run import run_status

    (run_dir,) = (tmp_path / "demo" / "runs").iterdir()
    assert run_dir.name == "masac-ea_1"
    assert run_status(run_dir)["status"] == "finished" and run_status(run_dir)["timesteps"] == 400
    assert MASAC.load(run_dir / "masac-ea.pt").num_updates == demo.num_updates
    capsys.readouterr()
    assert main(["train", "--resume", str(run_dir)]) == 0
    assert "the run has finished (400 steps)" in capsys.readouterr().out
    # --set wins over the demo's threads, as over its budget
    one = ["--set", "learner.torch_threads=1", "--out", str(tmp_path / "one")]
    assert main(["demo", *settings, *tiny, *one]) == 0
    assert MASAC.load(tmp_path / "one" / "masac-ea.pt").config.torch_threads == 1
    assert main(["reproduce", "--algos", "sac", *settings, *tiny, "--out", str(tmp_path / "rep")]) == 0
    sac = MASAC.load(tmp_path / "rep" / "sac.pt")
    assert (sac.name, sac.config.precision, sac.config.hidden, sac.config.gamma) == (
        "SAC",
        "bf16",
        (16, 16),
        0.9,
    )
    assert sac.env.preview == tuple(range(1, 11)) and sac.num_timesteps == 400
    assert run_status(tmp_path / "rep" / "runs" / "sac_1")["status"] == "finished"
    capsys.readouterr()


def test_one_evaluation_scenario_by_default():
    """The commands' evaluation (masac.evaluation.Scenario), masac.robustness and the README's
    tables use the same 8 episodes; the README's commands that reproduce a table say so."""
    import inspect
    import re
    from pathlib import Path

    from masac.cli import build_parser
    from masac.evaluation import Scenario
    from masac.robustness import evaluate_model_error

    assert Scenario().episodes == 8
    assert inspect.signature(evaluate_model_error).parameters["episodes"].default == 8
    (sub,) = [a for a in build_parser()._actions if a.dest == "command"]
    for name in ("demo", "evaluate", "reproduce"):
        (episodes,) = [a for a in sub.choices[name]._actions if a.dest == "episodes"]
        assert episodes.default == 8 and "(default 8)" in episodes.help, name
    readme = " ".join((Path(__file__).resolve().parents[1] / "README.md").read_text().split())
    assert "8 evaluation episodes of 20 s" in readme and "standard episodes (8 of 20 s" in readme
    tables = [c for c in re.findall(r"`(masac (?:reproduce|evaluate) [^`]*)`", readme) if "--" in c]
    tables = [c for c in tables if "--ray" not in c]  # the Ray workflow's mention, no table of its own
    assert len(tables) == 3, tables
    assert all("--episodes 8" in c for c in tables), tables
