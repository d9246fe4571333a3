"""Live logs of a run: TensorBoard event files, CSV files beside them, periodic evaluations.

While :func:`masac.workflow.run.train` runs, every log entry of the learner
(:attr:`masac.agents.MASAC.logs`, one per ``training.log_interval`` steps) is written at once:

* ``RUN_DIR/tensorboard/``: TensorBoard event files (``tensorboard --logdir RUN_DIR``), with
  the scalars ``train/reward_per_step``, ``train/episode_return``, ``train/critic_loss``,
  ``train/actor_loss``, ``train/q``, ``train/alpha`` (the mean temperature) and
  ``train/alpha_agent<i>`` (each agent's), ``speed/updates_per_s`` and ``speed/steps_per_s``
  (over the interval), the replay buffer's ``buffer/rows`` and, with Experience Assembling,
  ``ea/rows_assembled``, ``ea/assembled_total``, ``ea/matches_found``, ``ea/passes`` and
  ``ea/last_pass_s``; at each evaluation ``eval/rmse_sum``, ``eval/rmse_motor<i>`` and
  ``eval/entropy_agent<i>`` (the policy's entropy estimated on the states of the
  evaluation episodes);
* ``RUN_DIR/<algo>_training.csv``: the learner's log entries, rewritten (atomically) at each;
* ``RUN_DIR/evaluations.csv``: one row per evaluation (step, the RMSE of each motor and their
  sum, the entropy of each agent);
* with domain randomization (``env.randomize``), ``RUN_DIR/robots.csv`` and the scalars
  ``robot/<parameter>``: the mean over the batch of the robots being simulated at each log
  entry (every drawn parameter of ``docs/model_error.md``; each step's own draws are in the
  env's ``info["robot"]``).

The evaluation (:class:`Evaluator`) runs the deterministic policy on fixed episodes
(``training.eval_episodes`` robots, seeded by ``training.eval_seed``: the same episodes at
every evaluation) with :func:`masac.evaluation.evaluate`: the paper's Fig. 3 in its own
metric (the RMSE sum, rad). It draws from no generator of the learner's, so training goes on
exactly as without it.

A resumed run's TensorBoard writer purges the events logged after its checkpoint (written by
the run that was interrupted), so the curves continue without doubled steps.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RunLogger", "Evaluator"]

#: the buffer statistics logged, under their TensorBoard names
_BUFFER_STATS = {"rows": "buffer/rows"}
_EA_STATS = {
    "rows_assembled": "ea/rows_assembled",
    "rows_assembled_total": "ea/assembled_total",
    "matches_found": "ea/matches_found",
    "assembly_passes": "ea/passes",
    "last_pass_seconds": "ea/last_pass_s",
}


class _Recorder:
    """A controller that acts as ``model`` (deterministic) and keeps every observation it saw."""

    def __init__(self, model):
        self.model = model
        self.name = model.name
        self.seen: list[np.ndarray] = []

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(obs, dtype=np.float32))
        return self.model.predict(obs, state, episode_start, deterministic=True)


class Evaluator:
    """The periodic evaluation of a run: ``episodes`` fixed episodes (seed ``seed``, the bed as
    in training, ``episode_steps`` control steps or the training env's length) in the settings
    of ``model``'s env. Calling it returns a row: ``timesteps``, ``rmse_motor1..3``,
    ``rmse_sum`` and ``entropy_agent<i>``."""

    def __init__(self, model, episodes: int, seed: int, episode_steps: int | None = None):
        from masac.evaluation import Scenario

        settings = model.env.spec_dict()
        self.scenario = Scenario(
            episodes=episodes, seed=seed, bed=bool(settings.get("bed", True)), episode_steps=episode_steps
        )
        self.env = self.scenario.env(settings)
        self.seed = seed

    def __call__(self, model) -> dict[str, float]:
        import torch

        from masac.evaluation import evaluate

        rec = _Recorder(model)
        result = evaluate(rec, self.env, seed=self.seed, name=model.name)
        row: dict[str, float] = {"timesteps": int(model.num_timesteps)}
        for i, v in enumerate(result.rmse_mean):
            row[f"rmse_motor{i + 1}"] = float(v)
        row["rmse_sum"] = result.rmse_sum
        # entropy of each policy on the states it met, from a generator of its own
        obs = np.concatenate(rec.seen[:: max(1, len(rec.seen) // 64)])
        gen = torch.Generator().manual_seed(self.seed)
        with torch.no_grad():
            x = model.env.normalize(torch.as_tensor(obs)).transpose(0, 1)
            _, logp = model.actor(x, generator=gen)
        for i, h in enumerate((-logp.mean(-1)).tolist()):
            row[f"entropy_agent{i + 1}"] = float(h)
        return row


class RunLogger:
    """Writes a run's logs as they come (see the module docs). A resumed run passes the step it
    restarts at (``purge_step``: its TensorBoard events from there on are dropped), its
    evaluations so far and how many of the learner's log entries were written (``logged``)."""

    def __init__(
        self,
        run_dir: str | Path,
        algo: str,
        tensorboard: bool = True,
        purge_step: int | None = None,
        evaluations: list[dict[str, float]] | None = None,
        logged: int = 0,
    ):
        self.run_dir = Path(run_dir)
        self.training_csv = self.run_dir / f"{algo}_training.csv"
        self.evaluations_csv = self.run_dir / "evaluations.csv"
        self.evaluations: list[dict[str, float]] = list(evaluations or [])
        #: with domain randomization, the drawn robots at every log entry (``robots.csv``)
        self.robots_csv = self.run_dir / "robots.csv"
        self.robots: list[dict[str, float]] = []
        self.writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as exc:  # pragma: no cover - installed with masac's workflow extra
                warnings.warn(
                    "training.tensorboard: the tensorboard package is not installed "
                    f"(pip install tensorboard), so the run logs CSV files only ({exc})",
                    stacklevel=3,
                )
            else:
                self.writer = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=purge_step)
        #: the learner's log entries written so far (a resumed run's were written before)
        self._logged = int(logged)

    def entries(self, model) -> None:
        """Writes the learner's log entries not written yet, with its buffer's statistics."""
        from masac.files import write_csv_atomic

        new = model.logs[self._logged :]
        if not new:
            return
        if self.writer is not None:
            previous = model.logs[self._logged - 1] if self._logged else None
            for entry in new:
                self._scalars(entry, previous)
                previous = entry
            step = int(new[-1]["timesteps"])
            alphas = model.log_alpha.detach().exp().tolist()
            if len(alphas) > 1:
                for i, a in enumerate(alphas):
                    self.writer.add_scalar(f"train/alpha_agent{i + 1}", a, step)
            stats = model.buffer.stats()
            names = {**_BUFFER_STATS, **(_EA_STATS if model.ea is not None else {})}
            for key, tag in names.items():
                if key in stats:
                    self.writer.add_scalar(tag, float(stats[key]), step)
        robots = self._robots(model)
        if robots is not None and self.writer is not None:
            for key, v in robots.items():
                if key != "timesteps":
                    self.writer.add_scalar(f"robot/{key}", v, robots["timesteps"])
        if self.writer is not None:
            self.writer.flush()
        self._logged = len(model.logs)
        write_csv_atomic(self.training_csv, model.logs)

    def _robots(self, model) -> dict[str, float] | None:
        """With domain randomization: the mean over the batch of the robots being simulated now
        (their drawn parameters), appended to ``robots.csv``; None without randomization."""
        from masac.files import write_csv_atomic

        env = model.env
        if not getattr(env, "randomized", False):
            return None
        row = {"timesteps": float(model.num_timesteps)}
        row.update({k: float(v.mean()) for k, v in env.sim.perturbations.items()})
        self.robots.append(row)
        write_csv_atomic(self.robots_csv, self.robots)
        return row

    def _scalars(self, entry: dict[str, Any], previous: dict[str, Any] | None) -> None:
        step = int(entry["timesteps"])
        for key in ("reward_per_step", "episode_return", "critic_loss", "actor_loss", "q", "alpha"):
            v = entry.get(key)
            if v is not None and math.isfinite(float(v)):
                self.writer.add_scalar(f"train/{key}", float(v), step)
        if previous is not None:
            dt = float(entry["time"]) - float(previous["time"])
            if dt > 0:
                self.writer.add_scalar(
                    "speed/updates_per_s", (entry["updates"] - previous["updates"]) / dt, step
                )
                self.writer.add_scalar(
                    "speed/steps_per_s", (entry["timesteps"] - previous["timesteps"]) / dt, step
                )

    def evaluation(self, row: dict[str, float]) -> None:
        """Writes one evaluation (a row of :class:`Evaluator`)."""
        from masac.files import write_csv_atomic

        self.evaluations.append(dict(row))
        if self.writer is not None:
            step = int(row["timesteps"])
            for k, v in row.items():
                if k != "timesteps":
                    self.writer.add_scalar(f"eval/{k}", float(v), step)
            self.writer.flush()
        write_csv_atomic(self.evaluations_csv, self.evaluations)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
