"""The fused native network passes (``precision="bf16-fused"`` and ``"fp32-fused"``): the same
functions and gradients as float32 networks within bfloat16 rounding (within float32 rounding
with float32 operands), the kernels alike, and a learner on them reproducible, resumable and
close to the float32 one."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from masac import _native
from masac.agents import MASAC
from masac.agents.native_mlp import FUSED_OPERANDS, native_kernel, native_kernels
from masac.agents.networks import EnsembleMLP, SquashedGaussianActors
from masac.envs import AgileEyeBatchEnv
from masac.errors import InvalidValueError, ShapeError

from tests.test_learner_update import _mlp, _state, _train, _warm

BF16, FP32 = "bf16-fused", "fp32-fused"
#: the fused precisions
FUSED = (BF16, FP32)
#: the kernels whose products are float32 FMA chains in one order
FMA = {"avx512", "avx2", "portable"}
#: the kernel float32 operands run on where bfloat16 ones would run on these (the native rule)
FP32_KERNEL = {"amx": "avx512", "avx512-bf16": "avx512"}
#: every kernel, the fastest first
KERNELS = ["amx", "avx512-bf16", "avx512", "avx2", "portable"]
#: what ``"auto"`` runs on the CPU, by the native kernel of bfloat16 operands there
AUTO = {"amx": BF16, "avx512-bf16": BF16, "avx512": BF16, "avx2": BF16, "portable": "fp32"}


def _pretend(monkeypatch, kernels: list[str]) -> None:
    """Makes :mod:`masac.agents.precision` see a host that runs the bfloat16 kernels
    ``kernels`` (the fastest first), and the float32 ones they give by the native rule."""
    import masac.agents.precision as precision_module

    def of(operands: str = "bf16") -> list[str]:
        if operands == "bf16":
            return list(kernels)
        return list(dict.fromkeys(FP32_KERNEL.get(k, k) for k in kernels))

    monkeypatch.setattr(precision_module, "native_kernels", of)
    monkeypatch.setattr(precision_module, "native_kernel", lambda operands="bf16": of(operands)[0])


def _close(got, want, rel):
    scale = want.abs().max().item()
    assert (got - want).abs().max().item() <= rel * scale, ((got - want).abs().max().item(), scale)


#: one input for all four members, one per pair (member m reads input m % 2), or one each;
#: with and without layer norm
SHAPES = [(None, False), (2, False), (4, False), (None, True), (2, True)]


def _problem(inputs, layer_norm):
    """A 4-member network, its input and an upstream gradient."""
    g = torch.Generator().manual_seed(3)
    net = EnsembleMLP(4, 13, (48, 40), 3, generator=g, layer_norm=layer_norm)
    x = torch.randn((37, 13) if inputs is None else (inputs, 37, 13), generator=g, requires_grad=True)
    dy = torch.randn(4, 37, 3, generator=g)
    return net, x, dy


def _outputs_and_grads(net, x, dy, compute) -> list[torch.Tensor]:
    """The output and the gradients of ``x`` and of every parameter, in ``compute``
    (``"reference"``: float32, a plain loop, or torch's layer-normalised network)."""
    x.grad = None
    net.zero_grad()
    xs = x if x.dim() == 2 or x.shape[0] == 4 else x.repeat(2, 1, 1)  # what torch's networks read
    if compute == "reference":
        out = net(xs) if net.layer_norm else _mlp(net._linears, xs)
    else:
        out = net(x if compute in FUSED else xs, compute)
    (out * dy).sum().backward()
    return [out.detach(), x.grad.clone()] + [p.grad.clone() for p in net.parameters()]


@pytest.mark.parametrize(("inputs", "layer_norm"), SHAPES)
def test_fused_passes_are_as_close_to_float32_as_torch_bfloat16_is(inputs, layer_norm):
    net, x, dy = _problem(inputs, layer_norm)
    want = _outputs_and_grads(net, x, dy, "reference")  # float32
    fused = _outputs_and_grads(net, x, dy, BF16)
    torch_bf16 = _outputs_and_grads(net, x, dy, torch.bfloat16)
    for got, bf, ref in zip(fused, torch_bf16, want, strict=True):
        assert got.shape == ref.shape
        err, err_bf16 = (got - ref).abs().max().item(), (bf - ref).abs().max().item()
        # the same rounding of the operands as torch's bfloat16 path, fewer roundings of sums:
        # errors of the same size (either may be the larger where a sum cancels; a wrong pass
        # would be off by the values' own scale)
        assert err <= 2 * err_bf16 + 1e-6 * ref.abs().max().item(), (err, err_bf16)
    _close(fused[0], want[0], 1e-2)
    assert not torch.equal(fused[0], want[0])  # and they are not float32: the rounding shows


#: float32 operands: torch's float32 products summed in another order. Every entry is a sum
#: of at most 48 products (37 for a weight's gradient), each rounded once; float32's unit
#: roundoff 6e-8 times 48 bounds a sum's error by 3e-6 of the sum of its terms' sizes, and
#: three layers chain a few such errors. 1e-5 of an entry, or of its tensor's largest entry
#: where it cancels, leaves room (measured: below 3e-7); bfloat16 operands (roundoff 2^-9 =
#: 2e-3) miss it by 2e-3 to 0.5, a hundredfold at least
FP32_RTOL, FP32_ATOL = 1e-5, 1e-5


@pytest.mark.parametrize(("inputs", "layer_norm"), SHAPES)
def test_float32_operands_give_torch_float32s_passes_to_float32_rounding(inputs, layer_norm):
    net, x, dy = _problem(inputs, layer_norm)
    want = _outputs_and_grads(net, x, dy, "reference")
    fp32 = _outputs_and_grads(net, x, dy, FP32)
    bf16 = _outputs_and_grads(net, x, dy, BF16)  # the same network, buffers of other operands
    for i, (got, bf, ref) in enumerate(zip(fp32, bf16, want, strict=True)):
        scale = ref.abs().max().item()
        torch.testing.assert_close(got, ref, rtol=FP32_RTOL, atol=FP32_ATOL * scale)
        # the test tells the operands apart: bfloat16's fail it tenfold loosened, in every
        # tensor but the output bias's gradient (the upstream gradient summed, whatever the
        # operands)
        if i < len(want) - 1:
            assert not torch.allclose(bf, ref, rtol=10 * FP32_RTOL, atol=10 * FP32_ATOL * scale), i
    assert {k[0] for k in net._workspaces._free} == {"bf16", "fp32"}


@pytest.mark.parametrize("precision", FUSED)
def test_detached_weights_get_no_gradient_and_the_input_still_does(precision):
    g = torch.Generator().manual_seed(4)
    net = EnsembleMLP(2, 6, (32,), 1, generator=g)
    x = torch.randn(2, 16, 6, generator=g, requires_grad=True)
    net(x, precision, detach=True).sum().backward()
    assert all(p.grad is None for p in net.parameters())
    assert x.grad is not None and x.grad.abs().sum() > 0


@pytest.mark.parametrize(("precision", "rel"), [(BF16, 2e-2), (FP32, 1e-5)])
def test_the_actor_runs_body_and_head_as_one_fused_network(precision, rel):
    g = torch.Generator().manual_seed(5)
    actor = SquashedGaussianActors(3, 10, 1, (64, 64), generator=g)
    s = torch.randn(3, 20, 10, generator=g)
    noise = torch.randn(3, 20, 1, generator=g)
    a, logp = actor(s, noise=noise, compute_dtype=precision)
    a32, logp32 = actor(s, noise=noise)
    _close(a, a32, rel)
    _close(logp, logp32, rel)


def _runnable(kernel: str, operands: str = "bf16") -> None:
    """Skips the test, saying why, where this CPU cannot run ``kernel`` (for ``operands``)."""
    if kernel not in native_kernels(operands):
        pytest.skip(
            f"this CPU or OS cannot run the {kernel!r} kernel for {operands} operands "
            f"(it runs {native_kernels(operands)})"
        )


def _passes(kernel: str, operands: str = "bf16") -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    dims = [7, 64, 32, 2]
    w = [rng.normal(size=(3, dims[i], dims[i + 1])).astype(np.float32) * 0.3 for i in range(3)]
    b = [rng.normal(size=(3, 1, dims[i + 1])).astype(np.float32) * 0.1 for i in range(3)]
    x = rng.normal(size=(3, 40, 7)).astype(np.float32)
    dy = rng.normal(size=(3, 40, 2)).astype(np.float32)
    ws = _native.EnsembleMlpWorkspace(3, 40, dims, kernel=kernel, operands=operands)
    # float32 operands have no bfloat16 products: AMX and AVX512-BF16 become AVX-512's FMAs
    assert (ws.kernel, ws.operands) == (
        kernel if operands == "bf16" else FP32_KERNEL.get(kernel, kernel),
        operands,
    )
    out = np.empty((3, 40, 2), np.float32)
    ws.forward(x, w, b, out, 3, True, True)
    gx = np.empty_like(x)
    gw, gb = [np.empty_like(a) for a in w], [np.empty_like(a) for a in b]
    ws.backward(dy, gx, gw, gb)
    return [out, gx, *gw, *gb]


@pytest.mark.parametrize("operands", ["bf16", "fp32"])
@pytest.mark.parametrize("kernel", ["amx", "avx512-bf16", "avx512", "avx2"])
def test_every_native_kernel_computes_the_portable_kernels_passes(kernel, operands):
    _runnable(kernel)  # a kernel asked for by a bfloat16 name, whatever the operands
    want = _passes("portable", operands)
    for got, ref in zip(_passes(kernel, operands), want, strict=True):
        if kernel == "amx" and operands == "bf16":  # the tiles sum pairs in an order of their own
            np.testing.assert_allclose(got, ref, rtol=1e-3, atol=1e-3 * np.abs(ref).max())
        else:  # one chain of fused multiply-adds per entry at every vector width: the same bits
            np.testing.assert_array_equal(got, ref)  # (VDPBF16PS: as measured on a Zen 5)


def test_the_operands_are_checked_kept_and_change_the_passes():
    assert _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1]).operands == "bf16"  # the default
    assert _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1], operands="fp32").operands == "fp32"
    with pytest.raises(InvalidValueError, match="operands"):
        _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1], operands="fp16")
    bf16, fp32 = _passes("portable", "bf16"), _passes("portable", "fp32")
    # every output and gradient but the output bias's (the upstream gradient summed)
    assert not any(np.array_equal(a, b) for a, b in zip(bf16[:-1], fp32[:-1], strict=True))
    np.testing.assert_array_equal(bf16[-1], fp32[-1])
    # float32 operands run on the FMA kernels: AVX-512's where bfloat16 ones have AMX or BF16
    assert native_kernels("fp32") == list(dict.fromkeys(FP32_KERNEL.get(k, k) for k in native_kernels()))
    assert set(native_kernels("fp32")) <= FMA and native_kernels("fp32")[-1] == "portable"
    assert native_kernel("fp32") == FP32_KERNEL.get(native_kernel(), native_kernel())
    assert FUSED_OPERANDS == {BF16: "bf16", FP32: "fp32"}


