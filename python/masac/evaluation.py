"""Evaluation on the paper's metric: per-motor RMSE against the noise-free reference.

For each evaluation episode, the RMSE of motor i is computed between ``theta_i(t_k)`` and the
noise-free ``theta_ref_i(t_k)`` over ``k = 1..N`` (same instant, ``t_0`` excluded:
docs/robot_and_task.md §7.6), by the task's RMSE in Rust; the table reports each motor and their
sum, averaged over episodes run side by side in one batch of simulated robots.

Every controller of a comparison runs in the same :class:`Scenario` (its episodes, their seed,
the bed on or off, the episode length and random references) and, beyond it, in the env
settings it was trained in: a model's observation mode, agent grouping, control mode, robot and
periods come from its file (:meth:`Scenario.env`).

Several training seeds of one learner are summarised by :func:`summarize_seeds`: each seed's
score is its RMSE sum averaged over the evaluation episodes, and the summary is the mean and
standard deviation of those scores over seeds (the spread that decides whether one learner is
better than another, which the episode spread of a single seed does not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from masac import task
from masac.errors import InvalidValueError

#: env settings that a :class:`Scenario` decides, whatever a controller was trained with (the
#: robot is the nominal one: a controller trained with domain randomization meets no new draws)
SCENARIO_SETTINGS = ("bed", "episode_steps", "randomize")


@dataclass(frozen=True)
class Scenario:
    """What the controllers of a comparison are evaluated on: ``episodes`` robots side by side,
    one episode each, seeded by ``seed``; the bed moving (``bed=True``, as in the paper) or at
    rest; episodes of ``episode_steps`` control steps (None: the robot file's length) with
    random references, on the robot's nominal description (a controller trained with domain
    randomization is evaluated without it, as the baselines are)."""

    episodes: int = 8
    seed: int = 2024
    bed: bool = True
    episode_steps: int | None = None

    def __post_init__(self):
        for name, low in (("episodes", 1), ("seed", 0), ("episode_steps", 1)):
            v = getattr(self, name)
            if v is None and name == "episode_steps":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise InvalidValueError(f"{name}: expected an int >= {low}, got {v!r}")

    def env(self, settings: dict):
        """The batch env (no autoreset, one robot per episode) of a controller trained in
        ``settings`` (:meth:`~masac.envs.RobotBatchEnv.spec_dict`, as a model file keeps
        them) in this scenario: the controller's own settings with the scenario's
        :data:`SCENARIO_SETTINGS` on top (``bed`` only for a robot that has one). Settings this
        version does not know raise a ``ConfigError``; invalid ones the env's own error."""
        from masac.envs import RobotBatchEnv
        from masac.robots import robot_kind

        bed = self.bed if robot_kind(settings.get("robot")) == "agile_eye" else None
        return RobotBatchEnv.from_spec_dict(
            settings,
            num_envs=self.episodes,
            autoreset=False,
            bed=bed,
            episode_steps=self.episode_steps,
            randomize=None,
        )


