"""Networks of the soft actor-critic learners, batched over agents.

Every agent has its own weights, but all agents run in one batched matrix product
(:class:`EnsembleLinear`), which is several times faster on a CPU than a Python loop over
agents. With one agent they are the ordinary SAC networks.

Every random draw, the initial weights and the policies' noise alike, comes from a
``torch.Generator`` the caller passes (the learner's own); torch's global generator is never
used, so building or running a network leaves the caller's random state alone.
"""

from __future__ import annotations

import math

import torch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class EnsembleLinear(nn.Module):
    """``k`` independent linear layers applied to inputs ``(k, batch, in)`` -> ``(k, batch, out)``.

    Weights and biases start uniform in ``±1/sqrt(in)`` (torch's ``nn.Linear`` bound), drawn from
    ``generator`` (weights first)."""

    def __init__(self, k: int, n_in: int, n_out: int, generator: torch.Generator | None = None):
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(k, n_in, n_out).uniform_(-bound, bound, generator=generator))
        self.bias = nn.Parameter(torch.empty(k, 1, n_out).uniform_(-bound, bound, generator=generator))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


def ensemble_mlp(
    k: int, n_in: int, hidden: tuple[int, ...], n_out: int, generator: torch.Generator | None = None
) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = n_in
    for h in hidden:
        layers += [EnsembleLinear(k, last, h, generator), nn.ReLU()]
        last = h
    layers.append(EnsembleLinear(k, last, n_out, generator))
    return nn.Sequential(*layers)


class SquashedGaussianActors(nn.Module):
    """One tanh-squashed Gaussian policy per agent (decentralised: agent i sees only its input).

    ``forward(x)`` takes ``(agents, batch, obs_dim)`` and returns actions in ``[-1, 1]``
    ``(agents, batch, act_dim)`` and their log-probabilities ``(agents, batch)``; the Gaussian
    noise of a stochastic action is drawn from ``generator``.
    """

    def __init__(
        self,
        agents: int,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.body = ensemble_mlp(agents, obs_dim, hidden[:-1], hidden[-1], generator)
        self.head = EnsembleLinear(agents, hidden[-1], 2 * act_dim, generator)
        self.act_dim = act_dim

    def forward(self, x: torch.Tensor, deterministic: bool = False, generator: torch.Generator | None = None):
        h = torch.relu(self.body(x))
        mean, log_std = self.head(h).split(self.act_dim, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        std = log_std.exp()
        if deterministic:
            u = mean
        else:
            noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
            u = mean + std * noise
        a = torch.tanh(u)
        # log N(u; mean, std) - log |d tanh(u)/du|, summed over action dimensions
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(-1)
        return a, logp


class TwinCritics(nn.Module):
    """Two soft Q-functions per agent. Each sees the centralised input (all agents' inputs and all
    agents' actions): ``forward(x, a)`` with ``x (batch, joint_obs)`` and ``a (batch, joint_act)``,
    or one joint action per agent ``(agents, batch, joint_act)`` (agent i's critic then reads
    ``a[i]``), returns ``(2, agents, batch)``."""

    def __init__(
        self,
        agents: int,
        joint_obs: int,
        joint_act: int,
        hidden: tuple[int, ...],
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        self.agents = agents
        self.q = ensemble_mlp(2 * agents, joint_obs + joint_act, hidden, 1, generator)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        k = 2 * self.agents
        if a.dim() == 2:
            xa = torch.cat([x, a], dim=-1).unsqueeze(0).expand(k, -1, -1)
        else:  # per-agent joint actions: critic j belongs to agent j % agents
            xa = torch.cat([x.unsqueeze(0).expand(self.agents, -1, -1), a], dim=-1).repeat(2, 1, 1)
        return self.q(xa).squeeze(-1).view(2, self.agents, -1)
