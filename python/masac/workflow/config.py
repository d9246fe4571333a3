"""Run configurations: every setting of a training run in one TOML file.

A run configuration has four sections, each checked against the code that uses it, so that a
setting masac does not know, or a value of the wrong type, is an error naming the key:

``[training]``
    :class:`TrainingSettings`: the learner's name (``algo``), the budget, the robots, the
    seed, and how often the run logs, evaluates and checkpoints.
``[learner]``
    the fields of :class:`masac.agents.config.MASACConfig` (its ``seed`` is ``training.seed``).
``[ea]``
    the fields of :class:`masac.buffer.EAConfig`, used by ``masac-ea`` and ``sac-ea`` (its
    ``reward`` and ``reward_scale`` are the env's, so they are set in ``[env]``).
``[env]``
    the keywords of :class:`masac.envs.AgileEyeBatchEnv` (``observation``, ``preview``,
    ``residual``, ``perturb``, ``randomize``, ...). The learner decides ``agents``; the
    training section gives ``num_envs`` and ``seed``; a training env resets itself
    (``autoreset``) and draws random references.

TOML has no null: a setting that may be None is written ``"none"`` (and a None setting whose
default is None is left out, which means the same).

Presets (:data:`PRESETS`, listed by ``masac configs``) are overrides of the defaults; a
resolved configuration (:meth:`RunConfig.to_toml`) holds every value, so a run directory's
``config.toml`` reruns that run whatever later versions change in the defaults.

>>> from masac.workflow.config import RunConfig
>>> c = RunConfig.preset("paper")
>>> c.learner["gamma"], c.learner["hidden"], c.env["observation"]
(0.98, (256, 256, 256, 256), 'paper')
>>> c.with_overrides(["learner.batch_size=64", "env.preview=5"]).learner["batch_size"]
64
>>> RunConfig.from_dict({"learner": {"lerning_rate": 1e-3}})  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
masac.errors.ConfigError: learner.lerning_rate: unknown key; known keys of [learner]: ...
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import tomllib
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from masac.errors import ConfigError

__all__ = ["TrainingSettings", "RunConfig", "PRESETS", "SECTIONS", "to_toml", "override_key"]

SECTIONS = ("training", "learner", "ea", "env")
#: the learners a run configuration trains (``masac.training.LEARNERS``)
LEARNERS = ("masac-ea", "masac", "sac-ea", "sac")
#: settings that a section's code takes but the run decides (see the module docs)
_DECIDED = {
    "learner": {"seed": "training.seed"},
    "ea": {"reward": "env.reward", "reward_scale": "env.reward_scale"},
    "env": {
        "num_envs": "training.envs",
        "seed": "training.seed",
        "agents": "training.algo",
        "autoreset": "a training env resets itself",
        "reference": "a training env draws random references",
    },
}


@dataclass
class TrainingSettings:
    """The ``[training]`` section: what one run does beyond the learner's and the env's settings.

    The intervals count environment steps (summed over the robots, like ``steps``) and fall on
    multiples of ``log_interval``, when :meth:`masac.agents.MASAC.learn` calls back."""

    #: the learner: masac-ea, masac, sac-ea or sac
    algo: str = "masac-ea"
    #: environment steps of the run, summed over the robots
    steps: int = 200_000
    #: robots simulated side by side
    envs: int = 8
    #: training seed (the learner's generators and the env's episodes)
    seed: int = 0
    #: a log entry (TensorBoard, the training CSV) every this many steps
    log_interval: int = 2_000
    #: evaluate on the fixed evaluation episodes every this many steps (0: never)
    eval_interval: int = 10_000
    #: evaluation episodes, run side by side on as many robots
    eval_episodes: int = 4
    #: seed of the evaluation episodes (the same episodes at every evaluation)
    eval_seed: int = 2024
    #: control steps of an evaluation episode (None: the training env's episode length)
    eval_episode_steps: int | None = None
    #: write a checkpoint every this many steps (0: only at the end and on an interruption)
    checkpoint_interval: int = 10_000
    #: checkpoints hold the replay buffer: resuming is then exact (bit for bit)
    checkpoint_buffer: bool = True
    #: write TensorBoard event files (in RUN_DIR/tensorboard)
    tensorboard: bool = True

    def check(self) -> None:
        """Raises a :class:`~masac.errors.ConfigError` naming the first invalid setting."""
        if self.algo not in LEARNERS:
            raise ConfigError(f"training.algo: expected one of {', '.join(LEARNERS)}, got {self.algo!r}")
        for name, low in (("steps", 1), ("envs", 1), ("log_interval", 1), ("eval_episodes", 1)):
            if getattr(self, name) < low:
                raise ConfigError(f"training.{name}: expected an integer >= {low}, got {getattr(self, name)}")
        for name in ("seed", "eval_seed", "eval_interval", "checkpoint_interval"):
            if getattr(self, name) < 0:
                raise ConfigError(f"training.{name}: expected an integer >= 0, got {getattr(self, name)}")
        if self.eval_episode_steps is not None and self.eval_episode_steps < 1:
            raise ConfigError(
                f"training.eval_episode_steps: expected an integer >= 1, got {self.eval_episode_steps}"
            )
        for name in ("eval_interval", "checkpoint_interval"):
            value = getattr(self, name)
            if value % self.log_interval:
                raise ConfigError(
                    f"training.{name}: expected a multiple of training.log_interval "
                    f"({self.log_interval}), got {value}"
                )


#: the learned-controller recipe's sections (results/recipes), shared by ``fast`` and ``robust``
_FAST_RECIPE: dict[str, dict[str, Any]] = {
    "training": {"algo": "masac-ea"},
    "learner": {"actor_prior": "pd", "critic_layer_norm": True, "gamma": 0.9},
    "env": {"preview": 10, "reward_target": "clean"},
}


def _preview_residual(base: str, steps: int, **env: Any) -> dict[str, dict[str, Any]]:
    """The sections of residual control on ``base``, a controller reading the whole preview of
    10, for ``steps``: MASAC without EA (which would relabel the references the base reads),
    LayerNorm critics, gamma 0.9, the fast recipe's env with the references shown as a quadratic
    fit over 10 samples ahead and 10 behind; ``env``: further env settings."""
    return {
        "training": {"algo": "masac", "steps": steps},
        "learner": {"critic_layer_norm": True, "gamma": 0.9},
        "env": {
            **_FAST_RECIPE["env"],
            "history": 10,
            "reference_features": "fit",
            "residual": base,
            **env,
        },
    }


#: Shipped presets: overrides of the defaults, by section (``masac configs`` lists them).
PRESETS: dict[str, dict[str, Any]] = {
    "default": {
        "description": "masac's defaults (MASACConfig, EAConfig, AgileEyeBatchEnv, TrainingSettings)",
    },
    "paper": {
        "description": "the paper's settings: learning rate 3e-4, gamma 0.98, four 256-unit layers, "
        "100 epochs of 2,000 steps, the paper's observation (no reference preview)",
        "training": {"algo": "masac-ea", "steps": 200_000, "log_interval": 2_000, "eval_interval": 2_000},
        "learner": {"learning_rate": 3e-4, "gamma": 0.98, "hidden": [256, 256, 256, 256]},
        "env": {"observation": "paper", "episode_steps": 2_000},
    },
    "fast": {
        "description": "the learned-controller recipe (results/recipes): MASAC-EA with a PD prior "
        "in its actors, LayerNorm critics and gamma 0.9, rewarded against the noise-free "
        "reference, with a reference preview of 10 samples",
        **{section: dict(values) for section, values in _FAST_RECIPE.items()},
    },
    "fast-swept": {
        "description": "the fast recipe with the horizon and learning rate a sweep on training "
        "seeds found (gamma 0.8, learning rate 1e-3; results/recipes): better than fast on every "
        "seed at 60,000 steps and over 15 minutes (three seeds); masac demo trains it",
        **{section: dict(values) for section, values in _FAST_RECIPE.items()},
        "learner": {**_FAST_RECIPE["learner"], "gamma": 0.8, "learning_rate": 1e-3},
    },
    "robust": {
        "description": "the fast recipe trained for model error (results/recipes): a new "
        "perturbed robot each episode (randomize 'default', actuation delay included) and each "
        "agent's last action in its observation",
        **{section: dict(values) for section, values in _FAST_RECIPE.items()},
        "env": {**_FAST_RECIPE["env"], "randomize": "default", "previous_action": True},
    },
    "robust-residual": {
        "description": "residual control for model error (results/model_error): MASAC (no EA, "
        "which would relabel the references the base reads) adding its actions to computed "
        "torque tuned for model error (the nominal model), trained like robust on a new "
        "perturbed robot each episode with its last action observed, 90,000 steps",
        "training": {"algo": "masac", "steps": 90_000},
        "learner": {"critic_layer_norm": True, "gamma": 0.9},
        "env": {
            **_FAST_RECIPE["env"],
            "randomize": "default",
            "previous_action": True,
            "residual": "computed-torque-robust",
        },
    },
    "preview-residual": {
        "description": "residual control on a robot whose model is known (results/recipes): "
        "MASAC (no EA) adding its actions to computed torque whose reference filter reads the "
        "whole preview of 10 (computed-torque-preview, the nominal model), the references "
        "shown as a quadratic fit over 10 samples ahead and 10 behind, 90,000 steps; the "
        "tracker that beats computed torque with an exact model",
        **_preview_residual("computed-torque-preview", 90_000),
    },
    # The agents' share is 0.15 of the torque range, not the env's 0.2: the torques they learn
    # (gravity and inertia) stay below 0.15 N m (the trained agents' largest correction on the
    # evaluation episodes is 0.149 N m, 99 % of them below 0.133), and over three training
    # seeds the smaller share tracks better on every seed (0.0038 +- 0.0002 against 0.0045 +-
    # 0.0003 after 150,000 steps, results/recipes/README.md): the same action resolution on a
    # finer torque. 300,000 steps take it to 0.0033 +- 0.0002, below computed torque with an
    # exact model (0.00365) on every seed; 600,000 steps (the curves still fell at 300,000) to
    # 0.0029 +- 0.0002, better on every seed again (p = 0.015).
    "pd-preview-residual": {
        "description": "model-free residual control (results/recipes): preview-residual on the "
        "torque PD whose error and velocity come from a fit of the whole preview of 10 "
        "(pd-torque-preview: no model of the robot anywhere, the gravity and inertia torques "
        "left to the agents to learn), the agents' share 0.15 of the torque range, 600,000 steps",
        **_preview_residual("pd-torque-preview", 600_000, residual_scale=0.15),
    },
}


def _section_fields() -> dict[str, dict[str, tuple[Any, Any]]]:
    """``{section: {key: (type hint, default)}}`` read from the code that uses each section."""
    from masac.agents.config import MASACConfig
    from masac.buffer import EAConfig
    from masac.envs import AgileEyeBatchEnv

    def of_dataclass(cls) -> dict[str, tuple[Any, Any]]:
        hints = typing.get_type_hints(cls)
        out = {}
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            out[f.name] = (hints[f.name], default)
        return out

    hints = typing.get_type_hints(AgileEyeBatchEnv.__init__)
    env = {
        k: (hints.get(k, Any), p.default)
        for k, p in inspect.signature(AgileEyeBatchEnv.__init__).parameters.items()
        if k != "self"
    }
    fields = {
        "training": of_dataclass(TrainingSettings),
        "learner": of_dataclass(MASACConfig),
        "ea": of_dataclass(EAConfig),
        "env": env,
    }
    for section, decided in _DECIDED.items():
        for k in decided:
            fields[section].pop(k, None)
    return fields


def _optional(hint: Any) -> tuple[Any, bool]:
    """``(X, True)`` for ``X | None``, ``(hint, False)`` otherwise."""
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:
        return next(a for a in args if a is not type(None)), True
    return hint, False


def _checked(key: str, value: Any, hint: Any) -> Any:
    """``value`` of setting ``key`` as ``hint`` wants it (TOML lists as tuples where a tuple is
    wanted, integers as floats where a float is); a wrong type is a ``ConfigError`` naming
    ``key``."""
    hint, optional = _optional(hint)
    if optional and (value is None or value == "none"):
        return None
    if hint is Any:
        return value
    origin = typing.get_origin(hint)

    def wrong(what: str) -> ConfigError:
        return ConfigError(f"{key}: expected {what}, got {value!r} ({type(value).__name__})")

    if hint is bool:
        if not isinstance(value, bool):
            raise wrong("true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong("an integer" + (' or "none"' if optional else ""))
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise wrong("a number" + (' or "none"' if optional else ""))
        if not math.isfinite(value):
            raise wrong("a finite number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise wrong("a string")
        return value
    if origin is tuple:
        (item, *_rest) = typing.get_args(hint)
        if not isinstance(value, (list, tuple)) or not value:
            raise wrong("a non-empty list")
        return tuple(_checked(f"{key}[{i}]", v, item) for i, v in enumerate(value))
    raise ConfigError(
        f"{key}: settings of type {hint} cannot be set from a configuration"
    )  # pragma: no cover


def _plain(value: Any) -> Any:
    """A setting as TOML data (tuples as lists)."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


