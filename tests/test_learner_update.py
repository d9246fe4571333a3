"""The learner's update: the same mathematics as a plain reference, in either precision, on the
device asked for, compiled or not."""

from __future__ import annotations

import copy
import math
import warnings

import pytest
import torch
from masac.agents import MASAC, SAC, MASACConfig
from masac.envs import AgileEyeBatchEnv
from masac.errors import InvalidValueError

SMALL = dict(
    hidden=(32, 32), batch_size=64, learning_starts=200, gradient_steps=1, buffer_size=5_000, precision="fp32"
)


def _warm(agents="per_limb", **kw) -> MASAC:
    """A model whose buffer holds the warm-up (no update yet)."""
    env = AgileEyeBatchEnv(2, agents=agents, seed=2, episode_steps=50)
    cls = SAC if agents == "single" else MASAC
    m = cls(env, seed=5, **{**SMALL, **kw})
    m.learn(m.config.learning_starts - env.num_envs)
    assert m.num_updates == 0
    return m


def _mlp(layers, x):
    """Reference ensemble MLP: one member at a time, ReLU between the layers."""
    outs = []
    for k in range(layers[0].weight.shape[0]):
        h = x if x.dim() == 2 else x[k]
        for i, lin in enumerate(layers):
            h = h @ lin.weight[k] + lin.bias[k]
            if i < len(layers) - 1:
                h = torch.relu(h)
        outs.append(h)
    return torch.stack(outs)


def _reference_policy(actor, s, noise):
    layers = [*actor.body._linears, actor.head]
    mean, l = _mlp(layers, s).split(actor.act_dim, -1)
    log_std = -5.0 + 0.5 * 7.0 * (torch.tanh(l) + 1)
    u = mean + log_std.exp() * noise
    dist = torch.distributions.Normal(mean, log_std.exp())
    logp = (dist.log_prob(u) - 2 * (math.log(2) - u - torch.nn.functional.softplus(-2 * u))).sum(-1)
    return torch.tanh(u), logp


def _reference_q(critic, x, a):
    """(2, N, B) from centralised inputs x (B, .) and joint actions a (B, .) or (N, B, .)."""
    n = critic.agents
    if a.dim() == 2:
        xa = torch.cat([x, a], -1)
    else:
        xa = torch.cat([x.expand(n, -1, -1), a], -1).repeat(2, 1, 1)
    return _mlp(critic.q._linears, xa).squeeze(-1).view(2, n, -1)


@pytest.mark.parametrize("agents", ["per_limb", "single"])
def test_one_update_has_the_gradients_of_the_plain_formulas(agents):
    """Critic, actor and temperature gradients of one update equal those of the paper's
    equations written out plainly (per-member loops, torch.distributions, the temperature's
    loss through autograd, the other agents' actions held fixed by assembling the joint
    action by hand)."""
    m = _warm(agents)
    c = m.config
    b = m._batch()
    m._batch = lambda: b  # the same batch and noise for both
    ref = copy.deepcopy({"actor": m.actor, "critic": m.critic, "target": m.critic_target})
    log_alpha = m.log_alpha.detach().clone().requires_grad_(True)
    m._train_step()

    n, B = m.n, c.batch_size
    terminated = torch.from_numpy(m._batch_arrays["terminated"]).float()
    assert torch.equal(b["discount"], c.gamma * (1 - terminated))
    s, s2 = b["inputs"][0].transpose(0, 1), b["inputs"][1].transpose(0, 1)
    x, x2 = b["inputs"][0].reshape(B, -1), b["inputs"][1].reshape(B, -1)
    alpha = log_alpha.exp().detach()
    with torch.no_grad():
        a2, logp2 = _reference_policy(ref["actor"], s2, b["noise"][0])
        q2 = _reference_q(ref["target"], x2, a2.transpose(0, 1).reshape(B, -1)).min(0).values
        y = b["reward"].T + b["discount"] * (q2 - alpha[:, None] * logp2)
    q = _reference_q(ref["critic"], x, b["action"])
    critic_loss = 0.5 * ((q - y) ** 2).mean(-1).sum()
    critic_loss.backward()
    for p, r in zip(m.critic.parameters(), ref["critic"].parameters(), strict=True):
        torch.testing.assert_close(p.grad, r.grad, rtol=1e-4, atol=1e-6)
    # the actor's loss sees the updated critics: take the learner's
    ref["critic"].load_state_dict(m.critic.state_dict())
    a_new, logp = _reference_policy(ref["actor"], s, b["noise"][1])
    joints = []
    for i in range(n):
        parts = [a_new[j] if j == i else a_new[j].detach() for j in range(n)]
        joints.append(torch.cat(parts, -1))
    q_pi = _reference_q(ref["critic"], x, torch.stack(joints)).min(0).values
    actor_loss = (alpha[:, None] * logp - q_pi).mean(-1).sum()
    actor_loss.backward()
    for p, r in zip(m.actor.parameters(), ref["actor"].parameters(), strict=True):
        torch.testing.assert_close(p.grad, r.grad, rtol=1e-4, atol=1e-6)
    alpha_loss = -(log_alpha * (logp.detach() + m.target_entropy).mean(-1)).sum()
    alpha_loss.backward()
    torch.testing.assert_close(m.log_alpha.grad, log_alpha.grad, rtol=1e-5, atol=1e-7)