@dataclass
class EvalResult:
    name: str
    rmse: np.ndarray  # (episodes, dof) per-motor RMSE (rad)
    completed: np.ndarray  # (episodes,) whether the episode ran to its time limit
    steps: np.ndarray  # (episodes,) control steps actually run
    t: np.ndarray = field(repr=False)  # (N,) times t_1..t_N of episode 0
    theta: np.ndarray = field(repr=False)  # (N, dof) motor angles of episode 0
    theta_ref: np.ndarray = field(repr=False)  # (N, dof) clean references of episode 0
    #: (N, 3) the platform's pose of episode 0 in the robot's task coordinates (``pose_name``:
    #: the Agile Eye's camera-frame (yaw, pitch, roll) in rad, the Delta's position in m)
    pose: np.ndarray = field(repr=False)
    pose_ref: np.ndarray = field(repr=False)  # (N, 3) that of the noise-free reference
    group: str | None = None  # the learner (or baseline) the result belongs to
    seed: int | None = None  # its training seed, when known
    #: (episodes,) the platform's pose RMSE against the noise-free reference, in ``pose_unit``
    #: (the Agile Eye: the rotation angle to the reference orientation; the Delta: the distance)
    pose_rmse: np.ndarray | None = field(default=None, repr=False)
    pose_unit: str = "rad"
    pose_name: str = "camera_euler"

    @property
    def learner(self) -> str:
        return self.group or self.name

    @property
    def euler(self) -> np.ndarray:
        """:attr:`pose` of the Agile Eye: its camera-frame (yaw, pitch, roll) (rad)."""
        return self.pose

    @property
    def euler_ref(self) -> np.ndarray:
        return self.pose_ref

    @property
    def pose_rmse_display(self) -> tuple[float, str]:
        """The pose RMSE's mean over the episodes, as the tables show it: ``(value, unit)``,
        millimetres for a position in metres."""
        if self.pose_rmse is None or not len(self.pose_rmse):
            return float("nan"), self.pose_unit
        v = float(np.mean(self.pose_rmse))
        return (v * 1e3, "mm") if self.pose_unit == "m" else (v, self.pose_unit)

    @property
    def rmse_mean(self) -> np.ndarray:
        return self.rmse.mean(axis=0)

    @property
    def rmse_sum(self) -> float:
        return float(self.rmse.sum(axis=1).mean())

    def row(self) -> dict[str, float | str]:
        m = self.rmse_mean
        row: dict[str, float | str] = {"controller": self.name}
        row.update({f"motor{i + 1}": v for i, v in enumerate(m)})
        row.update(
            {
                "sum": self.rmse_sum,
                "sum_std": float(self.rmse.sum(axis=1).std()),
                "completed": f"{int(self.completed.sum())}/{len(self.completed)}",
            }
        )
        if self.pose_unit != "rad" and self.pose_rmse is not None:
            value, unit = self.pose_rmse_display
            row[f"platform_{unit}"] = value
        return row


def evaluate(
    controller,
    env,
    seed: int = 2024,
    name: str | None = None,
    group: str | None = None,
    training_seed: int | None = None,
) -> EvalResult:
    """Runs one episode on every robot of ``env`` (a :class:`~masac.envs.RobotBatchEnv` built
    with ``autoreset=False``) under ``controller`` (anything with ``predict(obs)``: a learner or
    a PID) and measures the tracking RMSE: per motor, and the platform's pose error in the
    robot's own unit. ``group`` and ``training_seed`` label the result for
    :func:`summarize_seeds`."""
    if hasattr(controller, "bind"):
        controller.bind(env)
    n, N, dof = env.num_envs, env.episode_steps, env.dof
    obs = env.reset(seed=seed)
    theta = np.zeros((N, n, dof))
    ref = np.zeros((N, n, dof))
    pose_error = np.zeros((N, n))
    alive = np.ones(n, bool)
    steps = np.zeros(n, dtype=np.int64)
    poses, pose_refs = [], []
    for k in range(N):
        actions, _ = controller.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(actions)
        theta[k] = env.sim.theta
        ref[k] = info["theta_ref_clean"]
        pose_error[k] = env.sim.pose_error
        pose, pose_ref = env.sim.task_pose()
        poses.append(pose[0].copy())
        pose_refs.append(pose_ref[0].copy())
        steps[alive] += 1
        ended = (term | trunc) & alive
        if k < N - 1 and ended.any():
            alive &= ~ended
        if not alive.any():
            break
    completed = steps >= N
    rmse = np.stack([task.rmse_per_joint(theta[: steps[i], i], ref[: steps[i], i]) for i in range(n)])
    # the pose error's RMSE by the same RMSE (of the errors against zero)
    pose_rmse = np.array(
        [task.rmse_per_joint(pose_error[: steps[i], i, None], np.zeros((steps[i], 1)))[0] for i in range(n)]
    )
    s0 = steps[0]
    t = (np.arange(s0) + 1) * env.sim.control_period
    return EvalResult(
        name or getattr(controller, "name", type(controller).__name__),
        rmse,
        completed,
        steps,
        t,
        theta[:s0, 0],
        ref[:s0, 0],
        np.stack(poses[:s0]),
        np.stack(pose_refs[:s0]),
        group=group,
        seed=training_seed,
        pose_rmse=pose_rmse,
        pose_unit=env.sim.pose_unit,
        pose_name=env.sim.task_pose_name,
    )


