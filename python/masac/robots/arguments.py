"""How every robot's simulator reads its arguments: robot files, model-error options, seeds and
the envs a reset touches.

The Agile Eye's class of episodes (:class:`masac.robots.agile_eye.sim.AgileEyeSim`) and the
generic one of any robot (:func:`masac.robots.make_batch`) take the same kinds of arguments and
hand the Rust core the same forms of them, so they read them here, once:

- :func:`robot_toml_text`: a robot given by name, path, TOML text or a dict shaped like the
  file, as the TOML text the core parses;
- :func:`_options_text`: a model-error preset's name or a dict of its fields, as the core reads
  them (``perturb=``, ``randomize=``);
- :func:`_seed_u64` and :func:`reset_targets`: a batch seed as the core's ``u64``, and which envs
  a batched ``reset`` resets with which seeds.

Each mistake raises a class of :mod:`masac.errors` that names the argument.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from masac import _native
from masac.errors import InvalidValueError, MasacIOError, ShapeError

__all__ = ["robot_toml_text", "reset_targets"]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise InvalidValueError(f"robot: cannot write {type(v).__name__} value {v!r} as TOML")


def robot_toml_text(robot: Any) -> str | None:
    """The TOML text of ``robot``: ``None`` (given back as ``None``: the simulator's own default,
    for the Agile Eye the package's ``robot.toml``), a built-in robot's name
    (``"agile_eye"``: :func:`masac.robots.available_robots`), a path, TOML text, or a dict
    shaped like the file (``{"name": ..., "geometry": {...}, ...}``)."""
    if robot is None:
        return None
    if isinstance(robot, str) and robot in _native.robot_names():
        return _native.robot_file_text(robot)
    if isinstance(robot, dict):
        top = [f"{k} = {_toml_value(v)}" for k, v in robot.items() if not isinstance(v, dict)]
        tables = []
        for k, v in robot.items():
            if isinstance(v, dict):
                tables.append(f"[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()))
        return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"
    if isinstance(robot, os.PathLike) or (isinstance(robot, str) and "\n" not in robot):
        p = Path(robot)
        try:
            return p.read_text()
        except OSError as exc:
            raise MasacIOError(f"{p}: {exc.strerror or exc}") from None
    if isinstance(robot, str):
        return robot
    raise InvalidValueError(f"robot: expected None, a path, TOML text or a dict, got {type(robot).__name__}")


def _options_text(name: str, value: Any) -> str | None:
    """A preset name or a dict of fields as the core reads them (a name, or TOML lines)."""
    if value is None or value is False:
        return None
    if isinstance(value, str):
        if "=" in value or "\n" in value:
            raise InvalidValueError(f"{name}: expected a preset name or a dict, got {value!r}")
        return value
    if isinstance(value, dict):
        bad = [k for k in value if not isinstance(k, str) or not k.isidentifier()]
        if bad:
            raise InvalidValueError(f"{name}: keys must be field names, got {bad}")
        return "\n".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "\n"
    raise InvalidValueError(f"{name}: expected a preset name or a dict, got {type(value).__name__}")


def _seed_u64(seed: Any) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise InvalidValueError(f"seed: expected an int, got {seed!r}")
    s = int(seed)
    if s < 0:
        raise InvalidValueError(f"seed: must be >= 0, got {s}")
    return s % 2**64


def reset_targets(n: int, env_ids: Any, seed: Any) -> tuple[list[int] | None, dict[str, Any]]:
    """What a batched ``reset`` of ``n`` envs resets and how it seeds them: the env indices
    (``None``: all; ``env_ids`` ints or a boolean mask of ``n``) and the native call's seed
    keywords (``seed``: one int for all, one per reset env, or ``None``). Each mistake names
    its argument."""
    ids = None
    if env_ids is not None:
        arr = np.asarray(env_ids)
        if arr.dtype == bool:
            if arr.shape != (n,):
                raise ShapeError(f"env_ids: a mask must have shape ({n},), got {arr.shape}")
            arr = np.flatnonzero(arr)
        if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
            raise InvalidValueError(f"env_ids: expected a 1-d sequence of ints, got {env_ids!r}")
        if arr.size and (arr.min() < 0 or arr.max() >= n):
            raise InvalidValueError(f"env_ids: indices must be in [0, {n}), got {arr.tolist()}")
        ids = [int(i) for i in arr]
    m = n if ids is None else len(ids)
    kw: dict[str, Any] = {}
    if seed is not None:
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            kw["seed"] = _seed_u64(seed)
        else:
            seeds = list(np.asarray(seed).reshape(-1))
            if len(seeds) != m:
                raise ShapeError(f"seed: expected one seed per reset env ({m}), got {len(seeds)}")
            kw["seeds"] = [_seed_u64(s) for s in seeds]
    return ids, kw
