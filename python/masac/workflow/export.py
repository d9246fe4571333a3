"""Policy export: the deterministic joint policy of a trained learner as ONNX, a ``torch.export``
program (``.pt2``) or, on a torch that still has it, TorchScript.

:func:`export_policy` writes one self-contained file that maps the observations of every agent
to their actions and to the motor commands, with the env's observation normalisation (a fixed
linear map, :meth:`~masac.envs.AgileEyeBatchEnv.normalize`) inside, so a controller on a real
robot needs nothing from masac::

    observations  float32 (batch, agents, obs_dim)   as the env returns them
        -> actions   float32 (batch, agents, act_dim)  the policies' means, squashed to [-1, 1]
        -> commands  float32 (batch, 3)                motor torques (N m, torque mode) or speed
                                                       commands (rad/s, velocity mode), by motor

The layout (every observation component by name, the units, the control period, the env
settings the policy was trained in) is stored in the file: ONNX ``metadata_props`` (key
``masac``: JSON, and a readable ``description``); a ``.pt2`` program and TorchScript an extra
file ``masac.json``. :func:`load_policy` reads each back as a callable with that metadata.

The formats:

- ``onnx``: run by ONNX Runtime (C, C++, C#, Java, Python; no torch needed on the robot).
- ``pt2``: ``torch.export``'s program, loaded with ``torch.export.load(path).module()``; the
  input of AOTInductor (``torch._inductor.aoti_compile_and_package``) where a C++ runtime
  without Python is the target.
- ``torchscript``: ``torch.jit.trace``; torch 2.16 removed TorchScript, so this format exists
  only on a torch that still ships ``torch.jit.trace`` (:func:`available_formats` says which);
  elsewhere asking for it is an error that names the alternatives.

A residual policy (``residual="torque-pid"``) is refused: its commands add the env's torque
PID, which is not part of the policy.
"""

from __future__ import annotations

import copy
import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from masac.errors import CorruptFileError, InvalidValueError, MasacIOError
from masac.files import atomic_write

__all__ = [
    "FORMATS",
    "available_formats",
    "export_policy",
    "load_policy",
    "joint_policy",
    "observation_layout",
    "ExportedPolicy",
]

FORMATS = ("onnx", "pt2", "torchscript")
"""Every format masac can write; :func:`available_formats` is the subset the installed torch
runs."""
SUFFIXES = {"onnx": ".onnx", "pt2": ".pt2", "torchscript": ".torchscript.pt"}
"""The file name ending ``masac export`` gives each format when ``--out`` is not given."""
METADATA_FORMAT = "masac-policy-v1"


def _has_torchscript(torch) -> bool:
    return all(hasattr(torch.jit, name) for name in ("trace", "save", "load"))


def available_formats() -> tuple[str, ...]:
    """The formats the installed torch can write: ``onnx`` and ``pt2`` always, ``torchscript``
    only while ``torch.jit.trace`` exists (torch < 2.16)."""
    return tuple(f for f in FORMATS if f != "torchscript" or _has_torchscript(_torch()))


def _check_format(format: str) -> None:
    if format not in FORMATS:
        raise InvalidValueError(f"format: expected one of {', '.join(FORMATS)}, got {format!r}")
    if format not in available_formats():
        raise InvalidValueError(
            f"format: torchscript needs torch.jit.trace, which torch {_torch().__version__} no longer "
            "has; use 'pt2' (torch.export, loadable with torch.export.load) or 'onnx'"
        )


def observation_layout(env) -> list[str]:
    """The names of one agent's observation components, in order (``theta``, ``thetadot``,
    the reference preview ``ref[t+k]``, the history ``ref[t]``, ``ref[t-k]`` if observed, the
    last action if observed, the shared dynamic state ``s_d``: the Agile Eye's bed angles and
    rates, nothing for a robot on a fixed base), with the motor for agents of several legs
    (``theta_m1``)."""
    L = env.legs_per_agent

    def legs(name: str) -> list[str]:
        return [name] if L == 1 else [f"{name}_m{j + 1}" for j in range(L)]

    names = legs("theta") + legs("thetadot")
    for k in env.reference_offsets:
        names += legs(f"ref[t{k:+d}]" if k else "ref[t]")
    if env.previous_action:
        names += legs("last_action")
    if env.dyn_dim:
        names += ["bed_roll", "bed_pitch", "bed_yaw", "bed_roll_rate", "bed_pitch_rate", "bed_yaw_rate"]
    assert len(names) == env.agent_obs_dim
    return names


def _torch():
    import torch

    return torch


