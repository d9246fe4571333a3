"""The Experience-Assembling replay buffer, implemented in Rust (``ea_buffer``).

A transition of ``num_agents`` agents holds, per agent, the observation ``obs``
``(num_agents, obs_dim)``, the *achieved* vector ``achieved`` ``(num_agents, achieved_dim)``
(the part of the observation a reference describes; for the Agile Eye the motor angle), the
reference ``ref`` ``(num_agents, ref_dim)`` (``ref_dim >= achieved_dim``: its first
``achieved_dim`` components are compared with ``achieved``, the rest, e.g. a preview of later
reference values, is carried along), the action ``(num_agents, act_dim)`` and the reward
``(num_agents,)``; the shared dynamic state ``dyn`` ``(dyn_dim,)``; the same state parts at
the next time (``next_obs``, ``next_achieved``, ``next_ref``, ``next_dyn``); ``terminated``,
``truncated``; the ``episode`` id and the ``step`` within it.

Experience Assembling (the paper's Section III-A, Algorithm 1 lines 15-25) relabels stored
segments of one episode with the references of another wherever what the first achieved
matches what the second was asked to reach, recomputing the rewards with the task's reward
function (``tracking_task`` in Rust, the same function the environments use). The precise
definition, and every choice the paper leaves open, is in ``docs/experience_assembling.md``.

>>> import numpy as np
>>> from masac.buffer import EABuffer, EAConfig
>>> buf = EABuffer(1000, num_agents=3, obs_dim=2, ref_dim=1, dyn_dim=6, act_dim=1,
...                ea=EAConfig(tolerance=0.01), seed=0)
>>> z = lambda *s: np.zeros(s)
>>> buf.add(obs=z(3, 2), achieved=z(3, 1), ref=z(3, 1), dyn=z(6), action=z(3, 1),
...         reward=None, next_obs=z(3, 2), next_achieved=z(3, 1), next_ref=z(3, 1),
...         next_dyn=z(6), terminated=False, truncated=True, episode=0, step=0)
0
>>> len(buf)
1
>>> batch = buf.sample(4)
>>> batch["obs"].shape, batch["obs"].dtype, batch["reward"].shape
((4, 3, 2), dtype('float32'), (4, 3))
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from masac import _native
from masac._arrays import as_f64
from masac.errors import DTypeError, InvalidValueError, ShapeError

__all__ = ["EAConfig", "EABuffer", "SAMPLE_KEYS", "EXTRA_SAMPLE_KEYS"]

#: Keys of the dict ``sample`` returns by default.
SAMPLE_KEYS = (
    "obs",
    "achieved",
    "ref",
    "dyn",
    "action",
    "reward",
    "next_obs",
    "next_achieved",
    "next_ref",
    "next_dyn",
    "terminated",
    "truncated",
    "episode",
    "step",
    "assembled",
)
#: Keys available on request (``keys=...``): which agents were relabelled ``(batch, N)`` and
#: the episode and step whose reference they carry ``(batch,)``.
EXTRA_SAMPLE_KEYS = ("relabelled", "ref_episode", "ref_step")

_I64_MAX = np.iinfo(np.int64).max
_FLOAT_FIELDS = (
    "obs",
    "achieved",
    "ref",
    "dyn",
    "action",
    "next_obs",
    "next_achieved",
    "next_ref",
    "next_dyn",
)


@dataclass(frozen=True)
class EAConfig:
    """How Experience Assembling matches and relabels (see ``docs/experience_assembling.md``).

    Attributes:
        enabled: run assembly at all; when False the whole capacity holds real rows.
        tolerance: a match is ``||achieved - ref|| <= tolerance`` (reference units; rad here).
        norm: ``"l1"``, ``"l2"`` or ``"linf"``.
        match_mode: ``"joint"`` (the norm of all agents' vectors together) or ``"per_agent"``
            (each agent on its own; a match relabels that agent only).
        matches_per_trajectory: at most this many segments per source episode.
        max_segment_len: caps the segment length ``m = min(p, q)`` (None: the paper's ``m``).
        min_segment_len: shorter segments are not assembled.
        max_assembled_share: share of the capacity reserved for assembled rows (their own
            ring: they never evict real rows), in (0, 1).
        batch_assembled_fraction: default share of assembled rows in a sampled batch
            (None: uniform over all stored rows).
        reward: the task's reward kind, ``"l1"`` (paper Eq. 13) or ``"l2"``; must be the one
            the environment uses.
        reward_scale: its positive scale.
    """

    enabled: bool = True
    tolerance: float = 0.01
    norm: str = "l2"
    match_mode: str = "joint"
    matches_per_trajectory: int = 4
    max_segment_len: int | None = None
    min_segment_len: int = 1
    max_assembled_share: float = 0.5
    batch_assembled_fraction: float | None = None
    reward: str = "l1"
    reward_scale: float = 1.0


def _int(name: str, value: Any, minimum: int = 0) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InvalidValueError(f"{name}: expected an integer, got {value!r}")
    if int(value) < minimum:
        raise InvalidValueError(f"{name}: must be at least {minimum}, got {value}")
    return int(value)


def _contig(arr: np.ndarray, dtype: Any) -> np.ndarray:
    out = np.asarray(arr, dtype=dtype)
    return out if out.flags.c_contiguous else np.ascontiguousarray(out)


def _flags(name: str, value: Any) -> np.ndarray:
    if isinstance(value, (bool, np.bool_)):  # the one-transition fast path
        return np.array(bool(value))
    arr = np.asarray(value)
    if arr.dtype.kind not in "biu":
        raise DTypeError(f"{name}: expected booleans, got dtype {arr.dtype}")
    return _contig(arr, np.bool_)


def _ids(name: str, value: Any) -> np.ndarray:
    if isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        if not 0 <= value <= _I64_MAX:  # the one-transition fast path
            raise InvalidValueError(f"{name}: must be in [0, 2**63), got {value}")
        return np.array(int(value), dtype=np.int64)
    arr = np.asarray(value)
    if arr.dtype.kind not in "iu":
        raise DTypeError(f"{name}: expected integers, got dtype {arr.dtype}")
    if arr.size and (arr < 0).any():
        raise InvalidValueError(f"{name}: must be non-negative")
    if arr.dtype.kind == "u" and arr.size and (arr > np.iinfo(np.int64).max).any():
        raise InvalidValueError(f"{name}: must be below 2**63")
    return _contig(arr, np.int64)


def _scalar(name: str, arr: np.ndarray) -> np.ndarray:
    if arr.ndim != 0:
        raise ShapeError(f"{name}: expected a scalar for one transition, got shape {arr.shape}")
    return arr.reshape(1)


class EABuffer:
    """A lock-free multi-agent replay buffer with Experience Assembling.

    Args:
        capacity: rows in total (real plus assembled; with EA enabled,
            ``floor(capacity * ea.max_assembled_share)`` of them hold assembled rows).
        num_agents, obs_dim, ref_dim, dyn_dim, act_dim: the transition's dimensions
            (Agile Eye: 3, 2, 1, 6, 1; with the two-step preview of ``AgileEyeBatchEnv``,
            ``ref_dim = 3``). ``dyn_dim`` may be 0.
        ea: an :class:`EAConfig` (default ``EAConfig()``; ``True`` is the same);
            ``None``, ``False`` or ``EAConfig(enabled=False)``: no assembly, the whole
            capacity holds real rows (``None`` means off here as everywhere in masac:
            ``MASAC(ea=None)``, ``AgileEyeBatchEnv.make_buffer(ea=None)``).
        seed: seeds sampling and the order in which assembly tries a source's rows
            (None: 0). Same seed, same calls, same draws.
        achieved_dim: the per-agent length of ``achieved``/``next_achieved``, in
            ``1..ref_dim`` (None: ``ref_dim``). Matching and recomputed rewards compare the
            achieved vector with the first ``achieved_dim`` components of each agent's
            reference; relabelling replaces whole references (all ``ref_dim`` components), so
            a preview stored after the target is relabelled consistently. The matching key
            (``num_agents * achieved_dim`` jointly, ``achieved_dim`` per agent) has at most 8
            dimensions.
        layout: ``"columns"`` (one contiguous array per field, the default) or ``"rows"``
            (one array of 64-byte-padded row records). Same behaviour and file format; ``rows``
            samples large buffers several times faster (BENCHMARKS.md).

    All methods are thread-safe; ``add`` and ``sample`` release the GIL and take no lock.
    Stored precision: observations, dynamic states, actions and rewards are float32; achieved
    vectors and references float64 (matching and recomputed rewards use them at the
    environment's precision). ``sample`` returns float32 for every float field.
    """

    def __init__(
        self,
        capacity: int,
        num_agents: int,
        obs_dim: int,
        ref_dim: int,
        dyn_dim: int,
        act_dim: int,
        ea: EAConfig | bool | None = EAConfig(),
        seed: int | None = None,
        *,
        achieved_dim: int | None = None,
        layout: str = "columns",
        _native_buffer: Any = None,
    ) -> None:
        if _native_buffer is not None:
            self._b = _native_buffer
            cfg = self._b.config()
            self._ea = EAConfig(**{k: cfg[k] for k in EAConfig.__dataclass_fields__})
        else:
            if ea is True:
                ea = EAConfig()
            elif ea is None or ea is False:
                ea = EAConfig(enabled=False)
            elif not isinstance(ea, EAConfig):
                raise InvalidValueError(f"ea: expected an EAConfig, got {type(ea).__name__}")
            kw = asdict(ea)
            for k in ("matches_per_trajectory", "min_segment_len"):
                kw[k] = _int(f"ea.{k}", kw[k])
            if kw["max_segment_len"] is not None:
                kw["max_segment_len"] = _int("ea.max_segment_len", kw["max_segment_len"])
            self._b = _native.EABuffer(
                _int("capacity", capacity),
                _int("num_agents", num_agents),
                _int("obs_dim", obs_dim),
                _int("ref_dim", ref_dim),
                _int("dyn_dim", dyn_dim),
                _int("act_dim", act_dim),
                seed=0 if seed is None else _int("seed", seed),
                layout=str(layout),
                achieved_dim=None if achieved_dim is None else _int("achieved_dim", achieved_dim),
                **kw,
            )
            self._ea = ea
        c = self._b.config()
        self._n, self._obs, self._ref = c["num_agents"], c["obs_dim"], c["ref_dim"]
        self._dyn, self._act, self._ach = c["dyn_dim"], c["act_dim"], c["achieved_dim"]

    # -- properties -------------------------------------------------------------------------
    @property
    def ea(self) -> EAConfig:
        """The Experience-Assembling configuration."""
        return self._ea

    @property
    def config(self) -> dict[str, Any]:
        """Dimensions (``achieved_dim`` included), capacity, seed and EA configuration."""
        return self._b.config()

    @property
    def achieved_dim(self) -> int:
        """The per-agent length of the achieved vectors (``<= ref_dim``)."""
        return self._ach

    @property
    def layout(self) -> str:
        """The storage layout, ``"columns"`` or ``"rows"``."""
        return self._b.config()["layout"]

    @property
    def capacity(self) -> int:
        return self._b.config()["capacity"]

    def __len__(self) -> int:
        """Rows held now, real and assembled."""
        return len(self._b)

    def __repr__(self) -> str:
        c = self._b.config()
        return (
            f"EABuffer(capacity={c['capacity']}, num_agents={self._n}, obs_dim={self._obs}, "
            f"ref_dim={self._ref}, dyn_dim={self._dyn}, act_dim={self._act}, "
            f"achieved_dim={self._ach}, layout={c['layout']!r}, len={len(self)})"
        )

    # -- writing ----------------------------------------------------------------------------
    def add(
        self,
        obs,
        achieved,
        ref,
        dyn,
        action,
        reward,
        next_obs,
        next_achieved,
        next_ref,
        next_dyn,
        terminated,
        truncated,
        episode,
        step,
    ) -> int:
        """Stores one transition, or a batch with a leading batch axis on every argument.

        One transition: ``obs`` ``(N, obs_dim)``, ``achieved`` ``(N, achieved_dim)``, ``ref``
        ``(N, ref_dim)``, ``dyn`` ``(dyn_dim,)``, ``action`` ``(N, act_dim)``, ``reward``
        ``(N,)`` or None (then computed by the task's reward function from ``next_achieved``
        and the first ``achieved_dim`` components of ``next_ref``),
        the ``next_*`` alike, ``terminated``/``truncated`` bools, ``episode``/``step``
        non-negative ints. A batch: the same with a leading ``B`` axis (``(B,)`` for the
        flags and ids). The whole batch is checked before anything is written: a wrong shape
        (:class:`~masac.errors.ShapeError`), dtype (:class:`~masac.errors.DTypeError`) or a
        non-finite value (:class:`~masac.errors.NonFiniteError`) stores nothing.

        A row with ``terminated`` or ``truncated`` ends its episode (as :meth:`end_episode`).
        Episode ids must be unique across writers. Returns the first row's ticket (a
        monotonically increasing row number).
        """
        o = as_f64("obs", obs)
        if o.ndim == 2:
            single = True
        elif o.ndim == 3:
            single = False
        else:
            raise ShapeError(
                f"obs: expected shape ({self._n}, {self._obs}) for one transition "
                f"or (batch, {self._n}, {self._obs}) for a batch, got {o.shape}"
            )
        vals = {"obs": o}
        loc = locals()
        for name in _FLOAT_FIELDS[1:]:
            vals[name] = as_f64(name, loc[name])
        rew = None if reward is None else as_f64("reward", reward)
        term, trunc = _flags("terminated", terminated), _flags("truncated", truncated)
        ep, st = _ids("episode", episode), _ids("step", step)
        if single:
            vals = {k: v[None] for k, v in vals.items()}
            rew = None if rew is None else rew[None]
            term, trunc = _scalar("terminated", term), _scalar("truncated", trunc)
            ep, st = _scalar("episode", ep), _scalar("step", st)
        return self._b.add(
            vals["obs"],
            vals["achieved"],
            vals["ref"],
            vals["dyn"],
            vals["action"],
            rew,
            vals["next_obs"],
            vals["next_achieved"],
            vals["next_ref"],
            vals["next_dyn"],
            term,
            trunc,
            ep,
            st,
        )

    def end_episode(self, episode: int | Iterable[int]) -> None:
        """Marks one or more episodes as ended: they are assembled by the next pass."""
        self._b.end_episode(np.atleast_1d(_ids("episode", episode)).ravel().tolist())

    # -- assembly ---------------------------------------------------------------------------
    def assemble(self) -> dict[str, Any]:
        """Runs one assembly pass now (indexing new rows first) and returns what it did:
        ``rows_indexed``, ``episodes``, ``matches``, ``rows_assembled``, ``segments_aborted``,
        ``seconds``."""
        return self._b.assemble()

    def start_assembler(self, interval: float = 0.01) -> None:
        """Starts a background Rust thread that indexes new rows and assembles ended episodes
        every ``interval`` seconds (sooner after :meth:`end_episode`)."""
        self._b.start_assembler(float(interval))

    def stop_assembler(self) -> bool:
        """Stops the background assembler (after its current pass); returns whether it ran."""
        return self._b.stop_assembler()

    # -- reading ----------------------------------------------------------------------------
    def sample(
        self,
        batch_size: int,
        assembled_fraction: float | None = None,
        *,
        replace: bool = True,
        keys: Sequence[str] | None = None,
        out: Mapping[str, np.ndarray] | None = None,
    ) -> dict[str, np.ndarray]:
        """A batch of ``batch_size`` rows as a dict of fresh arrays.

        Shapes: ``obs``/``next_obs`` ``(B, N, obs_dim)``; ``achieved``/``next_achieved``
        ``(B, N, achieved_dim)``; ``ref``/``next_ref`` ``(B, N, ref_dim)``; ``dyn``/``next_dyn``
        ``(B, dyn_dim)``; ``action`` ``(B, N, act_dim)``; ``reward`` ``(B, N)`` (all
        float32); ``terminated``, ``truncated``, ``assembled`` ``(B,)`` bool; ``episode``,
        ``step`` ``(B,)`` int64. ``keys`` selects a subset (or adds ``relabelled``,
        ``ref_episode``, ``ref_step``).

        ``assembled_fraction`` (default: ``ea.batch_assembled_fraction``) asks for
        ``round(fraction * B)`` assembled rows; None draws uniformly over all stored rows.
        With replacement, while no assembled row exists the batch is all real. Sampling an
        empty buffer, or more rows (of a kind) than stored without replacement, raises
        :class:`~masac.errors.EmptyBufferError`.

        ``out``: a dict of preallocated C-contiguous arrays (float32 / bool / int64 of the
        shapes above, any subset of keys) to fill instead; it is returned.
        """
        frac = None if assembled_fraction is None else float(assembled_fraction)
        if out is not None:
            if not isinstance(out, dict):
                out = dict(out)
            self._b.sample_into(out, frac, bool(replace))
            return out  # type: ignore[return-value]
        return self._b.sample(
            _int("batch_size", batch_size), frac, bool(replace), None if keys is None else list(keys)
        )

    def find_matches(self, achieved, agent: int | None = None) -> dict[str, np.ndarray]:
        """For each query, the stored reference nearest within ``ea.tolerance`` (the index
        query of Experience Assembling, from any episode): ``found`` ``(Q,)`` bool,
        ``episode``, ``step`` ``(Q,)`` int64 (-1 if none) and ``distance`` ``(Q,)`` float64.
        ``achieved`` is ``(Q, num_agents, achieved_dim)`` (joint mode) or ``(Q, achieved_dim)``
        with ``agent`` (per-agent mode). The matched value is that row's ``next_ref``, its
        first ``achieved_dim`` components per agent."""
        a = as_f64("achieved", achieved)
        return self._b.find_matches(a, None if agent is None else _int("agent", agent))

    def stats(self) -> dict[str, Any]:
        """Counters: ``rows``, ``rows_real``, ``rows_assembled``, ``rows_added_total``,
        capacities, ``rows_indexed``, ``episodes_indexed``, ``episodes_assembled``,
        ``matches_found``, ``segments_aborted``, ``rows_assembled_total``,
        ``assembly_passes``, ``assembly_seconds`` (total), ``last_pass_seconds``,
        ``assembler_running``; and ``achieved_dim``."""
        return self._b.stats()

    # -- files ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Writes the buffer to ``path`` (versioned binary format with a checksum), atomically:
        a crash during the save leaves the previous file intact. Pauses assembly meanwhile."""
        self._b.save(os.fspath(path))

    @classmethod
    def load(cls, path: str | os.PathLike) -> EABuffer:
        """A new buffer read from a file written by :meth:`save` (rows, episode state,
        configuration, seed and sampling position; the background assembler is not running).
        A truncated, corrupted or foreign file raises :class:`~masac.errors.CorruptFileError`.
        Files of format version 1 (before ``achieved_dim``) are read with
        ``achieved_dim = ref_dim``.
        """
        return cls(0, 0, 0, 0, 0, 0, _native_buffer=_native.EABuffer.load(os.fspath(path)))

    def check_index(self) -> None:
        """Checks the assembler's index against the stored rows (a test helper; call it with
        no concurrent writers). Raises :class:`~masac.errors.InternalError` if inconsistent."""
        self._b.check_index()

    def __enter__(self) -> EABuffer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop_assembler()
