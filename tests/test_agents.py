"""The learners learn, are reproducible and persist; the baselines track."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from masac.agents import MASAC, SAC, TorquePID, VelocityPID
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv
from masac.errors import ConfigError, InvalidValueError
from masac.evaluation import evaluate

SMALL = dict(hidden=(64, 64), batch_size=128, learning_starts=500, gradient_steps=1)


def _eval_env(agents="per_limb", mode="torque", steps=100):
    return AgileEyeBatchEnv(4, agents=agents, control_mode=mode, autoreset=False,
                            episode_steps=steps, bed=False)


def test_short_masac_ea_run_measurably_improves_tracking():
    env = AgileEyeBatchEnv(4, seed=0, episode_steps=100, bed=False)
    model = MASAC(env, ea=EAConfig(tolerance=0.02, match_mode="per_agent"), seed=0,
                  assemble_every=1000, **{**SMALL, "gradient_steps": 2})
    ev = _eval_env()
    before = evaluate(model, ev, seed=7)
    model.learn(8_000, progress_bar=False)
    after = evaluate(model, ev, seed=7)
    # The untrained policy lets the top-heavy robot fall to its position limit within ~0.3 s;
    # the trained one keeps it up for the whole second and tracks.
    assert before.steps.mean() < 60
    assert after.completed.all(), after.steps
    assert after.rmse_sum < 0.3, after.rmse
    assert model.buffer.stats()["rows_assembled"] > 0


def test_same_seed_same_training_bit_for_bit():
    def run():
        env = AgileEyeBatchEnv(2, seed=3, episode_steps=50)
        m = MASAC(env, seed=3, **{**SMALL, "learning_starts": 200})
        m.learn(600, progress_bar=False)
        return [p.detach().clone() for p in m.actor.parameters()]

    for a, b in zip(run(), run(), strict=False):
        assert torch.equal(a, b)


def test_save_load_round_trip_predicts_the_same(tmp_path):
    env = AgileEyeBatchEnv(2, seed=1, episode_steps=50)
    m = MASAC(env, seed=1, **{**SMALL, "learning_starts": 200})
    m.learn(400, progress_bar=False)
    path = m.save(tmp_path / "m.pt")
    m2 = MASAC.load(path)
    obs = env.reset(seed=5)
    np.testing.assert_array_equal(m.predict(obs), m2.predict(obs))
    assert m2.num_updates == m.num_updates and m2.name == "MASAC"
    with pytest.raises(InvalidValueError):
        bad = tmp_path / "bad.pt"
        torch.save({"format": "other"}, bad)
        MASAC.load(bad)


def test_sac_is_the_single_agent_grouping():
    env = AgileEyeBatchEnv(2, agents="single", seed=0, episode_steps=50)
    m = SAC(env, ea=EAConfig(), **{**SMALL, "learning_starts": 100})
    assert m.name == "SAC-EA" and m.n == 1 and m.act_dim == 3
    m.learn(300, progress_bar=False)
    assert m.predict(env.reset(seed=0)).shape == (2, 1, 3)
    with pytest.raises(InvalidValueError):
        SAC(AgileEyeBatchEnv(1))


def test_unknown_learner_option_is_named():
    with pytest.raises(ConfigError, match="learnin_rate"):
        MASAC(AgileEyeBatchEnv(1), learnin_rate=1e-3)


def test_velocity_pid_reproduces_the_papers_order_of_accuracy():
    ev = _eval_env(mode="velocity", steps=500)
    r = evaluate(VelocityPID(ev), ev, seed=1)
    assert r.completed.all()
    # paper: 0.0095 / 0.0090 / 0.0090 rad in its own scene
    assert (r.rmse_mean < 0.02).all() and (r.rmse_mean > 0.003).all()


def test_torque_pid_holds_and_tracks():
    ev = _eval_env(steps=500)
    r = evaluate(TorquePID(ev), ev, seed=1)
    assert r.completed.all() and r.rmse_sum < 0.03


def test_pid_refuses_an_env_of_the_other_mode():
    with pytest.raises(InvalidValueError):
        VelocityPID(_eval_env(mode="torque"))
    with pytest.raises(InvalidValueError):
        TorquePID(AgileEyeBatchEnv(1, observation="paper"))