def _joint_policy_class():
    torch = _torch()

    class JointPolicy(torch.nn.Module):
        """observations ``(batch, agents, obs_dim)`` -> ``(actions, commands)`` (see the module
        docs): normalisation, every agent's deterministic actor, the action scale."""

        def __init__(self, model):
            super().__init__()
            env = model.env
            self.register_buffer("feature", torch.as_tensor(env._feature.T, dtype=torch.float32))
            self.actor = copy.deepcopy(model.actor).float().eval().requires_grad_(False)
            # one number, or one per motor (a robot whose drives differ)
            self.register_buffer("scale", torch.as_tensor(env.action_scale, dtype=torch.float32))
            self.dof = int(env.dof)

        def forward(self, observations):
            x = (observations @ self.feature).transpose(0, 1)
            a, _ = self.actor(x, deterministic=True)
            actions = a.transpose(0, 1)
            return actions, actions.reshape(actions.shape[0], self.dof) * self.scale

    return JointPolicy


def joint_policy(model):
    """The ``torch.nn.Module`` that is exported: observations ``(batch, agents, obs_dim)`` ->
    ``(actions, commands)``, a copy of ``model``'s actors (training it changes nothing here)."""
    return _joint_policy_class()(model).eval()


def metadata(model) -> dict[str, Any]:
    """What an exported file says about its inputs and outputs."""
    env = model.env
    torque = env.control_mode == "torque"
    spec = {k: (os.fspath(v) if isinstance(v, os.PathLike) else v) for k, v in env.spec_dict().items()}
    return {
        "format": METADATA_FORMAT,
        "learner": model.name,
        "robot": env.robot_name,
        "trained_steps": int(model.num_timesteps),
        "agents": env.num_agents,
        "control_mode": env.control_mode,
        "control_period_s": float(env.sim.control_period),
        "inputs": {
            "observations": {
                "dtype": "float32",
                "shape": ["batch", env.num_agents, env.agent_obs_dim],
                "per_agent": observation_layout(env),
                "agent_motors": [
                    list(range(i * env.legs_per_agent + 1, (i + 1) * env.legs_per_agent + 1))
                    for i in range(env.num_agents)
                ],
                "units": "rad, rad/s (as measured); normalised inside the policy",
            }
        },
        "outputs": {
            "actions": {
                "dtype": "float32",
                "shape": ["batch", env.num_agents, env.agent_act_dim],
                "range": [-1.0, 1.0],
            },
            "commands": {
                "dtype": "float32",
                "shape": ["batch", env.dof],
                "meaning": "motor torques" if torque else "motor speed commands",
                "unit": "N m" if torque else "rad/s",
                "scale": np.asarray(env.action_scale, dtype=float).tolist(),
                "is": f"actions reshaped to (batch, {env.dof}), motor by motor, times scale",
            },
        },
        "env": spec,
    }


def export_policy(model, path: str | os.PathLike, format: str = "onnx") -> Path:
    """Writes the deterministic joint policy of ``model`` (a trained
    :class:`~masac.agents.MASAC` or ``SAC``) to ``path`` as ``format`` (``"onnx"``, ``"pt2"``,
    or ``"torchscript"`` where the installed torch has it), atomically, and returns the path."""
    torch = _torch()
    _check_format(format)
    if getattr(model.env, "residual", None) is not None:
        raise InvalidValueError(
            f"model: a residual policy's commands add the env's {model.env.residual} controller, "
            "which an exported policy does not hold"
        )
    policy = joint_policy(model)
    meta = metadata(model)
    example = torch.zeros(2, model.env.num_agents, model.env.agent_obs_dim)

    def write(tmp: Path) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", FutureWarning)
            if format == "torchscript":
                traced = torch.jit.trace(policy, example)
                torch.jit.save(traced, str(tmp), _extra_files={"masac.json": json.dumps(meta)})
            elif format == "pt2":
                program = torch.export.export(
                    policy, (example,), dynamic_shapes={"observations": {0: torch.export.Dim("batch")}}
                )
                # into memory first: the archive's inner folder is named for the file, and the
                # temporary file's name is not the one the policy ends up with
                buffer = io.BytesIO()
                torch.export.save(program, buffer, extra_files={"masac.json": json.dumps(meta)})
                tmp.write_bytes(buffer.getvalue())
            else:
                _export_onnx(policy, example, str(tmp), meta)

    return atomic_write(path, write)


def _export_onnx(policy, example, tmp: str, meta: dict[str, Any]) -> None:
    import logging

    import onnx

    torch = _torch()
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        program = torch.onnx.export(
            policy,
            (example,),
            dynamo=True,
            input_names=["observations"],
            output_names=["actions", "commands"],
            dynamic_shapes={"observations": {0: torch.export.Dim("batch")}},
            verbose=False,
        )
    finally:
        quiet.setLevel(level)
    proto = program.model_proto
    del proto.metadata_props[:]
    for key, value in (("masac", json.dumps(meta)), ("description", _describe(meta))):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(proto, tmp)


