"""The fused native network passes (``precision="bf16-fused"``): the same functions and
gradients as float32 networks within bfloat16 rounding, both kernels alike, and a learner on
them reproducible, resumable and close to the float32 one."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from masac import _native
from masac.agents import MASAC
from masac.agents.native_mlp import FUSED, native_kernel, native_kernels
from masac.agents.networks import EnsembleMLP, SquashedGaussianActors
from masac.envs import AgileEyeBatchEnv
from masac.errors import InvalidValueError, ShapeError

from tests.test_learner_update import _mlp, _state, _train, _warm


def _close(got, want, rel):
    scale = want.abs().max().item()
    assert (got - want).abs().max().item() <= rel * scale, ((got - want).abs().max().item(), scale)


@pytest.mark.parametrize(
    ("inputs", "layer_norm"), [(None, False), (2, False), (4, False), (None, True), (2, True)]
)
def test_fused_passes_are_as_close_to_float32_as_torch_bfloat16_is(inputs, layer_norm):
    g = torch.Generator().manual_seed(3)
    net = EnsembleMLP(4, 13, (48, 40), 3, generator=g, layer_norm=layer_norm)
    # one input for all four members, one per pair (member m reads input m % 2), or one each
    x = torch.randn((37, 13) if inputs is None else (inputs, 37, 13), generator=g, requires_grad=True)
    dy = torch.randn(4, 37, 3, generator=g)

    def outputs_and_grads(compute):
        x.grad = None
        net.zero_grad()
        xs = x if inputs in (None, 4) else x.repeat(2, 1, 1)  # what torch's networks read
        if compute == "reference":  # float32: a plain loop, or torch's layer-normalised network
            out = net(xs) if layer_norm else _mlp(net._linears, xs)
        else:
            out = net(x if compute == FUSED else xs, compute)
        (out * dy).sum().backward()
        return [out.detach(), x.grad.clone()] + [p.grad.clone() for p in net.parameters()]

    want = outputs_and_grads("reference")  # float32
    fused = outputs_and_grads(FUSED)
    torch_bf16 = outputs_and_grads(torch.bfloat16)
    for got, bf, ref in zip(fused, torch_bf16, want, strict=True):
        assert got.shape == ref.shape
        err, err_bf16 = (got - ref).abs().max().item(), (bf - ref).abs().max().item()
        # the same rounding of the operands as torch's bfloat16 path, fewer roundings of sums:
        # errors of the same size (either may be the larger where a sum cancels; a wrong pass
        # would be off by the values' own scale)
        assert err <= 2 * err_bf16 + 1e-6 * ref.abs().max().item(), (err, err_bf16)
    _close(fused[0], want[0], 1e-2)
    assert not torch.equal(fused[0], want[0])  # and they are not float32: the rounding shows


def test_detached_weights_get_no_gradient_and_the_input_still_does():
    g = torch.Generator().manual_seed(4)
    net = EnsembleMLP(2, 6, (32,), 1, generator=g)
    x = torch.randn(2, 16, 6, generator=g, requires_grad=True)
    net(x, FUSED, detach=True).sum().backward()
    assert all(p.grad is None for p in net.parameters())
    assert x.grad is not None and x.grad.abs().sum() > 0


def test_the_actor_runs_body_and_head_as_one_fused_network():
    g = torch.Generator().manual_seed(5)
    actor = SquashedGaussianActors(3, 10, 1, (64, 64), generator=g)
    s = torch.randn(3, 20, 10, generator=g)
    noise = torch.randn(3, 20, 1, generator=g)
    a, logp = actor(s, noise=noise, compute_dtype=FUSED)
    a32, logp32 = actor(s, noise=noise)
    _close(a, a32, 2e-2)
    _close(logp, logp32, 2e-2)


def _runnable(kernel: str) -> None:
    """Skips the test, saying why, where this CPU cannot run ``kernel``."""
    if kernel not in native_kernels():
        pytest.skip(f"this CPU or OS cannot run the {kernel!r} kernel (it runs {native_kernels()})")


def _passes(kernel: str) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    dims = [7, 64, 32, 2]
    w = [rng.normal(size=(3, dims[i], dims[i + 1])).astype(np.float32) * 0.3 for i in range(3)]
    b = [rng.normal(size=(3, 1, dims[i + 1])).astype(np.float32) * 0.1 for i in range(3)]
    x = rng.normal(size=(3, 40, 7)).astype(np.float32)
    dy = rng.normal(size=(3, 40, 2)).astype(np.float32)
    ws = _native.EnsembleMlpWorkspace(3, 40, dims, kernel=kernel)
    assert ws.kernel == kernel
    out = np.empty((3, 40, 2), np.float32)
    ws.forward(x, w, b, out, 3, True, True)
    gx = np.empty_like(x)
    gw, gb = [np.empty_like(a) for a in w], [np.empty_like(a) for a in b]
    ws.backward(dy, gx, gw, gb)
    return [out, gx, *gw, *gb]


@pytest.mark.parametrize("kernel", ["amx", "avx512-bf16", "avx512", "avx2"])
def test_every_native_kernel_computes_the_portable_kernels_passes(kernel):
    _runnable(kernel)
    want = _passes("portable")
    for got, ref in zip(_passes(kernel), want, strict=True):
        if kernel == "amx":  # the tiles sum pairs in an order of their own
            np.testing.assert_allclose(got, ref, rtol=1e-3, atol=1e-3 * np.abs(ref).max())
        else:  # one chain of fused multiply-adds per entry at every vector width: the same bits
            np.testing.assert_array_equal(got, ref)  # (VDPBF16PS: as measured on a Zen 5)


def test_the_kernel_is_forced_by_name_in_masac_simd(monkeypatch):
    monkeypatch.setenv("MASAC_SIMD", "portable")
    assert native_kernel() == "portable"
    assert _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1]).kernel == "portable"
    monkeypatch.setenv("MASAC_SIMD", "sse9")
    with pytest.raises(
        InvalidValueError, match="MASAC_SIMD: expected 'amx', 'avx512-bf16', 'avx512', 'avx2' or 'portable'"
    ):
        native_kernel()
    monkeypatch.delenv("MASAC_SIMD")
    assert native_kernel() == native_kernels()[0]
    assert native_kernels()[-1] == "portable"


def test_a_kernel_this_cpu_cannot_run_is_a_clear_error(monkeypatch):
    missing = [k for k in ("amx", "avx512-bf16", "avx512", "avx2") if k not in native_kernels()]
    if not missing:
        pytest.skip("this CPU runs every kernel")
    with pytest.raises(InvalidValueError, match=f"kernel: '{missing[0]}' asked for, but "):
        _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1], kernel=missing[0])
    monkeypatch.setenv("MASAC_SIMD", missing[0])
    with pytest.raises(InvalidValueError, match=f"MASAC_SIMD: '{missing[0]}' asked for"):
        native_kernel()


def test_bad_arrays_and_a_second_backward_are_clear_errors():
    ws = _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1])
    w = [np.zeros((1, 2, 32), np.float32), np.zeros((1, 32, 1), np.float32)]
    b = [np.zeros((1, 1, 32), np.float32), np.zeros((1, 1, 1), np.float32)]
    out = np.empty((1, 4, 1), np.float32)
    with pytest.raises(ShapeError, match="x: expected 8 values"):
        ws.forward(np.zeros((1, 3, 2), np.float32), w, b, out, 1, False, False)
    with pytest.raises(ShapeError, match=r"weights\[1\]"):
        ws.forward(np.zeros((1, 4, 2), np.float32), [w[0], w[0]], b, out, 1, False, False)
    with pytest.raises(ShapeError, match="backward: no forward pass kept"):
        ws.backward(np.zeros((1, 4, 1), np.float32))
    with pytest.raises(
        InvalidValueError, match="kernel: expected 'amx', 'avx512-bf16', 'avx512', 'avx2' or 'portable'"
    ):
        _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1], kernel="gpu")
    with pytest.raises(ShapeError, match="dims"):
        _native.EnsembleMlpWorkspace(1, 4, [2, 1])
    net = EnsembleMLP(1, 2, (32,), 1)
    y = net(torch.zeros(1, 4, 2), FUSED).sum()
    y.backward(retain_graph=True)
    with pytest.raises(RuntimeError, match="twice"):
        y.backward()


def test_fused_learner_is_reproducible_and_stays_near_the_float32_one():
    a, b = _train(precision="bf16-fused"), _train(precision="bf16-fused")
    for x, y in zip(_state(a), _state(b), strict=True):
        assert torch.equal(x, y)
    assert all(t.dtype == torch.float32 for t in _state(a))
    f, start = _train(precision="fp32"), _warm(precision="fp32")
    assert not all(torch.equal(x, y) for x, y in zip(_state(a), _state(f), strict=True))
    moved = max((x - y).abs().max() for x, y in zip(_state(f), _state(start), strict=True))
    apart = max((x - y).abs().max() for x, y in zip(_state(a), _state(f), strict=True))
    assert apart < 0.25 * moved, (apart, moved)


def test_fused_learner_resumes_bit_for_bit(tmp_path):
    whole, half = _warm(precision="bf16-fused"), _warm(precision="bf16-fused")
    whole.learn(200, reset_num_timesteps=False, log_interval=50)
    half.learn(100, reset_num_timesteps=False, log_interval=50)
    resumed = MASAC.load(half.save(tmp_path / "m.pt", include_buffer=True))
    assert resumed.config.precision == "bf16-fused"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resumed.learn(100, reset_num_timesteps=False, log_interval=50)
    for x, y in zip(_state(whole), _state(resumed), strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize(
    ("option", "said"),
    [
        ("crossq", "crossq=False"),
        ("compile", "compile=False"),
    ],
)
def test_fused_precision_refuses_what_it_cannot_run(option, said):
    with pytest.raises(InvalidValueError, match=f"precision: 'bf16-fused'.*{said}"):
        MASAC(AgileEyeBatchEnv(1), precision="bf16-fused", **{option: True})


def test_fused_precision_refuses_a_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    with pytest.raises(InvalidValueError, match="precision: 'bf16-fused' runs on the CPU only"):
        MASAC(AgileEyeBatchEnv(1), precision="bf16-fused", device="cuda")


def _optimiser_states(m: MASAC) -> list[torch.Tensor]:
    out = []
    for opt in (m.actor_opt, m.critic_opt, m.alpha_opt):
        for p in opt.param_groups[0]["params"]:
            st = opt.state.get(p)
            if st and float(st["step"]) > 0:  # an optimiser that has stepped (alpha's may not)
                out += [st["exp_avg"], st["exp_avg_sq"], st["step"]]
    return out


@pytest.mark.parametrize(
    ("agents", "options"),
    [
        ("per_limb", {}),
        ("single", {}),
        ("per_limb", {"actor_prior": "pd", "autotune_alpha": False, "gamma": 0.8}),
        ("per_limb", {"n_step": 3, "hidden": (48, 40), "critic_hidden": (64,)}),
        ("per_limb", {"critic_layer_norm": True, "gamma": 0.9, "actor_prior": "pd"}),
        ("single", {"critic_layer_norm": True}),
    ],
)
def test_native_update_is_the_autograd_update_through_the_same_networks(agents, options):
    # the same networks' passes either way; the losses, the squashing, Adam and the Polyak
    # averaging once in Rust, once in torch: equal up to float32 rounding
    native = _warm(agents, precision="bf16-fused", **options)
    reference = _warm(agents, precision="bf16-fused", **options)
    for _ in range(3):
        got = {k: float(v.mean()) for k, v in native._train_step().items()}
        want = {k: float(v.mean()) for k, v in reference._train_step_torch(reference._batch()).items()}
        assert got == pytest.approx(want, rel=1e-4, abs=1e-6)
    assert native.num_updates == reference.num_updates == 3
    off = total = 0
    for x, y in zip(
        _state(native) + _optimiser_states(native),
        _state(reference) + _optimiser_states(reference),
        strict=True,
    ):
        # a gradient off by one bfloat16 rounding moves a weight by Adam's normalised step: a
        # few such elements are allowed, a wrong formula would move most of them
        torch.testing.assert_close(x, y, rtol=1e-4, atol=2e-5)
        off += int(((x - y).abs() > 2e-6 + 1e-4 * y.abs()).sum())
        total += x.numel()
    assert off < 1e-3 * total, (off, total)
    # and the update did something: the weights moved
    start = _warm(agents, precision="bf16-fused", **options)
    assert max((x - y).abs().max() for x, y in zip(_state(native), _state(start), strict=True)) > 1e-4


def test_a_fused_learner_acts_in_float32_as_its_exported_policy(tmp_path):
    from masac.workflow.export import export_policy, load_policy

    m = _train(precision="bf16-fused")
    obs = np.random.default_rng(0).normal(size=(64, m.n, m.obs_dim)).astype(np.float32)
    actions, _ = m.predict(obs, deterministic=True)
    want, _ = m.actor(m._inputs(obs), deterministic=True)  # float32 torch networks
    np.testing.assert_array_equal(actions, want.transpose(0, 1).detach().numpy().astype(np.float64))
    policy = load_policy(export_policy(m, tmp_path / "policy.pt2", "pt2"))
    np.testing.assert_allclose(policy(obs)[0], actions, atol=1e-5, rtol=0)


def test_auto_precision_is_the_fused_one_where_a_native_kernel_runs_and_float32_elsewhere(monkeypatch):
    import masac.agents.precision as precision_module

    env = AgileEyeBatchEnv(1)
    assert MASAC(env).config.precision == "auto"
    native = native_kernel() != "portable"  # AMX, AVX-512 or AVX2
    assert MASAC(env).precision == ("bf16-fused" if native else "fp32")
    assert MASAC(env).kernel == (native_kernel() if native else None)
    assert MASAC(env, critic_layer_norm=True).precision == ("bf16-fused" if native else "fp32")
    assert MASAC(env, crossq=True).precision == "fp32"
    assert MASAC(env, precision="fp32").precision == "fp32"
    assert MASAC(env, precision="fp32").kernel is None
    monkeypatch.setattr(precision_module, "native_kernel", lambda: "portable")
    assert MASAC(env).precision == "fp32"


def _native_steps(monkeypatch, kernel: str, steps: int = 3, **options) -> MASAC:
    monkeypatch.setenv("MASAC_SIMD", kernel)
    m = _warm(precision="bf16-fused", **options)
    for _ in range(steps):
        m._train_step()
    assert m.kernel == kernel and m._native().kernel == kernel
    monkeypatch.delenv("MASAC_SIMD")
    return m


@pytest.mark.parametrize("kernel", ["avx512-bf16", "avx512", "avx2", "portable"])
@pytest.mark.parametrize("options", [{}, {"critic_layer_norm": True, "actor_prior": "pd"}])
def test_every_kernel_runs_the_autograd_update_and_the_fma_kernels_agree_bit_for_bit(
    monkeypatch, kernel, options
):
    _runnable(kernel)
    native = _native_steps(monkeypatch, kernel, **options)
    monkeypatch.setenv("MASAC_SIMD", kernel)
    reference = _warm(precision="bf16-fused", **options)
    for _ in range(3):
        reference._train_step_torch(reference._batch())
    monkeypatch.delenv("MASAC_SIMD")
    for x, y in zip(_state(native), _state(reference), strict=True):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=2e-5)
    if kernel != "portable":
        portable = _native_steps(monkeypatch, "portable", **options)
        for x, y in zip(_state(native), _state(portable), strict=True):
            assert torch.equal(x, y)


def test_the_native_update_gives_the_same_bits_on_any_number_of_threads(monkeypatch):
    threads = torch.get_num_threads()
    kernel = native_kernels()[0]
    one = _native_steps(monkeypatch, kernel, torch_threads=1)
    two = _native_steps(monkeypatch, kernel, torch_threads=2)
    three = _native_steps(monkeypatch, kernel, torch_threads=3)
    assert (one._native().threads, two._native().threads, three._native().threads) == (1, 2, 3)
    for x, y, z in zip(_state(one), _state(two), _state(three), strict=True):
        assert torch.equal(x, y) and torch.equal(x, z)
    assert torch.get_num_threads() == threads  # the caller's setting untouched


def test_on_the_native_path_torch_runs_on_one_thread_and_the_update_on_torch_threads(monkeypatch):
    # torch's idle threads spin on the cores the native update needs: on the native path the
    # learner's threads are the update's, torch keeps one, and the caller's setting comes back
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen = []
        monkeypatch.setenv("MASAC_SIMD", native_kernels()[0])
        m = _warm(precision="bf16-fused", torch_threads=2)
        step = m._train_step_native
        monkeypatch.setattr(
            m, "_train_step_native", lambda b: (seen.append(torch.get_num_threads()), step(b))[1]
        )
        m.learn(20, reset_num_timesteps=False)
        m.train_step()
        assert m._native().threads == 2
        assert seen and set(seen) == {1}
        assert torch.get_num_threads() == 2
        # the torch path keeps torch on torch_threads
        t = _warm(precision="fp32", torch_threads=2)
        inside = []
        t.learn(
            20,
            reset_num_timesteps=False,
            log_interval=10,
            callback=lambda model: inside.append(torch.get_num_threads()),
        )
        assert inside and set(inside) == {2}
    finally:
        torch.set_num_threads(before)


def test_a_model_keeps_its_precision_and_kernel_and_warns_where_they_cannot_run(tmp_path, monkeypatch):
    import masac.agents.precision as precision_module

    m = _train(precision="auto")
    if m.kernel is None:
        pytest.skip("no native kernel but the portable one runs here: auto is float32")
    path = m.save(tmp_path / "m.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same = MASAC.load(path)
    assert (same.precision, same.kernel) == (m.precision, m.kernel)
    # a host without this kernel: the learner goes on, on its own, and says so
    state = torch.load(path, weights_only=True)
    state["arithmetic"]["kernel"] = "avx512"
    torch.save(state, tmp_path / "avx512.pt")
    monkeypatch.setattr(precision_module, "native_kernels", lambda: ["avx2", "portable"])
    monkeypatch.setattr(precision_module, "native_kernel", lambda: "avx2")
    said = "trained in precision 'bf16-fused' on the 'avx512' kernel, which this host cannot run; "
    # another FMA kernel: the same bits, and strict accepts it
    with pytest.warns(UserWarning, match=said + ".*on the 'avx2' kernel, the same arithmetic"):
        assert MASAC.load(tmp_path / "avx512.pt", strict=True).kernel == "avx2"
    # a model trained on AMX tiles, loaded here: other sums, said, or refused with strict
    state["arithmetic"]["kernel"] = "amx"
    torch.save(state, tmp_path / "amx.pt")
    monkeypatch.setattr(
        precision_module, "native_kernels", lambda: [k for k in native_kernels() if k != "amx"]
    )
    monkeypatch.setattr(precision_module, "native_kernel", lambda: "avx2")
    with pytest.warns(UserWarning, match="on the 'amx' kernel.*on the 'avx2' kernel, no longer bit for bit"):
        assert MASAC.load(tmp_path / "amx.pt").kernel == "avx2"
    with pytest.raises(InvalidValueError, match="strict: .*'amx' kernel.*no longer bit for bit"):
        MASAC.load(tmp_path / "amx.pt", strict=True)
    # a model trained in float32 by auto (no native kernel there) stays float32 here
    monkeypatch.setattr(precision_module, "native_kernel", lambda: "portable")
    f32 = _train(precision="auto")
    assert (f32.precision, f32.kernel) == ("fp32", None)
    path32 = f32.save(tmp_path / "f32.pt")
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert MASAC.load(path32).precision == "fp32"
    assert MASAC(AgileEyeBatchEnv(1)).precision == "bf16-fused"


def _tiny_run(**learner):
    """A 60-step MASAC run configuration (checkpoints every 30 steps), ``learner`` on top."""
    from masac.workflow.config import RunConfig

    return RunConfig.from_dict(
        {
            "training": {
                "algo": "masac",
                "steps": 60,
                "envs": 2,
                "log_interval": 30,
                "eval_interval": 0,
                "checkpoint_interval": 30,
                "tensorboard": False,
            },
            "learner": {
                "hidden": [32, 32],
                "batch_size": 32,
                "learning_starts": 40,
                "buffer_size": 2_000,
                **learner,
            },
            "env": {"episode_steps": 40},
        }
    )


def test_a_run_records_the_precision_kernel_and_cpu_its_updates_ran_on(tmp_path):
    from masac.machine import cpu_info
    from masac.workflow import run_status, train

    model = train(_tiny_run(), tmp_path)
    status = run_status(tmp_path)
    assert (status["precision"], status["kernel"]) == (model.precision, model.kernel)
    assert status["cpu"] == cpu_info().label() and cpu_info().name in status["cpu"]
    assert model.kernel == (native_kernel() if model.precision == "bf16-fused" else None)
    saved = torch.load(tmp_path / status["checkpoint"] / "model.pt", weights_only=True)
    assert saved["arithmetic"] == {"precision": model.precision, "kernel": model.kernel}


def test_strict_refuses_a_run_or_model_of_another_arithmetic_at_the_api_and_the_command_line(
    tmp_path, monkeypatch, capsys
):
    import masac.agents.precision as precision_module
    from masac import cli
    from masac.workflow import resume, run_status, train

    config = _tiny_run(precision="bf16-fused")
    run_dir = tmp_path / "run"
    train(config, run_dir)
    checkpoint = run_dir / run_status(run_dir)["checkpoint"]
    state = torch.load(checkpoint / "model.pt", weights_only=True)
    state["arithmetic"]["kernel"] = "amx"  # as if trained on AMX tiles
    torch.save(state, checkpoint / "model.pt")
    torch.save(state, tmp_path / "amx.pt")
    monkeypatch.setattr(precision_module, "native_kernels", lambda: ["avx2", "portable"])
    monkeypatch.setattr(precision_module, "native_kernel", lambda: "avx2")
    with pytest.raises(InvalidValueError, match="^strict: .*'amx' kernel"):
        resume(run_dir, checkpoint=checkpoint, strict=True)
    # the command line: evaluate refuses with --strict, evaluates with a warning without it
    args = ["evaluate", str(tmp_path / "amx.pt"), "--no-baselines", "--episodes", "1", "--strict"]
    with pytest.raises(SystemExit) as exit_:
        cli.main(args)
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "argument models" in line and "'amx' kernel" in line
    with pytest.warns(UserWarning, match="'amx' kernel.*no longer bit for bit"):
        assert cli.main(args[:-1]) == 0
    capsys.readouterr()
    # --strict means something only where a run is loaded
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "masac", "--strict", "--out", str(tmp_path / "new")])
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "argument --strict" in line and "--resume" in line
