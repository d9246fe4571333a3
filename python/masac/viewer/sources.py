"""The controllers a viewer command names, recorded on one episode.

A source is a saved model file (``.pt`` of ``masac train``), a run folder (its final model, or
its latest checkpoint while it trains), or a named controller (``pd-gravity``,
``computed-torque-robust``, ...: :data:`masac.training.CONTROLLERS`). Every source
runs on the same episode: episode ``episode`` of the evaluation scenario of ``seed`` (the one
``masac evaluate --eval-seed SEED`` runs as its robot ``episode``), each controller in the env
settings it was trained in, the scenario's bed on top, and the model-error preset ``perturb``
on the simulated robot when given. Side by side, controllers must drive the same robot: a
model trained on another robot file is refused.

``robot`` names the robot to drive: the Agile Eye (``None``, ``"agile_eye"``, or an Agile Eye
robot file: :func:`masac.robots.robot_kind`) runs as above, in its own simulator with its bed;
any other robot of :mod:`masac.robots` (``"delta"``, or its robot file) runs the joint-space baselines of
:mod:`masac.robots.controllers` (``pid-velocity``, ``pid-torque``, ``pd-gravity``,
``computed-torque``, with their default gains) on episode ``episode`` of its batch of seed
``seed`` (env ``episode`` of ``masac.robots.controllers.run_episodes(robot, ..., seed=seed)``,
the same RMSE: tested), on the robot's random references or a named ``reference``.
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


def generic_robot(robot) -> str | None:
    """The robot ``robot`` names when the viewer drives it through :mod:`masac.robots` (its
    kind, e.g. ``"delta"``), or None for the Agile Eye (its own simulator, with its bed). An
    unknown name or an unreadable robot file raises an error naming ``robot``."""
    from masac.robots import robot_kind

    kind = robot_kind(robot)
    return None if kind == "agile_eye" else kind


def record_robot_sources(
    sources: list[str],
    robot,
    seed: int = 2024,
    episode: int = 0,
    perturb: str | None = None,
    seconds: float | None = None,
    reference: str = "random",
) -> list[Recording]:
    """One recording per named controller of ``sources`` on episode ``episode`` of ``robot``'s
    batch of seed ``seed`` (see the module doc)."""
    from masac.robots import make_batch
    from masac.robots.controllers import NAMED_CONTROLLERS as named
    from masac.training import BASELINE_LABELS
    from masac.viewer.recording import record_robot_episode

    name = generic_robot(robot)
    recordings = []
    for source in sources:
        if source not in named:
            raise InvalidValueError(
                f"controllers: {source!r}: the {name} runs the named controllers {', '.join(named)} "
                "(learned models of it are not viewable yet)"
            )
        controller = named[source]()
        sim = make_batch(
            robot,
            num_envs=episode + 1,
            control_mode=controller.control_mode,
            reference=reference,
            seed=seed,
            perturb=None if perturb == "nominal" else perturb,
        )
        recordings.append(
            record_robot_episode(
                controller, sim, episode=episode, label=BASELINE_LABELS[source], seconds=seconds
            )
        )
    return recordings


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
    reference: str = "random",
) -> list[Recording]:
    """One :class:`~masac.viewer.recording.Recording` per source, all of episode ``episode``
    of the scenario of ``seed`` (see the module doc); its first ``seconds`` only, when given.
    ``robot``: the robot driven (a name or a robot file; None: the Agile Eye); ``reference``: a
    robot of :mod:`masac.robots`' reference (``"random"``, ``"home"``, a named path)."""
    if not sources:
        raise InvalidValueError("controllers: name at least one model file, run folder or baseline")
    if isinstance(episode, bool) or not isinstance(episode, int) or episode < 0:
        raise InvalidValueError(f"episode: expected an int >= 0, got {episode!r}")
    if generic_robot(robot) is not None:
        return record_robot_sources(
            sources, robot, seed=seed, episode=episode, perturb=perturb, seconds=seconds, reference=reference
        )
    if reference != "random":
        raise InvalidValueError(
            f"reference: the Agile Eye's episodes follow the scenario's random reference, got {reference!r}"
        )
    from masac.agents import MASAC
    from masac.evaluation import Scenario
    from masac.sim import PERTURBATION_PRESETS
    from masac.training import BASELINE_LABELS, env_for, make_controller

    if perturb is not None and perturb not in PERTURBATION_PRESETS:
        raise InvalidValueError(
            f"perturb: expected one of {', '.join(PERTURBATION_PRESETS)}, got {perturb!r}"
        )
    scenario = Scenario(episodes=episode + 1, seed=seed, bed=bed)
    paths = [model_path(s) for s in sources]
    # the robot of the first model, else the robot file given: the baselines drive it too
    robot = {} if robot in (None, "agile_eye") else {"robot": str(robot)}
    for p in paths:
        if p is not None:
            first = MASAC.load_env_settings(p)
            robot = {k: first.get(k) for k in ("robot", "physics_dt", "control_period")}
            break
    recordings, robots = [], []
    for source, path in zip(sources, paths, strict=True):
        if path is None:
            settings = {**env_for(source, 1).spec_dict(), **robot}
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
