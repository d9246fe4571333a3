"""Networks of the soft actor-critic learners, batched over agents.

Every agent has its own weights, but all agents run in one batched matrix product
(:class:`EnsembleLinear`), which is several times faster on a CPU than a Python loop over
agents: all agents' actors are one :class:`SquashedGaussianActors`, all agents' twin critics
one :class:`TwinCritics`. With one agent they are the ordinary SAC networks.

Fused passes: ``forward(..., compute_dtype="bf16-fused")`` (or ``"fp32-fused"``) runs a whole
network (actor or critics) as masac's native fused passes (:mod:`masac.agents.native_mlp`),
with the operands of that precision.

Mixed precision: ``forward(..., compute_dtype=torch.bfloat16)`` runs the hidden layers (every
layer but the output layer: their matrix products, biases and ReLUs) in bfloat16 on bfloat16
copies of the float32 weights, and the output layer and everything after it (the actors'
means, standard deviations and log-probabilities, the critics' values) in float32. The
weights, their gradients and the optimisers' states stay float32. ``compute_dtype=None`` (or
float32) is plain float32.

Every random draw, the initial weights and the policies' noise alike, comes from a
``torch.Generator`` the caller passes (the learner's own), or is passed in as a ready tensor
(``noise=``); torch's global generator is never used, so building or running a network leaves
the caller's random state alone.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from masac.agents.native_mlp import FUSED_OPERANDS, _Workspaces
from masac.agents.native_mlp import ensemble_mlp as _fused_mlp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_LOG_STD_MID, _LOG_STD_HALF_RANGE = 0.5 * (LOG_STD_MAX + LOG_STD_MIN), 0.5 * (LOG_STD_MAX - LOG_STD_MIN)
_LOG2, _HALF_LOG_2PI = math.log(2.0), 0.5 * math.log(2.0 * math.pi)


class EnsembleLinear(nn.Module):
    """``k`` independent linear layers applied to inputs ``(k, batch, in)`` -> ``(k, batch, out)``
    (an input ``(batch, in)``, or one expanded from it, feeds all ``k`` layers).

    Weights and biases start uniform in ``±1/sqrt(in)`` (torch's ``nn.Linear`` bound), drawn from
    ``generator`` (weights first). ``forward(x, detach=True)`` uses the weights without
    recording their gradients (gradients still flow to ``x``). An input of a lower precision
    than the weights is multiplied with a copy of the weights in its dtype (the copy's gradient
    arrives in the weights' own dtype)."""

    def __init__(self, k: int, n_in: int, n_out: int, generator: torch.Generator | None = None):
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(k, n_in, n_out).uniform_(-bound, bound, generator=generator))
        self.bias = nn.Parameter(torch.empty(k, 1, n_out).uniform_(-bound, bound, generator=generator))

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        w, b = self.weight, self.bias
        if detach:
            w, b = w.detach(), b.detach()
        if x.dtype != w.dtype:
            w, b = w.to(x.dtype), b.to(x.dtype)
        if x.dim() == 2:
            x = x.expand(w.shape[0], -1, -1)
        return torch.baddbmm(b, x, w)


class EnsembleBatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe, 2017) of ``k`` ensemble members' units, the normalisation
    of CrossQ's critics (Bhatt et al., ICLR 2024): inputs ``(k, batch, n)``, statistics per
    member and unit over the batch.

    In training mode a unit is normalised with its batch's mean and standard deviation, and the
    running statistics move towards them by ``momentum``; after ``warmup`` training calls the
    batch's normalisation is corrected towards the running one (``r`` clipped to
    ``[1/r_max, r_max]``, ``d`` to ``[-d_max, d_max]``, no gradient through either), so that
    training and evaluation see the same function. In evaluation mode the running statistics
    normalise. A learned scale and shift per member and unit follow (a unit of a plain
    normalised layer would be active on half of every batch). The defaults are CrossQ's."""

    def __init__(
        self,
        k: int,
        n: int,
        momentum: float = 0.01,
        eps: float = 1e-3,
        warmup: int = 100_000,
        r_max: float = 3.0,
        d_max: float = 5.0,
    ):
        super().__init__()
        self.momentum, self.eps, self.warmup, self.r_max, self.d_max = momentum, eps, warmup, r_max, d_max
        self.weight = nn.Parameter(torch.ones(k, 1, n))
        self.bias = nn.Parameter(torch.zeros(k, 1, n))
        self.register_buffer("running_mean", torch.zeros(k, 1, n))
        self.register_buffer("running_var", torch.ones(k, 1, n))
        #: training calls so far (the warm-up counts these)
        self.register_buffer("steps", torch.zeros((), dtype=torch.int64))

    def forward(self, x: torch.Tensor, detach: bool = False) -> torch.Tensor:
        """``detach=True``: the scale and shift without recording their gradients."""
        dt = x.dtype
        x = x.float()
        running_std = (self.running_var + self.eps).sqrt()
        if self.training:
            var, mean = torch.var_mean(x, dim=1, keepdim=True, correction=0)
            std = (var + self.eps).sqrt()
            x_hat = (x - mean) / std
            if int(self.steps) >= self.warmup:
                r = (std.detach() / running_std).clamp(1.0 / self.r_max, self.r_max)
                d = ((mean.detach() - self.running_mean) / running_std).clamp(-self.d_max, self.d_max)
                x_hat = x_hat * r + d
            with torch.no_grad():
                self.running_mean.lerp_(mean.detach(), self.momentum)
                self.running_var.lerp_(var.detach(), self.momentum)
                self.steps += 1
        else:
            x_hat = (x - self.running_mean) / running_std
        w, b = (self.weight.detach(), self.bias.detach()) if detach else (self.weight, self.bias)
        return torch.addcmul(b, x_hat, w).to(dt)


