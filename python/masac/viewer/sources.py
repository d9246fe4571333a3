"""The controllers a viewer command names, recorded on one episode.

A source is a saved model file (``.pt`` of ``masac train``), a run folder (its final model, or
its latest checkpoint while it trains), or a named controller (``pd-gravity``,
``computed-torque-robust``, ...: :data:`masac.training.CONTROLLERS`). Every source
runs on the same episode: episode ``episode`` of the evaluation scenario of ``seed`` (the one
``masac evaluate --eval-seed SEED`` runs as its robot ``episode``), each controller in the env
settings it was trained in, the scenario's bed on top, and the model-error preset ``perturb``
on the simulated robot when given. Side by side, controllers must drive the same robot: a
model trained on another robot file is refused.

``robot`` names the robot the baselines drive (a name of :mod:`masac.robots` or a robot file;
by default the first model's, else the Agile Eye). Every robot runs the same way, in the batch
env of :meth:`masac.evaluation.Scenario.env`: the Agile Eye in its own class (:class:`~masac.robots.agile_eye.sim.AgileEyeSim`) with its bed
and its baselines, the Delta (or any robot of :mod:`masac.robots`) in its batch with the named
baselines of :mod:`masac.robots.controllers` (``pid-velocity``, ``pid-torque``,
``pd-gravity``, ``computed-torque``, as env policies) and the learners trained on it: episode
``episode`` is robot ``episode`` of ``masac evaluate --robot ROBOT``'s batch.
"""

from __future__ import annotations

from pathlib import Path

from masac.errors import InvalidValueError, MasacError
from masac.viewer.recording import Recording, record_episode


def model_path(source: str) -> Path | None:
    """The model file a source names (a file, or a run folder's model or latest checkpoint);
    None for a baseline's name. Raises :class:`~masac.errors.InvalidValueError` for anything
    else."""
    from masac.training import CONTROLLERS
    from masac.workflow import checkpoints

    if source in CONTROLLERS:
        return None
    path = Path(source)
    if path.is_dir():
        state = checkpoints.read_run_state(path)
        if state.get("model") and (path / state["model"]).is_file():
            return path / state["model"]
        latest = checkpoints.latest_checkpoint(path)
        if latest is None:
            raise InvalidValueError(f"controllers: the run folder {source} has no model nor checkpoint yet")
        return latest / checkpoints.MODEL
    if path.is_file():
        return path
    raise InvalidValueError(
        f"controllers: {source!r} is neither a model file, a run folder nor one of {', '.join(CONTROLLERS)}"
    )


def _settings(settings: dict, perturb: str | None) -> dict:
    if perturb is None:
        return settings
    return {**settings, "perturb": None if perturb == "nominal" else perturb, "randomize": None}


def record_sources(
    sources: list[str],
    seed: int = 2024,
    episode: int = 0,
    bed: bool = True,
    perturb: str | None = None,
    seconds: float | None = None,
    robot=None,
) -> list[Recording]:
    """One :class:`~masac.viewer.recording.Recording` per source, all of episode ``episode``
    of the scenario of ``seed`` (see the module doc); its first ``seconds`` only, when given.
    ``robot``: the robot the baselines drive (a name or a robot file; None: the first model's,
    else the Agile Eye); a model trained on another kind of robot is refused, naming ``robot``."""
    from masac.robots import robot_kind

    if not sources:
        raise InvalidValueError("controllers: name at least one model file, run folder or baseline")
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
        raise InvalidValueError(f"episode: expected an int >= 0, got {episode!r}")
    kind = None if robot is None else robot_kind(robot)  # an unknown robot is refused first
    from masac.agents import MASAC
    from masac.evaluation import Scenario
    from masac.robots.agile_eye.sim import PERTURBATION_PRESETS
    from masac.training import BASELINE_LABELS, env_for, make_controller

    if perturb is not None and perturb not in PERTURBATION_PRESETS:
        raise InvalidValueError(
            f"perturb: expected one of {', '.join(PERTURBATION_PRESETS)}, got {perturb!r}"
        )
    scenario = Scenario(episodes=episode + 1, seed=seed, bed=bed)
    paths = [model_path(s) for s in sources]
    # the robot given, else the robot of the first model: the baselines drive it
    baseline_robot = None if robot is None else {"robot": str(robot)}
    for source, p in zip(sources, paths, strict=True):
        if p is None:
            continue
        settings = MASAC.load_env_settings(p)
        trained_on = robot_kind(settings.get("robot"))
        if kind is not None and trained_on != kind:
            raise InvalidValueError(
                f"robot: {robot}: {source} was trained on the {trained_on}, and runs on it"
            )
        if baseline_robot is None:
            baseline_robot = {k: settings.get(k) for k in ("robot", "physics_dt", "control_period")}
    baseline_robot = baseline_robot or {}
    recordings, robots = [], []
    for source, path in zip(sources, paths, strict=True):
        if path is None:
            settings = {**env_for(source, 1).spec_dict(), **baseline_robot}
            env = scenario.env(_settings(settings, perturb))
            controller, label = make_controller(source, env), BASELINE_LABELS[source]
        else:
            settings = MASAC.load_env_settings(path)
            try:
                env = scenario.env(_settings(settings, perturb))
                controller = MASAC.load(path, env=env, buffer=False)
            except MasacError as exc:
                raise InvalidValueError(f"controllers: {source}: the model cannot run here ({exc})") from None
            label = f"{controller.name} ({Path(source).name})"
        robot_toml = env.sim.robot_toml
        for other, other_toml in robots:
            if other_toml != robot_toml:
                raise InvalidValueError(
                    f"controllers: {source} drives another robot than {other}; "
                    "controllers side by side must drive the same robot"
                )
        robots.append((source, robot_toml))
        recordings.append(
            record_episode(controller, env, seed=seed, episode=episode, label=label, seconds=seconds)
        )
    return recordings