@dataclass
class RunConfig:
    """A resolved run configuration: every setting of every section, checked.

    ``training`` is a :class:`TrainingSettings`; ``learner``, ``ea`` and ``env`` are dicts of
    the keyword values of :class:`~masac.agents.config.MASACConfig`,
    :class:`~masac.buffer.EAConfig` and :class:`~masac.envs.AgileEyeBatchEnv` (every key, the
    defaults filled in)."""

    training: TrainingSettings = field(default_factory=TrainingSettings)
    learner: dict[str, Any] = field(default_factory=dict)
    ea: dict[str, Any] = field(default_factory=dict)
    env: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------------------------------------
    # reading
    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunConfig:
        """The defaults with the settings of ``d`` (``{section: {key: value}}``, as TOML reads)
        on top. An unknown section or key, or a value of the wrong type, raises a
        :class:`~masac.errors.ConfigError` naming it (``learner.batch_size: expected an
        integer, ...``); so does a value the env or the replay buffer refuses."""
        if not isinstance(d, Mapping):
            raise ConfigError(f"configuration: expected a table of sections, got {type(d).__name__}")
        unknown = [s for s in d if s not in SECTIONS]
        if unknown:
            raise ConfigError(f"{unknown[0]}: unknown section; the sections are {', '.join(SECTIONS)}")
        fields = _section_fields()
        values: dict[str, dict[str, Any]] = {}
        for section in SECTIONS:
            given = d.get(section, {})
            if not isinstance(given, Mapping):
                raise ConfigError(f"{section}: expected a table of settings, got {given!r}")
            known = fields[section]
            out = {k: default for k, (_hint, default) in known.items()}
            for k, v in given.items():
                out[k] = _setting(section, k, v, fields)
            values[section] = out
        config = cls(TrainingSettings(**values["training"]), values["learner"], values["ea"], values["env"])
        config.check()
        return config

    @classmethod
    def preset(cls, name: str) -> RunConfig:
        """A shipped preset (:data:`PRESETS`) by name."""
        if name not in PRESETS:
            raise ConfigError(f"preset: expected one of {', '.join(PRESETS)}, got {name!r}")
        return cls.from_dict({k: v for k, v in PRESETS[name].items() if k != "description"})

    @classmethod
    def load(cls, source: str | Path) -> RunConfig:
        """A preset by name, or a TOML file (a run directory's ``config.toml`` among them); a
        file's errors start with its path."""
        if isinstance(source, str) and source in PRESETS:
            return cls.preset(source)
        path = Path(source)
        if path.is_dir() and (path / "config.toml").is_file():
            path = path / "config.toml"
        try:
            text = path.read_text()
        except FileNotFoundError:
            raise ConfigError(f"{source}: no such file, and not a preset ({', '.join(PRESETS)})") from None
        except IsADirectoryError:
            raise ConfigError(f"{source} is a folder without a config.toml") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{source}: {getattr(exc, 'strerror', None) or exc}") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not a TOML file ({exc})") from None
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """``{section: {key: value}}`` of every setting (TOML data: lists, not tuples)."""
        return {
            "training": _plain(dataclasses.asdict(self.training)),
            "learner": _plain(self.learner),
            "ea": _plain(self.ea),
            "env": _plain(self.env),
        }

    def with_overrides(self, overrides: Iterable[str]) -> RunConfig:
        """A copy with ``key=value`` overrides (``--set``) applied together, then checked as one
        configuration (so ``training.log_interval=250`` and ``training.eval_interval=1000``
        go together in either order; a later override of a key wins): ``key`` is
        ``section.key`` (``learner.batch_size``), or a bare key that one section alone has
        (``steps``); ``value`` is a TOML value (``1e-3``, ``[64, 64]``, ``true``, ``"paper"``)
        or, when it does not parse as one, the text itself (``env.perturb=payload``). An
        unknown key or a value of the wrong type is named in order (the first bad override);
        then :meth:`check` names the first value out of its range."""
        d = self.to_dict()
        fields = _section_fields()
        for item in overrides:
            if not isinstance(item, str) or "=" not in item:
                raise ConfigError(f"{item!r}: expected KEY=VALUE")
            key, text = (s.strip() for s in item.split("=", 1))
            section, name = _override_key(key, fields).split(".", 1)
            value = _toml_value(text)
            _setting(section, name, value, fields)  # an unknown key or a wrong type, named now
            d[section][name] = value
        return RunConfig.from_dict(d)

    # ------------------------------------------------------------------------------------------
    # checking and building
    # ------------------------------------------------------------------------------------------
    def check(self) -> None:
        """Every value beyond its type, for the learner of ``training.algo``: the training
        section's ranges, what the env, the learner (:meth:`MASACConfig.check
        <masac.agents.config.MASACConfig.check>`: learning rate, tau, batch and buffer sizes,
        widths, intervals, ...) and the replay buffer with Experience Assembling (tolerance,
        shares, ...; checked for every learner, so that a configuration is valid whichever
        learner a sweep gives it) say of theirs. The first value out of its range raises a
        :class:`~masac.errors.ConfigError` that starts with its key and says its range
        (``learner.batch_size: expected an integer >= 1, got -4``). :meth:`from_dict` (and so
        :meth:`load`, :meth:`with_overrides`, the command line, sweeps and resuming) runs it;
        :func:`masac.workflow.train` runs it again, for a configuration built by hand."""
        from masac.agents.config import MASACConfig
        from masac.buffer import EAConfig
        from masac.errors import MasacError

        fields = _section_fields()
        self.training.check()
        try:
            env = self.make_env(num_envs=1)
        except (MasacError, ValueError, TypeError) as exc:
            raise _keyed("env", exc, fields) from None
        try:
            MASACConfig.from_dict(dict(self.learner)).check(
                experience_assembling=self.training.algo.endswith("-ea"),
                episode_steps=env.episode_steps,
            )
        except (MasacError, ValueError, TypeError) as exc:
            raise _keyed("learner", exc, fields) from None
        try:
            # EA's settings are checked for every learner (a sweep may give them to any), on a
            # residual-free env where the learner does not assemble (EA and residual exclude
            # each other only when both are used)
            uses_ea = self.training.algo.endswith("-ea")
            probe = env if uses_ea or env.residual is None else self.make_env(num_envs=1, residual=None)
            probe.make_buffer(capacity=8, ea=EAConfig(**self.ea), seed=0)
        except (MasacError, ValueError, TypeError) as exc:
            raise _keyed("ea", exc, fields) from None

    @property
    def agents(self) -> str:
        """The env's agent grouping that the learner needs."""
        return "single" if self.training.algo.startswith("sac") else "per_limb"

    def make_env(self, num_envs: int | None = None, seed: int | None = None, **overrides: Any):
        """The training env (``training.envs`` robots, seeded by ``training.seed``)."""
        from masac.envs import AgileEyeBatchEnv

        settings = {**self.env, "agents": self.agents, **overrides}
        return AgileEyeBatchEnv(
            self.training.envs if num_envs is None else num_envs,
            seed=self.training.seed if seed is None else seed,
            **settings,
        )

    def make_model(self, env=None):
        """The learner (not yet trained) for ``env`` (default: :meth:`make_env`)."""
        from masac.training import make_controller

        env = self.make_env() if env is None else env
        ea = self.ea if self.training.algo.endswith("-ea") else None
        return make_controller(self.training.algo, env, seed=self.training.seed, ea_kwargs=ea, **self.learner)

    # ------------------------------------------------------------------------------------------
    # writing
    # ------------------------------------------------------------------------------------------
    def to_toml(self) -> str:
        """Every setting as TOML, with the meaning of each section (``tomllib`` reads it back
        to an equal :class:`RunConfig`)."""
        fields = _section_fields()
        notes = {
            "training": "masac.workflow.config.TrainingSettings",
            "learner": "masac.agents.config.MASACConfig (seed: training.seed)",
            "ea": "masac.buffer.EAConfig, used by masac-ea and sac-ea (reward: the env's)",
            "env": "masac.envs.AgileEyeBatchEnv (agents: from the learner; robots and seed: [training])",
        }
        d = self.to_dict()
        text = "# a masac run configuration: masac train --config FILE\n"
        for section in SECTIONS:
            values = {}
            for k, v in d[section].items():
                if v is None:
                    if fields[section][k][1] is None:
                        continue  # None by default: leaving it out says the same
                    v = "none"
                values[k] = v
            text += f"\n# {notes[section]}\n" + to_toml({section: values})
        return text

    def save(self, path: str | Path) -> Path:
        """Writes :meth:`to_toml` to ``path`` atomically."""
        from masac.files import write_text_atomic

        return write_text_atomic(path, self.to_toml())