def _train(**kw) -> MASAC:
    m = _warm(**kw)
    m.learn(300, reset_num_timesteps=False)
    return m


def _state(m: MASAC) -> list[torch.Tensor]:
    out = [*m.actor.parameters(), *m.critic.parameters(), *m.critic_target.parameters(), m.log_alpha]
    return [t.detach() for t in out]


def test_bf16_is_reproducible_keeps_fp32_masters_and_learns_differently_from_fp32():
    a, b = _train(precision="bf16"), _train(precision="bf16")
    for x, y in zip(_state(a), _state(b), strict=True):
        assert torch.equal(x, y)
    assert all(t.dtype == torch.float32 for t in _state(a))
    for o in (a.actor_opt, a.critic_opt, a.alpha_opt):
        for st in o.state.values():
            assert st["exp_avg"].dtype == torch.float32
    f, start = _train(precision="fp32"), _warm(precision="fp32")
    assert not all(torch.equal(x, y) for x, y in zip(_state(a), _state(f), strict=True))
    # ... but not far: the same updates in another arithmetic (300 updates moved the weights
    # by ~0.06 at most; bf16 ends ~0.005 from fp32)
    moved = max((x - y).abs().max() for x, y in zip(_state(f), _state(start), strict=True))
    apart = max((x - y).abs().max() for x, y in zip(_state(a), _state(f), strict=True))
    assert apart < 0.25 * moved, (apart, moved)


def test_bf16_runs_the_hidden_layers_in_bfloat16_and_the_outputs_in_float32():
    m = _warm(precision="bf16")
    seen = []

    def spy(mod, inputs, out):
        seen.append((mod, inputs[0].dtype, out.dtype))

    linears = [*m.actor.body._linears, m.actor.head, *m.critic.q._linears]
    hooks = [lin.register_forward_hook(spy) for lin in linears]
    try:
        m._train_step()
    finally:
        for h in hooks:
            h.remove()
    outputs = {m.actor.head, m.critic.q._linears[-1]}
    assert {(d_in, d_out) for mod, d_in, d_out in seen if mod in outputs} == {(torch.float32,) * 2}
    assert {(d_in, d_out) for mod, d_in, d_out in seen if mod not in outputs} == {(torch.bfloat16,) * 2}


