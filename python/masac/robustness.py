"""Evaluation under model error: every controller on the nominal robot and on perturbed ones.

For each perturbation preset (``docs/model_error.md``: ``payload``, ``mismatch``, ``delay``,
``noise``, ``all``) the *simulated* robot changes while each controller keeps what it was built
with: model-based controllers their nominal model, learners their trained policy. The table puts
the RMSE sum (the paper's metric, :func:`masac.evaluation.evaluate`) on the nominal robot beside
each preset's, with the relative degradation, every controller on the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from masac.errors import InvalidValueError
from masac.evaluation import evaluate, markdown_table

__all__ = [
    "ModelErrorResult",
    "evaluate_model_error",
    "format_model_error_table",
    "baseline_entries",
    "model_entries",
    "model_error_presets",
]


@dataclass
class ModelErrorResult:
    """One controller's RMSE sums (rad, mean over the episodes), preset by preset, and how many
    of its episodes fell (reached the position limit before their end; an episode that fell
    counts its RMSE until then)."""

    name: str
    sums: dict[str, float]
    fell: dict[str, int] | None = None
    episodes: int | None = None

    def degradation(self, preset: str) -> float:
        """Relative change of the RMSE sum from the nominal robot to ``preset`` (0.5: 50 %
        worse)."""
        return self.sums[preset] / self.sums["nominal"] - 1.0

    def row(self) -> dict[str, float | str]:
        out: dict[str, float | str] = {"controller": self.name}
        for p, v in self.sums.items():
            out[p] = v
            if p != "nominal":
                out[p + "_degradation"] = self.degradation(p)
        for p, n in (self.fell or {}).items():
            out[p + "_fell"] = n
        return out


def evaluate_model_error(
    entries: Sequence[tuple[str, dict[str, Any], Callable[[Any], Any]]],
    presets: Sequence[str] | None = None,
    episodes: int = 8,
    seed: int = 2024,
    episode_steps: int | None = None,
    bed: bool = True,
) -> list[ModelErrorResult]:
    """Evaluates every controller on the nominal robot and under each preset, on the same
    episodes.

    Args:
        entries: ``(name, env_settings, make)``: the env settings the controller runs in (a
            model's :meth:`~masac.envs.AgileEyeBatchEnv.spec_dict`) and ``make(env)``, which
            returns the controller for an env (a learner returns itself).
        presets: preset names (default: every preset of the robot: the Agile Eye's
            :data:`masac.robots.agile_eye.sim.PERTURBATION_PRESETS`, another robot's
            ``model_error_presets``); ``nominal`` is always first. The entries are of one robot.
        episodes, seed, episode_steps, bed: the evaluation episodes (the standard scenario: 8,
            2024, the robot file's length, the bed moving where the robot has one).

    A learner trained with domain randomization is evaluated on the preset's robot alone."""
    from masac.envs import RobotBatchEnv
    from masac.robots import robot_kind

    robots = {robot_kind(settings.get("robot")) for _, settings, _ in entries}
    if len(robots) > 1:
        raise InvalidValueError(f"entries: the controllers of one table run one robot, got {sorted(robots)}")
    robot = robots.pop() if robots else "agile_eye"
    known = model_error_presets(robot)
    presets = list(known if presets is None else presets)
    unknown = [p for p in presets if p not in known]
    if unknown:
        raise InvalidValueError(f"perturb: unknown preset(s) {unknown}; expected some of {list(known)}")
    presets = ["nominal"] + [p for p in dict.fromkeys(presets) if p != "nominal"]
    out = []
    for name, settings, make in entries:
        sums, fell = {}, {}
        for p in presets:
            env = RobotBatchEnv.from_spec_dict(
                settings,
                num_envs=episodes,
                autoreset=False,
                episode_steps=episode_steps,
                bed=bed if robot == "agile_eye" else None,
                perturb=None if p == "nominal" else p,
                randomize=None,
            )
            r = evaluate(make(env), env, seed=seed, name=name)
            sums[p], fell[p] = r.rmse_sum, int((~r.completed).sum())
        out.append(ModelErrorResult(name, sums, fell, episodes))
    return out


def format_model_error_table(results: Sequence[ModelErrorResult]) -> str:
    """A Markdown table: every controller's RMSE sum per preset, with the relative degradation
    from the nominal robot and, where some of its episodes fell, how many (``3/8 fell``)."""
    presets = list(results[0].sums)
    head = ["controller"] + [p if p == "nominal" else f"{p} (change)" for p in presets]
    rows = []
    for r in results:
        cells = [r.name]
        for p in presets:
            v, fell = r.sums[p], (r.fell or {}).get(p, 0)
            notes = [] if p == "nominal" else [f"{100 * r.degradation(p):+.0f} %"]
            notes += [f"{fell}/{r.episodes} fell"] if fell else []
            cells.append(f"{v:.4f}" + (f" ({', '.join(notes)})" if notes else ""))
        rows.append(cells)
    return markdown_table(head, rows)


def model_error_presets(robot: Any = None) -> tuple[str, ...]:
    """The model-error presets of ``robot`` (a name or robot file; None: the Agile Eye),
    ``"nominal"`` first."""
    from masac.robots import make_batch, robot_kind
    from masac.robots.agile_eye.sim import PERTURBATION_PRESETS

    if robot_kind(robot) == "agile_eye":
        return tuple(PERTURBATION_PRESETS)
    return tuple(make_batch(robot, num_envs=1, seed=0).model_error_presets)


def baseline_entries(
    names: Sequence[str] | None = None, robot: Any = None
) -> list[tuple[str, dict[str, Any], Callable[[Any], Any]]]:
    """:func:`evaluate_model_error` entries of the named baselines of ``robot`` (None: the
    Agile Eye), each in the env it runs in. Default: every one of
    :data:`masac.training.CONTROLLERS` for the Agile Eye (the nominal comparison's and those
    given the knowledge of the model error), the nominal comparison's for another robot."""
    from masac.robots import robot_kind
    from masac.training import BASELINE_LABELS, BASELINES, CONTROLLERS, env_for, make_controller

    if names is None:
        names = CONTROLLERS if robot_kind(robot) == "agile_eye" else BASELINES
    out = []
    for algo in names:
        settings = env_for(algo, 1, robot=robot).spec_dict()
        out.append((BASELINE_LABELS[algo], settings, lambda env, algo=algo: make_controller(algo, env)))
    return out


def model_entries(models: Sequence[Any], names: Sequence[str] | None = None):
    """:func:`evaluate_model_error` entries of trained learners, each in its own env settings."""
    names = [m.name for m in models] if names is None else names
    return [(n, m.env.spec_dict(), lambda env, m=m: m) for m, n in zip(models, names, strict=True)]