@dataclass
class SeedSummary:
    """One learner over its training seeds: ``sums[j]`` is seed ``seeds[j]``'s RMSE sum (rad)."""

    name: str
    seeds: list[int | None]
    sums: np.ndarray
    per_motor: np.ndarray  # (seeds, dof) per-motor RMSE, averaged over episodes
    #: (seeds,) the platform's pose RMSE of each seed as the tables show it (``platform_unit``);
    #: None for the Agile Eye, whose tables report the motors only
    platform: np.ndarray | None = None
    platform_unit: str = "mm"

    @property
    def mean(self) -> float:
        return float(self.sums.mean())

    @property
    def std(self) -> float:
        """Sample standard deviation over seeds (0 for a single seed)."""
        return float(self.sums.std(ddof=1)) if len(self.sums) > 1 else 0.0

    def row(self) -> dict[str, float | int | str]:
        m = self.per_motor.mean(axis=0)
        row: dict[str, float | int | str] = {"controller": self.name, "seeds": len(self.sums)}
        row.update({f"motor{i + 1}": v for i, v in enumerate(m)})
        if self.platform is not None:
            row[f"platform_{self.platform_unit}"] = float(self.platform.mean())
        return row | {
            "sum_mean": self.mean,
            "sum_std_over_seeds": self.std,
            "sum_min": float(self.sums.min()),
            "sum_max": float(self.sums.max()),
            "per_seed": " ".join(
                f"{v:.4f}" if s is None else f"{s}:{v:.4f}"
                for s, v in zip(self.seeds, self.sums, strict=True)
            ),
        }


def summarize_seeds(results: list[EvalResult]) -> list[SeedSummary]:
    """Groups results by learner (first appearance order) into per-learner seed summaries."""
    groups: dict[str, list[EvalResult]] = {}
    for r in results:
        groups.setdefault(r.learner, []).append(r)
    return [
        SeedSummary(
            name,
            [r.seed for r in rs],
            np.array([r.rmse_sum for r in rs]),
            np.stack([r.rmse_mean for r in rs]),
            *_platform_column(rs),
        )
        for name, rs in groups.items()
    ]


def _platform_column(results: list[EvalResult]) -> tuple[np.ndarray | None, str]:
    """The pose RMSE the tables show beside the motors' (a robot whose poses are positions: in
    mm), one value per result; ``(None, unit)`` for the Agile Eye, whose tables (those of the
    paper) report the motors only."""
    if not results or any(r.pose_unit == "rad" or r.pose_rmse is None for r in results):
        return None, "rad"
    shown = [r.pose_rmse_display for r in results]
    return np.array([v for v, _ in shown]), shown[0][1]


def _motor_headers(dof: int) -> list[str]:
    return [f"motor {i + 1}" for i in range(dof)]


def format_seed_table(summaries: list[SeedSummary]) -> str:
    """A Markdown table of mean ± std over training seeds, with every seed's score."""
    rows = []
    dof = max((s.per_motor.shape[1] for s in summaries), default=3)
    platform = summaries and all(s.platform is not None for s in summaries)
    for s in summaries:
        d = s.row()
        rows.append(
            [
                d["controller"],
                d["seeds"],
                *(f"{d[f'motor{i + 1}']:.4f}" for i in range(dof)),
                *([f"{s.platform.mean():.2f} ± {_std(s.platform):.2f}"] if platform else []),
                f"{d['sum_mean']:.4f} ± {d['sum_std_over_seeds']:.4f}",
                d["per_seed"],
            ]
        )
    unit = summaries[0].platform_unit if platform else ""
    return markdown_table(
        [
            "controller",
            "seeds",
            *_motor_headers(dof),
            *([f"platform ({unit})"] if platform else []),
            "sum: mean ± std over seeds",
            "per seed",
        ],
        rows,
    )


def _std(values: np.ndarray) -> float:
    """Sample standard deviation (0 for one value), as the seed tables report spreads."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta function ``I_x(a, b)`` (continued fraction, modified Lentz)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    if x > (a + 1.0) / (a + b + 2.0):
        return 1.0 - _betainc(b, a, 1.0 - x)
    tiny = 1e-300
    front = (
        math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
        / a
    )
    c, d, f = 1.0, 1.0 - (a + b) * x / (a + 1.0), 0.0
    d = 1.0 / (d if abs(d) > tiny else tiny)
    f = d
    for m in range(1, 300):
        for num in (
            m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1)),
        ):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            f *= c * d
        if abs(c * d - 1.0) < 1e-15:
            break
    return front * f


def student_t_p_two_sided(t: float, df: int) -> float:
    """Two-sided p-value of Student's t statistic ``t`` with ``df`` degrees of freedom."""
    if not math.isfinite(t):
        return 0.0
    return _betainc(df / 2.0, 0.5, df / (df + t * t))


