"""n-step transitions: the rewards of ``n`` consecutive steps summed on their way into a replay
buffer.

A one-step transition ``(s_t, a_t, r_t, s_t+1)`` teaches a critic through a bootstrap on
``Q(s_t+1, .)`` after one step; an n-step transition ``(s_t, a_t, R_t, s_t+n)`` with
``R_t = r_t + gamma r_t+1 + ... + gamma^(n-1) r_t+n-1`` bootstraps on ``Q(s_t+n, .)`` with the
discount ``gamma^n``, so the reward reaches the critic ``n`` times faster and the target leans
less on the critic's own (early, wrong) estimates. The price is a bias: the ``n - 1`` later
actions were taken by older policies (no correction for that here, as in Rainbow and DrQ-v2),
and the entropy bonus of the intermediate steps is left out of ``R_t``.

:class:`NStepWriter` stands where a replay buffer's ``add`` is called (``env.store(writer,
...)``) and writes to the buffer, per robot, the n-step transition that starts ``n - 1`` steps
back, as soon as its ``n`` steps are known. At an episode's end:

- **terminated** (no bootstrap): the shorter windows that end there are written too, each with
  the rewards it has; their discount does not matter, since the learner does not bootstrap
  after a termination.
- **truncated** (the episode is cut, the state is not terminal): the ``n - 1`` shorter windows
  that end at the cut would need the discounts ``gamma^m`` of their own, which the buffer has no
  field for; they are dropped, so every stored non-terminal row bootstraps with exactly
  ``gamma^n``. This leaves out the last ``n - 1`` starting states of each cut episode (0.1 % of
  the rows with ``n = 3`` and episodes of 2,000 steps).

>>> import numpy as np
>>> from masac.n_step import NStepWriter
>>> class Rows:  # stands in for a replay buffer
...     def __init__(self): self.rewards = []
...     def add(self, **f): self.rewards += f["reward"][:, 0].tolist()
>>> rows = Rows()
>>> w = NStepWriter(rows, n=3, gamma=0.5)
>>> z = lambda *s: np.zeros(s)
>>> for t in range(4):
...     w.add(obs=z(1, 1, 2), achieved=z(1, 1, 1), ref=z(1, 1, 1), dyn=z(1, 6), action=z(1, 1, 1),
...           reward=np.full((1, 1), 1.0 + t), next_obs=z(1, 1, 2), next_achieved=z(1, 1, 1),
...           next_ref=z(1, 1, 1), next_dyn=z(1, 6), terminated=np.array([False]),
...           truncated=np.array([False]), episode=np.array([0]), step=np.array([t]))
>>> rows.rewards  # 1 + 0.5 * 2 + 0.25 * 3, then 2 + 0.5 * 3 + 0.25 * 4
[2.75, 4.5]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from masac.errors import InvalidValueError

__all__ = ["NStepWriter"]

#: fields an n-step row takes from the step its window starts at
_FIRST = ("obs", "achieved", "ref", "dyn", "action", "episode", "step")
#: fields it takes from the step its window ends at
_LAST = ("next_obs", "next_achieved", "next_ref", "next_dyn", "terminated", "truncated")


class NStepWriter:
    """Writes n-step transitions of a batch of robots to ``buffer`` (anything with the
    :meth:`masac.buffer.EABuffer.add` keywords); ``n = 1`` passes every call straight on.

    Args:
        buffer: where the n-step rows go.
        n: steps per transition, >= 1.
        gamma: the discount the rewards of a window are summed with, in [0, 1].
    """

    def __init__(self, buffer, n: int, gamma: float):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InvalidValueError(f"n_step: expected an integer >= 1, got {n!r}")
        if not 0.0 <= float(gamma) <= 1.0:
            raise InvalidValueError(f"gamma: expected a number in [0, 1], got {gamma!r}")
        self.buffer = buffer
        self.n = n
        self.gamma = float(gamma)
        # the last (up to) n batched one-step transitions, oldest first
        self._steps: list[dict[str, np.ndarray]] = []
        # per robot: how many of them belong to its current episode (at most n)
        self._count: np.ndarray | None = None

    def clear(self) -> None:
        """Forgets the windows in progress (every robot starts a new episode)."""
        self._steps, self._count = [], None

    def add(self, **fields: Any) -> None:
        """Takes the one-step transitions of one batch step (``(num_envs, ...)`` arrays, the
        buffer's keywords) and writes the n-step rows they complete."""
        if self.n == 1:
            self.buffer.add(**fields)
            return
        step = {k: np.array(v, copy=True) for k, v in fields.items()}
        robots = len(step["terminated"])
        if self._count is None or len(self._count) != robots:
            self._steps, self._count = [], np.zeros(robots, dtype=np.int64)
        self._steps.append(step)
        if len(self._steps) > self.n:
            self._steps.pop(0)
        self._count = np.minimum(self._count + 1, self.n)
        terminated = step["terminated"].astype(bool)
        done = terminated | step["truncated"].astype(bool)
        # windows of length m ending now: robots whose episode has m steps in the window, all
        # of length n, and the shorter ones of a terminated episode (longest first, so that
        # an episode's rows arrive in step order)
        windows = []
        for m in range(self.n, 0, -1):
            full = self._count == m if m == self.n else terminated & (self._count >= m)
            who = np.flatnonzero(full)
            if who.size:
                windows.append((m, who))
        if windows:
            parts = [self._window(m, who) for m, who in windows]
            self.buffer.add(**{k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
        self._count[done] = 0

    def _window(self, m: int, who: np.ndarray) -> dict[str, np.ndarray]:
        """The n-step rows of robots ``who`` whose windows span the last ``m`` steps."""
        first, last = self._steps[-m], self._steps[-1]
        row = {k: first[k][who] for k in _FIRST}
        row.update({k: last[k][who] for k in _LAST})
        rewards = np.stack([s["reward"][who] for s in self._steps[-m:]])  # (m, robots, agents)
        weights = self.gamma ** np.arange(m, dtype=np.float64)
        row["reward"] = np.tensordot(weights, rewards, axes=1)
        return row

    # -----------------------------------------------------------------------------------------
    # checkpoints: the windows in progress travel with the episodes in progress
    # -----------------------------------------------------------------------------------------
    def state(self) -> dict[str, Any] | None:
        """The windows in progress as tensors and plain data (None when there are none)."""
        if self.n == 1 or self._count is None:
            return None
        return {
            "steps": [{k: torch.from_numpy(v.copy()) for k, v in s.items()} for s in self._steps],
            "count": self._count.tolist(),
        }

    def restore(self, state: Mapping[str, Any] | None) -> None:
        """Puts back the windows :meth:`state` described (None: none in progress)."""
        if state is None:
            self.clear()
            return
        self._steps = [{k: v.numpy().copy() for k, v in s.items()} for s in state["steps"]]
        self._count = np.asarray(state["count"], dtype=np.int64)
