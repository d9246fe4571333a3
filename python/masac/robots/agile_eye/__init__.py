"""The Agile Eye: a spherical parallel robot that points a camera, the robot masac began with.

Three motors on orthogonal axes turn three arms; each arm's distal link carries the platform,
so the platform (the camera) rotates about one fixed point, the centre of rotation O, and its
pose is a rotation ``R`` (3, 3). In masac it stands on a disturbance bed that rolls, pitches and
yaws the robot's base while it tracks its reference (docs/robot_and_task.md). Its physics lives
in the Rust crate ``crates/agile_eye_sim`` behind the robot interface of
``crates/parallel_robot``; this folder is its Python side:

- :mod:`masac.robots.agile_eye.sim`: :class:`AgileEyeSim`, the Agile Eye's batched episodes
  (the native ``RobotSimBatch`` every robot runs) with its disturbance bed, model-error presets (:data:`PERTURBATION_PRESETS`) and
  domain randomization, and the helpers that read its robot file (:func:`default_robot_toml`,
  :func:`load_robot`, :func:`robot_toml_text`);
- :mod:`masac.robots.agile_eye.kinematics`: its closed-form inverse and forward kinematics,
  Jacobians, singularity index and the camera-frame Euler angles;
- :mod:`masac.robots.agile_eye.dynamics`: its closed-form equations of motion
  (:class:`RobotModel`, and ``mass_matrix``, ``bias``, ``gravity``, ... of the package's
  robot), the model of the model-based controllers (:mod:`masac.controllers`);
- :mod:`masac.robots.agile_eye.bodies`: the drawing of its rigid bodies from its robot file
  (the shapes of :mod:`masac.bodies` that the frames and the 3D viewer draw).

The robot file itself stays at the top of the package, ``masac/robot.toml``: the Rust core
embeds that file as the Agile Eye's default robot, and the wheel includes it from there.

The older names ``masac.sim``, ``masac.kinematics`` and ``masac.dynamics`` (and
``masac.bodies.body_shapes``) give these modules' very same objects, kept for existing code; the
package's own code imports the names here.

Like every robot of :func:`masac.robots.available_robots`, the Agile Eye also runs in the
generic episode layer (``masac.robots.make_batch("agile_eye")``); the envs drive it through
:class:`AgileEyeSim`, the one with the moving bed.

>>> import numpy as np
>>> from masac.robots.agile_eye import AgileEyeSim, kinematics
>>> sim = AgileEyeSim(num_envs=2, seed=0)
>>> bool(np.allclose(kinematics.fk(sim.theta), sim.platform_R, atol=1e-6))
True
"""

from __future__ import annotations

from masac.robots.agile_eye import bodies, dynamics, kinematics, sim
from masac.robots.agile_eye.dynamics import RobotModel
from masac.robots.agile_eye.sim import (
    PERTURBATION_PRESETS,
    AgileEyeSim,
    default_robot_toml,
    load_robot,
    robot_toml_text,
)

__all__ = [
    "ROBOT",
    "AgileEyeSim",
    "PERTURBATION_PRESETS",
    "RobotModel",
    "default_robot_toml",
    "load_robot",
    "robot_toml_text",
    "sim",
    "kinematics",
    "dynamics",
    "bodies",
]

#: The Agile Eye's name among the built-in robots (:func:`masac.robots.available_robots`).
ROBOT = "agile_eye"
