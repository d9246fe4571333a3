"""Live logs of a run: TensorBoard event files and CSV files written during training, the
periodic evaluation on fixed episodes, and that evaluating changes nothing in the training."""

from __future__ import annotations

import csv

import numpy as np
import torch
from masac.agents.masac import MASAC
from masac.evaluation import Scenario, evaluate
from masac.workflow import resume, train
from masac.workflow.config import RunConfig
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

TINY = {
    "training": {
        "algo": "masac-ea",
        "steps": 160,
        "envs": 2,
        "log_interval": 20,
        "eval_interval": 40,
        "checkpoint_interval": 100,
        "eval_episodes": 2,
        "eval_episode_steps": 20,
    },
    "learner": {"hidden": [16, 16], "batch_size": 32, "learning_starts": 40, "gradient_steps": 1},
    "ea": {"tolerance": 0.05},
    "env": {"episode_steps": 30},
}


def _config(**training):
    d = {k: dict(v) for k, v in TINY.items()}
    d["training"].update(training)
    return RunConfig.from_dict(d)


def _scalars(run_dir) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(run_dir / "tensorboard"))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _rows(path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_the_logs_are_written_while_the_run_trains(tmp_path):
    seen = {}

    def look(model):
        # at each log entry the files already hold it
        seen[model.num_timesteps] = (
            len(_rows(tmp_path / "masac-ea_training.csv")),
            {tag: len(v) for tag, v in _scalars(tmp_path).items()},
        )

    model = train(_config(), tmp_path, callback=look)
    assert sorted(seen) == [20, 40, 60, 80, 100, 120, 140, 160]
    assert [rows for rows, _ in seen.values()] == list(range(1, 9))
    assert seen[60][1]["train/reward_per_step"] == 3 and seen[60][1]["eval/rmse_sum"] == 1
    tb = _scalars(tmp_path)
    for tag in (
        "train/reward_per_step",
        "train/critic_loss",
        "train/actor_loss",
        "train/alpha",
        "train/alpha_agent1",
        "train/alpha_agent3",
        "speed/updates_per_s",
        "speed/steps_per_s",
        "buffer/rows",
        "ea/assembled_total",
        "ea/passes",
        "eval/rmse_sum",
        "eval/rmse_motor2",
        "eval/entropy_agent1",
    ):
        assert tag in tb, tag
    # the TensorBoard scalars are the learner's log entries
    logged = [(e["timesteps"], e["reward_per_step"]) for e in model.logs]
    assert [s for s, _ in tb["train/reward_per_step"]] == [s for s, _ in logged]
    np.testing.assert_allclose([v for _, v in tb["train/reward_per_step"]], [v for _, v in logged], rtol=1e-6)
    assert [s for s, _ in tb["train/critic_loss"]][0] >= 40  # losses once the updates start
    # the evaluations: every 40 steps, on the fixed episodes
    evals = _rows(tmp_path / "evaluations.csv")
    assert [int(r["timesteps"]) for r in evals] == [40, 80, 120, 160]
    assert [s for s, _ in tb["eval/rmse_sum"]] == [40, 80, 120, 160]
    final = MASAC.load(tmp_path / "masac-ea.pt")
    scenario = Scenario(episodes=2, seed=2024, episode_steps=20)
    again = evaluate(final, scenario.env(final.env.spec_dict()), seed=2024)
    assert float(evals[-1]["rmse_sum"]) == again.rmse_sum
    np.testing.assert_allclose(
        [float(evals[-1][f"rmse_motor{i}"]) for i in (1, 2, 3)], again.rmse_mean, rtol=0, atol=0
    )


def test_evaluating_and_logging_change_nothing_in_the_training(tmp_path):
    logged = train(_config(), tmp_path / "logged")
    quiet = train(_config(eval_interval=0, tensorboard=False), tmp_path / "quiet")
    for a, b in zip(logged.actor.parameters(), quiet.actor.parameters(), strict=True):
        assert torch.equal(a, b)
    assert not (tmp_path / "quiet" / "tensorboard").exists()
    assert not (tmp_path / "quiet" / "evaluations.csv").exists()


def test_a_resumed_run_continues_its_curves_without_doubled_steps(tmp_path):
    with_stop = _config()
    train(with_stop, tmp_path, callback=lambda m: m.num_timesteps < 100)  # stops with a checkpoint at 100
    resume(tmp_path)
    tb = _scalars(tmp_path)
    steps = [s for s, _ in tb["train/reward_per_step"]]
    assert steps == [20, 40, 60, 80, 100, 120, 140, 160]
    assert [s for s, _ in tb["eval/rmse_sum"]] == [40, 80, 120, 160]
    assert [int(r["timesteps"]) for r in _rows(tmp_path / "evaluations.csv")] == [40, 80, 120, 160]
    assert len(_rows(tmp_path / "masac-ea_training.csv")) == 8