def test_bf16_resumes_bit_for_bit(tmp_path):
    whole, half = _warm(precision="bf16"), _warm(precision="bf16")
    whole.learn(200, reset_num_timesteps=False, log_interval=50)
    half.learn(100, reset_num_timesteps=False, log_interval=50)
    path = half.save(tmp_path / "m.pt", include_buffer=True)
    resumed = MASAC.load(path)
    assert resumed.config.precision == "bf16"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resumed.learn(100, reset_num_timesteps=False, log_interval=50)
    for x, y in zip(_state(whole), _state(resumed), strict=True):
        assert torch.equal(x, y)
    assert [e | {"time": 0} for e in whole.logs] == [e | {"time": 0} for e in resumed.logs]


@pytest.mark.parametrize(
    ("option", "value", "said"),
    [
        (
            "precision",
            "fp16",
            "precision: expected 'auto', 'fp32', 'bf16', 'bf16-fused' or 'fp32-fused', got 'fp16'",
        ),
        ("compile", "yes", "compile: expected True or False"),
        ("device", "tpu", "device: expected 'cpu', 'cuda' or 'auto'"),
        ("device", 3, "device: expected 'cpu', 'cuda' or 'auto'"),
        ("hidden", (32, 0), "hidden: expected a non-empty list of positive ints"),
        ("crossq", 1, "crossq: expected True or False"),
        ("critic_hidden", (), "critic_hidden: expected a non-empty list of positive ints"),
        ("critic_hidden", (64.0,), "critic_hidden: expected a non-empty list of positive ints"),
    ],
)
def test_bad_precision_compile_or_device_is_named(option, value, said):
    env = AgileEyeBatchEnv(1)
    with pytest.raises(InvalidValueError, match=said):
        MASAC(env, **{option: value})


def test_auto_device_is_the_cpu_without_cuda_and_cpu_never_asks_for_cuda(monkeypatch):
    env = AgileEyeBatchEnv(1)

    def no_cuda():
        raise AssertionError("torch.cuda.is_available() was called")

    monkeypatch.setattr(torch.cuda, "is_available", no_cuda)
    m = MASAC(env, device="cpu", **SMALL)  # the default asks nothing of CUDA
    assert MASACConfig().device == "cpu" and m.device == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    m = MASAC(env, device="auto", **SMALL)
    assert m.device == torch.device("cpu")
    assert all(p.device.type == "cpu" for p in m.actor.parameters())
    with pytest.raises(InvalidValueError, match="device: 'cuda' asked for, but torch sees no CUDA GPU"):
        MASAC(env, device="cuda", **SMALL)


def test_a_failing_compiler_warns_once_and_training_goes_on_uncompiled(monkeypatch):
    calls = []

    def broken_compile(fn, *args, **kwargs):
        def run(*a, **k):
            calls.append(fn)
            raise RuntimeError("no C++ compiler found\nmore detail")

        return run

    monkeypatch.setattr(torch, "compile", broken_compile)
    with pytest.warns(
        UserWarning, match=r"compile: torch.compile failed \(RuntimeError: no C\+\+ compiler found\)"
    ):
        a = _train(compile=True)
    assert len(calls) == 1  # tried once, then never again
    b = _train(compile=False)
    for x, y in zip(_state(a), _state(b), strict=True):
        assert torch.equal(x, y)


def test_the_statistics_of_the_last_update_are_logged():
    m = _warm()
    m.learn(100, reset_num_timesteps=False, log_interval=50)
    entry = m.logs[-1]
    assert set(entry) >= {"critic_loss", "actor_loss", "alpha", "q"}
    assert all(isinstance(entry[k], float) for k in ("critic_loss", "actor_loss", "alpha", "q"))
    stats = m.train_step()
    assert set(stats) == {"critic_loss", "actor_loss", "alpha", "q"}
    assert all(isinstance(v, float) and math.isfinite(v) for v in stats.values())


