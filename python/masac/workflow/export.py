"""Policy export: the deterministic joint policy of a trained learner as ONNX or TorchScript.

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
``masac``: JSON, and a readable ``description``); TorchScript an extra file ``masac.json``.
:func:`load_policy` reads either back as a callable with that metadata.

A residual policy (``residual="torque-pid"``) is refused: its commands add the env's torque
PID, which is not part of the policy.
"""

from __future__ import annotations

import copy
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from masac.errors import CorruptFileError, InvalidValueError, MasacIOError

__all__ = ["FORMATS", "export_policy", "load_policy", "joint_policy", "observation_layout", "ExportedPolicy"]

FORMATS = ("onnx", "torchscript")
METADATA_FORMAT = "masac-policy-v1"


def observation_layout(env) -> list[str]:
    """The names of one agent's observation components, in order (``theta``, ``thetadot``,
    the reference preview ``ref[t+k]``, the history ``ref[t]``, ``ref[t-k]`` if observed, the
    last action if observed, the bed's angles and rates), with the motor for agents of several
    legs (``theta_m1``)."""
    L = env.legs_per_agent

    def legs(name: str) -> list[str]:
        return [name] if L == 1 else [f"{name}_m{j + 1}" for j in range(L)]

    names = legs("theta") + legs("thetadot")
    for k in env.reference_offsets:
        names += legs(f"ref[t{k:+d}]" if k else "ref[t]")
    if env.previous_action:
        names += legs("last_action")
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
            self.scale = float(env.action_scale)

        def forward(self, observations):
            x = (observations @ self.feature).transpose(0, 1)
            a, _ = self.actor(x, deterministic=True)
            actions = a.transpose(0, 1)
            return actions, actions.reshape(actions.shape[0], 3) * self.scale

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
                "shape": ["batch", 3],
                "meaning": "motor torques" if torque else "motor speed commands",
                "unit": "N m" if torque else "rad/s",
                "scale": float(env.action_scale),
                "is": "actions reshaped to (batch, 3), motor by motor, times scale",
            },
        },
        "env": spec,
    }


def export_policy(model, path: str | os.PathLike, format: str = "onnx") -> Path:
    """Writes the deterministic joint policy of ``model`` (a trained
    :class:`~masac.agents.MASAC` or ``SAC``) to ``path`` as ``format`` (``"onnx"`` or
    ``"torchscript"``), atomically, and returns the path."""
    import tempfile

    torch = _torch()
    if format not in FORMATS:
        raise InvalidValueError(f"format: expected one of {', '.join(FORMATS)}, got {format!r}")
    if getattr(model.env, "residual", None) is not None:
        raise InvalidValueError(
            f"model: a residual policy's commands add the env's {model.env.residual} controller, "
            "which an exported policy does not hold"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    policy = joint_policy(model)
    meta = metadata(model)
    example = torch.zeros(2, model.env.num_agents, model.env.agent_obs_dim)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    os.close(fd)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            warnings.simplefilter("ignore", UserWarning)
            warnings.simplefilter("ignore", FutureWarning)
            if format == "torchscript":
                traced = torch.jit.trace(policy, example)
                torch.jit.save(traced, tmp, _extra_files={"masac.json": json.dumps(meta)})
            else:
                _export_onnx(policy, example, tmp, meta)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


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
        if head[:2] == b"PK":  # TorchScript files are zip archives
            torch = _torch()
            extra = {"masac.json": ""}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                warnings.simplefilter("ignore", FutureWarning)
                self._module = torch.jit.load(str(path), _extra_files=extra)
            self.format = "torchscript"
            self.metadata = json.loads(extra["masac.json"])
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


def load_policy(path: str | os.PathLike) -> ExportedPolicy:
    """An exported policy (ONNX, run by ONNX Runtime on one thread, or TorchScript)."""
    return ExportedPolicy(path)
