"""Benchmark: masac's Experience-Assembling buffer against peers holding the same fields.

Measured in one run, side by side (Agile Eye dimensions: 3 agents, obs 2, ref 1, dyn 6, act 1):

* ``add``: one transition per call, and batches of 1,000 per call, into a buffer of
  ``--capacity`` rows;
* ``sample(256)`` from that buffer once full;

  for ``masac.buffer.EABuffer`` (Python API, EA enabled; both storage layouts, ``columns`` =
  one array per field and ``rows`` = padded row records), a plain NumPy ring buffer (a dict of
  preallocated float32 arrays, one per field, fancy-indexed), ``cpprb.ReplayBuffer`` (the same
  14 fields) and Stable-Baselines3's ``ReplayBuffer`` (its fixed fields: the per-state parts
  packed into one 18-wide observation, actions 3, a scalar reward; ``sample`` returns torch
  tensors, as SB3 does). SB3 has no batch add: its batch figure is 1,000 single adds.

* matching: for 10^4, 10^5, 10^6 stored references (joint 3-D, uniform in [-1, 1] rad), the
  nearest stored reference within the tolerance (0.01, L2) of each query, through the buffer's
  grid index (``EABuffer.find_matches``) against a brute-force NumPy search (all distances,
  argmin). Half the queries lie near a stored reference, half are uniform.
* one assembly pass over 100 episodes of 2,000 steps (smooth sinusoidal references, achieved
  angles lagging them with noise; default EAConfig: tolerance 0.01, 4 matches per episode,
  uncapped segments), indexing included, and with segments capped at 64.

Each timing is the best of ``--repeat`` runs of a loop lasting about ``--seconds``; the add and
sample figures visit the contenders in turn within each round.
Run: ``python benchmarks/bench_buffer.py [--quick] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable

import numpy as np
from masac.buffer import EABuffer, EAConfig

N, OBS, REF, DYN, ACT = 3, 2, 1, 6, 1
FIELDS = {  # name -> trailing shape
    "obs": (N, OBS),
    "achieved": (N, REF),
    "ref": (N, REF),
    "dyn": (DYN,),
    "action": (N, ACT),
    "reward": (N,),
    "next_obs": (N, OBS),
    "next_achieved": (N, REF),
    "next_ref": (N, REF),
    "next_dyn": (DYN,),
    "terminated": (),
    "truncated": (),
    "episode": (),
    "step": (),
}


def data(b: int, rng: np.random.Generator, step0: int = 0) -> dict[str, np.ndarray]:
    d = {k: rng.uniform(-1, 1, (b, *s)) for k, s in FIELDS.items()}
    d["terminated"] = np.zeros(b, bool)
    d["truncated"] = np.zeros(b, bool)
    d["episode"] = np.arange(step0, step0 + b) // 2000
    d["step"] = np.arange(step0, step0 + b) % 2000
    return d


def rate(fn: Callable[[], None], seconds: float, repeat: int) -> float:
    """Best calls per second of ``fn`` over ``repeat`` loops of about ``seconds``."""
    fn()  # warm-up
    best = 0.0
    for _ in range(repeat):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            dt = time.perf_counter() - t0
            if dt >= seconds:
                break
        best = max(best, n / dt)
    return best


# -- the contenders ----------------------------------------------------------------------------
class NumpyRing:
    """The plain baseline: one float32 array per field, a cursor, fancy indexing."""

    def __init__(self, cap: int, rng: np.random.Generator):
        self.cap, self.pos, self.full, self.rng = cap, 0, False, rng
        self.a = {}
        for k, s in FIELDS.items():
            dt = (
                np.bool_
                if k in ("terminated", "truncated")
                else (np.int64 if k in ("episode", "step") else np.float32)
            )
            self.a[k] = np.zeros((cap, *s), dt)

    def add(self, **d):
        b = len(d["episode"]) if np.ndim(d["episode"]) else 1
        if b == 1 and np.ndim(d["episode"]) == 0:
            for k, v in d.items():
                self.a[k][self.pos] = v
        else:
            idx = (self.pos + np.arange(b)) % self.cap
            for k, v in d.items():
                self.a[k][idx] = v
        self.full = self.full or self.pos + b >= self.cap
        self.pos = (self.pos + b) % self.cap

    def sample(self, n):
        idx = self.rng.integers(0, self.cap if self.full else self.pos, n)
        return {k: v[idx] for k, v in self.a.items()}


def make_cpprb(cap: int):
    import cpprb

    env = {k: {"shape": s or 1} for k, s in FIELDS.items()}
    for k in ("terminated", "truncated"):
        env[k]["dtype"] = np.bool_
    for k in ("episode", "step"):
        env[k]["dtype"] = np.int64
    return cpprb.ReplayBuffer(cap, env)


def make_sb3(cap: int):
    import gymnasium as gym
    from stable_baselines3.common.buffers import ReplayBuffer

    w = N * OBS + 2 * N * REF + DYN
    obs_space = gym.spaces.Box(-np.inf, np.inf, (w,), np.float32)
    act_space = gym.spaces.Box(-1, 1, (N * ACT,), np.float32)
    return ReplayBuffer(cap, obs_space, act_space, device="cpu", n_envs=1, handle_timeout_termination=True)


def sb3_pack(d, i=None):
    sel = (lambda v: v) if i is None else (lambda v: v[i])
    o = np.concatenate(
        [
            sel(d["obs"]).reshape(-1),
            sel(d["achieved"]).reshape(-1),
            sel(d["ref"]).reshape(-1),
            sel(d["dyn"]).reshape(-1),
        ]
    )[None]
    no = np.concatenate(
        [
            sel(d["next_obs"]).reshape(-1),
            sel(d["next_achieved"]).reshape(-1),
            sel(d["next_ref"]).reshape(-1),
            sel(d["next_dyn"]).reshape(-1),
        ]
    )[None]
    return (
        o,
        no,
        sel(d["action"]).reshape(1, -1),
        np.array([sel(d["reward"]).sum()]),
        np.array([bool(sel(d["terminated"]))]),
    )


def bench_add_sample(cap: int, seconds: float, repeat: int) -> dict[str, dict[str, float]]:
    """All contenders are built and filled first; each measurement then visits them in turn,
    ``repeat`` rounds, keeping each one's best: on a shared machine the background load hits
    all of them alike."""
    rng = np.random.default_rng(0)
    one = data(1, rng)
    one = {k: v[0] for k, v in one.items()}
    thousand = data(1000, rng)
    fill = data(10_000, rng)
    learner = ["obs", "ref", "dyn", "action", "reward", "next_obs", "next_ref", "next_dyn", "terminated"]
    ops: dict[str, dict[str, Callable[[], None]]] = {}
    for layout in ("columns", "rows"):
        # EA enabled: the real region holds `cap` rows
        buf = EABuffer(2 * cap, N, OBS, REF, DYN, ACT, ea=EAConfig(), seed=0, layout=layout)
        while buf.stats()["rows_real"] < cap:
            buf.add(**fill)
        pre = {
            k: np.zeros(
                (256, *s),
                np.bool_
                if k in ("terminated", "truncated")
                else (np.int64 if k in ("episode", "step") else np.float32),
            )
            for k, s in FIELDS.items()
        }
        pre["assembled"] = np.zeros(256, np.bool_)
        ops[f"masac EABuffer ({layout})"] = {
            "add1": (lambda b=buf: b.add(**one)),
            "add1000": (lambda b=buf: b.add(**thousand)),
            "sample256": (lambda b=buf: b.sample(256)),
            "sample256_into": (lambda b=buf, o=pre: b.sample(256, out=o)),
            "sample256_learner_keys": (lambda b=buf: b.sample(256, keys=learner)),
        }
    ring = NumpyRing(cap, np.random.default_rng(0))
    ring.full = True  # preallocated; sampling cost does not depend on the values
    ops["NumPy ring"] = {
        "add1": lambda: ring.add(**one),
        "add1000": lambda: ring.add(**thousand),
        "sample256": lambda: ring.sample(256),
    }
    cb = make_cpprb(cap)
    while cb.get_stored_size() < cap:
        cb.add(**fill)
    c_one = {k: np.asarray(v) for k, v in one.items()}
    ops["cpprb"] = {
        "add1": lambda: cb.add(**c_one),
        "add1000": lambda: cb.add(**thousand),
        "sample256": lambda: cb.sample(256),
    }
    sb = make_sb3(cap)
    sb.full = True  # preallocated, as above
    packed = sb3_pack(one)
    packs = [sb3_pack(thousand, i) for i in range(1000)]

    def sb_add_1000():
        for p in packs:
            sb.add(*p, [{}])

    ops["SB3 ReplayBuffer"] = {
        "add1": lambda: sb.add(*packed, [{}]),
        "add1000": sb_add_1000,
        "sample256": lambda: sb.sample(256),
    }
    out: dict[str, dict[str, float]] = {k: {} for k in ops}
    for _ in range(repeat):
        for name, d in ops.items():
            for op, fn in d.items():
                r = rate(fn, seconds, 1) * (1000 if op == "add1000" else 1)
                out[name][op] = max(out[name].get(op, 0.0), r)
    return out


def bench_matching(sizes, seconds: float, repeat: int, tol: float = 0.01):
    rng = np.random.default_rng(1)
    res = []
    for n in sizes:
        refs = rng.uniform(-1, 1, (n, N, REF))
        near = refs[rng.integers(0, n, 5000)] + rng.uniform(-tol / 2, tol / 2, (5000, N, REF))
        far = rng.uniform(-1, 1, (5000, N, REF))
        queries = np.concatenate([near, far])
        rng.shuffle(queries)
        buf = EABuffer(2 * n, N, OBS, REF, DYN, ACT, ea=EAConfig(tolerance=tol), seed=0)
        d = data(n, rng)
        d["next_ref"] = refs
        buf.add(**d)
        t0 = time.perf_counter()
        buf.find_matches(queries[:1])  # brings the index up to date: n insertions
        t_index = time.perf_counter() - t0
        q_rate = rate(lambda: buf.find_matches(queries), seconds, repeat) * len(queries)  # noqa: F821 (buf is deleted later in the loop)
        flat = np.ascontiguousarray(refs.reshape(n, -1))
        nb = max(4, min(len(queries), int(2e7 // n)))
        bq = queries[:nb].reshape(nb, -1)

        def brute():
            for q in bq:
                dist = np.sqrt(((flat - q) ** 2).sum(1))
                i = dist.argmin()
                _ = dist[i] <= tol

        b_rate = rate(brute, seconds, repeat) * nb
        # both find the same matches
        got = buf.find_matches(queries[:nb])
        for k, q in enumerate(bq):
            dist = np.sqrt(((flat - q) ** 2).sum(1))
            assert got["found"][k] == (dist.min() <= tol)
        res.append(
            {
                "n": n,
                "grid_queries_per_s": q_rate,
                "brute_queries_per_s": b_rate,
                "speedup": q_rate / b_rate,
                "index_insert_per_s": n / t_index,
                "found_share": float(buf.find_matches(queries)["found"].mean()),
            }
        )
        del buf
    return res


def episodes(n_ep: int, T: int, rng):
    """Smooth references (sums of two sinusoids per motor) and achieved angles that lag them
    with noise, at dt = 0.01 s."""
    t = np.arange(T + 1) * 0.01
    for e in range(n_ep):
        A = rng.uniform(0.2, 0.6, (N, 1))
        f = rng.uniform(0.05, 0.3, (N, 1))
        ph = rng.uniform(0, 2 * np.pi, (N, 1))
        ref = (A * np.sin(2 * np.pi * f * t + ph)).T[:, :, None]  # (T+1, N, 1)
        lag = 5
        ach = np.concatenate([np.repeat(ref[:1], lag, 0), ref[:-lag]]) + rng.normal(0, 0.01, ref.shape)
        d = data(T, rng)
        d.update(
            achieved=ach[:-1],
            next_achieved=ach[1:],
            ref=ref[:-1],
            next_ref=ref[1:],
            reward=None,
            episode=np.full(T, e),
            step=np.arange(T),
            truncated=np.arange(T) == T - 1,
        )
        d["obs"][:, :, 0] = ach[:-1, :, 0]
        d["next_obs"][:, :, 0] = ach[1:, :, 0]
        yield d


def bench_assembly(n_ep: int, T: int, repeat: int):
    res = []
    for cap_seg in (None, 64):
        best = None
        for r in range(repeat):
            rng = np.random.default_rng(2)
            buf = EABuffer(2 * n_ep * T, N, OBS, REF, DYN, ACT, ea=EAConfig(max_segment_len=cap_seg), seed=r)
            t0 = time.perf_counter()
            for d in episodes(n_ep, T, rng):
                buf.add(**d)
            t_add = time.perf_counter() - t0
            t0 = time.perf_counter()
            buf.find_matches(np.zeros((1, N, REF)))  # indexing alone (the pass would do it)
            t_index = time.perf_counter() - t0
            rep = buf.assemble()
            t_pass = time.perf_counter() - t0
            row = {
                "max_segment_len": cap_seg,
                "episodes": rep["episodes"],
                "matches": rep["matches"],
                "rows_assembled": rep["rows_assembled"],
                "index_seconds": t_index,
                "pass_seconds_incl_index": t_pass,
                "add_seconds": t_add,
            }
            if best is None or t_pass < best["pass_seconds_incl_index"]:
                best = row
            del buf
        res.append(best)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--capacity", type=int, default=1_000_000)
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="small sizes, one repeat")
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args()
    sizes = [10_000, 100_000, 1_000_000]
    n_ep, T = 100, 2000
    if a.quick:
        a.capacity, a.seconds, a.repeat, sizes, n_ep = 100_000, 0.2, 1, [10_000, 100_000], 10
    from importlib.metadata import version

    import stable_baselines3

    info = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpprb": version("cpprb"),
        "stable_baselines3": stable_baselines3.__version__,
        "capacity": a.capacity,
    }
    print("setup:", info)
    res = {"info": info}
    res["add_sample"] = ab = bench_add_sample(a.capacity, a.seconds, a.repeat)
    print(f"\nadd / sample, capacity {a.capacity:,} rows (best of {a.repeat})")
    print("| buffer | add, 1 row/call (rows/s) | add, 1,000 rows/call (rows/s) | sample(256) (batches/s) |")
    print("|---|---:|---:|---:|")
    for k, v in ab.items():
        extra = (
            (
                f" ({v['sample256_into']:,.0f} into caller arrays; "
                f"{v['sample256_learner_keys']:,.0f} with 9 learner keys)"
            )
            if "sample256_into" in v
            else ""
        )
        print(f"| {k} | {v['add1']:,.0f} | {v['add1000']:,.0f} | {v['sample256']:,.0f}{extra} |")
    for lay in ("columns", "rows"):
        m = ab[f"masac EABuffer ({lay})"]["sample256"]
        print(
            f"sample(256), all fields, {lay} layout: "
            + ", ".join(
                f"{m / ab[k]['sample256']:.1f}x {k}" for k in ("cpprb", "NumPy ring", "SB3 ReplayBuffer")
            )
        )
    res["matching"] = m = bench_matching(sizes, a.seconds, a.repeat)
    print("\nmatching: nearest stored reference within 0.01 (L2), joint 3-D")
    print(
        "| stored refs | grid index (queries/s) | brute-force NumPy (queries/s) | speed-up | index inserts/s | queries matched |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for r in m:
        print(
            f"| {r['n']:,} | {r['grid_queries_per_s']:,.0f} | {r['brute_queries_per_s']:,.0f} | "
            f"{r['speedup']:,.0f}x | {r['index_insert_per_s']:,.0f} | {r['found_share']:.0%} |"
        )
    res["assembly"] = asm = bench_assembly(n_ep, T, a.repeat)
    print(f"\nassembly pass over {n_ep} episodes x {T} steps ({n_ep * T:,} rows)")
    print("| max_segment_len | pass incl. indexing (s) | of which indexing (s) | matches | rows assembled |")
    print("|---|---:|---:|---:|---:|")
    for r in asm:
        print(
            f"| {r['max_segment_len'] or 'none (paper)'} | {r['pass_seconds_incl_index']:.3f} | "
            f"{r['index_seconds']:.3f} | {r['matches']} | {r['rows_assembled']:,} |"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