def test_a_model_saved_on_a_gpu_loads_on_the_cpu_with_a_warning_and_with_the_fused_adam(
    tmp_path, monkeypatch
):
    path = _warm().save(tmp_path / "m.pt")
    state = torch.load(path, weights_only=True)
    state["config"]["device"] = "cuda"
    for o in state["optim"]:  # as a version before the fused optimiser wrote them
        for g in o["param_groups"]:
            g["fused"], g["foreach"] = None, None
    torch.save(state, path)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.warns(
        UserWarning, match=r"device: .* was saved with device='cuda', but torch sees no CUDA GPU"
    ):
        m = MASAC.load(path)
    assert m.device == torch.device("cpu") and m.config.device == "cpu"
    for o in (m.actor_opt, m.critic_opt, m.alpha_opt):
        assert all(g["fused"] for g in o.param_groups)
    assert MASAC.load(path, device="cpu").device == torch.device("cpu")
    with pytest.raises(InvalidValueError, match="device: 'cuda' asked for"):
        MASAC.load(path, device="cuda")


def test_the_functional_adam_step_is_optimizer_step_bit_for_bit(monkeypatch):
    import masac.agents.losses as losses

    fast = _train()
    monkeypatch.setattr(losses, "adam_step", lambda opt: opt.step())
    slow = _train()
    for x, y in zip(_state(fast), _state(slow), strict=True):
        assert torch.equal(x, y)
    for a, b in zip((fast.actor_opt, fast.critic_opt), (slow.actor_opt, slow.critic_opt), strict=True):
        for sa, sb in zip(a.state.values(), b.state.values(), strict=True):
            assert all(torch.equal(sa[k], sb[k]) for k in ("step", "exp_avg", "exp_avg_sq"))


def test_critic_layer_norm_normalises_the_hidden_layers_and_is_saved(tmp_path):
    from masac.agents.networks import TwinCritics

    g = torch.Generator().manual_seed(0)
    plain = TwinCritics(3, 12, 3, (16, 16), g)
    normed = TwinCritics(3, 12, 3, (16, 16), g, layer_norm=True)
    normed.load_state_dict(plain.state_dict())
    x, a = torch.randn(5, 12, generator=g), torch.randn(5, 3, generator=g)
    assert not torch.allclose(plain(x, a), normed(x, a))
    # LayerNorm makes a critic blind to the scale of its first layer; a plain one is not
    with torch.no_grad():
        for net in (plain, normed):
            first = net.q._linears[0]
            before = net(x, a).clone()
            first.weight.mul_(3.0)
            first.bias.mul_(3.0)
            same = torch.allclose(net(x, a), before, atol=1e-5)
            assert same == (net is normed)
    m = _warm(critic_layer_norm=True)
    m.learn(40, reset_num_timesteps=False)
    assert m.num_updates > 0 and m.critic.q.layer_norm
    m.save(tmp_path / "m.pt")
    again = MASAC.load(tmp_path / "m.pt")
    assert again.config.critic_layer_norm and again.critic.q.layer_norm
    for x, y in zip(m.critic.state_dict().values(), again.critic.state_dict().values(), strict=True):
        assert torch.equal(x, y)


def test_batch_renorm_normalises_over_the_batch_in_training_and_by_running_statistics_in_evaluation():
    from masac.agents.networks import EnsembleBatchRenorm

    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 64, 4, generator=g) * 3.0 + 5.0
    bn = EnsembleBatchRenorm(2, 4, momentum=0.1)
    y = bn(x)
    assert torch.allclose(y.mean(1), torch.zeros(2, 4), atol=1e-5)
    assert torch.allclose(y.var(1, correction=0), torch.ones(2, 4), atol=1e-3)
    var, mean = torch.var_mean(x, dim=1, keepdim=True, correction=0)
    assert torch.allclose(bn.running_mean, 0.1 * mean) and torch.allclose(bn.running_var, 0.9 + 0.1 * var)
    assert int(bn.steps) == 1
    bn.eval()
    expected = (x - bn.running_mean) / (bn.running_var + bn.eps).sqrt()
    assert torch.allclose(bn(x), expected) and int(bn.steps) == 1  # evaluation leaves the statistics
    # after the warm-up the batch's normalisation is pulled towards the running one, clipped
    bn.train()
    bn.warmup, bn.r_max, bn.d_max = 0, 1.5, 0.5
    rm, rs = bn.running_mean.clone(), (bn.running_var + bn.eps).sqrt()
    std = (var + bn.eps).sqrt()
    r, d = (std / rs).clamp(1 / 1.5, 1.5), ((mean - rm) / rs).clamp(-0.5, 0.5)
    assert torch.allclose(bn(x), (x - mean) / std * r + d, atol=1e-5)


