"""Ray Tune trials that go on, and reproduce's trainings on Ray, on a local Ray started here
(loopback address, two CPUs):

* a sweep of two trials in which one trial crashes after its first checkpoint (a worker setup
  hook makes it crash once, the first time, so masac's own code is what runs) is restored
  with ``masac sweep --resume``: the finished trial is not run again, the crashed one goes on
  from its checkpoint, and the table holds both;
* ``masac reproduce --ray`` trains two learners as trials and writes the report of a
  reproduce; its learners have the settings and networks, bit for bit, of those that
  ``masac reproduce`` trains here (on a budget of the warm-up alone);
* :func:`masac.workflow.sweep.resumable`: a trial goes on from a run folder of its own
  configuration only.
"""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import pytest
import ray
import torch
from masac import cli
from masac.workflow.config import RunConfig
from test_workflow_sweep import TINY


def crash_once_hook(flag: str, log: str):
    """A worker setup hook: it wraps masac's training functions so that every start of a
    trial's run is written to ``log`` ("train <run folder>", "resume <run folder> from tune" or
    "... from run folder"), and, while the file ``flag`` exists, the trial of seed 1 crashes
    right after it reported its first checkpoint to Tune (removing ``flag``: once)."""

    def setup():
        from pathlib import Path

        from masac.workflow import run

        train, resume = run.train, run.resume

        def note(line: str) -> None:
            with open(log, "a") as f:
                f.write(line + "\n")

        def crashing_train(config, run_dir, **hooks):
            note(f"train {Path(run_dir).name}")
            report = hooks["callback"]

            def callback(model):
                report(model)
                if Path(run_dir).name.endswith("seed1") and model.num_timesteps == 40 and Path(flag).exists():
                    Path(flag).unlink()
                    raise RuntimeError("a crash of the trial, on purpose")

            return train(config, run_dir, **{**hooks, "callback": callback})

        def noted_resume(run_dir, **hooks):
            where = "tune" if hooks.get("checkpoint") is not None else "run folder"
            note(f"resume {Path(run_dir).name} from {where}")
            return resume(run_dir, **hooks)

        run.train, run.resume = crashing_train, noted_resume

    return setup


@pytest.fixture(scope="module")
def hooked_ray(tmp_path_factory):
    """A Ray instance on this machine alone, whose workers run :func:`crash_once_hook`; yields
    the hook's flag and log files."""
    folder = tmp_path_factory.mktemp("hook")
    flag, log = folder / "crash-once", folder / "starts.log"
    mp = pytest.MonkeyPatch()
    mp.setenv("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        log_to_driver=False,
        runtime_env={"worker_process_setup_hook": crash_once_hook(str(flag), str(log))},
    )
    yield flag, log
    ray.shutdown()
    mp.undo()


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_half_finished_sweep_resumes_its_unfinished_trial_from_its_checkpoint(hooked_ray, tmp_path, capsys):
    flag, log = hooked_ray
    flag.touch()
    log.write_text("")
    RunConfig.from_dict(TINY).save(tmp_path / "tiny.toml")
    sweep = ["sweep", "--config", str(tmp_path / "tiny.toml"), "--algos", "masac", "--seeds", "0", "1"]
    where = ["--out", str(tmp_path), "--name", "half"]
    assert cli.main(sweep + where) == 1  # a trial failed
    err = capsys.readouterr().err
    assert "failed: masac seed 1" in err and "on purpose" in err
    assert not flag.exists()  # it crashed, once
    half, runs = tmp_path / "half", tmp_path / "half" / "runs"
    with open(half / "trials.csv") as f:
        assert [t["seed"] for t in csv.DictReader(f)] == ["0"]
    from masac.workflow import run

    assert run.run_status(runs / "masac-seed0")["status"] == "finished"
    state = run.run_status(runs / "masac-seed1")
    assert (state["status"], state["timesteps"]) == ("running", 40)  # crashed, checkpoint at 40
    finished = _digest(runs / "masac-seed0" / "masac.pt")
    assert sorted(log.read_text().splitlines()) == ["train masac-seed0", "train masac-seed1"]

    assert cli.main(["sweep", "--resume", *where]) == 0
    out = capsys.readouterr().out
    assert "masac" in out and "0:" in out and "1:" in out  # the table over both seeds
    # the finished trial did not run again; the crashed one went on from Tune's checkpoint
    assert log.read_text().splitlines()[2:] == ["resume masac-seed1 from tune"]
    assert _digest(runs / "masac-seed0" / "masac.pt") == finished
    state = run.run_status(runs / "masac-seed1")
    assert (state["status"], state["timesteps"]) == ("finished", 80)
    with open(half / "trials.csv") as f:
        assert [t["seed"] for t in csv.DictReader(f)] == ["0", "1"]
    (summary,) = [line for line in (half / "seeds.md").read_text().splitlines() if line.startswith("| masac")]
    assert "| 2 |" in summary  # two seeds
    from ray import tune

    analysis = tune.ExperimentAnalysis(str(half))
    steps = {
        trial.config["seed"]: list(analysis.trial_dataframes[trial.trial_id]["timesteps"])
        for trial in analysis.trials
    }
    # what each trial reported: seed 1 reported 40 before the crash and went on at 80 (a rerun
    # from the start would have reported 40 again)
    assert steps == {0: [40, 80, 80], 1: [40, 80, 80]}
    from masac.agents import MASAC

    logged = [int(e["timesteps"]) for e in MASAC.load(runs / "masac-seed1" / "masac.pt", buffer=False).logs]
    assert logged == [20, 40, 60, 80]