def _describe(meta: dict[str, Any]) -> str:
    obs = meta["inputs"]["observations"]
    cmd = meta["outputs"]["commands"]
    return (
        f"{meta['learner']} policy ({meta['control_mode']} mode, control period "
        f"{meta['control_period_s']} s). Input 'observations' float32 {obs['shape']}, per agent: "
        f"{', '.join(obs['per_agent'])}. Outputs 'actions' float32 "
        f"{meta['outputs']['actions']['shape']} in [-1, 1]; 'commands' float32 {cmd['shape']}: "
        f"{cmd['meaning']} ({cmd['unit']}) = actions x {cmd['scale']}."
    )


class ExportedPolicy:
    """An exported policy file: ``policy(observations) -> (actions, commands)`` as float32
    NumPy arrays, and its :attr:`metadata`."""

    def __init__(self, path: str | os.PathLike):
        path = Path(path)
        if not path.is_file():
            raise MasacIOError(f"path: {path}: no such file")
        head = path.read_bytes()[:4]
        if head[:2] == b"PK":  # torch.export programs and TorchScript files are zip archives
            self.format = _archive_format(path)
            torch = _torch()
            extra = {"masac.json": ""}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                warnings.simplefilter("ignore", FutureWarning)
                warnings.simplefilter("ignore", UserWarning)
                try:
                    if self.format == "pt2":
                        self._module = torch.export.load(str(path), extra_files=extra).module()
                    else:
                        if not _has_torchscript(torch):
                            raise CorruptFileError(
                                f"path: {path} is a TorchScript file, which torch {torch.__version__} "
                                "cannot load (TorchScript was removed in torch 2.16); export the model "
                                "again as pt2 or onnx"
                            )
                        self._module = torch.jit.load(str(path), _extra_files=extra)
                except CorruptFileError:
                    raise
                except Exception as exc:  # noqa: BLE001 - whatever torch says of a foreign archive
                    raise CorruptFileError(f"path: {path} is not an exported masac policy ({exc})") from None
            try:
                self.metadata = json.loads(extra["masac.json"] or "{}")
            except ValueError:
                raise CorruptFileError(f"path: {path} is not an exported masac policy") from None
        else:
            try:
                import onnx
                import onnxruntime

                proto = onnx.load(str(path), load_external_data=False)
            except Exception as exc:  # noqa: BLE001 - whatever onnx says of a foreign file
                raise CorruptFileError(f"path: {path} is not an exported masac policy ({exc})") from None
            props = {p.key: p.value for p in proto.metadata_props}
            if "masac" not in props:
                raise CorruptFileError(f"path: {path} is not an exported masac policy")
            self.metadata = json.loads(props["masac"])
            options = onnxruntime.SessionOptions()
            options.intra_op_num_threads = 1
            options.inter_op_num_threads = 1
            self._session = onnxruntime.InferenceSession(
                str(path), options, providers=["CPUExecutionProvider"]
            )
            self.format = "onnx"
        if self.metadata.get("format") != METADATA_FORMAT:
            raise CorruptFileError(f"path: {path} is not an exported masac policy")

    def __call__(self, observations) -> tuple[np.ndarray, np.ndarray]:
        obs = np.ascontiguousarray(observations, dtype=np.float32)
        if self.format == "onnx":
            actions, commands = self._session.run(None, {"observations": obs})
            return actions, commands
        torch = _torch()
        with torch.no_grad():
            actions, commands = self._module(torch.from_numpy(obs))
        return actions.numpy(), commands.numpy()


def _archive_format(path: Path) -> str:
    """``pt2`` for a ``torch.export`` archive, ``torchscript`` for a TorchScript one (each is a
    zip file; an exported program holds ``archive_format``, a TorchScript module ``code/``)."""
    import zipfile

    try:
        names = zipfile.ZipFile(path).namelist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise CorruptFileError(f"path: {path} is not an exported masac policy ({exc})") from None
    if any(n.endswith("archive_format") or "/models/" in n for n in names):
        return "pt2"
    if any("/code/" in n for n in names):
        return "torchscript"
    raise CorruptFileError(f"path: {path} is not an exported masac policy")


def load_policy(path: str | os.PathLike) -> ExportedPolicy:
    """An exported policy (ONNX, run by ONNX Runtime on one thread; a ``torch.export`` program;
    or TorchScript where the installed torch still loads it)."""
    return ExportedPolicy(path)