def test_crossq_trains_without_target_critics_and_resumes_bit_for_bit(tmp_path):
    whole, half = _warm(crossq=True), _warm(crossq=True)
    target = [t.clone() for t in whole.critic_target.state_dict().values()]
    whole.learn(200, reset_num_timesteps=False, log_interval=50)
    norms = whole.critic.q._norms
    assert len(norms) == 2 and all(int(n.steps) == whole.num_updates > 0 for n in norms)
    assert all(n.running_mean.abs().max() > 0 for n in norms)  # the statistics moved
    # the target critics are never read nor averaged
    assert all(
        torch.equal(a, b) for a, b in zip(target, whole.critic_target.state_dict().values(), strict=True)
    )
    half.learn(100, reset_num_timesteps=False, log_interval=50)
    resumed = MASAC.load(half.save(tmp_path / "m.pt", include_buffer=True))
    assert resumed.config.crossq
    resumed.learn(100, reset_num_timesteps=False, log_interval=50)
    for x, y in zip(whole.critic.state_dict().values(), resumed.critic.state_dict().values(), strict=True):
        assert torch.equal(x, y)  # weights and running statistics alike
    for x, y in zip(_state(whole), _state(resumed), strict=True):
        assert torch.equal(x, y)


def test_crossq_excludes_layer_norm():
    with pytest.raises(InvalidValueError, match="crossq: .*critic_layer_norm=False"):
        MASAC(AgileEyeBatchEnv(1), crossq=True, critic_layer_norm=True)


def test_critic_hidden_widens_the_critics_alone_and_is_saved(tmp_path):
    m = _warm(critic_hidden=(48, 40))
    assert [lin.weight.shape[-1] for lin in m.critic.q._linears] == [48, 40, 1]
    assert [lin.weight.shape[-1] for lin in m.critic_target.q._linears] == [48, 40, 1]
    assert m.actor.body._linears[0].weight.shape[-1] == 32  # the actors keep ``hidden``
    m.learn(40, reset_num_timesteps=False)
    assert m.num_updates > 0
    m.save(tmp_path / "m.pt")
    again = MASAC.load(tmp_path / "m.pt")
    assert again.config.critic_hidden == (48, 40)
    for x, y in zip(m.critic.state_dict().values(), again.critic.state_dict().values(), strict=True):
        assert torch.equal(x, y)
    # the default: the critics as wide as the actors
    assert [lin.weight.shape[-1] for lin in _warm().critic.q._linears] == [32, 32, 1]


def test_the_pd_prior_starts_the_actors_at_the_pd_command_and_is_saved(tmp_path):
    import numpy as np

    env = AgileEyeBatchEnv(3, seed=0, preview=4)
    obs = env.reset(seed=3)
    m = MASAC(env, seed=1, actor_prior="pd", prior_gains=(30.0, 0.5), hidden=(32, 32))
    a, _ = m.predict(obs, deterministic=True)
    theta, speed, ref_next = obs[..., 0], obs[..., 1], obs[..., 2]
    pd = (30.0 * (ref_next - theta) - 0.5 * speed) / env.action_scale
    assert np.abs(pd).max() > 0.01  # the check below has something to see
    # the networks start near zero: the untrained policy is the squashed PD command
    np.testing.assert_allclose(a[..., 0], np.tanh(pd), atol=5e-3)
    plain, _ = MASAC(env, seed=1, hidden=(32, 32)).predict(obs, deterministic=True)
    assert np.abs(plain[..., 0] - np.tanh(pd)).max() > 0.05
    # the single agent's prior drives its three motors alike
    single_env = AgileEyeBatchEnv(3, seed=0, agents="single")
    sobs = single_env.reset(seed=3)
    s, _ = SAC(single_env, seed=1, actor_prior="pd", hidden=(32, 32)).predict(sobs, deterministic=True)
    k = single_env.legs_per_agent
    spd = 20.0 * (sobs[..., 2 * k : 3 * k] - sobs[..., :k]) - 0.2 * sobs[..., k : 2 * k]
    np.testing.assert_allclose(s, np.tanh(spd / single_env.action_scale), atol=5e-3)
    m.save(tmp_path / "m.pt")
    again = MASAC.load(tmp_path / "m.pt")
    np.testing.assert_array_equal(again.predict(obs, deterministic=True)[0], a)