def _learner_state(model) -> dict:
    return {
        "actor": model.actor.state_dict(),
        "critic": model.critic.state_dict(),
        "log_alpha": model.log_alpha.detach(),
    }


def test_masac_reproduce_on_ray_trains_the_same_learners_and_writes_the_report(hooked_ray, tmp_path, capsys):
    # the smallest budget: the warm-up alone (no gradient step), one evaluation episode
    budget = ["--steps", "600", "--envs", "2", "--seed", "3"]
    args = ["reproduce", "--ray", "--algos", "masac", "sac", *budget, "--episodes", "1", "--no-progress"]
    assert cli.main([*args, "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "on Ray" in out and "MASAC (torque)" in out and "SAC (torque)" in out
    report = tmp_path / "out"
    for name in [
        "rmse.md",
        "rmse.csv",
        "rmse.png",
        "euler_error.png",
        "masac.pt",
        "sac.pt",
        "masac_training.csv",
        "sac_training.csv",
        "tracking_masac__torque.png",
        "tracking_sac__torque.png",
    ]:
        assert (report / name).stat().st_size > 0, name
    with open(report / "rmse.csv") as f:
        rows = {r["controller"]: r for r in csv.DictReader(f)}
    assert {"MASAC (torque)", "SAC (torque)", "PID (velocity)"} <= set(rows)
    assert "MASAC (torque)" in (report / "rmse.md").read_text()
    for algo in ("masac", "sac"):
        assert (report / "ray" / "runs" / f"{algo}-seed3" / "run.json").is_file()
    # the trials' learners are the learners of the defaults: the same settings (learner, EA,
    # env), seed, budget and networks, bit for bit
    from masac.agents import MASAC
    from masac.cli.report import log_interval
    from masac.training import env_for, make_controller

    for algo in ("masac", "sac"):
        here = make_controller(algo, env_for(algo, 2, seed=3), seed=3)
        here.learn(600, log_interval=log_interval(600))
        there = MASAC.load(report / f"{algo}.pt", buffer=False)
        assert (here.name, here.num_timesteps, here.num_updates) == (there.name, there.num_timesteps, 0)
        assert len(here.logs) == len(there.logs)
        assert here.config == there.config and here.config.seed == 3
        assert here.ea == there.ea and here.env.spec_dict() == there.env.spec_dict()
        for part, tensors in _learner_state(here).items():
            other = _learner_state(there)[part]
            if isinstance(tensors, dict):
                assert all(torch.equal(tensors[k], other[k]) for k in tensors), (algo, part)
            else:
                assert torch.equal(tensors, other), (algo, part)
    # --resume restores the experiment (Tuner.restore): its learners and seeds, the same report
    (report / "rmse.csv").unlink()
    resumed = ["reproduce", "--ray", "--resume", "--episodes", "1", "--no-progress", "--out", str(report)]
    assert cli.main(resumed) == 0
    out = capsys.readouterr().out
    assert "on Ray" in out and "MASAC (torque)" in out and "SAC (torque)" in out
    with open(report / "rmse.csv") as f:
        assert {"MASAC (torque)", "SAC (torque)"} <= {r["controller"] for r in csv.DictReader(f)}


def test_a_trial_goes_on_only_from_a_run_folder_of_its_own_configuration(tmp_path):
    from masac.workflow import run
    from masac.workflow.sweep import resumable

    config = RunConfig.from_dict(TINY).with_overrides(["training.steps=40", 'training.algo="sac"'])
    assert not resumable(tmp_path / "nothing", config)
    run.train(config, tmp_path / "run")
    assert resumable(tmp_path / "run", config)
    assert not resumable(tmp_path / "run", config.with_overrides(["training.steps=80"]))
    assert not resumable(tmp_path / "run", config.with_overrides(["training.seed=1"]))


def test_masac_reproduce_ray_options_reach_the_trials_and_a_failed_training_ends_it(
    tmp_path, monkeypatch, capsys
):
    """Without Ray: ``run_trials`` is replaced by a stand-in that records what it is given and
    answers that the one training failed."""
    from masac.workflow import sweep

    given = {}

    def failing_trials(base, out, **kwargs):
        given.update(base=base, out=out, **kwargs)
        return [sweep.TrialOutcome("sac", 5, {}, tmp_path / "x", "RuntimeError: out of memory")]

    monkeypatch.setattr(sweep, "run_trials", failing_trials)
    args = ["reproduce", "--ray", "--algos", "sac", "--seeds", "5", "--steps", "4000", "--envs", "2"]
    ray_args = ["--address", "auto", "--cpus-per-trial", "2", "--storage", str(tmp_path / "shared" / "exp")]
    assert cli.main([*args, *ray_args, "--out", str(tmp_path / "out")]) == 1
    assert capsys.readouterr().err == "failed: sac seed 5: RuntimeError: out of memory\n"
    assert not (tmp_path / "out" / "rmse.md").exists()  # no report
    assert (given["out"], given["name"]) == (tmp_path / "shared", "exp")
    assert given["address"] == "auto" and given["cpus_per_trial"] == 2 and "num_cpus" not in given
    assert given["algos"] == ["sac"] and given["seeds"] == [5] and given["evaluate"] is False
    t = given["base"].training
    assert (t.steps, t.envs, t.log_interval, t.eval_interval, t.checkpoint_interval) == (
        4000,
        2,
        1000,
        0,
        10_000,
    )
