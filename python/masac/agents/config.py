"""The learners' hyper-parameters, defined once.

:class:`MASACConfig` holds every default of :class:`masac.agents.MASAC` (and so of ``SAC``).
The command line (``masac train``), the README's example and ``docs/learners.md`` all use these
values; this module imports no torch, so the command line can read the defaults for its help
text without loading it.

>>> from masac.agents.config import MASACConfig
>>> MASACConfig().gradient_steps
4
>>> MASACConfig.from_dict({"batch_size": 64}).batch_size
64
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from masac.errors import ConfigError, InvalidValueError

__all__ = ["MASACConfig", "PRECISIONS", "FUSED_OPERANDS", "ACTOR_PRIORS"]

#: the fused precisions (the whole update native, the networks as fused passes) and the
#: operands of their hidden layers' products
FUSED_OPERANDS = {"bf16-fused": "bf16", "fp32-fused": "fp32"}
#: the ``precision`` settings
PRECISIONS = ("auto", "fp32", "bf16", *FUSED_OPERANDS)
#: the ``actor_prior`` settings
ACTOR_PRIORS = (None, "pd", "pd-filtered")


@dataclass
class MASACConfig:
    """Hyper-parameters of MASAC / SAC (the values behind the published results).

    The network, optimiser and target settings are CleanRL's and SB3's SAC defaults, with
    128-wide networks (see ``docs/learners.md`` for why).
    """

    #: Adam's learning rate for the actors, the critics and the temperatures
    learning_rate: float = 3e-4
    #: rows of the replay buffer (real plus, with Experience Assembling, assembled rows)
    buffer_size: int = 1_000_000
    #: rows per gradient step
    batch_size: int = 256
    gamma: float = 0.99
    #: steps per transition of the critics' targets: 1 (SAC's one-step target) or ``n > 1``:
    #: the rewards of ``n`` steps summed with ``gamma`` and the bootstrap discounted by
    #: ``gamma ** n`` (:mod:`masac.n_step`; the later actions' policies are not corrected
    #: for). Not with Experience Assembling, whose assembled rows are one-step transitions
    n_step: int = 1
    #: Polyak averaging rate of the target critics
    tau: float = 0.005
    #: initial entropy temperature of every agent; tuned towards ``target_entropy``
    init_alpha: float = 0.1
    autotune_alpha: bool = True
    #: environment steps (summed over the batch of robots) stored in an empty replay buffer
    #: with uniform random actions before the first gradient step
    learning_starts: int = 5_000
    #: gradient steps per batch step of the robots (with 8 robots: an update-to-data ratio
    #: of 0.5)
    gradient_steps: int = 4
    #: hidden layer widths of every actor and (unless ``critic_hidden`` says otherwise) critic
    hidden: tuple[int, ...] = (128, 128)
    #: hidden layer widths of the critics; None: ``hidden``. Wider critics than actors are a
    #: common remedy for value estimates that lag the policy (the critics see all agents)
    critic_hidden: tuple[int, ...] | None = None
    #: LayerNorm on the critics' hidden layers (before each ReLU, no learned scale/shift)
    critic_layer_norm: bool = False
    #: CrossQ's critics (Bhatt et al., ICLR 2024): batch renormalisation in every critic's
    #: hidden layers and no target critics; the current and the next state-action pairs go
    #: through the critics as one batch (so the statistics cover both) and the target uses
    #: the critics' own next values, the actor loss reads the running statistics. ``tau`` is
    #: then unused; not with ``critic_layer_norm``. Unlike the paper: no policy delay, Adam's
    #: default betas, critics as wide as ``critic_hidden`` says
    crossq: bool = False
    #: a fixed policy each actor's mean starts from, the networks learning a correction:
    #: None, or ``"pd"``: every motor's PD command on what its agent observes,
    #: ``kp (theta_ref(t_k+1) - theta) - kd thetadot`` (torque mode; model-free: no robot
    #: model), or ``"pd-filtered"``: the same with ``theta_ref(t_k+1)`` read from a
    #: least-squares quadratic through every reference sample the agent sees (the preview and
    #: ``env.history``), which averages the reference's noise away (at least 3 samples)
    actor_prior: str | None = None
    #: ``(kp, kd)`` of the ``"pd"`` prior, N*m/rad and N*m*s/rad; None: the robot's own
    #: (``env.default_prior_gains``: the Agile Eye's torque PID gains (20, 0.2), the Delta's
    #: PD + gravity gains (8000, 80), its torques being a hundred times larger)
    prior_gains: tuple[float, float] | None = None
    #: entropy target of each agent; None: ``-act_dim`` (SAC's default)
    target_entropy: float | None = None
    #: run Experience Assembling every this many environment steps (when it is enabled)
    assemble_every: int = 2_000
    #: seeds the learner's generators (None: fresh entropy)
    seed: int | None = None
    #: threads the learner computes on while :meth:`~masac.agents.MASAC.learn` or
    #: :meth:`~masac.agents.MASAC.train_step` runs (set on entry and restored on return: the
    #: caller's setting is unchanged afterwards); None: torch's own setting. On the torch
    #: path they are torch's threads. On the native path (``"bf16-fused"``, ``"fp32-fused"``)
    #: they are the native update's, and torch itself runs on one thread meanwhile: its few
    #: small operations around the update (the batch's input map, acting) gain nothing from
    #: a second thread, and its idle threads spin on the cores the update needs. One thread
    #: suits these small networks on a shared machine: on a 2-core one, two threads made
    #: every learner (SB3's SAC too) 3-5x slower while other jobs ran (BENCHMARKS.md).
    torch_threads: int | None = 1
    #: the arithmetic of the updates: ``"fp32"`` (float32 throughout), ``"bf16"`` (the
    #: hidden layers' matrix products, biases and ReLUs in bfloat16; output layers, losses,
    #: targets, temperatures, weights, gradients and optimiser states float32),
    #: ``"bf16-fused"`` (the whole update native, the networks' hidden layers as bfloat16
    #: products with float32 sums on AMX tiles, AVX512-BF16, or float32 FMA on AVX-512 or
    #: AVX2, everything else float32), ``"fp32-fused"`` (the same native update with float32
    #: operands: float32 FMA on AVX-512 or AVX2, float32 throughout) or ``"auto"``: on the
    #: CPU without ``crossq`` or ``compile``, ``"bf16-fused"`` where a native kernel runs
    #: (AMX, AVX512-BF16, AVX-512 or AVX2), else ``"fp32"``. The
    #: fused precisions run ReLU networks, with or without ``critic_layer_norm``, on the CPU
    #: only, and are slow on a CPU without AVX2. The learner's ``precision`` and ``kernel``
    #: attributes say which one runs. See ``docs/learners.md`` for what each costs and gains
    precision: str = "auto"
    #: compile the losses (forward and backward) with ``torch.compile`` on the first gradient
    #: step (which then takes tens of seconds); where compiling fails (no C++ compiler, say)
    #: training warns once and goes on uncompiled
    compile: bool = False
    #: where the networks live and the updates run: ``"cpu"``, ``"cuda"`` (``"cuda:1"``, ...),
    #: or ``"auto"``: CUDA when torch sees a GPU, else the CPU. The environments, the replay
    #: buffer and the random generators stay on the CPU (results on a GPU are not
    #: bit-identical to the CPU's).
    device: str = "cpu"

    def check(self, experience_assembling: bool, episode_steps: int) -> None:
        """The values beyond their types, for a learner with or without Experience Assembling
        in episodes of ``episode_steps``; a bad one raises
        :class:`~masac.errors.InvalidValueError` naming it and its range. Every learner and
        every run configuration is checked here (:meth:`masac.workflow.config.RunConfig.check`
        calls it), so a value out of range never reaches the training loop (where
        ``assemble_every = 0`` divided by zero, a negative ``batch_size`` trained nothing)."""
        _check_ranges(self)
        if self.actor_prior not in ACTOR_PRIORS:
            raise InvalidValueError(
                f"actor_prior: expected None, 'pd' or 'pd-filtered', got {self.actor_prior!r}"
            )
        gains = self.prior_gains
        if gains is not None and (
            not isinstance(gains, tuple)
            or len(gains) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in gains)
        ):
            raise InvalidValueError(f"prior_gains: expected two non-negative numbers (kp, kd), got {gains!r}")
        if self.precision not in PRECISIONS:
            choices = ", ".join(map(repr, PRECISIONS[:-1])) + f" or {PRECISIONS[-1]!r}"
            raise InvalidValueError(f"precision: expected {choices}, got {self.precision!r}")
        for key in ("hidden", "critic_hidden"):
            widths = getattr(self, key)
            if key == "critic_hidden" and widths is None:
                continue
            if not (
                isinstance(widths, tuple)
                and widths
                and all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in widths)
            ):
                raise InvalidValueError(f"{key}: expected a non-empty list of positive ints, got {widths!r}")
        for flag in ("compile", "critic_layer_norm", "crossq"):
            if not isinstance(getattr(self, flag), bool):
                raise InvalidValueError(f"{flag}: expected True or False, got {getattr(self, flag)!r}")
        n = self.n_step
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n < episode_steps:
            raise InvalidValueError(
                f"n_step: expected an integer from 1 to episode_steps - 1 ({episode_steps - 1}), got {n!r}"
            )
        if n > 1 and experience_assembling:
            raise InvalidValueError(
                "n_step: n-step returns need a learner without Experience Assembling (its "
                "assembled rows are one-step transitions): masac or sac, or ea=None"
            )
        if self.crossq and self.critic_layer_norm:
            raise InvalidValueError("crossq: its critics are batch-renormalised; set critic_layer_norm=False")
        if self.precision in FUSED_OPERANDS:
            for flag, why in (
                ("crossq", "batch-renormalised critics"),
                ("compile", "compiled losses (its passes are fused already)"),
            ):
                if getattr(self, flag):
                    raise InvalidValueError(
                        f"precision: {self.precision!r} runs ReLU networks on the CPU, without "
                        f"{why}; set {flag}=False or another precision"
                    )

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MASACConfig:
        """A config from keyword values; an unknown key raises :class:`~masac.errors.ConfigError`
        naming it."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown MASAC option(s) {unknown}; known: {sorted(known)}")
        d = dict(d)
        for key in ("hidden", "critic_hidden", "prior_gains"):
            if key in d and isinstance(d[key], (list, tuple)):
                d[key] = tuple(d[key])
        return cls(**d)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


