"""The learners' networks through masac's fused native passes (``precision="bf16-fused"`` or
``"fp32-fused"``).

torch runs a small MLP as a chain of kernels (a batched product, a bias, a ReLU, casts), each a
pass over activations larger than a core's cache, plus autograd's bookkeeping between them.
The Rust crate ``ensemble_mlp`` runs each layer as one product followed by one pass for the
bias and the ReLU, and the backward pass the same way. The product runs on the fastest unit the
CPU has for its operands. With bfloat16 operands: Intel AMX tiles (``"amx"``), else
AVX512-BF16's pair dot products (``"avx512-bf16"``), else float32 FMA microkernels on AVX-512F
(``"avx512"``) or AVX2 (``"avx2"``) registers, which give the same bits as each other and as
the portable loops (``"portable"``: correct, slow; ``"avx512-bf16"`` gave them too on the AMD
Zen 5 it was tested on). With float32 operands: the FMA kernels only (``"avx512"``, ``"avx2"``,
``"portable"``: the same bits). The environment variable ``MASAC_SIMD`` forces one by name (how
CI runs the AVX2 and portable paths on an AVX-512 CPU). This module wraps those passes as one
``torch.autograd.Function`` per network call, for network calls inside ordinary torch code:
the autograd update that the learners' native step (``masac._native.SacUpdate``, which calls
the same passes from Rust) is tested against, and any loss a user writes around the networks.

The arithmetic (:data:`FUSED_OPERANDS`): with ``"bf16-fused"`` the hidden layers' products take
bfloat16 operands (inputs, activations and weights rounded to bfloat16) with float32 sums;
biases, ReLUs and the output layer are float32 (the output layer reads the bfloat16
activations), and the hidden layers' gradients are rounded to bfloat16 for their products.
With ``"fp32-fused"`` nothing is rounded to bfloat16: float32 throughout, as torch's float32
networks up to the order of the sums. Weights, gradients and optimiser states stay float32
either way.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from masac import _native
from masac.agents.config import FUSED_OPERANDS

__all__ = ["FUSED_OPERANDS", "native_kernel", "native_kernels", "ensemble_mlp"]


def native_kernel(operands: str = "bf16") -> str:
    """The kernel the fused passes with ``operands`` (``"bf16"`` or ``"fp32"``) use on this
    machine: ``"amx"``, ``"avx512-bf16"``, ``"avx512"``, ``"avx2"`` or ``"portable"`` (the
    fastest the CPU runs for them, unless ``MASAC_SIMD`` names another; a name it cannot run
    raises :class:`~masac.errors.InvalidValueError`). Float32 operands run on the FMA kernels
    only: ``"avx512"`` where bfloat16 ones would run on ``"amx"`` or ``"avx512-bf16"``."""
    return _native.ensemble_mlp_kernel(operands=operands)


def native_kernels(operands: str = "bf16") -> list[str]:
    """Every kernel this CPU and OS run for ``operands``, the fastest first (``"portable"``
    last)."""
    return _native.ensemble_mlp_kernels(operands=operands)


class _Workspaces:
    """The native buffers of one network, one set per (operands, batch, inputs): a forward
    pass that keeps data for a backward pass takes its own until that backward pass returns
    it, so that two graphs in flight never share buffers."""

    def __init__(self, layer_norm: bool = False):
        #: the network's hidden layers are layer-normalised
        self.layer_norm = layer_norm
        self._free: dict[tuple[str, int, int], list] = {}

    def __deepcopy__(self, memo):  # a copied network (a target critic) gets buffers of its own
        return _Workspaces(self.layer_norm)

    def __getstate__(self):  # buffers are not state: a pickled network starts without them
        return {"layer_norm": self.layer_norm}

    def __setstate__(self, state):
        self.layer_norm = state["layer_norm"]
        self._free = {}

    def take(self, members: int, batch: int, dims: list[int], inputs: int, operands: str):
        # one network: its members and widths are fixed, the operands, batch and inputs vary
        free = self._free.get((operands, batch, inputs))
        if free:
            return free.pop()
        return _native.EnsembleMlpWorkspace(
            members, batch, dims, layer_norm=self.layer_norm, operands=operands
        )

    def give(self, ws, inputs: int) -> None:
        self._free.setdefault((ws.operands, ws.shape[1], inputs), []).append(ws)


def _array(t: torch.Tensor):
    return t.detach().contiguous().numpy()


class _EnsembleMLPFunction(torch.autograd.Function):
    """``(x, workspaces, operands, W_0, b_0, W_1, b_1, ...) -> out (members, batch, out)``."""

    @staticmethod
    def forward(ctx, x, workspaces, operands, *params):
        weights, biases = params[0::2], params[1::2]
        members = weights[0].shape[0]
        inputs = 1 if x.dim() == 2 else x.shape[0]  # member m reads input m % inputs
        batch = x.shape[-2]
        dims = [weights[0].shape[1], *(w.shape[2] for w in weights)]
        need_x, need_params = ctx.needs_input_grad[0], any(ctx.needs_input_grad[3:])
        ws = workspaces.take(members, batch, dims, inputs, operands)
        out = torch.empty((members, batch, dims[-1]), dtype=torch.float32)
        ws.forward(
            _array(x),
            [_array(w) for w in weights],
            [_array(b) for b in biases],
            out.numpy(),
            inputs,
            need_params,
            need_x,
        )
        if need_x or need_params:
            ctx.ws, ctx.workspaces, ctx.inputs, ctx.x_shape = ws, workspaces, inputs, x.shape
            ctx.param_shapes = [(w.shape, b.shape) for w, b in zip(weights, biases, strict=True)]
        else:
            workspaces.give(ws, inputs)
        return out

    @staticmethod
    def backward(ctx, grad_out):
        ws = ctx.ws
        if ws is None:
            raise RuntimeError("backward through a fused network pass twice (retain_graph is not supported)")
        need_x, need_params = ctx.needs_input_grad[0], any(ctx.needs_input_grad[3:])
        grad_x = torch.empty(ctx.x_shape, dtype=torch.float32) if need_x else None
        gw = [torch.empty(ws_, dtype=torch.float32) for ws_, _ in ctx.param_shapes] if need_params else None
        gb = [torch.empty(bs, dtype=torch.float32) for _, bs in ctx.param_shapes] if need_params else None
        ws.backward(
            _array(grad_out),
            None if grad_x is None else grad_x.numpy(),
            None if gw is None else [g.numpy() for g in gw],
            None if gb is None else [g.numpy() for g in gb],
        )
        ctx.workspaces.give(ws, ctx.inputs)
        ctx.ws = None
        grads = [None] * (2 * len(ctx.param_shapes))
        if need_params:
            grads[0::2], grads[1::2] = gw, gb
        return (grad_x, None, None, *grads)


def ensemble_mlp(
    layers: Sequence,
    workspaces: _Workspaces,
    x: torch.Tensor,
    detach: bool = False,
    operands: str = "bf16",
) -> torch.Tensor:
    """The ensemble MLP of ``layers`` (``EnsembleLinear``, ReLUs between them, none after the
    last) on ``x`` ``(inputs, batch, in)`` (``inputs`` dividing the members: member ``m`` reads
    input ``m % inputs``) or ``(batch, in)`` (one input for every member),
    through the fused passes with ``operands`` (``"bf16"`` or ``"fp32"``: the values of
    :data:`FUSED_OPERANDS`): ``(members, batch, out)`` float32. ``detach=True``: gradients
    flow to ``x`` only."""
    if x.device.type != "cpu":
        raise ValueError(
            f"the fused network passes run on the CPU only (precision {' or '.join(map(repr, FUSED_OPERANDS))})"
        )
    params = []
    for layer in layers:
        w, b = layer.weight, layer.bias
        if detach:
            w, b = w.detach(), b.detach()
        params += [w, b]
    return _EnsembleMLPFunction.apply(x.float(), workspaces, operands, *params)