def test_the_filtered_pd_prior_reads_a_quadratic_fit_of_the_samples_the_agent_sees(tmp_path):
    import numpy as np
    from masac.controllers.reference_filter import fit_weights

    env = AgileEyeBatchEnv(3, seed=0, preview=4, history=5)
    obs = env.reset(seed=3)
    for _ in range(8):  # past the episode's first instant, so the history holds distinct samples
        obs, *_ = env.step(np.zeros((3, 3, 1)))
    m = MASAC(env, seed=1, actor_prior="pd-filtered", prior_gains=(30.0, 0.5), hidden=(32, 32))
    a, _ = m.predict(obs, deterministic=True)
    offsets = np.asarray(env.reference_offsets)
    assert list(offsets) == [1, 2, 3, 4, 0, -1, -2, -3, -4]
    refs = obs[..., 2 : 2 + len(offsets)]  # per agent: its motor's reference samples
    w = fit_weights(offsets - 1)[0]
    # the weights reproduce a quadratic exactly at t_k+1 and average noise (gain < 1)
    np.testing.assert_allclose(w @ (0.3 + 0.2 * (offsets - 1) - 0.05 * (offsets - 1.0) ** 2), 0.3, atol=1e-12)
    assert np.linalg.norm(w) < 0.6
    # with the preview of 10 and a history of 10 the noise gain is 0.34 (docs/learners.md)
    assert round(float(np.linalg.norm(fit_weights(np.r_[1:11, 0:-10:-1] - 1)[0])), 2) == 0.34
    theta, speed = obs[..., 0], obs[..., 1]
    pd = (30.0 * (refs @ w - theta) - 0.5 * speed) / env.action_scale
    np.testing.assert_allclose(a[..., 0], np.tanh(pd), atol=5e-3)
    plain, _ = MASAC(env, seed=1, actor_prior="pd", prior_gains=(30.0, 0.5), hidden=(32, 32)).predict(obs)
    assert np.abs(plain[..., 0] - a[..., 0]).max() > 1e-3  # a different reference than the first sample
    m.save(tmp_path / "m.pt")
    np.testing.assert_array_equal(MASAC.load(tmp_path / "m.pt").predict(obs, deterministic=True)[0], a)
    with pytest.raises(InvalidValueError, match="actor_prior: 'pd-filtered' .* at least 3"):
        MASAC(AgileEyeBatchEnv(1, preview=2), actor_prior="pd-filtered")


@pytest.mark.parametrize(
    "kw, said",
    [
        (dict(actor_prior="pid"), "actor_prior"),
        (dict(actor_prior="pd", prior_gains=(1.0,)), "prior_gains"),
        (dict(actor_prior="pd", prior_gains=(1.0, -2.0)), "prior_gains"),
        (dict(critic_layer_norm="yes"), "critic_layer_norm"),
        (dict(critic_layer_norm=1), "critic_layer_norm"),
    ],
)
def test_a_bad_actor_prior_or_critic_option_is_named(kw, said):
    with pytest.raises(InvalidValueError, match=said):
        MASAC(AgileEyeBatchEnv(1), **kw)
    with pytest.raises(InvalidValueError, match="actor_prior"):
        MASAC(AgileEyeBatchEnv(1, control_mode="velocity"), actor_prior="pd")