def _setting(section: str, key: str, value: Any, fields: Mapping[str, Mapping[str, tuple[Any, Any]]]) -> Any:
    """``value`` of ``section.key`` as its code wants it; an unknown key, a key the run decides
    or a value of the wrong type is a :class:`~masac.errors.ConfigError` naming the key."""
    known = fields[section]
    if key not in known:
        why = _DECIDED.get(section, {}).get(key)
        if why is not None:
            raise ConfigError(f"{section}.{key}: not a setting of a run configuration (set by {why})")
        raise ConfigError(
            f"{section}.{key}: unknown key; known keys of [{section}]: {', '.join(sorted(known))}"
        )
    return _checked(f"{section}.{key}", value, known[key][0])


def _override_key(key: str, fields: Mapping[str, Mapping[str, Any]]) -> str:
    """``section.key`` of an override's key (``learner.batch_size``, or a bare key one section
    alone has: ``steps``)."""
    if "." in key:
        section = key.split(".", 1)[0]
        if section not in SECTIONS:
            raise ConfigError(f"{key}: unknown section {section!r}; the sections are {', '.join(SECTIONS)}")
        return key
    holders = [s for s in SECTIONS if key in fields[s]]
    if len(holders) != 1:
        raise ConfigError(
            f"{key}: "
            + (
                f"a key of several sections ({', '.join(holders)}): write SECTION.{key}"
                if holders
                else "unknown key; write SECTION.KEY (masac train --print-config shows them)"
            )
        )
    return f"{holders[0]}.{key}"


