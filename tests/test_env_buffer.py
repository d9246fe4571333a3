"""AgileEyeBatchEnv + EABuffer end to end: references with a preview (ref_dim = 3 >
achieved_dim = 1 per agent), stored, assembled and sampled."""

from __future__ import annotations

import numpy as np
import pytest
from masac import _native
from masac.buffer import EAConfig
from masac.envs import AgileEyeBatchEnv


def small_actions(steps: int, num_envs: int = 4):
    """The same small random actions for every test: ``steps`` arrays ``(num_envs, 3, 1)``."""
    rng = np.random.default_rng(0)
    return [rng.uniform(-0.05, 0.05, (num_envs, 3, 1)) for _ in range(steps)]


def recomputed(s, scale=1.0):
    """The buffer's reward from a sample: -scale |next_achieved - next_ref[..., :1]| (float64
    from the float32 sample)."""
    ach = np.ascontiguousarray(s["next_achieved"], dtype=np.float64)
    target = np.ascontiguousarray(s["next_ref"][..., :1], dtype=np.float64)
    return _native.reward(ach, target, "l1", scale)


@pytest.fixture(scope="module", params=["per_agent", "joint"])
def filled(request):
    mode = request.param
    env = AgileEyeBatchEnv(4, seed=0, episode_steps=50)
    tol = 0.05 if mode == "per_agent" else 0.1
    buf = env.make_buffer(10_000, ea=EAConfig(tolerance=tol, match_mode=mode), seed=0)
    # the same rows with the reward left to the buffer (computed in float64 from the stored
    # achieved vector and the first component of the stored reference)
    ref_buf = env.make_buffer(10_000, ea=EAConfig(tolerance=tol, match_mode=mode), seed=0)
    env.reset(seed=0)
    for a in small_actions(200):
        obs, r, te, tr, info = env.step(a)
        env.store(buf, a, r, te, tr, info)
        p, q = info["parts"], info["next_parts"]
        ref_buf.add(
            obs=p["obs"],
            achieved=p["achieved"],
            ref=p["ref"],
            dyn=p["dyn"],
            action=a,
            reward=None,
            next_obs=q["obs"],
            next_achieved=q["achieved"],
            next_ref=q["ref"],
            next_dyn=q["dyn"],
            terminated=te,
            truncated=tr,
            episode=info["episode_id"],
            step=info["step"],
        )
    stats = buf.assemble()
    assert ref_buf.assemble()["rows_assembled"] == stats["rows_assembled"]
    return env, buf, ref_buf, stats, mode


def test_make_buffer_shapes(filled):
    env, buf, _, _, _ = filled
    c = buf.config
    assert (c["num_agents"], c["ref_dim"], c["achieved_dim"], c["layout"]) == (3, 3, 1, "rows")
    assert (env.ref_dim, env.achieved_dim) == (3, 1)
    s = buf.sample(16)
    assert s["achieved"].shape == (16, 3, 1) and s["next_achieved"].shape == (16, 3, 1)
    assert s["ref"].shape == (16, 3, 3) and s["next_ref"].shape == (16, 3, 3)
    # the learner's observation from a sample: obs, the preview ref[..., 1:], dyn
    assert env.compose(s).shape == (16, 3, env.agent_obs_dim)


def test_real_rows_store_the_buffers_own_reward(filled):
    _, buf, ref_buf, stats, _ = filled
    assert stats["rows_indexed"] == 800
    keys = ["episode", "step", "reward", "next_achieved", "next_ref", "assembled"]
    a = buf.sample(800, assembled_fraction=0.0, replace=False, keys=keys)
    b = ref_buf.sample(800, assembled_fraction=0.0, replace=False, keys=keys)
    assert not a["assembled"].any()
    oa, ob = np.lexsort((a["step"], a["episode"])), np.lexsort((b["step"], b["episode"]))
    for k in keys:
        np.testing.assert_array_equal(a[k][oa], b[k][ob], err_msg=k)
    # the environment's reward is the buffer's, bit for bit
    np.testing.assert_array_equal(a["reward"][oa], b["reward"][ob])
    np.testing.assert_allclose(a["reward"], recomputed(a), rtol=0, atol=1e-6)


def test_assembled_rows_reward_their_new_target(filled):
    _, buf, _, stats, mode = filled
    assert stats["matches"] > 0 and stats["rows_assembled"] > 0
    keys = [
        "episode",
        "step",
        "ref_episode",
        "ref_step",
        "reward",
        "next_achieved",
        "ref",
        "next_ref",
        "assembled",
        "relabelled",
    ]
    s = buf.sample(2000, assembled_fraction=0.5, keys=keys)
    asm = s["assembled"]
    assert asm.sum() == 1000
    err = np.abs(s["reward"] - recomputed(s))
    assert err[~asm].max() < 1e-6 and err[asm].max() < 1e-6
    assert (s["ref_episode"][asm] != s["episode"][asm]).all()
    rel = s["relabelled"][asm]
    assert rel.any(axis=1).all()
    if mode == "joint":
        assert rel.all()
    # relabelled agents carry the whole reference (target and preview) of the row they took it
    # from; the others keep their own
    real = buf.sample(800, assembled_fraction=0.0, replace=False, keys=["episode", "step", "ref", "next_ref"])
    table = {(e, t): i for i, (e, t) in enumerate(zip(real["episode"], real["step"], strict=False))}
    for i in np.flatnonzero(asm)[:200]:
        j = table[(s["ref_episode"][i], s["ref_step"][i])]
        own = table[(s["episode"][i], s["step"][i])]
        for k in range(3):
            src = j if s["relabelled"][i, k] else own
            np.testing.assert_array_equal(s["ref"][i, k], real["ref"][src, k])
            np.testing.assert_array_equal(s["next_ref"][i, k], real["next_ref"][src, k])


def test_env_rows_assemble_per_agent_and_sample_by_fraction_with_their_rewards():
    env = AgileEyeBatchEnv(4, seed=0, episode_steps=50)
    buf = env.make_buffer(10_000, ea=EAConfig(tolerance=0.05, match_mode="per_agent"), seed=0)
    env.reset(seed=0)
    for a in small_actions(200):
        obs, r, te, tr, info = env.step(a)
        env.store(buf, a, r, te, tr, info)
    stats = buf.assemble()
    assert stats["rows_assembled"] > 0
    for frac in (0.0, 1.0):
        s = buf.sample(512, assembled_fraction=frac)
        assert s["assembled"].all() == (frac == 1.0) and s["assembled"].any() == (frac == 1.0)
        target = s["next_ref"][..., 0].astype(np.float64)
        want = -np.abs(s["next_achieved"][..., 0].astype(np.float64) - target)
        np.testing.assert_allclose(s["reward"], want, rtol=0, atol=1e-6)