class EnsembleMLP(nn.Sequential):
    """``k`` independent MLPs (``EnsembleLinear`` layers with ReLUs between them, none after the
    last): ``(k, batch, in)`` or ``(batch, in)`` -> ``(k, batch, out)``.

    ``forward(x, compute_dtype)`` runs the hidden layers in ``compute_dtype`` (None: the
    input's dtype) and the last layer in float32 on a float32 input, or, with
    ``output_layer=False`` at construction (a body whose last layer is itself hidden, followed
    by the caller's ReLU), every layer in ``compute_dtype``. ``detach=True`` uses the weights
    without recording their gradients. ``layer_norm=True`` normalises every hidden layer's
    pre-activations over its units (no learned scale or shift: the next layer's weights do
    that), which keeps a critic's features of order one as its targets drift.
    ``batch_renorm=True`` normalises them over the batch instead (:class:`EnsembleBatchRenorm`,
    batch statistics in training mode, running ones in evaluation mode)."""

    def __init__(
        self,
        k: int,
        n_in: int,
        hidden: tuple[int, ...],
        n_out: int,
        generator: torch.Generator | None = None,
        output_layer: bool = True,
        layer_norm: bool = False,
        batch_renorm: bool = False,
    ):
        if layer_norm and batch_renorm:
            raise ValueError("layer_norm and batch_renorm exclude each other")
        layers: list[nn.Module] = []
        last = n_in
        for h in hidden:
            layers.append(EnsembleLinear(k, last, h, generator))
            if batch_renorm:
                layers.append(EnsembleBatchRenorm(k, h))
            layers.append(nn.ReLU())
            last = h
        layers.append(EnsembleLinear(k, last, n_out, generator))
        super().__init__(*layers)
        self._linears = tuple(m for m in layers if isinstance(m, EnsembleLinear))
        self._norms = tuple(m for m in layers if isinstance(m, EnsembleBatchRenorm))
        self._output_layer = output_layer
        self.layer_norm = bool(layer_norm)
        self._workspaces = _Workspaces(self.layer_norm)

    def forward(
        self, x: torch.Tensor, compute_dtype: torch.dtype | str | None = None, detach: bool = False
    ) -> torch.Tensor:
        operands = FUSED_OPERANDS.get(compute_dtype)
        if operands is not None:
            if self._norms or not self._output_layer:
                raise ValueError(
                    f"precision {compute_dtype!r} runs ReLU MLPs with or without layer norm, no batch norm"
                )
            return _fused_mlp(self._linears, self._workspaces, x, detach, operands)
        if compute_dtype is not None:
            x = x.to(compute_dtype)
        *hidden, last = self._linears
        for i, layer in enumerate(hidden):
            x = layer(x, detach)
            if self.layer_norm:
                x = nn.functional.layer_norm(x, x.shape[-1:])
            elif self._norms:
                x = self._norms[i](x, detach)
            x = x.relu_()  # in place: the product (or its norm) is still in the cache
        if self._output_layer:
            x = x.float()
        return last(x, detach)


def ensemble_mlp(
    k: int,
    n_in: int,
    hidden: tuple[int, ...],
    n_out: int,
    generator: torch.Generator | None = None,
    output_layer: bool = True,
    layer_norm: bool = False,
    batch_renorm: bool = False,
) -> EnsembleMLP:
    return EnsembleMLP(k, n_in, hidden, n_out, generator, output_layer, layer_norm, batch_renorm)


