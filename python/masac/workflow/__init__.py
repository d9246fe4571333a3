"""The experiment workflow: run configurations, live logs, checkpoints, policy export, sweeps.

* :mod:`masac.workflow.config`: :class:`RunConfig`, every setting of a run in one TOML file,
  and the shipped presets (``masac configs``);
* :mod:`masac.workflow.run`: :func:`train` and :func:`resume`, a run in its own folder
  (``masac train --config``, ``masac train --resume``);
* :mod:`masac.workflow.checkpoints`: the atomic checkpoints a run resumes from;
* :mod:`masac.workflow.logging`: TensorBoard and CSV logs, the periodic evaluation;
* :mod:`masac.workflow.export`: the deterministic joint policy as ONNX or TorchScript
  (``masac export``);
* :mod:`masac.workflow.sweep`: algorithms x seeds x grids as Ray Tune trials (``masac sweep``).

Only the configuration is imported here; the rest is imported on first use (it needs torch,
and the sweeps Ray). See ``docs/workflow.md``.
"""

from __future__ import annotations

from typing import Any

from masac.workflow.config import PRESETS, RunConfig, TrainingSettings

__all__ = ["PRESETS", "RunConfig", "TrainingSettings", "train", "resume", "run_status"]


def __getattr__(name: str) -> Any:
    if name in ("train", "resume", "run_status"):
        from masac.workflow import run

        return getattr(run, name)
    raise AttributeError(f"module 'masac.workflow' has no attribute {name!r}")