#: ``(key, lowest)`` of the integer settings
_INTEGERS = (
    ("buffer_size", 1),
    ("batch_size", 1),
    ("learning_starts", 0),
    ("gradient_steps", 1),
    ("assemble_every", 1),
)
#: ``(key, low, high, low included, high included, range as the message writes it)`` of the
#: real-valued settings
_NUMBERS = (
    ("learning_rate", 0.0, math.inf, False, False, "a finite number > 0"),
    ("gamma", 0.0, 1.0, True, False, "a number in [0, 1)"),
    ("tau", 0.0, 1.0, False, True, "a number in (0, 1]"),
    ("init_alpha", 0.0, math.inf, False, False, "a finite number > 0"),
)


def _check_ranges(c: MASACConfig) -> None:
    """The ranges of the counts, sizes and rates of ``c`` (:meth:`MASACConfig.check`)."""
    for key, low in _INTEGERS:
        value = getattr(c, key)
        if not _is_int(value) or value < low:
            raise InvalidValueError(f"{key}: expected an integer >= {low}, got {value!r}")
    if c.batch_size > c.buffer_size:
        raise InvalidValueError(
            f"buffer_size: expected at least batch_size ({c.batch_size}) rows, got {c.buffer_size}"
        )
    for key, low, high, low_in, high_in, what in _NUMBERS:
        value = getattr(c, key)
        ok = (
            _is_number(value)
            and (value >= low if low_in else value > low)
            and (value <= high if high_in else value < high)
        )
        if not ok:
            raise InvalidValueError(f"{key}: expected {what}, got {value!r}")
    if c.target_entropy is not None and not _is_number(c.target_entropy):
        raise InvalidValueError(f"target_entropy: expected a finite number or None, got {c.target_entropy!r}")
    for key, low in (("torch_threads", 1), ("seed", 0)):
        value = getattr(c, key)
        if value is not None and (not _is_int(value) or value < low):
            raise InvalidValueError(f"{key}: expected None or an integer >= {low}, got {value!r}")
