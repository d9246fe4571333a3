"""MASAC and MASAC-EA: multi-agent soft actor-critic with Experience Assembling.

This module follows the paper's Algorithm 1 from top to bottom (the learner's construction and
its learning loop; the steps it calls live beside it, one job a module):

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

Beside this module:

- :mod:`masac.agents.losses`: the critics', actors' and temperatures' losses and the update step
  with torch's autograd (step 4);
- :mod:`masac.agents.native_update`: the same update in one native call
  (``precision="bf16-fused"`` or ``"fp32-fused"``);
- :mod:`masac.agents.precision`: which arithmetic and native kernel the updates run in;
- :mod:`masac.agents.persistence`: ``save``, ``load``, ``load_env_settings`` and resuming;
- :mod:`masac.agents.rollout`: what the loop carries between steps (and its checkpointed form);
- :mod:`masac.agents.networks`, :mod:`masac.agents.config`: the networks and the settings.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch

from masac.agents.config import MASACConfig
from masac.agents.losses import TorchUpdate, adam
from masac.agents.native_mlp import FUSED_OPERANDS
from masac.agents.native_update import NativeUpdate
from masac.agents.networks import SquashedGaussianActors, TwinCritics
from masac.agents.persistence import SaveLoad
from masac.agents.precision import COMPUTE_DTYPES, kernel_of, resolve_precision
from masac.agents.rollout import Rollout
from masac.errors import InvalidValueError
from masac.n_step import NStepWriter
from masac.reference_fit import fit_weights

__all__ = ["MASAC", "SAC", "MASACConfig"]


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


def _count(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidValueError(f"{name}: expected an integer, got {value!r}")
    if value < minimum:
        raise InvalidValueError(f"{name}: must be at least {minimum}, got {value}")
    return int(value)


class MASAC(SaveLoad, TorchUpdate, NativeUpdate):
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

    The settings of the env a saved model was trained in: :meth:`load_env_settings`. Saving,
    loading and resuming are :class:`~masac.agents.persistence.SaveLoad`'s, the losses and the
    autograd update :class:`~masac.agents.losses.TorchUpdate`'s, the native update
    :class:`~masac.agents.native_update.NativeUpdate`'s.
    """

    def __init__(self, env, ea=None, **kwargs):
        self.config = MASACConfig.from_dict(kwargs)
        self.env = env
        self.ea = _ea_config(ea)
        c = self.config
        c.check(experience_assembling=self.ea is not None, episode_steps=env.episode_steps)
        #: where the networks live (from ``device``)
        self.device = _device(c.device)
        if c.precision in FUSED_OPERANDS and self.device.type != "cpu":
            raise InvalidValueError(
                f"precision: {c.precision!r} runs on the CPU only, got device={c.device!r}; "
                "use 'bf16' or 'fp32' on a GPU"
            )
        #: the precision the updates run in (``config.precision`` with ``"auto"`` resolved)
        self.precision = resolve_precision(c, self.device)
        self._compute_dtype = COMPUTE_DTYPES[self.precision]
        #: the native kernel of a fused precision (``"amx"``, ``"avx512-bf16"``, ``"avx512"``,
        #: ``"avx2"``, ``"portable"``: :func:`masac.agents.native_mlp.native_kernel` of its
        #: operands), None for torch's
        self.kernel = kernel_of(self.precision)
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
        self.actor_opt = adam(self.actor.parameters(), c.learning_rate)
        self.critic_opt = adam(self.critic.parameters(), c.learning_rate)
        self.alpha_opt = adam([self.log_alpha], c.learning_rate)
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
        # a fused precision: the whole update in one native call, on the tensors' arrays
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
        self._rollout: Rollout | None = None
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
        # a fused precision is the arithmetic of the updates; the policy acts in float32, the
        # arithmetic of an exported policy (so predict() and the export agree)
        dt = None if self._operands else self._compute_dtype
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
        training stops there. With ``torch_threads`` set (default 1), the learner computes on
        that many threads during the call (torch's on the torch path; the native update's on
        the native path, torch then on one) and torch gets its previous setting back on
        return.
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
        with self._torch_threads():
            arithmetic = self.precision + (f" on {self.kernel}" if self.kernel else "")
            bar = tqdm(total=total, disable=not progress_bar, desc=f"{self.name} ({arithmetic})", unit="step")
            t0 = time.perf_counter() - self._train_seconds
            try:
                if self._rollout is None:
                    self._rollout = Rollout(env, env.reset(seed=int(self.rng.integers(2**31))))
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
        return self

    @contextlib.contextmanager
    def _torch_threads(self) -> Iterator[None]:
        """torch's threads while the learner computes (``torch_threads``; one on the native
        path, whose update runs on ``torch_threads`` threads of its own), the caller's
        setting back afterwards."""
        c = self.config
        before = torch.get_num_threads()
        if c.torch_threads is not None:
            torch.set_num_threads(1 if self._operands else c.torch_threads)
        try:
            yield
        finally:
            if c.torch_threads is not None:
                torch.set_num_threads(before)

    def _log_entry(self, ro: Rollout, seconds: float) -> dict[str, float]:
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

    def train_step(self) -> dict[str, float]:
        """One gradient step for every agent (Algorithm 1, lines 27-33); returns its losses
        (``critic_loss``, ``actor_loss``), the mean temperature ``alpha`` and mean ``q``."""
        with self._torch_threads():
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

    def _train_step(self) -> dict[str, torch.Tensor]:
        """:meth:`train_step`, its statistics left as tensors (reading them waits for the
        device and costs a conversion: the learning loop reads them when it logs)."""
        b = self._batch()
        if self._operands:
            # Eqs. 4-11, the temperatures and line 32 in one native call (masac._native.SacUpdate)
            return self._train_step_native(b)
        return self._train_step_torch(b)

    def _stats(self) -> dict[str, float]:
        """The last update's statistics as numbers (converted once, when asked for)."""
        if self._pending_stats is not None:
            self._last_stats = {k: float(v.mean()) for k, v in self._pending_stats.items()}
            self._pending_stats = None
        return self._last_stats

    @property
    def _operands(self) -> str | None:
        """The operands of the fused passes (``"bf16"``, ``"fp32"``), None on the torch path."""
        return FUSED_OPERANDS.get(self.precision)

    @property
    def name(self) -> str:
        """``MASAC``, ``MASAC-EA``, ``SAC`` or ``SAC-EA`` (``-EA``: assembly enabled)."""
        base = "MASAC" if self.n > 1 else "SAC"
        return base + ("-EA" if self.ea is not None else "")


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
