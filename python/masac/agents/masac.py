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
the paper's SAC and SAC-EA baselines, class :class:`SAC`); with ``ea=None`` it is vanilla
(MA)SAC.

The API follows Stable-Baselines3: ``learn(total_timesteps, callback, log_interval,
reset_num_timesteps, progress_bar)``, ``predict(observation, state, episode_start,
deterministic) -> (actions, state)``, ``save(path)`` and ``MASAC.load(path)``. A checkpoint
holds everything training needs to go on: ``MASAC.load(path).learn(n, reset_num_timesteps=False)``
continues bit for bit as if training had not stopped (see :meth:`MASAC.save`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import tempfile
import time
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as nn_functional
from torch.optim.adam import adam as functional_adam

from masac.agents.config import MASACConfig
from masac.agents.native_mlp import FUSED, native_kernel, native_kernels
from masac.agents.networks import SquashedGaussianActors, TwinCritics
from masac.errors import CorruptFileError, InvalidValueError, MasacIOError
from masac.n_step import NStepWriter
from masac.reference_fit import fit_weights

__all__ = ["MASAC", "SAC", "MASACConfig"]

#: The checkpoint format :meth:`MASAC.save` writes (``masac-model-v1`` files, which hold no
#: random-generator or episode state, load too).
FORMAT = "masac-model-v2"
_FORMATS = ("masac-model-v1", FORMAT)


def _ea_config(ea: Any):
    """``ea`` as an enabled :class:`~masac.buffer.EAConfig`, or None when assembly is off
    (``None``, ``False`` or ``EAConfig(enabled=False)``; ``True`` is ``EAConfig()``)."""
    from masac.buffer import EAConfig

    if ea is None or ea is False:
        return None
    if ea is True:
        return EAConfig()
    if not isinstance(ea, EAConfig):
        raise InvalidValueError(f"ea: expected an EAConfig, True, False or None, got {type(ea).__name__}")
    return ea if ea.enabled else None


def _crossed(before: int, after: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in ``(before, after]``: schedules keyed to the
    step counter, so they neither restart nor burst when training resumes."""
    return after // every > before // every


def _actor_prior(env, c: MASACConfig, agents: int) -> torch.Tensor | None:
    """The actors' fixed prior policy ``(agents, obs_dim, act_dim)`` of ``actor_prior``."""
    if c.actor_prior is None:
        return None
    # checked by MASACConfig.check, like actor_prior; None: the robot's own gains
    gains = env.default_prior_gains if c.prior_gains is None else c.prior_gains
    weights = None
    if c.actor_prior == "pd-filtered":
        offsets = np.asarray(env.reference_offsets)
        if len(offsets) < 3:
            raise InvalidValueError(
                "actor_prior: 'pd-filtered' fits a quadratic to the reference samples the agents "
                f"see, which needs at least 3 (env.preview + env.history), got {len(offsets)}"
            )
        weights = fit_weights(offsets - 1)[0]  # the fit's position at t_k+1
    w = torch.as_tensor(env.pd_prior(float(gains[0]), float(gains[1]), weights), dtype=torch.float32)
    return w.expand(agents, -1, -1)


def _device(device: Any) -> torch.device:
    """The device a ``device`` setting names (``"auto"``: CUDA when torch sees a GPU). CUDA is
    only asked about when the setting is ``"auto"`` or names it."""
    if not isinstance(device, (str, torch.device)):
        raise InvalidValueError(f"device: expected 'cpu', 'cuda' or 'auto', got {device!r}")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        raise InvalidValueError(f"device: expected 'cpu', 'cuda' or 'auto', got {device!r}") from None
    if dev.type not in ("cpu", "cuda"):
        raise InvalidValueError(f"device: expected 'cpu', 'cuda' or 'auto', got {device!r}")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InvalidValueError(
            f"device: {device!r} asked for, but torch sees no CUDA GPU here (use 'cpu' or 'auto')"
        )
    return dev


#: the dtype of the hidden layers for each ``precision`` setting (None: float32 throughout)
_COMPUTE_DTYPES = {"fp32": None, "bf16": torch.bfloat16, "bf16-fused": FUSED}


#: the native kernels whose products are float32 FMA chains in one order: the same bits
#: ("avx512-bf16" gave them too where it was tested, but flushes values below 2^-126 to zero)
_FMA_KERNELS = {"avx512", "avx2", "portable"}


def _resolve_precision(c: MASACConfig, device: torch.device) -> str:
    """The precision a learner runs (``"auto"`` resolved: see ``MASACConfig.precision``)."""
    if c.precision != "auto":
        return c.precision
    plain = not (c.crossq or c.compile)
    native = native_kernel() != "portable"  # AMX tiles, or float32 FMA on AVX-512 or AVX2
    return "bf16-fused" if plain and device.type == "cpu" and native else "fp32"


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam with its fused kernel (one call updates every tensor), else the multi-tensor one."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, ValueError):  # pragma: no cover - builds without the fused kernel
        return torch.optim.Adam(params, lr=lr, foreach=True)


def _adam_step(opt: torch.optim.Adam) -> None:
    """``opt.step()`` for an Adam of one parameter group whose state exists, through torch's
    functional Adam: the same kernel and arithmetic (bit-identical results) without the ~0.1 ms
    of bookkeeping per call that ``Optimizer.step`` spends on these few tensors."""
    (group,) = opt.param_groups
    params = group["params"]
    states = [opt.state.get(p) for p in params]
    plain = group["fused"] and not any(
        group[k] for k in ("amsgrad", "weight_decay", "maximize", "capturable", "differentiable")
    )
    if not plain or not all(states) or any(p.grad is None for p in params):
        opt.step()  # the first step creates the state
        return
    beta1, beta2 = group["betas"]
    functional_adam(
        params,
        [p.grad for p in params],
        [st["exp_avg"] for st in states],
        [st["exp_avg_sq"] for st in states],
        [],
        [st["step"] for st in states],
        fused=True,
        amsgrad=False,
        beta1=beta1,
        beta2=beta2,
        lr=group["lr"],
        weight_decay=0.0,
        eps=group["eps"],
        maximize=False,
    )


def _count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidValueError(f"{name}: expected an integer, got {value!r}")
    if value < minimum:
        raise InvalidValueError(f"{name}: must be at least {minimum}, got {value}")
    return int(value)


class _Rollout:
    """What the learning loop carries from one step to the next: the observation, every
    robot's actions since its episode began (what :meth:`AgileEyeBatchEnv.restore_episode_state`
    replays on resuming), the returns of the episodes in progress and the log interval's sums."""

    def __init__(self, env, obs: np.ndarray):
        self.obs = obs
        self.actions = np.zeros((env.num_envs, env.episode_steps, env.num_agents, env.agent_act_dim))
        self.ep_returns = np.zeros(env.num_envs)
        self.finished: list[float] = []
        self.interval_reward = 0.0
        self.interval_steps = 0
        self.mark(env)

    def mark(self, env) -> None:
        """Remembers where the env's episodes stand, to notice if it was used in between."""
        self.where = (env.episode_id.copy(), env.step_in_episode.copy())

    def matches(self, env) -> bool:
        ids, steps = self.where
        return (
            env.num_envs == len(ids)
            and np.array_equal(env.episode_id, ids)
            and np.array_equal(env.step_in_episode, steps)
        )

    def to_state(self, env) -> dict[str, Any]:
        k = int(env.step_in_episode.max(initial=0))
        return {
            "env": env.episode_state(),
            "actions": torch.from_numpy(self.actions[:, :k].copy()),
            "ep_returns": self.ep_returns.tolist(),
            "finished": list(self.finished),
            "interval_reward": self.interval_reward,
            "interval_steps": self.interval_steps,
        }

    @classmethod
    def from_state(cls, env, s: dict[str, Any]) -> _Rollout:
        actions = s["actions"].numpy()
        obs = env.restore_episode_state(s["env"], actions)
        ro = cls(env, obs)
        ro.actions[:, : actions.shape[1]] = actions
        ro.ep_returns[:] = s["ep_returns"]
        ro.finished = list(s["finished"])
        ro.interval_reward, ro.interval_steps = s["interval_reward"], s["interval_steps"]
        return ro


class MASAC:
    """Multi-agent SAC (MASAC, MASAC-EA) and, with one agent, SAC (SAC, SAC-EA).

    Args:
        env: a :class:`masac.envs.AgileEyeBatchEnv` (batched simulator with an agent axis).
        ea: an :class:`masac.buffer.EAConfig` to enable Experience Assembling (``True``:
            ``EAConfig()``); ``None``, ``False`` or ``EAConfig(enabled=False)``: no assembly.
        **kwargs: fields of :class:`MASACConfig` (its defaults are the published ones).

    Random state: the learner draws from its own generators only (a NumPy ``Generator`` for
    the warm-up actions and the env's episode seeds, a ``torch.Generator`` for the initial
    weights and the policies' noise during training, another for :meth:`predict`, and the
    buffer's seeded sampler), all seeded from ``seed``. It never seeds or draws from torch's or
    NumPy's global generators and leaves torch's thread count as it found it, so the same seed
    gives bit-identical training whatever the caller does around it.

    The settings of the env a saved model was trained in: :meth:`load_env_settings`.
    """

    def __init__(self, env, ea=None, **kwargs):
        self.config = MASACConfig.from_dict(kwargs)
        self.env = env
        self.ea = _ea_config(ea)
        c = self.config
        c.check(experience_assembling=self.ea is not None, episode_steps=env.episode_steps)
        #: where the networks live (from ``device``)
        self.device = _device(c.device)
        if c.precision == "bf16-fused" and self.device.type != "cpu":
            raise InvalidValueError(
                f"precision: 'bf16-fused' runs on the CPU only, got device={c.device!r}; "
                "use 'bf16' or 'fp32' on a GPU"
            )
        #: the precision the updates run in (``config.precision`` with ``"auto"`` resolved)
        self.precision = _resolve_precision(c, self.device)
        self._compute_dtype = _COMPUTE_DTYPES[self.precision]
        #: the native kernel of ``"bf16-fused"`` (``"amx"``, ``"avx512-bf16"``, ``"avx512"``,
        #: ``"avx2"``, ``"portable"``: :func:`masac.agents.native_mlp.native_kernel`), None for
        #: torch's
        self.kernel = native_kernel() if self.precision == "bf16-fused" else None
        self.rng = np.random.default_rng(c.seed)
        # Three seeds, drawn in this order: the generator of predict(), the one of the initial
        # weights and of the noise of training, and the buffer's sampler.
        self._predict_gen = torch.Generator().manual_seed(int(self.rng.integers(2**62)))
        self._gen = torch.Generator().manual_seed(int(self.rng.integers(2**62)))
        g = self._gen
        self.n = env.num_agents
        self.obs_dim = env.agent_obs_dim
        self.act_dim = env.agent_act_dim
        joint_obs = self.n * self.obs_dim
        joint_act = self.n * self.act_dim
        # Line 2-5: per-agent actor, twin critics and their targets (which draw initial weights
        # of their own before taking the critics').
        self.actor = SquashedGaussianActors(
            self.n, self.obs_dim, self.act_dim, c.hidden, g, _actor_prior(env, c, self.n)
        )
        critic_hidden = c.hidden if c.critic_hidden is None else c.critic_hidden
        self._critic_hidden = critic_hidden
        norms = (c.critic_layer_norm, c.crossq)  # (layer_norm, batch_renorm)
        self.critic = TwinCritics(self.n, joint_obs, joint_act, critic_hidden, g, *norms)
        # with ``crossq`` the target critics are kept (a checkpoint has them) but never read
        self.critic_target = TwinCritics(self.n, joint_obs, joint_act, critic_hidden, g, *norms)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        for net in (self.actor, self.critic, self.critic_target):
            net.to(self.device)
        self.log_alpha = torch.full(
            (self.n,), float(np.log(c.init_alpha)), device=self.device, requires_grad=True
        )
        self.target_entropy = -float(self.act_dim) if c.target_entropy is None else float(c.target_entropy)
        # Adam with its fused kernel: one call updates all of an optimiser's tensors
        self.actor_opt = _adam(self.actor.parameters(), c.learning_rate)
        self.critic_opt = _adam(self.critic.parameters(), c.learning_rate)
        self.alpha_opt = _adam([self.log_alpha], c.learning_rate)
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        # the network inputs' fixed linear map (AgileEyeBatchEnv.normalize) as a matrix
        d = self.obs_dim
        self._normalize = env.normalize(torch.eye(d, dtype=torch.float32)).contiguous()
        # agent i's joint action in its actor loss: its own fresh action (own[i]) among the
        # others' held fixed
        own = torch.eye(self.n, dtype=torch.bool).repeat_interleave(self.act_dim, dim=1)
        self._own_action = own.unsqueeze(1).to(self.device)  # (N, 1, N * act)
        self._batch_arrays: dict[str, np.ndarray] | None = None
        self._losses = {"critic": self._critic_loss, "actor": self._actor_loss}
        self._compiled: dict[str, Callable] = {}
        self._compile_failed = False
        # precision "bf16-fused": the whole update in one native call, on the tensors' arrays
        # (built at the first update, after any checkpoint has been loaded into the tensors)
        self._native_update = None
        self._pending_stats: dict[str, torch.Tensor] | None = None
        # Line 1: the replay buffer D.
        self.buffer = env.make_buffer(capacity=c.buffer_size, ea=self.ea, seed=int(self.rng.integers(2**62)))
        # what stores the robots' transitions in it: n-step windows (n = 1: each as it comes)
        self._writer = NStepWriter(self.buffer, c.n_step, c.gamma)
        #: the discount of a (non-terminal) row's bootstrap
        self._bootstrap = float(c.gamma) ** c.n_step
        #: environment steps (summed over the robots) of training so far
        self.num_timesteps = 0
        #: gradient steps so far
        self.num_updates = 0
        #: one entry per log interval (see :meth:`learn`)
        self.logs: list[dict[str, float]] = []
        #: environment steps stored in the current replay buffer (the warm-up counts these)
        self._buffer_steps = 0
        self._train_seconds = 0.0
        self._last_stats: dict[str, float] = {}
        self._rollout: _Rollout | None = None
        # set by load(): the episodes in progress when the model was saved, and what a resume
        # cannot restore
        self._saved_rollout: dict[str, Any] | None = None
        self._resume_losses: list[str] = []

    # ---------------------------------------------------------------------------------------
    # acting
    # ---------------------------------------------------------------------------------------
    def _inputs(self, obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Network inputs ``(agents, batch, obs_dim)`` from observations ``(batch, agents, obs_dim)``."""
        x = torch.as_tensor(obs, dtype=torch.float32)
        return (x @ self._normalize).transpose(0, 1)

    def _act(self, obs: np.ndarray, deterministic: bool, generator: torch.Generator) -> np.ndarray:
        """The policies' actions ``(batch, agents, act_dim)`` for observations ``(batch, agents,
        obs_dim)``; the noise is drawn from ``generator`` (on the CPU, whatever the device)."""
        x = self._inputs(obs).to(self.device)
        noise = None
        if not deterministic:
            noise = torch.randn((self.n, x.shape[1], self.act_dim), generator=generator).to(self.device)
        # "bf16-fused" is the arithmetic of the updates; the policy acts in float32, the
        # arithmetic of an exported policy (so predict() and the export agree)
        dt = None if self._compute_dtype == FUSED else self._compute_dtype
        a, _ = self.actor(x, deterministic=deterministic, noise=noise, compute_dtype=dt)
        return a.transpose(0, 1).cpu().numpy().astype(np.float64)

    def _observations(self, observation: Any) -> tuple[np.ndarray, bool]:
        obs = np.asarray(observation, dtype=np.float32)
        shape = (self.n, self.obs_dim)
        if obs.ndim not in (2, 3) or obs.shape[-2:] != shape:
            raise InvalidValueError(
                f"observation: expected shape {shape} or (batch, {shape[0]}, {shape[1]}), got {obs.shape}"
            )
        return (obs[None], True) if obs.ndim == 2 else (obs, False)

    @torch.no_grad()
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """Stable-Baselines3's ``predict``: ``(actions, state)``.

        ``actions`` ``(batch, agents, act_dim)`` in ``[-1, 1]`` for observations
        ``(batch, agents, obs_dim)`` (a single ``(agents, obs_dim)`` gives ``(agents,
        act_dim)``). ``deterministic=False`` (SB3's default) samples the policies, with noise
        from the learner's own ``predict`` generator (training's stream is not touched);
        ``deterministic=True`` gives the policies' means, as the evaluation uses. The policies
        have no recurrent state: ``state`` is returned as given and ``episode_start`` is
        ignored."""
        obs, single = self._observations(observation)
        a = self._act(obs, deterministic, self._predict_gen)
        return (a[0] if single else a), state

    @torch.no_grad()
    def _explore(self, obs: np.ndarray) -> np.ndarray:
        """Training's actions: the policies sampled with the training generator."""
        return self._act(np.asarray(obs, dtype=np.float32), False, self._gen)

    # ---------------------------------------------------------------------------------------
    # learning
    # ---------------------------------------------------------------------------------------
    def learn(
        self,
        total_timesteps: int,
        callback: Callable[[MASAC], bool | None] | None = None,
        log_interval: int = 2_000,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> MASAC:
        """Collects ``total_timesteps`` environment steps (summed over the batch of robots, in
        whole batch steps) and trains on them; returns ``self``.

        ``reset_num_timesteps=True`` (SB3's default) starts a new run: the step counter and its
        schedules restart at 0 and every robot starts a new episode (the replay buffer, the
        networks and the number of updates are kept). ``False`` goes on: ``total_timesteps``
        more steps, the counter, the log and assembly schedules and the episodes in progress
        continue where the last ``learn`` stopped, or where the loaded checkpoint was saved
        (bit for bit, when it was saved with its buffer: see :meth:`save`).

        The first ``learning_starts`` steps stored in an empty replay buffer are collected
        with uniform random actions and no gradient steps (the warm-up). Every
        ``log_interval`` steps (multiples of it) an entry is appended to :attr:`logs`
        (``timesteps``, ``updates``, ``time`` in seconds of training, ``reward_per_step`` of
        the interval, mean ``episode_return`` and number of ``episodes`` finished in it, and
        the last update's losses) and then ``callback(self)`` runs; if it returns ``False``,
        training stops there. With ``torch_threads`` set (default 1), torch runs on that many
        threads during the call and gets its previous setting back on return.
        """
        from tqdm.auto import tqdm

        total = _count("total_timesteps", total_timesteps, 0)
        log_interval = _count("log_interval", log_interval, 1)
        c = self.config
        env = self.env
        if not env.autoreset:
            raise InvalidValueError("env: learn() needs an env with autoreset=True")
        if reset_num_timesteps:
            self.num_timesteps = 0
            self._train_seconds = 0.0
            self._rollout = None
            self._saved_rollout = None
            self._resume_losses = []
        else:
            self._resume(env)
        target = self.num_timesteps + total
        threads = torch.get_num_threads()
        if c.torch_threads is not None:
            torch.set_num_threads(c.torch_threads)
        arithmetic = self.precision + (f" on {self.kernel}" if self.kernel else "")
        bar = tqdm(total=total, disable=not progress_bar, desc=f"{self.name} ({arithmetic})", unit="step")
        t0 = time.perf_counter() - self._train_seconds
        try:
            if self._rollout is None:
                self._rollout = _Rollout(env, env.reset(seed=int(self.rng.integers(2**31))))
                self._writer.clear()
            ro = self._rollout
            writer = self._writer
            writer.buffer = self.buffer  # load() may have put in the saved buffer
            robots = np.arange(env.num_envs)
            while self.num_timesteps < target:
                # Lines 8-11: every agent acts on its own input (uniformly at random while the
                # buffer warms up).
                warm_up = self._buffer_steps < c.learning_starts
                if warm_up:
                    actions = self.rng.uniform(-1, 1, size=(env.num_envs, self.n, self.act_dim))
                else:
                    actions = self._explore(ro.obs)
                ro.actions[robots, env.step_in_episode] = actions
                # Lines 12-13: step the robots and store the transitions.
                ro.obs, rewards, terminated, truncated, info = env.step(actions)
                env.store(writer, actions, rewards, terminated, truncated, info)
                self._buffer_steps += env.num_envs
                ro.ep_returns += rewards.sum(axis=1)
                ro.interval_reward += float(rewards.sum())
                ro.interval_steps += env.num_envs
                done = terminated | truncated
                ro.finished += ro.ep_returns[done].tolist()
                ro.ep_returns[done] = 0.0
                before = self.num_timesteps
                self.num_timesteps += env.num_envs
                bar.update(env.num_envs)
                # Lines 15-25: Experience Assembling over the stored trajectories.
                if self.ea is not None and _crossed(before, self.num_timesteps, c.assemble_every):
                    self.buffer.assemble()
                # Lines 26-34: gradient steps.
                if self._buffer_steps >= c.learning_starts and len(self.buffer) >= c.batch_size:
                    for _ in range(c.gradient_steps):
                        self._pending_stats = self._train_step()
                if _crossed(before, self.num_timesteps, log_interval):
                    ro.mark(env)
                    entry = self._log_entry(ro, time.perf_counter() - t0)
                    bar.set_postfix(reward_per_step=f"{entry['reward_per_step']:.4f}")
                    if callback is not None and callback(self) is False:
                        break
            ro.mark(env)
        finally:
            self._train_seconds = time.perf_counter() - t0
            bar.close()
            if c.torch_threads is not None:
                torch.set_num_threads(threads)
        return self

    def _log_entry(self, ro: _Rollout, seconds: float) -> dict[str, float]:
        # reward per robot step over the interval (summed over agents): a tracking measure
        # that does not depend on how long episodes last
        entry = {
            "timesteps": self.num_timesteps,
            "updates": self.num_updates,
            "time": seconds,
            "reward_per_step": ro.interval_reward / max(ro.interval_steps, 1),
            "episode_return": float(np.mean(ro.finished)) if ro.finished else float("nan"),
            "episodes": len(ro.finished),
            **self._stats(),
        }
        ro.interval_reward, ro.interval_steps, ro.finished = 0.0, 0, []
        self.logs.append(entry)
        return entry

    def _resume(self, env) -> None:
        """Prepares ``learn(..., reset_num_timesteps=False)``: the episodes in progress of the
        last call, or of the loaded checkpoint; warns about whatever cannot be restored."""
        losses = self._resume_losses
        self._resume_losses = []
        if self._rollout is not None and not self._rollout.matches(env):
            losses.append(
                "the env was reset or stepped since the last learn(): every robot starts a new episode"
            )
            self._rollout = None
        saved, self._saved_rollout = self._saved_rollout, None
        if saved is not None:
            ours = {k: v for k, v in env.spec_dict().items() if k != "num_threads"}
            theirs = {k: v for k, v in saved["spec"].items() if k != "num_threads"}
            if env.num_envs != saved["state"]["env"]["num_envs"] or ours != theirs:
                losses.append(
                    f"the env differs from the one the model was saved in "
                    f"({env.num_envs} robots {ours}, saved: "
                    f"{saved['state']['env']['num_envs']} robots {theirs}): every "
                    "robot starts a new episode"
                )
            else:
                self._rollout = _Rollout.from_state(env, saved["state"])
                self._writer.restore(saved["state"].get("n_step"))
        if losses:
            warnings.warn("resuming training without " + "; ".join(losses) + ".", stacklevel=3)

    def train_step(self) -> dict[str, float]:
        """One gradient step for every agent (Algorithm 1, lines 27-33); returns its losses
        (``critic_loss``, ``actor_loss``), the mean temperature ``alpha`` and mean ``q``."""
        return {k: float(v.mean()) for k, v in self._train_step().items()}

    def _batch(self) -> dict[str, torch.Tensor]:
        """A batch from the replay buffer as the update's tensors, on the learner's device.

        The buffer fills preallocated arrays, which the tensors view (no copy) on the CPU; on a
        GPU everything the update reads (the noise of the policies included) travels in one
        transfer."""
        c, n = self.config, self.n
        B = c.batch_size
        if self._batch_arrays is None:
            d = self.buffer.config
            N, f32 = d["num_agents"], np.float32
            shapes = {"obs": (N, d["obs_dim"]), "ref": (N, d["ref_dim"]), "dyn": (d["dyn_dim"],)}
            arrays = {}
            for k, shape in shapes.items():
                arrays[k] = np.empty((B, *shape), f32)
                arrays["next_" + k] = np.empty((B, *shape), f32)
            arrays["action"] = np.empty((B, N, d["act_dim"]), f32)
            arrays["reward"] = np.empty((B, N), f32)
            arrays["terminated"] = np.empty((B,), bool)
            self._batch_arrays = arrays
            self._discount = np.empty((B,), f32)
        b = self.buffer.sample(B, out=self._batch_arrays)
        env = self.env
        obs = np.stack([env.compose(b, next=False), env.compose(b, next=True)])  # (2, B, N, obs)
        inputs = torch.from_numpy(obs).to(torch.float32) @ self._normalize
        # the policies' noise at the next and the current states
        noise = torch.randn((2, n, B, self.act_dim), generator=self._gen)
        t = {
            "inputs": inputs,
            "action": torch.from_numpy(b["action"]).reshape(B, -1),  # (B, N * act)
            "reward": torch.from_numpy(b["reward"]),  # (B, N)
            # gamma^n (1 - terminated): truncations bootstrap
            "discount": torch.from_numpy(np.multiply(~b["terminated"], self._bootstrap, out=self._discount)),
            "noise": noise,
        }
        if self.device.type != "cpu":
            sizes = [v.numel() for v in t.values()]
            flat = torch.cat([v.reshape(-1) for v in t.values()]).to(self.device)
            t = {k: part.view(v.shape) for (k, v), part in zip(t.items(), flat.split(sizes), strict=True)}
        return t

    def _critic_loss(self, inputs, action, reward, discount, noise, alpha):
        """The soft Bellman residual of both critics of every agent (Eqs. 4-8), and the
        critics' values."""
        dt = self._compute_dtype
        B = action.shape[0]
        s2 = inputs[1].transpose(0, 1)  # (N, B, obs): each agent's input at the next state
        x, x2 = inputs[0].reshape(B, -1), inputs[1].reshape(B, -1)  # the centralised inputs
        # Eq. 8: soft target with the target critics and the next actions of every agent.
        with torch.no_grad():
            a2, logp2 = self.actor(s2, noise=noise[0], compute_dtype=dt)  # (N, B, act), (N, B)
            a2 = a2.transpose(0, 1).reshape(B, -1)
        if self.config.crossq:
            # CrossQ: the critics themselves on (s, a) and (s', a') as one batch, whose
            # statistics normalise both halves; the next values are held fixed
            self.critic.train()
            q_both = self.critic(torch.cat([x, x2]), torch.cat([action, a2]), dt)  # (2, N, 2B)
            q, q2 = q_both[..., :B], q_both[..., B:].detach()
        else:
            with torch.no_grad():
                q2 = self.critic_target(x2, a2, dt)
        with torch.no_grad():
            soft_q2 = torch.minimum(q2[0], q2[1]) - alpha[:, None] * logp2  # (N, B)
            y = torch.addcmul(reward.T, discount, soft_q2)
        if not self.config.crossq:
            # Eqs. 4-6: both critics of every agent on the stored actions
            q = self.critic(x, action, dt)  # (2, N, B)
        # the loss sums over agents and critics the mean over the batch of 0.5 (Q - y)^2
        critic_loss = nn_functional.mse_loss(q, y.expand_as(q), reduction="sum") * (0.5 / B)
        return critic_loss, q.detach()

    def _actor_loss(self, inputs, noise, alpha):
        """Eq. 11 for every agent, and the log-probabilities of the fresh actions."""
        dt = self._compute_dtype
        B = inputs.shape[1]
        s, x = inputs[0].transpose(0, 1), inputs[0].reshape(B, -1)
        a_new, logp = self.actor(s, noise=noise[1], compute_dtype=dt)  # (N, B, act), (N, B)
        joint = a_new.transpose(0, 1).reshape(B, -1)  # (B, N * act)
        if self.n > 1:
            # agent i's joint action: its own fresh action, the other agents' fresh from their
            # current policies but held fixed
            joint = torch.where(self._own_action, joint, joint.detach())  # (N, B, N * act)
        # the critics only pass gradients through to the actions here (detach=True: their
        # weights' gradients would be discarded, so autograd skips them); CrossQ's critics
        # normalise with their running statistics here
        if self.config.crossq:
            self.critic.eval()
        q = self.critic(x, joint, dt, detach=True)
        q_pi = torch.minimum(q[0], q[1])  # (N, B)
        actor_loss = (alpha[:, None] * logp - q_pi).sum() / B
        return actor_loss, logp.detach()

    def _loss(self, name: str, *args):
        """Runs one of the losses (``critic``, ``actor``), compiled with ``torch.compile`` when
        ``compile=True``. Where its first compiled call fails, training warns and goes on with
        the uncompiled losses."""
        fn = self._losses[name]
        if not self.config.compile or self._compile_failed:
            return fn(*args)
        compiled = self._compiled.get(name)
        if compiled is not None:
            return compiled(*args)
        compiled = torch.compile(fn)
        try:
            out = compiled(*args)
        except Exception as exc:  # noqa: BLE001 - whatever stops the compiler, fall back
            self._compile_failed = True
            warnings.warn(
                f"compile: torch.compile failed ({type(exc).__name__}: "
                f"{(str(exc).strip().splitlines() or [''])[0]}); training goes on uncompiled",
                stacklevel=4,
            )
            return fn(*args)
        self._compiled[name] = compiled
        return out

    def _native(self):
        """The native update of ``precision="bf16-fused"``: ``masac._native.SacUpdate`` on the
        arrays of this learner's tensors, built once (Adam's states created as torch creates
        them, so that a checkpoint holds them either way)."""
        if self._native_update is None:
            from masac import _native

            c = self.config

            def arrays(tensors):
                return [t.detach().numpy() for t in tensors]

            def adam_states(opt):
                params = opt.param_groups[0]["params"]
                for p in params:
                    if not opt.state.get(p):
                        opt.state[p] = {
                            "step": torch.zeros((), dtype=torch.float32),
                            "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                            "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format),
                        }
                st = [opt.state[p] for p in params]
                return (
                    arrays(s["exp_avg"] for s in st),
                    arrays(s["exp_avg_sq"] for s in st),
                    arrays(s["step"].view(1) for s in st),
                )

            group = self.critic_opt.param_groups[0]
            prior = self.actor.prior
            self._native_update = _native.SacUpdate(
                self.n,
                self.obs_dim,
                self.act_dim,
                c.batch_size,
                list(c.hidden),
                list(self._critic_hidden),
                None if prior is None else prior.contiguous().numpy(),
                arrays(self.actor.parameters()),
                arrays(self._critic_params),
                arrays(self._target_params),
                self.log_alpha.detach().numpy(),
                adam_states(self.actor_opt),
                adam_states(self.critic_opt),
                adam_states(self.alpha_opt),
                group["lr"],
                group["betas"],
                group["eps"],
                c.tau,
                self.target_entropy,
                c.autotune_alpha,
                c.critic_layer_norm,
                kernel=self.kernel,
                threads=c.torch_threads or torch.get_num_threads(),
            )
        return self._native_update

    def _train_step(self) -> dict[str, torch.Tensor]:
        """:meth:`train_step`, its statistics left as tensors (reading them waits for the
        device and costs a conversion: the learning loop reads them when it logs)."""
        b = self._batch()
        if self._compute_dtype == FUSED:
            # Eqs. 4-11, the temperatures and line 32 in one native call (masac._native.SacUpdate)
            keys = ("inputs", "action", "reward", "discount", "noise")
            stats = self._native().step(*(b[k].numpy() for k in keys))
            self.num_updates += 1
            return dict(
                zip(("critic_loss", "actor_loss", "q", "alpha"), map(torch.tensor, stats), strict=True)
            )
        return self._train_step_torch(b)

    def _train_step_torch(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The update on batch ``b`` with torch's autograd (every precision; with
        ``"bf16-fused"`` the networks' passes are the native ones, the rest torch's: the
        reference the native update is tested against)."""
        c = self.config
        alpha = self.log_alpha.exp().detach()  # (N,)

        # Eqs. 4-8: the critics on the soft Bellman residual.
        critic_loss, q = self._loss(
            "critic", b["inputs"], b["action"], b["reward"], b["discount"], b["noise"], alpha
        )
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        _adam_step(self.critic_opt)

        # Eq. 11: each actor against its own centralised critic (just updated).
        actor_loss, logp = self._loss("actor", b["inputs"], b["noise"], alpha)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        _adam_step(self.actor_opt)

        # Temperature of every agent towards the target entropy -|A_i|: the gradient of
        # -(log_alpha_i * (log pi_i + target)).mean() is written down directly.
        if c.autotune_alpha:
            self.log_alpha.grad = -(logp + self.target_entropy).mean(-1)
            _adam_step(self.alpha_opt)

        # Line 32: Polyak averaging of the target critics.
        if not c.crossq:
            with torch.no_grad():
                torch._foreach_lerp_(self._target_params, self._critic_params, c.tau)
        self.num_updates += 1
        # the statistics (the means of alpha and q are taken when they are read)
        return {
            "critic_loss": critic_loss.detach(),
            "actor_loss": actor_loss.detach(),
            "alpha": alpha,
            "q": q,
        }

    def _stats(self) -> dict[str, float]:
        """The last update's statistics as numbers (converted once, when asked for)."""
        if self._pending_stats is not None:
            self._last_stats = {k: float(v.mean()) for k, v in self._pending_stats.items()}
            self._pending_stats = None
        return self._last_stats

    # ---------------------------------------------------------------------------------------
    # persistence
    # ---------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        """``MASAC``, ``MASAC-EA``, ``SAC`` or ``SAC-EA`` (``-EA``: assembly enabled)."""
        base = "MASAC" if self.n > 1 else "SAC"
        return base + ("-EA" if self.ea is not None else "")

    @staticmethod
    def buffer_path(path: str | os.PathLike) -> Path:
        """Where ``save(path, include_buffer=True)`` writes the replay buffer: beside the
        model, ``<path>.buffer.eab``."""
        path = Path(path)
        return path.with_name(path.name + ".buffer.eab")

    @staticmethod
    def _fingerprint(buffer) -> dict[str, int]:
        """What ties a buffer file to the model file saved with it."""
        s = buffer.stats()
        return {
            "seed": int(buffer.config["seed"]),
            "rows_added_total": int(s["rows_added_total"]),
            "assembly_passes": int(s["assembly_passes"]),
        }

    def save(self, path: str | os.PathLike, include_buffer: bool = False) -> Path:
        """Writes the model to ``path`` atomically and returns the path.

        The file holds the networks, the optimisers' states, the temperatures, the settings
        (learner, Experience Assembling, env: :meth:`load_env_settings`), the counters and
        logs, the state of every random generator, and the episodes in progress (each robot's
        episode seed and actions so far, from which they are replayed exactly). Only tensors
        and plain data: :meth:`load` reads it with ``torch.load(weights_only=True)``.

        ``include_buffer=True`` also writes the replay buffer, atomically, to
        :meth:`buffer_path` (``<path>.buffer.eab``; written first, and recognised by the model
        file, so a crash between the two writes is detected on loading). With it,
        ``MASAC.load(path).learn(n, reset_num_timesteps=False)`` gives bit for bit what
        training on without stopping would have. Without it a resumed run starts from an
        empty buffer (warm-up again) and says so.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        spec = {
            k: (os.fspath(v) if isinstance(v, os.PathLike) else v) for k, v in self.env.spec_dict().items()
        }
        buffer = None
        if include_buffer:
            bpath = self.buffer_path(path)
            self.buffer.save(bpath)
            buffer = {"file": bpath.name, "fingerprint": self._fingerprint(self.buffer)}
        rollout = None
        if self._rollout is not None and self._rollout.matches(self.env):
            rollout = self._rollout.to_state(self.env)
            rollout["n_step"] = self._writer.state()
        state = {
            "format": FORMAT,
            "name": self.name,
            "config": asdict(self.config),
            # what the updates ran in ("auto" resolved): loading elsewhere keeps it or warns
            "arithmetic": {"precision": self.precision, "kernel": self.kernel},
            "env": spec,
            "dims": {"num_agents": self.n, "obs_dim": self.obs_dim, "act_dim": self.act_dim},
            "ea": None if self.ea is None else dataclasses.asdict(self.ea),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "optim": [o.state_dict() for o in (self.actor_opt, self.critic_opt, self.alpha_opt)],
            "num_timesteps": self.num_timesteps,
            "num_updates": self.num_updates,
            "logs": json.dumps(self.logs),
            "train_seconds": self._train_seconds,
            "buffer_steps": self._buffer_steps,
            "last_stats": dict(self._stats()),
            "rng": json.dumps(self.rng.bit_generator.state),
            "torch_rng": self._gen.get_state(),
            "predict_rng": self._predict_gen.get_state(),
            "rollout": rollout,
            "buffer": buffer,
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

    def _restore_arithmetic(self, saved: dict[str, Any], path, strict: bool) -> None:
        """The saved precision and kernel where this host runs them, else a warning naming
        both (``strict``: an error)."""
        precision, kernel = saved["precision"], saved["kernel"]
        if precision == "bf16-fused" and self.device.type != "cpu":
            here = (self.precision, self.kernel)
        elif precision == "bf16-fused":
            self.precision, self._compute_dtype = precision, FUSED
            self.kernel = kernel if kernel in native_kernels() else native_kernel()
            here = (precision, self.kernel)
        else:
            self.precision, self._compute_dtype, self.kernel = precision, _COMPUTE_DTYPES[precision], None
            here = (precision, None)
        if here == (precision, kernel):
            return

        def said(p, k):
            return f"precision {p!r}" + (f" on the {k!r} kernel" if k else "")

        why = f"{path} was trained in {said(precision, kernel)}, which this host cannot run; training goes on in {said(*here)}"
        if here[0] == precision and {here[1], kernel} <= _FMA_KERNELS:
            # the FMA kernels sum every entry alike: the same bits, at another speed
            warnings.warn(f"{why}, the same arithmetic (the FMA kernels give the same bits)", stacklevel=3)
            return
        if strict:
            raise InvalidValueError(f"strict: {why}, no longer bit for bit")
        warnings.warn(f"{why}, no longer bit for bit", stacklevel=3)

    @staticmethod
    def _read(path: str | os.PathLike) -> dict[str, Any]:
        """The checkpoint's dict, read with ``weights_only=True`` (no code runs)."""
        p = Path(path)
        if not p.exists():
            raise MasacIOError(f"path: {path}: no such file")
        if p.is_dir():
            raise MasacIOError(f"path: {path} is a directory, not a model file")
        if not zipfile.is_zipfile(p):  # what torch.save writes
            raise CorruptFileError(f"path: {path} is not a masac model file")
        try:
            state = torch.load(p, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as exc:
            if "Weights only load failed" not in str(exc):
                raise CorruptFileError(f"path: {path} is not a masac model file ({exc})") from None
            why = [line for line in str(exc).splitlines() if "GLOBAL" in line or "global" in line]
            raise CorruptFileError(
                f"path: {path} holds objects other than tensors and plain data, which masac "
                "refuses to load (loading them could run code from the file)"
                + (f": {why[0].strip()}" if why else "")
            ) from None
        except (RuntimeError, EOFError, ValueError, zipfile.BadZipFile, OSError) as exc:
            raise CorruptFileError(f"path: {path} is not a masac model file ({exc})") from None
        if not isinstance(state, dict) or state.get("format") not in _FORMATS:
            raise CorruptFileError(f"path: {path} is not a masac model file")
        return state

    @classmethod
    def load_env_settings(cls, path: str | os.PathLike) -> dict[str, Any]:
        """The settings of the env the model at ``path`` was trained in, without building the
        model: the keyword arguments of :class:`~masac.envs.AgileEyeBatchEnv` (``agents``,
        ``observation``, ``control_mode``, ``bed``, ``episode_steps``, ``reward``, ...) that
        ``AgileEyeBatchEnv.from_spec_dict`` takes."""
        return dict(cls._read(path)["env"])

    @classmethod
    def load(
        cls,
        path: str | os.PathLike,
        env=None,
        *,
        buffer: bool = True,
        device: str | None = None,
        strict: bool = False,
    ) -> MASAC:
        """Loads a model saved by :meth:`save`.

        ``env``: the env to act and train in; None builds one from the saved settings, with as
        many robots as training used (one for files without that record). It must have the
        saved agents and observation and action sizes. ``MASAC.load`` of a single-agent model
        gives a :class:`SAC`; ``SAC.load`` refuses a multi-agent one.

        ``buffer``: read the replay buffer saved beside the model (``include_buffer=True``),
        if there is one; with ``False`` a resumed run starts from an empty buffer. Whatever a
        resume cannot restore (no buffer, an env of other settings, a file of format v1) is
        named in a warning when ``learn(..., reset_num_timesteps=False)`` starts.

        ``device``: where the loaded networks live (``"cpu"``, ``"cuda"``, ``"auto"``); None:
        the saved ``device`` setting, or the CPU, with a warning, for a model saved on a GPU
        when torch sees none here.

        The updates go on in the precision and on the native kernel the model was trained in
        (``"auto"`` is not resolved anew); where this host cannot run them (a bfloat16 model
        trained on AMX loaded on a CPU without it, say) the load warns, naming both, and
        training goes on in this host's arithmetic, no longer bit for bit (``strict=True``
        refuses instead); one FMA kernel for another (``"avx512"``, ``"avx2"``,
        ``"portable"``) gives the same bits, and the warning says so.
        """
        from masac.buffer import EABuffer, EAConfig
        from masac.envs import AgileEyeBatchEnv

        state = cls._read(path)
        rollout = state.get("rollout")
        if env is None:
            num_envs = rollout["env"]["num_envs"] if rollout is not None else 1
            env = AgileEyeBatchEnv.from_spec_dict(state["env"], num_envs=num_envs)
        dims = state.get("dims")
        if dims is not None:
            have = {"num_agents": env.num_agents, "obs_dim": env.agent_obs_dim, "act_dim": env.agent_act_dim}
            if have != dims:
                raise InvalidValueError(f"env: the model at {path} acts for {dims}, the env has {have}")
        model_cls = SAC if cls is MASAC and env.num_agents == 1 else cls
        ea = None if state["ea"] is None else EAConfig(**state["ea"])
        config = dict(state["config"])
        if device is not None:
            config["device"] = device
        elif str(config.get("device", "cpu")).startswith("cuda") and not torch.cuda.is_available():
            warnings.warn(
                f"device: {path} was saved with device={config['device']!r}, but torch sees no "
                "CUDA GPU here: the model is loaded on the CPU",
                stacklevel=2,
            )
            config["device"] = "cpu"
        model = model_cls(env, ea=ea, **config)
        if state.get("arithmetic") is not None:
            model._restore_arithmetic(state["arithmetic"], path, strict)
        try:
            model.actor.load_state_dict(state["actor"])
            model.critic.load_state_dict(state["critic"])
            model.critic_target.load_state_dict(state["critic_target"])
        except RuntimeError as exc:
            raise InvalidValueError(
                f"env: the networks at {path} do not fit this env: {str(exc).splitlines()[0]}"
            ) from None
        with torch.no_grad():
            model.log_alpha.copy_(state["log_alpha"])
        for o, s in zip((model.actor_opt, model.critic_opt, model.alpha_opt), state["optim"], strict=True):
            flags = {k: o.defaults[k] for k in ("fused", "foreach")}
            o.load_state_dict(s)
            for group in o.param_groups:  # this version's kernel, whatever the file's was
                group.update(flags)
        model.num_timesteps = state["num_timesteps"]
        model.num_updates = state["num_updates"]
        model.logs = json.loads(state["logs"])
        if state["format"] == "masac-model-v1":
            model._resume_losses.append(
                f"the random generators' states and the episodes in progress ({path} is of format v1)"
            )
            return model
        model._train_seconds = state["train_seconds"]
        model._last_stats = dict(state["last_stats"])
        model.rng.bit_generator.state = json.loads(state["rng"])
        model._gen.set_state(state["torch_rng"])
        model._predict_gen.set_state(state["predict_rng"])
        if rollout is not None:
            model._saved_rollout = {"state": rollout, "spec": state["env"]}
        elif model.num_timesteps > 0:
            model._resume_losses.append(
                "the episodes in progress (the env was reset or stepped "
                "between learn() and save()): every robot starts a new "
                "episode"
            )
        saved = state["buffer"]
        problem = None
        if saved is None:
            problem = "saved without include_buffer=True"
        elif not buffer:
            problem = "loaded with buffer=False"
        else:
            bpath = Path(path).with_name(saved["file"])
            if not bpath.exists():
                problem = f"{bpath} is missing"
            else:
                loaded = EABuffer.load(bpath)
                if cls._fingerprint(loaded) != saved["fingerprint"]:
                    problem = f"{bpath} was written by another save"
                else:
                    model.buffer = loaded
                    model._buffer_steps = state["buffer_steps"]
        if problem is not None and state["buffer_steps"] > 0:
            model._resume_losses.append(
                f"the replay buffer ({problem}): it starts empty, so "
                "the first learning_starts steps are warm-up again"
            )
        return model


class SAC(MASAC):
    """Single-agent SAC (``ea=None``) or SAC-EA: the same algorithm with one agent commanding
    all three motors (the paper's baselines). ``env`` must be an
    :class:`~masac.envs.AgileEyeBatchEnv` with ``agents="single"``; ``SAC.load`` refuses a
    multi-agent model, and ``MASAC.load`` of a single-agent model gives a ``SAC``."""

    def __init__(self, env, ea=None, **kwargs):
        if env.num_agents != 1:
            raise InvalidValueError(
                f"env: SAC needs an AgileEyeBatchEnv(agents='single'), got "
                f"one with {env.num_agents} agents (agents={env.agents!r})"
            )
        super().__init__(env, ea=ea, **kwargs)