def test_the_kernel_is_forced_by_name_in_masac_simd(monkeypatch):
    monkeypatch.setenv("MASAC_SIMD", "portable")
    assert native_kernel() == native_kernel("fp32") == "portable"
    assert _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1]).kernel == "portable"
    assert _native.EnsembleMlpWorkspace(1, 4, [2, 32, 1], operands="fp32").kernel == "portable"
    monkeypatch.setenv("MASAC_SIMD", "sse9")
    with pytest.raises(
        InvalidValueError, match="MASAC_SIMD: expected 'amx', 'avx512-bf16', 'avx512', 'avx2' or 'portable'"
    ):
        native_kernel()
    monkeypatch.delenv("MASAC_SIMD")
    assert native_kernel() == native_kernels()[0]
    assert native_kernel("fp32") == native_kernels("fp32")[0]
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
    y = net(torch.zeros(1, 4, 2), BF16).sum()
    y.backward(retain_graph=True)
    with pytest.raises(RuntimeError, match="twice"):
        y.backward()


@pytest.mark.parametrize("precision", FUSED)
def test_fused_learner_is_reproducible_and_stays_near_the_float32_one(precision):
    a, b = _train(precision=precision), _train(precision=precision)
    for x, y in zip(_state(a), _state(b), strict=True):
        assert torch.equal(x, y)
    assert all(t.dtype == torch.float32 for t in _state(a))
    f, start = _train(precision="fp32"), _warm(precision="fp32")
    assert not all(torch.equal(x, y) for x, y in zip(_state(a), _state(f), strict=True))
    moved = max((x - y).abs().max() for x, y in zip(_state(f), _state(start), strict=True))
    apart = max((x - y).abs().max() for x, y in zip(_state(a), _state(f), strict=True))
    assert apart < 0.25 * moved, (apart, moved)


