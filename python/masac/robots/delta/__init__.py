"""The Delta: a translational parallel robot, the pick-and-place machine of industry.

Three motors on a fixed base each turn an upper arm; a parallelogram forearm on each carries the
platform, which only translates: three motors, three limbs, the platform's position in R^3 (m).
Its model is the CIIRC model of the Autonox24 RL5-1450-6kg (docs/robots/delta.md).

Everything Delta-specific lives in its Rust crate, ``crates/delta_sim``: the robot file
(``crates/delta_sim/delta.toml``, built into the package as the robot ``"delta"``), its
kinematics, dynamics, rapier mechanism, named paths (the Adept 25/305/25 mm cycle ``"adept"``, a
``"circle"``, a ``"figure_eight"``) and model-error presets, behind the robot interface of
``crates/parallel_robot``. Python drives it through the generic layer, with nothing of its own
to add: :func:`masac.robots.make_batch` (``masac._native.RobotSimBatch``) for its episodes,
kinematics and closed-form model, the envs with ``robot="delta"``
(``gymnasium.make("masac/Delta-v0")``, ``gymnasium.make_vec("masac/Delta-v0", num_envs=16)``,
:class:`masac.envs.RobotBatchEnv`), and the joint-space baselines of
:mod:`masac.robots.controllers`, whose default gains are the Delta's (tuned by
``scripts/delta_baselines.py``). This folder gives the Delta's name and its two most used
entry points under it.

>>> from masac.robots import delta
>>> sim = delta.make_batch(num_envs=2, reference="adept", seed=0)
>>> sim.robot_name, sim.pose.shape, sim.pose_unit
('delta', (2, 3), 'm')
>>> "forearm_length" in delta.robot_file_text()
True
"""

from __future__ import annotations

from typing import Any

from masac import robots
from masac.errors import InvalidValueError

__all__ = ["ROBOT", "robot_file_text", "make_batch"]

#: The Delta's name among the built-in robots (:func:`masac.robots.available_robots`).
ROBOT = "delta"


def robot_file_text() -> str:
    """The Delta's robot file as TOML text (:func:`masac.robots.robot_file_text` of
    :data:`ROBOT`): a start for a Delta file of your own."""
    return robots.robot_file_text(ROBOT)


def make_batch(num_envs: int = 1, **kwargs: Any) -> robots.RobotSim:
    """``num_envs`` episodes of the Delta: :func:`masac.robots.make_batch` with ``robot="delta"``
    (every other keyword as it takes them: ``control_mode``, ``reference``, ``seed``,
    ``perturb``, ``num_threads``, ``closure_threshold``)."""
    if "robot" in kwargs:
        raise InvalidValueError(
            "robot: masac.robots.delta.make_batch always builds the Delta; "
            "use masac.robots.make_batch for another robot"
        )
    return robots.make_batch(ROBOT, num_envs, **kwargs)
