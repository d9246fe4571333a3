"""The environments through real third-party clients: TorchRL's PettingZoo wrapper, which
preallocates every info field from the first reset and converts each step's infos to tensors,
so an info key that appears late or holds a string breaks it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from masac.envs import TRUNCATION_REASONS, AgileEyeEnv, AgileEyeParallelEnv
from torchrl.envs import PettingZooWrapper

INFO_KEYS = {"theta_ref_clean", "camera_euler", "camera_euler_ref", "truncation_reason"}


def test_the_reason_codes_are_public_and_zero_means_none():
    assert TRUNCATION_REASONS == {0: "none", 1: "time_limit", 2: "position_limit", 3: "numerical_failure"}


@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested")
def test_torchrl_pettingzoo_wrapper_runs_300_random_steps_through_truncations():
    """Random torques for 300 steps with short episodes: episodes end at the time limit or,
    when the robot falls first, at the position limit; TorchRL resets the env itself each
    time (before the reason codes were numbers on every step, the first truncation raised
    ``TypeError: new(): invalid data type 'str'`` inside the wrapper)."""
    env = PettingZooWrapper(AgileEyeParallelEnv(episode_steps=15, bed=False), use_mask=False, seed=0)
    with torch.random.fork_rng():  # TorchRL draws its random actions from torch's global RNG
        torch.manual_seed(0)
        td = env.rollout(300, break_when_any_done=False)
    assert td.batch_size == torch.Size([300])
    nxt = td["next", "limb"]
    reason = nxt["info", "truncation_reason"]  # (300, 3 agents)
    assert reason.shape == (300, 3)
    assert set(nxt["info"].keys()) == INFO_KEYS
    truncated = nxt["truncated"].squeeze(-1)
    # the reason is nonzero exactly when the episode is truncated, the same for every agent
    assert torch.equal(truncated, reason != 0)
    assert (reason == reason[:, :1]).all()
    seen = {TRUNCATION_REASONS[int(c)] for c in reason[:, 0].unique()}
    assert {"none", "time_limit", "position_limit"} <= seen, seen
    assert set(reason.unique().tolist()) <= set(TRUNCATION_REASONS)
    assert int(truncated[:, 0].sum()) >= 10
    assert torch.isfinite(nxt["info", "camera_euler"]).all()


@pytest.mark.parametrize("env_kind", ["parallel", "gym"])
def test_infos_have_the_same_numeric_fields_on_every_step(env_kind):
    """What a client preallocates from the reset's infos fits every later step: the same keys,
    the same shapes, numbers only."""
    if env_kind == "parallel":
        env = AgileEyeParallelEnv(episode_steps=12, bed=False)
        infos_of = lambda out: list(out[-1].values())  # noqa: E731
    else:
        env = AgileEyeEnv(episode_steps=12, bed=False)
        infos_of = lambda out: [out[-1]]  # noqa: E731
    rng = np.random.default_rng(0)

    def layout(info):
        for v in info.values():
            assert isinstance(v, (int, float, np.ndarray)) and not isinstance(v, bool), v
            assert np.asarray(v).dtype.kind in "iuf"
        return {k: np.shape(v) for k, v in info.items()}

    first = env.reset(seed=1)
    expected = layout(infos_of(first)[0])
    assert set(expected) == INFO_KEYS
    reasons = set()
    for _ in range(100):
        if env_kind == "parallel":
            out = env.step({a: rng.uniform(-1, 1, 1) for a in env.agents})
            done = not env.agents
        else:
            out = env.step(rng.uniform(-1, 1, 3))
            done = out[3]
        for info in infos_of(out):
            assert layout(info) == expected
            reasons.add(info["truncation_reason"])
        if done:
            for info in infos_of(env.reset()):
                assert layout(info) == expected and info["truncation_reason"] == 0
    assert {0, 1, 2} <= reasons
