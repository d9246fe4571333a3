"""MASAC and MASAC-EA: multi-agent soft actor-critic with Experience Assembling.

This file follows the paper's Algorithm 1 from top to bottom:

1.  one agent per limb; each has a decentralised actor ``pi_i(a_i | s_i)`` that sees only its own
    input ``s_i`` (its observation, its reference preview in the ``tracking`` observation mode,
    and the shared dynamic state ``s_d``), and two centralised soft Q-functions
    ``Q_i(x, a_1..a_N)`` that see every agent's input ``x`` and every agent's action;
2.  experience is collected from a batch of simulated robots and stored in the multi-agent
    replay buffer (``masac.buffer.EABuffer``);
3.  after each batch of episodes, Experience Assembling relabels stored trajectories with the
    reference segments of other trajectories whose reference they reached (rewards recomputed by
    the task's reward function in Rust);
4.  each gradient step samples the buffer and updates, for every agent, the twin critics on the
    soft Bellman residual (Eqs. 4-8), the actor on Eq. 11, the temperature ``alpha_i``, and the
    target critics by Polyak averaging.

With ``agents="single"`` the same code is single-agent SAC (one agent commands the three motors:
the paper's SAC and SAC-EA baselines); with ``ea=None`` it is vanilla (MA)SAC.
The API follows Stable-Baselines3: ``learn``, ``predict``, ``save``, ``load``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from masac.agents.networks import SquashedGaussianActors, TwinCritics
from masac.errors import ConfigError, InvalidValueError


@dataclass
class MASACConfig:
    """Hyper-parameters (defaults: CleanRL/SB3 SAC, scaled to a laptop)."""

    learning_rate: float = 3e-4
    buffer_size: int = 1_000_000
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    #: initial entropy temperature of every agent; tuned towards ``-act_dim`` (per agent)
    init_alpha: float = 0.1
    autotune_alpha: bool = True
    #: environment steps (over all envs) collected with uniform random actions first
    learning_starts: int = 5_000
    #: gradient steps per vector-env step (update-to-data ratio x num_envs)
    gradient_steps: int = 1
    hidden: tuple[int, ...] = (128, 128)
    #: entropy target of each agent; None: ``-act_dim`` (SAC's default)
    target_entropy: float | None = None
    #: run Experience Assembling every this many env steps (when ``ea`` is set)
    assemble_every: int = 2_000
    seed: int | None = None
    torch_threads: int = 1

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MASACConfig:
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown MASAC option(s) {unknown}; known: {sorted(known)}")
        d = dict(d)
        if "hidden" in d:
            d["hidden"] = tuple(d["hidden"])
        return cls(**d)


class MASAC:
    """Multi-agent SAC (MASAC, MASAC-EA) and, with one agent, SAC (SAC, SAC-EA).

    Args:
        env: a :class:`masac.envs.AgileEyeBatchEnv` (batched simulator with an agent axis).
        ea: an :class:`masac.buffer.EAConfig` to enable Experience Assembling, or ``None``.
        **kwargs: fields of :class:`MASACConfig`.
    """

    def __init__(self, env, ea=None, **kwargs):
        self.config = MASACConfig.from_dict(kwargs)
        self.env = env
        self.ea = ea
        c = self.config
        torch.set_num_threads(c.torch_threads)
        self.rng = np.random.default_rng(c.seed)
        self.torch_gen = torch.Generator().manual_seed(int(self.rng.integers(2**62)))
        torch.manual_seed(int(self.rng.integers(2**62)))
        self.n = env.num_agents
        self.obs_dim = env.agent_obs_dim
        self.act_dim = env.agent_act_dim
        joint_obs = self.n * self.obs_dim
        joint_act = self.n * self.act_dim
        # Line 2-5: per-agent actor, twin critics and their targets.
        self.actor = SquashedGaussianActors(self.n, self.obs_dim, self.act_dim, c.hidden)
        self.critic = TwinCritics(self.n, joint_obs, joint_act, c.hidden)
        self.critic_target = TwinCritics(self.n, joint_obs, joint_act, c.hidden)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.full((self.n,), float(np.log(c.init_alpha)), requires_grad=True)
        self.target_entropy = (-float(self.act_dim) if c.target_entropy is None
                               else float(c.target_entropy))
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.learning_rate)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.learning_rate)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=c.learning_rate)
        # Line 1: the replay buffer D.
        self.buffer = env.make_buffer(capacity=c.buffer_size, ea=ea,
                                      seed=int(self.rng.integers(2**62)))
        self.num_timesteps = 0
        self.num_updates = 0
        self.logs: list[dict[str, float]] = []

    # ---------------------------------------------------------------------------------------
    # acting
    # ---------------------------------------------------------------------------------------
    def _inputs(self, obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Network inputs ``(agents, batch, obs_dim)`` from observations ``(batch, agents, obs_dim)``."""
        x = torch.as_tensor(obs, dtype=torch.float32)
        return self.env.normalize(x).transpose(0, 1)

    @torch.no_grad()
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions ``(batch, agents, act_dim)`` in ``[-1, 1]`` for observations
        ``(batch, agents, obs_dim)`` (a single ``(agents, obs_dim)`` works too)."""
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 2
        if single:
            obs = obs[None]
        a, _ = self.actor(self._inputs(obs), deterministic=deterministic)
        a = a.transpose(0, 1).numpy().astype(np.float64)
        return a[0] if single else a

    # ---------------------------------------------------------------------------------------
    # learning
    # ---------------------------------------------------------------------------------------
    def learn(self, total_timesteps: int, progress_bar: bool = True,
              callback: Callable[[MASAC], None] | None = None, log_every: int = 2_000) -> MASAC:
        """Collects ``total_timesteps`` environment steps (summed over the batch of robots) and
        trains on them. ``callback(self)`` runs every ``log_every`` steps."""
        from tqdm.auto import tqdm

        c = self.config
        env = self.env
        obs = env.reset(seed=int(self.rng.integers(2**31)))
        bar = tqdm(total=total_timesteps, disable=not progress_bar, desc=self.name, unit="step")
        next_assembly = c.assemble_every
        next_log = log_every
        ep_returns = np.zeros(env.num_envs)
        finished: list[float] = []
        interval_reward, interval_steps = 0.0, 0
        t0 = time.perf_counter()
        while self.num_timesteps < total_timesteps:
            # Lines 8-11: every agent acts on its own input.
            if self.num_timesteps < c.learning_starts:
                actions = self.rng.uniform(-1, 1, size=(env.num_envs, self.n, self.act_dim))
            else:
                actions = self.predict(obs, deterministic=False)
            # Lines 12-13: step the robots and store the transitions.
            obs, rewards, terminated, truncated, info = env.step(actions)
            env.store(self.buffer, actions, rewards, terminated, truncated, info)
            ep_returns += rewards.sum(axis=1)
            interval_reward += float(rewards.sum())
            interval_steps += env.num_envs
            done = terminated | truncated
            finished += ep_returns[done].tolist()
            ep_returns[done] = 0.0
            self.num_timesteps += env.num_envs
            bar.update(env.num_envs)
            # Lines 15-25: Experience Assembling over the stored trajectories.
            if self.ea is not None and self.num_timesteps >= next_assembly:
                self.buffer.assemble()
                next_assembly += c.assemble_every
            # Lines 26-34: gradient steps.
            if self.num_timesteps >= c.learning_starts and len(self.buffer) >= c.batch_size:
                for _ in range(c.gradient_steps):
                    stats = self.train_step()
            if self.num_timesteps >= next_log:
                next_log += log_every
                # reward per robot step over the interval (summed over agents): a tracking measure
                # that does not depend on how long episodes last
                entry = {"timesteps": self.num_timesteps, "updates": self.num_updates,
                         "time": time.perf_counter() - t0,
                         "reward_per_step": interval_reward / max(interval_steps, 1),
                         "episode_return": float(np.mean(finished)) if finished else float("nan"),
                         "episodes": len(finished)}
                interval_reward, interval_steps = 0.0, 0
                if self.num_updates:
                    entry.update(stats)
                self.logs.append(entry)
                finished = []
                bar.set_postfix(reward_per_step=f"{entry['reward_per_step']:.4f}")
                if callback is not None:
                    callback(self)
        bar.close()
        return self

    def train_step(self) -> dict[str, float]:
        """One gradient step for every agent (Algorithm 1, lines 27-33)."""
        c = self.config
        b = self.buffer.sample(c.batch_size)
        B = c.batch_size
        s = self._inputs(self.env.compose(b, next=False))        # (N, B, obs)
        s2 = self._inputs(self.env.compose(b, next=True))
        a = torch.as_tensor(b["action"], dtype=torch.float32)       # (B, N, act)
        r = torch.as_tensor(b["reward"], dtype=torch.float32).T      # (N, B)
        not_done = 1.0 - torch.as_tensor(b["terminated"], dtype=torch.float32)  # (B,)
        x = s.transpose(0, 1).reshape(B, -1)                     # centralised input
        x2 = s2.transpose(0, 1).reshape(B, -1)
        alpha = self.log_alpha.exp().detach()                    # (N,)

        # Eq. 8: soft target with the target critics and the next actions of every agent.
        with torch.no_grad():
            a2, logp2 = self.actor(s2)                          # (N, B, act), (N, B)
            q2 = self.critic_target(x2, a2.transpose(0, 1).reshape(B, -1)).min(0).values
            y = r + c.gamma * not_done * (q2 - alpha[:, None] * logp2)
        # Eqs. 4-6: soft Bellman residual of both critics of every agent.
        q = self.critic(x, a.reshape(B, -1))                     # (2, N, B)
        critic_loss = 0.5 * ((q - y.unsqueeze(0)) ** 2).mean(-1).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        # Eq. 11: each actor against its own centralised critic, the other agents' actions
        # fresh from their current policies but held fixed.
        a_new, logp = self.actor(s)                              # (N, B, act), (N, B)
        joint = a_new.detach().unsqueeze(0).expand(self.n, -1, -1, -1).clone()  # (N, N, B, act)
        idx = torch.arange(self.n)
        joint[idx, idx] = a_new
        joint = joint.permute(0, 2, 1, 3).reshape(self.n, B, -1)  # agent i's joint action
        # the critics only pass gradients through to the actions here: their weights' gradients
        # would be discarded, so autograd skips them (same actor gradients, a third less work)
        self.critic.requires_grad_(False)
        try:
            q_pi = self.critic(x, joint).min(0).values           # (N, B)
            actor_loss = (alpha[:, None] * logp - q_pi).mean(-1).sum()
            self.actor_opt.zero_grad(set_to_none=True)
            actor_loss.backward()
        finally:
            self.critic.requires_grad_(True)
        self.actor_opt.step()

        # Temperature of every agent towards the target entropy -|A_i|.
        alpha_loss = torch.zeros(())
        if c.autotune_alpha:
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy).mean(-1)).sum()
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()

        # Line 32: Polyak averaging of the target critics.
        with torch.no_grad():
            for p, pt in zip(self.critic.parameters(), self.critic_target.parameters(), strict=False):
                pt.lerp_(p, c.tau)
        self.num_updates += 1
        return {"critic_loss": float(critic_loss.detach()), "actor_loss": float(actor_loss.detach()),
                "alpha": float(alpha.mean()), "q": float(q.detach().mean())}

    # ---------------------------------------------------------------------------------------
    # persistence
    # ---------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        base = "MASAC" if self.n > 1 else "SAC"
        return base + ("-EA" if self.ea is not None else "")

    def save(self, path: str | os.PathLike) -> Path:
        """Saves the networks, optimisers, temperatures and settings (not the buffer: use
        ``model.buffer.save``), atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        cfg = asdict(self.config)
        state = {
            "format": "masac-model-v1",
            "name": self.name,
            "config": cfg,
            "env": self.env.spec_dict(),
            "ea": None if self.ea is None else dataclasses.asdict(self.ea),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "optim": [o.state_dict() for o in (self.actor_opt, self.critic_opt, self.alpha_opt)],
            "num_timesteps": self.num_timesteps,
            "num_updates": self.num_updates,
            "logs": json.dumps(self.logs),
        }
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
        os.close(fd)
        try:
            torch.save(state, tmp)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, env=None) -> MASAC:
        """Loads a model saved by :meth:`save`; builds its environment (one robot) unless one
        is given."""
        from masac.buffer import EAConfig
        from masac.envs import AgileEyeBatchEnv

        state = torch.load(path, map_location="cpu", weights_only=False)
        if not isinstance(state, dict) or state.get("format") != "masac-model-v1":
            raise InvalidValueError(f"path: {path} is not a masac model file")
        if env is None:
            env = AgileEyeBatchEnv.from_spec_dict(state["env"], num_envs=1)
        ea = None if state["ea"] is None else EAConfig(**state["ea"])
        cfg = dict(state["config"])
        cfg["buffer_size"] = min(cfg["buffer_size"], 10_000)  # a loaded policy needs no big buffer
        model = cls(env, ea=ea, **cfg)
        model.actor.load_state_dict(state["actor"])
        model.critic.load_state_dict(state["critic"])
        model.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            model.log_alpha.copy_(state["log_alpha"])
        for o, s in zip((model.actor_opt, model.critic_opt, model.alpha_opt), state["optim"], strict=False):
            o.load_state_dict(s)
        model.num_timesteps = state["num_timesteps"]
        model.num_updates = state["num_updates"]
        model.logs = json.loads(state["logs"])
        return model


def SAC(env, ea=None, **kwargs) -> MASAC:
    """Single-agent SAC (``ea=None``) or SAC-EA: the same algorithm with one agent commanding all
    three motors. ``env`` must be an :class:`~masac.envs.AgileEyeBatchEnv` with
    ``agents="single"``."""
    if env.num_agents != 1:
        raise InvalidValueError("env: SAC needs an AgileEyeBatchEnv(agents='single')")
    return MASAC(env, ea=ea, **kwargs)


