"""scripts/delta_learners.py: which learner a model is, and the robot each scenario runs."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from masac.agents import MASAC
from masac.envs import RobotBatchEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
delta_learners = pytest.importorskip("delta_learners")


def _model(tmp_path: Path, name: str, **env_options) -> str:
    env = RobotBatchEnv(num_envs=2, robot="delta", seed=0, episode_steps=20, **env_options)
    model = MASAC(env, seed=1, hidden=(8, 8), learning_starts=20, batch_size=8, buffer_size=200)
    model.learn(40)
    return str(model.save(tmp_path / f"{name}.pt"))


def test_a_randomized_learner_is_grouped_apart_and_evaluated_on_each_scenarios_robot(tmp_path, monkeypatch):
    plain = _model(tmp_path, "plain")
    randomized = _model(tmp_path, "randomized", randomize="default")
    shown = _model(tmp_path, "shown", randomize="default", previous_action=True)
    groups = [
        g for g, _, what in delta_learners.controllers([plain, randomized, shown]) if what.endswith(".pt")
    ]
    assert groups == [
        "MASAC (40 steps)",
        "MASAC, randomized (40 steps)",
        "MASAC, randomized, previous action (40 steps)",
    ]

    seen = []

    def evaluate(policy, env, seed):
        seen.append((env.randomized, env.sim.perturbations["payload_mass"].copy(), env.episode_steps))
        raise StopIteration

    monkeypatch.setattr(delta_learners, "evaluate", evaluate)
    settings, make = delta_learners.settings_and_policy(randomized)
    assert settings["randomize"] == "default"
    with pytest.raises(StopIteration):
        delta_learners.run(settings, make, 2, 2024, perturb="payload")
    ((was_randomized, payload, steps),) = seen
    # the payload preset's robot alone: no draw on top of it; the robot file's 20 s episodes,
    # not the 20 steps the model trained on
    assert not was_randomized and list(payload) == [0.0, 0.0]
    assert steps == 2000