def override_key(override: str) -> str:
    """The ``section.key`` an override (``KEY=VALUE``, as :meth:`RunConfig.with_overrides`
    takes it) sets: what the command line names a configuration's error by.

    >>> override_key("steps=1000"), override_key("learner.batch_size=64")
    ('training.steps', 'learner.batch_size')
    """
    return _override_key(override.split("=", 1)[0].strip(), _section_fields())


def _keyed(section: str, exc: BaseException, fields: Mapping[str, Mapping[str, Any]]) -> ConfigError:
    """The error the code of ``section`` raised for one of its values, as a
    :class:`~masac.errors.ConfigError` that starts with the value's ``section.key`` (``env:
    preview: ...`` from the env becomes ``env.preview: ...``)."""
    text = str(exc)
    if text.startswith((f"{section}.", f"{section}:")):  # already named: not "ea: ea: ..."
        return ConfigError(text)
    name, colon, rest = text.partition(":")
    # a field of the value itself keeps its name under the key: "randomize.link_mass_scale: ..."
    if colon and name.strip().split(".", 1)[0] in fields[section]:
        return ConfigError(f"{section}.{name.strip()}:{rest}")
    return ConfigError(f"{section}: {text}")


def _toml_value(text: str) -> Any:
    """A ``--set`` value: TOML when it parses as a TOML value, else the text itself."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _toml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_scalar(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{json.dumps(str(k))} = {_toml_scalar(x)}" for k, x in v.items()) + " }"
    raise ConfigError(f"cannot write {v!r} ({type(v).__name__}) as TOML")


def to_toml(tables: Mapping[str, Mapping[str, Any]]) -> str:
    """A tiny TOML writer for configuration data: tables of scalars, lists and nested tables
    (written as sub-tables after the scalars)."""

    def table(name: str, values: Mapping[str, Any]) -> str:
        plain = {k: v for k, v in values.items() if not isinstance(v, Mapping)}
        nested = {k: v for k, v in values.items() if isinstance(v, Mapping)}
        out = f"[{name}]\n" + "".join(f"{_key(k)} = {_toml_scalar(v)}\n" for k, v in plain.items())
        for k, v in nested.items():
            out += table(f"{name}.{_key(k)}", v)
        return out

    return "".join(table(_key(name), values) for name, values in tables.items())


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)