@pytest.mark.parametrize("precision", FUSED)
def test_fused_learner_resumes_bit_for_bit(tmp_path, precision):
    whole, half = _warm(precision=precision), _warm(precision=precision)
    whole.learn(200, reset_num_timesteps=False, log_interval=50)
    half.learn(100, reset_num_timesteps=False, log_interval=50)
    path = half.save(tmp_path / "m.pt", include_buffer=True)
    saved = torch.load(path, weights_only=True)["arithmetic"]
    assert saved == {"precision": precision, "kernel": native_kernel(FUSED_OPERANDS[precision])}
    resumed = MASAC.load(path)
    assert (resumed.config.precision, resumed.precision, resumed.kernel) == (precision, *saved.values())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        resumed.learn(100, reset_num_timesteps=False, log_interval=50)
    assert resumed._native().operands == FUSED_OPERANDS[precision]
    for x, y in zip(_state(whole), _state(resumed), strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("precision", FUSED)
@pytest.mark.parametrize(
    ("option", "said"),
    [
        ("crossq", "crossq=False"),
        ("compile", "compile=False"),
    ],
)
def test_fused_precision_refuses_what_it_cannot_run(option, said, precision):
    with pytest.raises(InvalidValueError, match=f"precision: '{precision}'.*{said}"):
        MASAC(AgileEyeBatchEnv(1), precision=precision, **{option: True})


@pytest.mark.parametrize("precision", FUSED)
def test_fused_precision_refuses_a_gpu(monkeypatch, precision):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    with pytest.raises(InvalidValueError, match=f"precision: '{precision}' runs on the CPU only"):
        MASAC(AgileEyeBatchEnv(1), precision=precision, device="cuda")


def _optimiser_states(m: MASAC) -> list[torch.Tensor]:
    out = []
    for opt in (m.actor_opt, m.critic_opt, m.alpha_opt):
        for p in opt.param_groups[0]["params"]:
            st = opt.state.get(p)
            if st and float(st["step"]) > 0:  # an optimiser that has stepped (alpha's may not)
                out += [st["exp_avg"], st["exp_avg_sq"], st["step"]]
    return out


#: how close the native update is to the autograd one through the same networks after three
#: updates, per precision: (rtol, atol) of every parameter and optimiser state. The losses sum
#: in another order in Rust than in torch, and the temperature's gradient (a mean of
#: log-probabilities plus the target entropy) cancels: float32 rounding, measured with float32
#: operands at most 1.3e-5 of an element (the temperature's Adam square) and 4e-7 absolute
#: elsewhere. With bfloat16 operands a gradient off by one bfloat16 rounding moves a weight
#: by Adam's normalised step: the tolerance is wider, and a few elements may be off by more
#: than float32 rounding
UPDATE_TOLERANCE = {BF16: (1e-4, 2e-5), FP32: (3e-5, 1e-6)}


def _states_apart(a: MASAC, b: MASAC, rtol: float, atol: float) -> tuple[int, int]:
    """Elements of the networks' and optimisers' states of ``a`` and ``b`` further apart than
    ``rtol``, ``atol``; elements in all."""
    off = total = 0
    for x, y in zip(_state(a) + _optimiser_states(a), _state(b) + _optimiser_states(b), strict=True):
        off += int(((x - y).abs() > atol + rtol * y.abs()).sum())
        total += x.numel()
    return off, total


@pytest.mark.parametrize("precision", FUSED)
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
def test_native_update_is_the_autograd_update_through_the_same_networks(agents, options, precision):
    # the same networks' passes either way; the losses, the squashing, Adam and the Polyak
    # averaging once in Rust, once in torch: equal up to float32 rounding
    rtol, atol = UPDATE_TOLERANCE[precision]
    native = _warm(agents, precision=precision, **options)
    reference = _warm(agents, precision=precision, **options)
    for _ in range(3):
        got = {k: float(v.mean()) for k, v in native._train_step().items()}
        want = {k: float(v.mean()) for k, v in reference._train_step_torch(reference._batch()).items()}
        assert got == pytest.approx(want, rel=1e-4, abs=1e-6)  # means of cancelling terms
    assert native.num_updates == reference.num_updates == 3
    assert native._native().operands == FUSED_OPERANDS[precision]
    for x, y in zip(
        _state(native) + _optimiser_states(native),
        _state(reference) + _optimiser_states(reference),
        strict=True,
    ):
        torch.testing.assert_close(x, y, rtol=rtol, atol=atol)
    if precision == BF16:  # a few elements off by an Adam step, a wrong formula would move most
        off, total = _states_apart(native, reference, rtol, atol / 10)
        assert off < 1e-3 * total, (off, total)
    # and the update did something: the weights moved
    start = _warm(agents, precision=precision, **options)
    assert max((x - y).abs().max() for x, y in zip(_state(native), _state(start), strict=True)) > 1e-4


@pytest.mark.parametrize("options", [{}, {"critic_layer_norm": True, "actor_prior": "pd", "gamma": 0.8}])
def test_the_native_float32_update_is_torchs_float32_update(options):
    # "fp32-fused" against precision "fp32", torch's own networks and autograd, from the same
    # state on the same batches: every state within float32 rounding after three steps, while
    # bfloat16 operands land further away than that
    rtol, atol = UPDATE_TOLERANCE[FP32]
    torch_fp32 = _warm(precision="fp32", **options)
    native, bf16 = _warm(precision=FP32, **options), _warm(precision=BF16, **options)
    for x, y in zip(_state(native), _state(torch_fp32), strict=True):
        assert torch.equal(x, y)  # the same start
    for _ in range(3):
        for m in (torch_fp32, native, bf16):
            m._train_step()
    assert torch_fp32.precision == "fp32" and native._native().operands == "fp32"
    for x, y in zip(
        _state(native) + _optimiser_states(native),
        _state(torch_fp32) + _optimiser_states(torch_fp32),
        strict=True,
    ):
        torch.testing.assert_close(x, y, rtol=rtol, atol=atol)
    off, total = _states_apart(bf16, torch_fp32, rtol, atol)
    assert off > 0.01 * total, (off, total)


def test_the_float32_update_is_told_apart_from_the_bfloat16_one():
    # the tolerance of the float32 operands' update is tight enough to fail bfloat16 operands
    rtol, atol = UPDATE_TOLERANCE[FP32]
    fp32, bf16 = _warm(precision=FP32), _warm(precision=BF16)
    for _ in range(3):
        fp32._train_step()
        bf16._train_step()
    off, total = _states_apart(bf16, fp32, rtol, atol)
    assert off > 0.05 * total, (off, total)  # a sixth of them, measured


@pytest.mark.parametrize("precision", FUSED)
def test_a_fused_learner_acts_in_float32_as_its_exported_policy(tmp_path, precision):
    from masac.workflow.export import export_policy, load_policy

    m = _train(precision=precision)
    obs = np.random.default_rng(0).normal(size=(64, m.n, m.obs_dim)).astype(np.float32)
    actions, _ = m.predict(obs, deterministic=True)
    want, _ = m.actor(m._inputs(obs), deterministic=True)  # float32 torch networks
    np.testing.assert_array_equal(actions, want.transpose(0, 1).detach().numpy().astype(np.float64))
    policy = load_policy(export_policy(m, tmp_path / "policy.pt2", "pt2"))
    np.testing.assert_allclose(policy(obs)[0], actions, atol=1e-5, rtol=0)


@pytest.mark.parametrize("kernel", KERNELS)
def test_auto_precision_follows_the_native_kernel(monkeypatch, kernel):
    # every native kernel: bfloat16 operands (the fastest update; float32 operands are a
    # choice); the portable loops: torch's float32
    _pretend(monkeypatch, KERNELS[KERNELS.index(kernel) :])
    env = AgileEyeBatchEnv(1)
    m = MASAC(env)
    want = AUTO[kernel]
    assert (m.config.precision, m.precision) == ("auto", want)
    assert m.kernel == (None if want == "fp32" else kernel)
    assert MASAC(env, critic_layer_norm=True).precision == want
    assert MASAC(env, crossq=True).precision == MASAC(env, compile=True).precision == "fp32"
    # a precision asked for is kept, on the kernel of its operands
    assert MASAC(env, precision=BF16).kernel == kernel
    assert MASAC(env, precision=FP32).kernel == FP32_KERNEL.get(kernel, kernel)
    assert MASAC(env, precision="fp32").kernel is None


def test_auto_precision_here_follows_this_cpus_kernel():
    m = MASAC(AgileEyeBatchEnv(1))
    assert m.precision == AUTO[native_kernel()]
    assert m.kernel == (native_kernel(FUSED_OPERANDS[m.precision]) if m.precision in FUSED else None)


def _native_steps(monkeypatch, kernel: str, steps: int = 3, precision: str = BF16, **options) -> MASAC:
    monkeypatch.setenv("MASAC_SIMD", kernel)
    m = _warm(precision=precision, **options)
    for _ in range(steps):
        m._train_step()
    assert m.kernel == kernel and m._native().kernel == kernel
    assert m._native().operands == FUSED_OPERANDS[precision]
    monkeypatch.delenv("MASAC_SIMD")
    return m


@pytest.mark.parametrize(
    ("precision", "kernel"),
    [(BF16, k) for k in ("avx512-bf16", "avx512", "avx2", "portable")]
    + [(FP32, k) for k in ("avx512", "avx2", "portable")],
)
@pytest.mark.parametrize("options", [{}, {"critic_layer_norm": True, "actor_prior": "pd"}])
def test_every_kernel_runs_the_autograd_update_and_the_fma_kernels_agree_bit_for_bit(
    monkeypatch, precision, kernel, options
):
    operands = FUSED_OPERANDS[precision]
    _runnable(kernel, operands)
    rtol, atol = UPDATE_TOLERANCE[precision]
    native = _native_steps(monkeypatch, kernel, precision=precision, **options)
    monkeypatch.setenv("MASAC_SIMD", kernel)
    reference = _warm(precision=precision, **options)
    for _ in range(3):
        reference._train_step_torch(reference._batch())
    monkeypatch.delenv("MASAC_SIMD")
    for x, y in zip(_state(native), _state(reference), strict=True):
        torch.testing.assert_close(x, y, rtol=rtol, atol=atol)
    if kernel != "portable":
        portable = _native_steps(monkeypatch, "portable", precision=precision, **options)
        for x, y in zip(_state(native), _state(portable), strict=True):
            assert torch.equal(x, y)


@pytest.mark.parametrize("precision", FUSED)
def test_the_native_update_gives_the_same_bits_on_any_number_of_threads(monkeypatch, precision):
    threads = torch.get_num_threads()
    kernel = native_kernels(FUSED_OPERANDS[precision])[0]
    one = _native_steps(monkeypatch, kernel, precision=precision, torch_threads=1)
    two = _native_steps(monkeypatch, kernel, precision=precision, torch_threads=2)
    three = _native_steps(monkeypatch, kernel, precision=precision, torch_threads=3)
    assert (one._native().threads, two._native().threads, three._native().threads) == (1, 2, 3)
    for x, y, z in zip(_state(one), _state(two), _state(three), strict=True):
        assert torch.equal(x, y) and torch.equal(x, z)
    assert torch.get_num_threads() == threads  # the caller's setting untouched


@pytest.mark.parametrize("precision", FUSED)
def test_on_the_native_path_torch_runs_on_one_thread_and_the_update_on_torch_threads(monkeypatch, precision):
    # torch's idle threads spin on the cores the native update needs: on the native path the
    # learner's threads are the update's, torch keeps one, and the caller's setting comes back
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen = []
        monkeypatch.setenv("MASAC_SIMD", native_kernels()[0])
        m = _warm(precision=precision, torch_threads=2)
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


def test_a_model_keeps_its_precision_and_kernel(tmp_path):
    m = _train(precision="auto")
    if m.kernel is None:
        pytest.skip("no native kernel but the portable one runs here: auto is float32")
    path = m.save(tmp_path / "m.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        same = MASAC.load(path)
    assert (same.precision, same.kernel) == (m.precision, m.kernel)


@pytest.mark.parametrize("precision", FUSED)
def test_a_model_goes_on_on_another_fma_kernel_with_the_same_bits_and_says_so(
    tmp_path, monkeypatch, precision
):
    state = torch.load(_warm(precision=precision).save(tmp_path / "m.pt"), weights_only=True)
    state["arithmetic"]["kernel"] = "avx512"  # as if trained on AVX-512
    torch.save(state, tmp_path / "avx512.pt")
    # a host that runs it keeps it, silently
    _pretend(monkeypatch, KERNELS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loaded = MASAC.load(tmp_path / "avx512.pt", strict=True)
    assert (loaded.precision, loaded.kernel) == (precision, "avx512")
    # a host without it: another FMA kernel, the same bits, and strict accepts it
    said = f"trained in precision '{precision}' on the 'avx512' kernel, which this host cannot run; "
    for here in (["avx2", "portable"], ["portable"]):
        _pretend(monkeypatch, here)
        with pytest.warns(
            UserWarning, match=said + f".*'{precision}' on the '{here[0]}' kernel, the same arithmetic"
        ):
            loaded = MASAC.load(tmp_path / "avx512.pt", strict=True)
        assert (loaded.precision, loaded.kernel) == (precision, here[0])


def test_a_model_trained_on_amx_tiles_warns_elsewhere_or_is_refused_with_strict(tmp_path, monkeypatch):
    state = torch.load(_warm(precision=BF16).save(tmp_path / "m.pt"), weights_only=True)
    state["arithmetic"]["kernel"] = "amx"
    torch.save(state, tmp_path / "amx.pt")
    _pretend(monkeypatch, ["avx512-bf16", "avx512", "avx2", "portable"])
    with pytest.warns(
        UserWarning, match="on the 'amx' kernel.*on the 'avx512-bf16' kernel, no longer bit for bit"
    ):
        assert MASAC.load(tmp_path / "amx.pt").kernel == "avx512-bf16"
    _pretend(monkeypatch, ["avx2", "portable"])
    with pytest.warns(UserWarning, match="on the 'amx' kernel.*on the 'avx2' kernel, no longer bit for bit"):
        assert MASAC.load(tmp_path / "amx.pt").kernel == "avx2"
    with pytest.raises(InvalidValueError, match="strict: .*'amx' kernel.*no longer bit for bit"):
        MASAC.load(tmp_path / "amx.pt", strict=True)


def test_a_model_trained_in_float32_by_auto_stays_float32(tmp_path, monkeypatch):
    _pretend(monkeypatch, ["portable"])  # no native kernel there: auto is float32
    f32 = _warm(precision="auto")
    assert (f32.precision, f32.kernel) == ("fp32", None)
    path32 = f32.save(tmp_path / "f32.pt")
    monkeypatch.undo()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (MASAC.load(path32).precision, MASAC.load(path32).kernel) == ("fp32", None)
    assert MASAC(AgileEyeBatchEnv(1)).precision == AUTO[native_kernel()]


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
    operands = FUSED_OPERANDS.get(model.precision)
    assert model.kernel == (None if operands is None else native_kernel(operands))
    saved = torch.load(tmp_path / status["checkpoint"] / "model.pt", weights_only=True)
    assert saved["arithmetic"] == {"precision": model.precision, "kernel": model.kernel}


def test_strict_refuses_a_run_or_model_of_another_arithmetic_at_the_api_and_the_command_line(
    tmp_path, monkeypatch, capsys
):
    from masac import cli
    from masac.workflow import resume, run_status, train

    config = _tiny_run(precision=BF16)
    run_dir = tmp_path / "run"
    train(config, run_dir)
    checkpoint = run_dir / run_status(run_dir)["checkpoint"]
    state = torch.load(checkpoint / "model.pt", weights_only=True)
    state["arithmetic"]["kernel"] = "amx"  # as if trained on AMX tiles
    torch.save(state, checkpoint / "model.pt")
    torch.save(state, tmp_path / "amx.pt")
    _pretend(monkeypatch, ["avx2", "portable"])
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