class SquashedGaussianActors(nn.Module):
    """One tanh-squashed Gaussian policy per agent (decentralised: agent i sees only its input).

    ``forward(x)`` takes ``(agents, batch, obs_dim)`` and returns actions in ``[-1, 1]``
    ``(agents, batch, act_dim)`` and their log-probabilities ``(agents, batch)``; the Gaussian
    noise of a stochastic action is ``noise`` (a standard normal tensor of the actions' shape)
    or, without it, drawn from ``generator``. ``compute_dtype``: see the module's docstring.
    ``prior`` ``(agents, obs_dim, act_dim)``: a fixed linear policy added to every mean before
    the squashing (the learners' ``actor_prior``), so the networks learn a correction of it.
    """

    def __init__(
        self,
        agents: int,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        generator: torch.Generator | None = None,
        prior: torch.Tensor | None = None,
    ):
        super().__init__()
        self.body = ensemble_mlp(agents, obs_dim, hidden[:-1], hidden[-1], generator, output_layer=False)
        self.head = EnsembleLinear(agents, hidden[-1], 2 * act_dim, generator)
        self.act_dim = act_dim
        # a fixed linear policy ``x @ prior`` ``(agents, obs_dim, act_dim)`` added to the
        # Gaussian's mean before the squashing: the network learns what it misses
        self.register_buffer("prior", None if prior is None else prior.to(torch.float32).clone())
        if prior is not None:  # start at the prior: the mean's output layer near zero
            with torch.no_grad():
                self.head.weight[..., :act_dim].mul_(0.01)
                self.head.bias[..., :act_dim].mul_(0.01)

    def forward(
        self,
        x: torch.Tensor,
        deterministic: bool = False,
        generator: torch.Generator | None = None,
        noise: torch.Tensor | None = None,
        compute_dtype: torch.dtype | str | None = None,
    ):
        operands = FUSED_OPERANDS.get(compute_dtype)
        if operands is not None:  # body and head as one network
            out = _fused_mlp((*self.body._linears, self.head), self.body._workspaces, x, operands=operands)
        else:
            h = self.body(x, compute_dtype).relu_()  # every body layer is a hidden layer
            out = self.head(h.float())
        mean, pre_log_std = out.split(self.act_dim, dim=-1)
        if self.prior is not None:
            mean = mean + torch.bmm(x.float().expand(self.prior.shape[0], -1, -1), self.prior)
        # log_std squashed into [LOG_STD_MIN, LOG_STD_MAX]
        log_std = torch.tanh(pre_log_std) * _LOG_STD_HALF_RANGE + _LOG_STD_MID
        if deterministic:
            u = mean
        else:
            if noise is None:
                noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
            u = torch.addcmul(mean, log_std.exp(), noise)
        a = torch.tanh(u)
        # log N(u; mean, std) - log |d tanh(u)/du|, summed over action dimensions; the
        # standardised draw (u - mean) / std is the noise itself (0 for the mean action), and
        # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
        neg_logp = log_std + 2.0 * (_LOG2 - u - nn.functional.softplus(-2.0 * u))
        if not deterministic:
            neg_logp = neg_logp + 0.5 * noise.square()
        logp = -neg_logp.sum(-1) - self.act_dim * _HALF_LOG_2PI
        return a, logp


class TwinCritics(nn.Module):
    """Two soft Q-functions per agent. Each sees the centralised input (all agents' inputs and all
    agents' actions): ``forward(x, a)`` with ``x (batch, joint_obs)`` and ``a (batch, joint_act)``,
    or one joint action per agent ``(agents, batch, joint_act)`` (agent i's critics then read
    ``a[i]``), returns ``(2, agents, batch)``. ``compute_dtype``, ``detach``, ``layer_norm`` and
    ``batch_renorm``: see :class:`EnsembleMLP`."""

    def __init__(
        self,
        agents: int,
        joint_obs: int,
        joint_act: int,
        hidden: tuple[int, ...],
        generator: torch.Generator | None = None,
        layer_norm: bool = False,
        batch_renorm: bool = False,
    ):
        super().__init__()
        self.agents = agents
        self.q = ensemble_mlp(
            2 * agents,
            joint_obs + joint_act,
            hidden,
            1,
            generator,
            layer_norm=layer_norm,
            batch_renorm=batch_renorm,
        )

    def forward(
        self,
        x: torch.Tensor,
        a: torch.Tensor,
        compute_dtype: torch.dtype | str | None = None,
        detach: bool = False,
    ) -> torch.Tensor:
        if a.dim() == 2:  # one input (batch, in) for all 2 * agents critics
            xa = torch.cat([x, a], dim=-1)
        else:  # per-agent joint actions: critic j belongs to agent j % agents
            xa = torch.cat([x.unsqueeze(0).expand(self.agents, -1, -1), a], dim=-1)
            if compute_dtype not in FUSED_OPERANDS:  # the fused passes read input j % agents themselves
                xa = xa.repeat(2, 1, 1)
        return self.q(xa, compute_dtype, detach).squeeze(-1).view(2, self.agents, -1)
