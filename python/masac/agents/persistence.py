"""Saving and loading a learner: the model file, the replay buffer beside it, and resuming.

A model file (format ``masac-model-v2``) holds everything training needs to go on, as tensors and
plain data only (read with ``torch.load(weights_only=True)``: no code from the file runs): the
networks, the optimisers' states, the temperatures, the settings, the counters and logs, every
random generator's state, the episodes in progress, and the precision and native kernel the
updates ran in. ``MASAC.load(path).learn(n, reset_num_timesteps=False)`` continues bit for bit
as if training had not stopped, when the file was saved with its buffer; whatever a resume
cannot restore is named in a warning. :class:`SaveLoad` holds this as methods of
:class:`masac.agents.MASAC`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import warnings
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from masac.agents.native_mlp import FUSED_OPERANDS
from masac.agents.precision import COMPUTE_DTYPES, FMA_KERNELS, kernel_of
from masac.agents.rollout import Rollout
from masac.errors import CorruptFileError, InvalidValueError, MasacIOError
from masac.files import atomic_write

if TYPE_CHECKING:
    from masac.agents.masac import MASAC

#: The checkpoint format :meth:`MASAC.save` writes (``masac-model-v1`` files, which hold no
#: random-generator or episode state, load too).
FORMAT = "masac-model-v2"
_FORMATS = ("masac-model-v1", FORMAT)


class SaveLoad:
    """``save``, ``load``, ``load_env_settings`` and resuming of :class:`masac.agents.MASAC` (a
    part of that class: the attributes it reads are set by ``MASAC.__init__``)."""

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
        return atomic_write(path, lambda tmp: torch.save(state, tmp))

    def _restore_arithmetic(self, saved: dict[str, Any], path, strict: bool) -> None:
        """The saved precision and kernel where this host runs them, else a warning naming
        both (``strict``: an error)."""
        precision, kernel = saved["precision"], saved["kernel"]
        if precision in FUSED_OPERANDS and self.device.type != "cpu":
            here = (self.precision, self.kernel)
        else:
            self.precision, self._compute_dtype = precision, COMPUTE_DTYPES[precision]
            self.kernel = kernel_of(precision, kernel)
            here = (precision, self.kernel)
        if here == (precision, kernel):
            return

        def said(p, k):
            return f"precision {p!r}" + (f" on the {k!r} kernel" if k else "")

        why = f"{path} was trained in {said(precision, kernel)}, which this host cannot run; training goes on in {said(*here)}"
        if here[0] == precision and {here[1], kernel} <= FMA_KERNELS:
            # the FMA kernels sum every entry alike, for either operands: the same bits, at
            # another speed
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
        ``"portable"``) gives the same bits, and the warning says so. ``"fp32-fused"`` runs on
        those kernels only, so its models go on bit for bit on any CPU.
        """
        from masac.agents.masac import MASAC, SAC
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
                self._rollout = Rollout.from_state(env, saved["state"])
                self._writer.restore(saved["state"].get("n_step"))
        if losses:
            warnings.warn("resuming training without " + "; ".join(losses) + ".", stacklevel=3)