@dataclass
class PairedComparison:
    """Learner ``a`` against learner ``b`` over the training seeds both have (paired by seed):
    ``diff = sum_b - sum_a`` (positive: ``a`` tracks better)."""

    a: str
    b: str
    seeds: list[int]
    diffs: np.ndarray

    @property
    def t(self) -> float:
        n, sd, mean = len(self.diffs), float(self.diffs.std(ddof=1)), float(self.diffs.mean())
        if sd == 0.0:  # identical differences: no evidence when they are zero, certainty otherwise
            return 0.0 if mean == 0.0 else math.copysign(math.inf, mean)
        return mean / (sd / math.sqrt(n))

    @property
    def p(self) -> float:
        return student_t_p_two_sided(self.t, len(self.diffs) - 1)

    def row(self) -> dict[str, float | int | str]:
        return {
            "a": self.a,
            "b": self.b,
            "seeds": len(self.diffs),
            "a_better_on": int((self.diffs > 0).sum()),
            "mean_diff": float(self.diffs.mean()),
            "std_diff": float(self.diffs.std(ddof=1)),
            "t": self.t,
            "p_two_sided": self.p,
        }


def paired_comparisons(summaries: list[SeedSummary]) -> list[PairedComparison]:
    """Every pair of learners with at least two training seeds in common, paired by seed (a
    paired t-test: the same seed number gives both learners the same training episodes, and all
    are evaluated on the same episodes; different seeds are independent)."""
    out = []
    learners = [s for s in summaries if len(s.sums) > 1 and None not in s.seeds]
    for i, sa in enumerate(learners):
        for sb in learners[i + 1 :]:
            common = [x for x in sa.seeds if x in sb.seeds]
            if len(common) < 2:
                continue
            va = np.array([sa.sums[sa.seeds.index(x)] for x in common])
            vb = np.array([sb.sums[sb.seeds.index(x)] for x in common])
            out.append(PairedComparison(sa.name, sb.name, common, vb - va))
    return out


def format_paired_table(comparisons: list[PairedComparison]) -> str:
    """A Markdown table of the paired comparisons (RMSE sums in rad)."""
    rows = []
    for c in comparisons:
        d = c.row()
        rows.append(
            [
                d["a"],
                d["b"],
                d["seeds"],
                f"{d['a_better_on']} of {d['seeds']}",
                f"{d['mean_diff']:+.4f}",
                f"{d['std_diff']:.4f}",
                f"{d['t']:.2f}",
                "< 0.001" if d["p_two_sided"] < 0.001 else f"{d['p_two_sided']:.3f}",
            ]
        )
    return markdown_table(
        ["A", "B", "seeds", "A better on", "mean (B - A)", "std", "t", "p (two-sided)"], rows
    )


def markdown_table(headers: list[str], rows: list[list]) -> str:
    """A Markdown table of ``rows`` (cells formatted by the caller) under ``headers``."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def format_table(results: list[EvalResult]) -> str:
    """A Markdown table in the layout of the paper's Table I (RMSE in rad), with the platform's
    position RMSE (mm) for a robot whose poses are positions."""
    rows = []
    dof = max((r.rmse.shape[1] for r in results), default=3)
    platform, unit = _platform_column(results)
    for j, r in enumerate(results):
        d = r.row()
        rows.append(
            [
                d["controller"],
                *(f"{d[f'motor{i + 1}']:.4f}" for i in range(dof)),
                *([f"{platform[j]:.2f}"] if platform is not None else []),
                f"{d['sum']:.4f} ± {d['sum_std']:.4f}",
                d["completed"],
            ]
        )
    headers = ["controller", *_motor_headers(dof), *([f"platform ({unit})"] if platform is not None else [])]
    return markdown_table([*headers, "sum", "completed"], rows)
