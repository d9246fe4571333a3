"""Training resumes where it stopped: a checkpoint holds everything needed to go on."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from masac.agents import MASAC, SAC
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv

# tiny networks and a short warm-up: a few hundred steps take seconds; 40-step episodes end
# (and robots leave their position limits) several times per run, and the half-way point
# falls in the middle of episodes
TINY = dict(
    hidden=(16, 16),
    batch_size=32,
    learning_starts=60,
    gradient_steps=2,
    assemble_every=100,
    buffer_size=5_000,
)
N = 200
LOG = 50


def _model(agents="per_limb", ea=True):
    env = AgileEyeBatchEnv(2, agents=agents, seed=3, episode_steps=40)
    cls = SAC if agents == "single" else MASAC
    return cls(env, ea=EAConfig(tolerance=0.05) if ea else None, seed=4, **TINY)


def _tensors(m: MASAC) -> list[torch.Tensor]:
    out = [*m.actor.parameters(), *m.critic.parameters(), *m.critic_target.parameters(), m.log_alpha.detach()]
    for opt in (m.actor_opt, m.critic_opt, m.alpha_opt):
        for s in opt.state_dict()["state"].values():
            out += [v for v in s.values() if isinstance(v, torch.Tensor)]
    return out


def _assert_same_training(a: MASAC, b: MASAC) -> None:
    ta, tb = _tensors(a), _tensors(b)
    assert len(ta) == len(tb)
    for x, y in zip(ta, tb, strict=True):
        assert torch.equal(x, y)
    assert (a.num_timesteps, a.num_updates) == (b.num_timesteps, b.num_updates)
    strip = [[{k: v for k, v in e.items() if k != "time"} for e in m.logs] for m in (a, b)]
    np.testing.assert_equal(strip[0], strip[1])  # NaN (no episode ended yet) equals NaN
    assert a.buffer.stats()["rows_added_total"] == b.buffer.stats()["rows_added_total"]
    assert a.buffer.stats()["rows_assembled_total"] == b.buffer.stats()["rows_assembled_total"]


# stopped half-way, and during the warm-up (where the learner's NumPy generator draws actions)
@pytest.mark.parametrize(("agents", "split"), [("per_limb", N), ("single", N), ("per_limb", 40)])
def test_save_with_buffer_load_and_go_on_is_bit_identical_to_one_run(tmp_path, agents, split):
    whole = _model(agents).learn(2 * N, log_interval=LOG)
    first = _model(agents).learn(split, log_interval=LOG)
    path = first.save(tmp_path / "half.pt", include_buffer=True)
    assert MASAC.buffer_path(path).exists()
    resumed = MASAC.load(path)
    assert type(resumed) is type(whole)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing was lost: no warning
        resumed.learn(2 * N - split, log_interval=LOG, reset_num_timesteps=False)
    _assert_same_training(whole, resumed)
    assert whole.buffer.stats()["rows_assembled_total"] > 0
    assert len(whole.logs) == 2 * N // LOG
    # and the next actions agree too
    obs = whole.env.reset(seed=9)
    np.testing.assert_array_equal(whole.predict(obs)[0], resumed.predict(obs)[0])


def test_a_residual_learner_on_a_model_based_base_resumes_bit_for_bit(tmp_path):
    # the episodes in progress are replayed with the base controller's commands added
    def model():
        env = AgileEyeBatchEnv(
            2, seed=3, episode_steps=40, residual="computed-torque-robust", previous_action=True
        )
        return MASAC(env, seed=4, **TINY)

    whole = model().learn(2 * N, log_interval=LOG)
    first = model().learn(N + 10, log_interval=LOG)  # stopped in the middle of episodes
    resumed = MASAC.load(first.save(tmp_path / "half.pt", include_buffer=True))
    resumed.learn(N - 10, log_interval=LOG, reset_num_timesteps=False)
    _assert_same_training(whole, resumed)


def test_a_residual_learner_on_the_delta_resumes_bit_for_bit(tmp_path):
    # the Delta's base (a baseline of masac.robots.controllers, reading the simulator) is
    # replayed with the episodes in progress, its integrators restarting where each began
    from masac.envs import RobotBatchEnv

    def model():
        env = RobotBatchEnv(2, robot="delta", seed=3, episode_steps=40, residual="torque-pid")
        return MASAC(env, seed=4, **TINY)

    whole = model().learn(2 * N, log_interval=LOG)
    first = model().learn(N + 10, log_interval=LOG)  # stopped in the middle of episodes
    resumed = MASAC.load(first.save(tmp_path / "half.pt", include_buffer=True))
    assert resumed.env.robot_name == "delta" and resumed.env.residual == "torque-pid"
    resumed.learn(N - 10, log_interval=LOG, reset_num_timesteps=False)
    _assert_same_training(whole, resumed)


def test_two_learn_calls_on_one_model_are_one_run():
    whole = _model(ea=True).learn(2 * N, log_interval=LOG)
    split = _model(ea=True).learn(N, log_interval=LOG)
    passes = split.buffer.stats()["assembly_passes"]
    split.learn(N, log_interval=LOG, reset_num_timesteps=False)
    _assert_same_training(whole, split)
    # the schedules went on: one log per interval and one assembly pass per assemble_every
    assert [e["timesteps"] for e in split.logs] == list(range(LOG, 2 * N + 1, LOG))
    assert split.buffer.stats()["assembly_passes"] - passes == N // TINY["assemble_every"]


def test_a_loaded_model_trains_with_the_default_arguments(tmp_path):
    m = _model(ea=False).learn(N, log_interval=LOG)
    path = m.save(tmp_path / "m.pt")
    again = MASAC.load(path)
    updates = again.num_updates
    again.learn(200, log_interval=LOG)  # a new run: counters restart, the networks stay
    assert again.num_timesteps == 200 and again.num_updates > updates
    assert [e["timesteps"] for e in again.logs[-4:]] == [50, 100, 150, 200]


def test_resuming_without_the_buffer_warns_and_warms_up_again(tmp_path):
    m = _model(ea=False).learn(N, log_interval=LOG)
    path = m.save(tmp_path / "m.pt")  # no buffer
    resumed = MASAC.load(path)
    updates = resumed.num_updates
    warm_up = TINY["learning_starts"] - 2  # one batch step short of its end
    with pytest.warns(UserWarning, match="replay buffer.*warm-up again"):
        resumed.learn(warm_up, log_interval=LOG, reset_num_timesteps=False)
    # the episodes in progress went on, but the empty buffer took a warm-up: no updates
    assert resumed.num_timesteps == N + warm_up
    assert resumed.num_updates == updates
    assert len(resumed.buffer) == warm_up
    resumed.learn(2, log_interval=LOG, reset_num_timesteps=False)
    assert resumed.num_updates > updates


def test_a_missing_or_foreign_buffer_file_is_named_in_the_warning(tmp_path):
    m = _model(ea=False).learn(N, log_interval=LOG)
    path = m.save(tmp_path / "m.pt", include_buffer=True)
    MASAC.buffer_path(path).unlink()
    with pytest.warns(UserWarning, match="is missing"):
        MASAC.load(path).learn(2, reset_num_timesteps=False)
    m.save(tmp_path / "m.pt", include_buffer=True)
    m.learn(10, reset_num_timesteps=False)
    m.buffer.save(MASAC.buffer_path(path))  # a later buffer beside the older model
    with pytest.warns(UserWarning, match="written by another save"):
        MASAC.load(path).learn(2, reset_num_timesteps=False)


def test_a_model_in_an_env_of_other_settings_restarts_its_episodes(tmp_path):
    m = _model(ea=False).learn(N, log_interval=LOG)
    path = m.save(tmp_path / "m.pt", include_buffer=True)
    other = AgileEyeBatchEnv(3, seed=3, episode_steps=40)
    resumed = MASAC.load(path, env=other)
    with pytest.warns(UserWarning, match="env differs"):
        resumed.learn(10, reset_num_timesteps=False)
    assert resumed.num_timesteps == N + 12  # whole steps of the 3 robots


def test_stepping_the_env_between_learn_calls_is_noticed():
    m = _model(ea=False).learn(N, log_interval=LOG)
    m.env.reset(seed=1)
    with pytest.warns(UserWarning, match="env was reset or stepped"):
        m.learn(10, reset_num_timesteps=False)


def test_a_file_of_the_first_format_loads_and_resumes_with_a_warning(tmp_path):
    m = _model(ea=False).learn(N, log_interval=LOG)
    path = m.save(tmp_path / "m.pt")
    state = torch.load(path, weights_only=True)
    v1 = {
        k: state[k]
        for k in (
            "name",
            "config",
            "env",
            "ea",
            "actor",
            "critic",
            "critic_target",
            "log_alpha",
            "optim",
            "num_timesteps",
            "num_updates",
            "logs",
        )
    }
    v1["format"] = "masac-model-v1"
    torch.save(v1, tmp_path / "v1.pt")
    old = MASAC.load(tmp_path / "v1.pt")
    obs = m.env.reset(seed=2)
    np.testing.assert_array_equal(
        old.predict(obs, deterministic=True)[0], m.predict(obs, deterministic=True)[0]
    )
    with pytest.warns(UserWarning, match="format v1"):
        old.learn(10, reset_num_timesteps=False)
    assert old.num_timesteps == N + 10
