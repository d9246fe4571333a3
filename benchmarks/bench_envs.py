"""Benchmark: masac's environments against a Gymnasium env of the same robot on MuJoCo.

Environment steps per second (one step = one control period = 10 physics steps of 1 ms), measured
in one run, side by side, rounds interleaved (every configuration once per round):

* masac: ``AgileEyeParallelEnv.step`` (PettingZoo, dict actions), ``AgileEyeEnv`` through
  ``gymnasium.make("masac/AgileEye-v0")``, ``AgileEyeVectorEnv`` through ``gymnasium.make_vec``
  (``vector_entry_point``) with 1 / 16 / 256 envs, and ``AgileEyeBatchEnv`` (the learners' env,
  ``agents="per_limb"``) with 1 / 16 / 256 envs; the batched ones also with ``num_threads=0``
  (all cores) for 16 and 256 envs;
* MuJoCo: :class:`MujocoAgileEyeEnv` below, a Gymnasium ``Env`` on MuJoCo's Python bindings
  (the model of ``benchmarks/mujoco_agile_eye.py``), through ``gymnasium.make``, and Gymnasium's
  ``SyncVectorEnv`` of 1 / 16 / 256 of them (``SAME_STEP`` autoreset, like masac's vector env).

The MuJoCo env is a faithful peer of ``AgileEyeEnv`` in its ``tracking`` mode: the same 18-value
observation ``(theta, thetadot, ref(t_k+1), ref(t_k+2), s_d)`` (``s_d`` = zeros: bed off), the
same spaces, ``tau = a * torque_limit``, ``mj_step(m, d, nstep=10)`` per step, reward
``-sum_i |theta_i(t_k+1) - ref_i(t_k+1)|``, truncation at ``episode_steps`` or the position limit,
the same infos (``theta_ref_clean``, ``camera_euler``, ``camera_euler_ref``, and at the end
``truncation_reason``). Its reference: per episode, camera-frame Euler angles drawn with NumPy as
the random smooth signal of docs/robot_and_task.md §6 (three sines per angle, the robot file's
amplitudes and band), mapped by ``masac.kinematics.ik`` for the whole episode at reset, plus the
robot file's Gaussian IK noise; the robot starts at rest at the clean reference of t = 0 (as
masac's envs do).

**Bed off on both sides.** MuJoCo's bed is prescribed per physics step from Python (10
``set_bed`` + ``mj_step`` calls per control step), which would make the peer measure that wrapper;
masac's bed costs a few % (one extra row, ``bed=True``, shows it).

Controller (the same for both sides, outside the timed calls): a PD on the motor angles towards
the observation's ``ref(t_k+1)``, ``a = clip((kp (ref - theta) - kd thetadot) / torque_limit)``
with kp 5, kd 0.2; it keeps the top-heavy robot inside the workspace, so episodes end at the
time limit (2000 steps); every reset a user would do (``env.reset()`` after a truncation, the
vector envs' autoresets) is inside the timing, and the table reports how many happened.

Only the env calls (``step`` and ``reset``) are timed. Each configuration runs about
``--seconds`` per round; the figure is the best of ``--rounds`` rounds (the median is in the
JSON). A cProfile of the masac vector env at 16 envs then splits its step into the Rust
simulator and Python.

Run: ``python benchmarks/bench_envs.py [--quick] [--json benchmarks/results_envs.json]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gymnasium as gym  # noqa: E402
import masac.envs  # noqa: E402,F401  (registers masac/AgileEye-v0)
import mujoco  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402
from masac import kinematics as kin  # noqa: E402
from masac.envs import AgileEyeBatchEnv, AgileEyeParallelEnv  # noqa: E402
from masac.envs.spaces import action_box, observation_box  # noqa: E402
from mujoco_agile_eye import CAM, AgileEyeMujoco, _smooth_signal  # noqa: E402

KP, KD = 5.0, 0.2


# =================================================================================== the peer
class MujocoAgileEyeEnv(gym.Env):
    """The Agile Eye tracking task as a Gymnasium ``Env`` on MuJoCo's Python bindings (bed off).

    Observation ``(theta x3, thetadot x3, ref(t_k+1) x3, ref(t_k+2) x3, s_d x6)`` (float64, the
    spaces of ``masac.envs.AgileEyeEnv``), action ``[-1, 1]^3`` scaled by ``torque_limit``, 10
    physics steps per control step, reward ``-sum |theta(t_k+1) - ref(t_k+1)|``.
    """

    metadata = {"render_modes": []}

    def __init__(self, episode_steps: int | None = None):
        self._mj = AgileEyeMujoco(bed=False)
        self.model, self.data = self._mj.model, self._mj.data
        robot = self._mj.robot
        self.torque_limit = self._mj.torque_limit
        self.position_limit = self._mj.position_limit
        self.control_period = self._mj.control_period
        self.nstep = round(self.control_period / self._mj.physics_dt)
        self.episode_steps = int(episode_steps or robot["simulation"]["episode_steps"])
        ref = robot["reference"]
        self._amps = [ref[f"amplitude_{a}"] for a in ("yaw", "pitch", "roll")]
        self._band = ref["frequency_band"]
        self._noise = float(ref["ik_noise_std"])
        self._mq, self._mdq = self._mj._mq, self._mj._mdq
        self._platform = self._mj._platform
        self.observation_space = observation_box(3, 2)
        self.action_space = action_box(3)
        self._obs = np.zeros(18)
        self._k = 0
        self._mj_step = mujoco.mj_step  # an attribute so that split() can time it

    def _new_reference(self) -> None:
        rng = self.np_random
        t = np.arange(self.episode_steps + 3) * self.control_period
        self._euler = np.stack([_smooth_signal(rng, t, a, self._band) for a in self._amps], -1)
        self._ref_clean = kin.ik(kin.camera_euler_to_R(self._euler))
        self._ref = self._ref_clean + rng.normal(0.0, self._noise, self._ref_clean.shape)

    def _observe(self) -> np.ndarray:
        d, k, o = self.data, self._k, self._obs
        o[0:3] = d.qpos[self._mq]
        o[3:6] = d.qvel[self._mdq]
        o[6:9] = self._ref[k + 1]
        o[9:12] = self._ref[k + 2]
        return o.copy()

    def _info(self, reason: int = 0) -> dict:
        mujoco.mj_kinematics(self.model, self.data)  # xmat of the current qpos
        Xp = self.data.xmat[self._platform].reshape(3, 3)
        info = {
            "theta_ref_clean": self._ref_clean[self._k].copy(),
            "camera_euler": kin.R_to_camera_euler(CAM @ Xp @ CAM.T),
            "camera_euler_ref": self._euler[self._k].copy(),
            # the same numeric code on every step as masac's envs (masac.envs.TRUNCATION_REASONS)
            "truncation_reason": reason,
        }
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._new_reference()
        self._k = 0
        self._mj.reset(theta=self._ref_clean[0])
        return self._observe(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.data.ctrl[:3] = a * self.torque_limit
        self._mj_step(self.model, self.data, nstep=self.nstep)
        self._k += 1
        theta = self.data.qpos[self._mq]
        reward = -float(np.abs(theta - self._ref[self._k]).sum())
        reason = 0
        if self._k >= self.episode_steps:
            reason = 1
        if np.abs(theta).max() > self.position_limit:
            reason = 2
        if not np.isfinite(self.data.qpos).all():
            reason = 3
        return self._observe(), reward, False, reason > 0, self._info(reason)


if "bench/AgileEyeMujoco-v0" not in gym.registry:
    gym.register(id="bench/AgileEyeMujoco-v0", entry_point=MujocoAgileEyeEnv)


# =============================================================================== the drivers
def pd(theta, thetadot, ref):
    return np.clip(KP * (ref - theta) - KD * thetadot, -1.0, 1.0)  # torque_limit = 1 N m


class Counter:
    """Resets seen by the driver; ``early`` = truncations before the time limit."""

    def __init__(self, n: int, episode_steps: int):
        self.age = np.zeros(n, dtype=np.int64)
        self.episode_steps = episode_steps
        self.resets = 0
        self.early = 0

    def update(self, truncated) -> None:
        self.age += 1
        tr = np.asarray(truncated, dtype=bool).reshape(-1)
        if tr.any():
            self.resets += int(tr.sum())
            self.early += int((self.age[tr] < self.episode_steps).sum())
            self.age[tr] = 0


def drive_parallel(env, seconds, min_steps, seed):
    agents = env.possible_agents
    obs, _ = env.reset(seed=seed)
    c = Counter(1, env._batch.episode_steps)
    el, steps, clock = 0.0, 0, time.perf_counter
    err = 0.0
    while el < seconds or steps < min_steps:
        o = np.stack([obs[a] for a in agents])  # (3, 10): theta, thetadot, ref1, ...
        u = pd(o[:, 0], o[:, 1], o[:, 2])
        actions = {a: np.array([u[i]], dtype=np.float32) for i, a in enumerate(agents)}
        t0 = clock()
        obs, rew, term, trunc, info = env.step(actions)
        el += clock() - t0
        steps += 1
        err -= sum(rew.values())
        done = trunc[agents[0]]
        c.update([done])
        if done:
            t0 = clock()
            obs, _ = env.reset()
            el += clock() - t0
    return el, steps, c, err / steps


def drive_single(env, seconds, min_steps, seed):
    obs, _ = env.reset(seed=seed)
    c = Counter(
        1,
        env.unwrapped.episode_steps
        if hasattr(env.unwrapped, "episode_steps")
        else env.unwrapped._batch.episode_steps,
    )
    el, steps, clock = 0.0, 0, time.perf_counter
    err = 0.0
    while el < seconds or steps < min_steps:
        a = pd(obs[0:3], obs[3:6], obs[6:9]).astype(np.float32)
        t0 = clock()
        obs, rew, term, trunc, info = env.step(a)
        el += clock() - t0
        steps += 1
        err -= rew
        c.update([trunc])
        if trunc or term:
            t0 = clock()
            obs, _ = env.reset()
            el += clock() - t0
    return el, steps, c, err / steps


def drive_vector(env, seconds, min_steps, seed, episode_steps):
    n = env.num_envs
    obs, _ = env.reset(seed=seed)
    c = Counter(n, episode_steps)
    el, steps, clock = 0.0, 0, time.perf_counter
    err = 0.0
    while el < seconds or steps < min_steps:
        a = pd(obs[:, 0:3], obs[:, 3:6], obs[:, 6:9]).astype(np.float32)
        t0 = clock()
        obs, rew, term, trunc, info = env.step(a)
        el += clock() - t0
        steps += 1
        err -= float(np.mean(rew))
        c.update(trunc)
    return el, steps * n, c, err / steps


def drive_batch(env, seconds, min_steps, seed):
    obs = env.reset(seed=seed)
    n = env.num_envs
    c = Counter(n, env.episode_steps)
    el, steps, clock = 0.0, 0, time.perf_counter
    err = 0.0
    while el < seconds or steps < min_steps:
        # per_limb: obs (n, 3, 10) = (theta_i, thetadot_i, ref_i(t_k+1), ref_i(t_k+2), s_d)
        a = pd(obs[..., 0:1], obs[..., 1:2], obs[..., 2:3])
        t0 = clock()
        obs, rew, term, trunc, info = env.step(a)
        el += clock() - t0
        steps += 1
        err -= float(rew.sum(-1).mean())
        c.update(trunc)
    return el, steps * n, c, err / steps


# ============================================================================== configurations
def configurations(quick: bool):
    big = 64 if quick else 256
    cfg = []

    def add(side, api, envs, threads, make, drive, bed=False):
        cfg.append(dict(side=side, api=api, envs=envs, threads=threads, bed=bed, make=make, drive=drive))

    add("masac", "PettingZoo ParallelEnv", 1, 1, lambda: AgileEyeParallelEnv(bed=False), drive_parallel)
    add(
        "masac",
        "Gymnasium Env (gym.make)",
        1,
        1,
        lambda: gym.make("masac/AgileEye-v0", bed=False),
        drive_single,
    )
    for n, th in ((1, 1), (16, 1), (16, 0), (big, 1), (big, 0)):
        add(
            "masac",
            "VectorEnv (gym.make_vec)",
            n,
            th,
            lambda n=n, th=th: gym.make_vec(
                "masac/AgileEye-v0",
                num_envs=n,
                vectorization_mode="vector_entry_point",
                bed=False,
                num_threads=th,
            ),
            lambda e, s, m, sd: drive_vector(e, s, m, sd, e.unwrapped._batch.episode_steps),
        )
    add(
        "masac",
        "VectorEnv (gym.make_vec)",
        16,
        1,
        lambda: gym.make_vec(
            "masac/AgileEye-v0", num_envs=16, vectorization_mode="vector_entry_point", bed=True
        ),
        lambda e, s, m, sd: drive_vector(e, s, m, sd, e.unwrapped._batch.episode_steps),
        bed=True,
    )
    for n, th in ((1, 1), (16, 1), (16, 0), (big, 1), (big, 0)):
        add(
            "masac",
            "AgileEyeBatchEnv (per_limb)",
            n,
            th,
            lambda n=n, th=th: AgileEyeBatchEnv(n, bed=False, num_threads=th),
            drive_batch,
        )
    add("MuJoCo", "Gymnasium Env (gym.make)", 1, 1, lambda: gym.make("bench/AgileEyeMujoco-v0"), drive_single)
    for n in (1, 16, big):
        add(
            "MuJoCo",
            "SyncVectorEnv",
            n,
            1,
            lambda n=n: SyncVectorEnv(
                [lambda: gym.make("bench/AgileEyeMujoco-v0")] * n, autoreset_mode=AutoresetMode.SAME_STEP
            ),
            lambda e, s, m, sd: drive_vector(e, s, m, sd, 2000),
        )
    return cfg


def run(cfgs, rounds: int, seconds: float, min_steps: int):
    envs = [c["make"]() for c in cfgs]
    # warm-up: a few steps of each (imports, allocations, first calls)
    for c, e in zip(cfgs, envs, strict=False):
        c["drive"](e, 0.0, 3, 0)
    for c in cfgs:
        c.update(runs=[], resets=0, early=0, steps=0)
    for r in range(rounds):
        for c, e in zip(cfgs, envs, strict=False):
            el, steps, cnt, err = c["drive"](e, seconds, min_steps, 100 + r)
            c["runs"].append(steps / el)
            c["resets"] += cnt.resets
            c["early"] += cnt.early
            c["steps"] += steps
            c["mean_abs_error"] = err
        print(f"round {r + 1}/{rounds} done", flush=True)
    for e in envs:
        getattr(e, "close", lambda: None)()
    for c in cfgs:
        c["steps_per_s"] = max(c["runs"])
        c["median"] = float(np.median(c["runs"]))
    return cfgs


# =================================================================================== profile
def profile_vector(n: int = 16, steps: int = 300, threads: int = 1) -> dict:
    """cProfile of the masac vector env's step: the share of the Rust simulator's step (the
    native ``step`` call, GIL released) against everything else (Python + the other calls into
    Rust for observations and flags)."""
    env = gym.make_vec(
        "masac/AgileEye-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        bed=False,
        num_threads=threads,
    )
    obs, _ = env.reset(seed=0)
    pr = cProfile.Profile()
    for k in range(steps + 20):
        a = pd(obs[:, 0:3], obs[:, 3:6], obs[:, 6:9]).astype(np.float32)
        if k == 20:
            pr.enable()
        obs, *_ = env.step(a)
    pr.disable()
    st = pstats.Stats(pr)
    total = sum(v[2] for v in st.stats.values())  # tottime over all functions
    rows = []
    native = 0.0
    for (fname, line, func), (_cc, nc, tt, _ct, _callers) in st.stats.items():
        rows.append((tt, nc, f"{Path(fname).name}:{line}({func})" if line else func))
        if "RobotSimBatch" in func and "'step'" in func:
            native = tt
    rows.sort(reverse=True)
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(18)
    env.close()
    return dict(
        envs=n,
        threads=threads,
        steps=steps,
        total_us=1e6 * total / steps,
        native_step_us=1e6 * native / steps,
        top=[dict(tottime_us=1e6 * t / steps, calls_per_step=c / steps, func=f) for t, c, f in rows[:18]],
        text=buf.getvalue(),
    )


class _TimedNative:
    """Forwards to masac's native simulator batch, timing its ``step`` (the physics)."""

    def __init__(self, native):
        self._native, self.t = native, 0.0

    def step(self, c):
        t0 = time.perf_counter()
        out = self._native.step(c)
        self.t += time.perf_counter() - t0
        return out

    def __getattr__(self, name):
        return getattr(self._native, name)


class _TimedMjStep:
    """Stands in for ``mujoco.mj_step`` in a :class:`MujocoAgileEyeEnv`, timing it."""

    def __init__(self):
        self.t = 0.0

    def __call__(self, m, d, nstep):
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=nstep)
        self.t += time.perf_counter() - t0


def split(cfg: dict, steps: int) -> dict:
    """Without the profiler: the mean env step (resets included) and, inside it, the physics
    call (masac: the native batch ``step``, GIL released; MuJoCo: each env's ``mj_step(m, d,
    10)``); the rest is the Python side (for masac including the short calls into Rust that read
    observations, references and flags, each ~0.3 us slower here through the timing proxy)."""
    env = cfg["make"]()
    timers = []
    if cfg["side"] == "masac":
        u = env.unwrapped if hasattr(env, "unwrapped") else env
        sim = (u._batch if hasattr(u, "_batch") else u).sim
        sim = getattr(sim, "_robot", sim)  # AgileEyeSim steps through the RobotSim it wraps
        sim._native = _TimedNative(sim._native)
        timers.append(sim._native)
    else:
        subs = [e.unwrapped for e in env.envs] if hasattr(env, "envs") else [env.unwrapped]
        for e in subs:
            e._mj_step = _TimedMjStep()
            timers.append(e._mj_step)
    cfg["drive"](env, 0.0, 5, 7)  # warm-up
    for t in timers:
        t.t = 0.0
    el, env_steps, _, _ = cfg["drive"](env, 0.0, steps, 8)
    phys = sum(t.t for t in timers)
    getattr(env, "close", lambda: None)()
    n = cfg["envs"]
    return dict(
        side=cfg["side"],
        api=cfg["api"],
        envs=n,
        step_us=1e6 * el * n / env_steps,
        physics_us=1e6 * phys * n / env_steps,
        python_us=1e6 * (el - phys) * n / env_steps,
        python_share=(el - phys) / el,
    )


# ====================================================================================== main
def machine() -> str:
    from masac.machine import cpu_info

    return (
        f"{cpu_info().label()}, {os.cpu_count()} vCPUs (shared KVM guest), Python {platform.python_version()}"
    )


def cpu_snapshot() -> tuple[float, float, float]:
    """(busy, steal, own) CPU seconds: the whole box's busy time and the hypervisor's steal time
    from /proc/stat, and this process's own CPU time."""
    busy = steal = float("nan")
    try:
        f = [float(x) for x in Path("/proc/stat").read_text().split("\n")[0].split()[1:]]
        hz = os.sysconf("SC_CLK_TCK")
        busy = (f[0] + f[1] + f[2] + f[5] + f[6]) / hz  # user nice system irq softirq
        steal = f[7] / hz if len(f) > 7 else 0.0
    except (OSError, ValueError, IndexError):
        pass
    t = os.times()
    return busy, steal, t.user + t.system


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="shorter runs, 64 instead of 256 envs")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--seconds", type=float, default=1.0, help="env time per config and round")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args()
    if args.quick:
        args.rounds, args.seconds = 2, 0.3
    t_start = time.perf_counter()
    cpu0 = cpu_snapshot()
    print(f"machine: {machine()}; MuJoCo {mujoco.__version__}, gymnasium {gym.__version__}")
    print(
        f"bed off on both sides (one masac row with bed on); PD kp {KP}, kd {KD}; "
        f"{args.rounds} rounds x ~{args.seconds} s per configuration\n",
        flush=True,
    )
    cfgs = run(configurations(args.quick), args.rounds, args.seconds, min_steps=10)

    mj1 = next(
        c["steps_per_s"]
        for c in cfgs
        if c["side"] == "MuJoCo" and c["envs"] == 1 and c["api"].startswith("Gymnasium")
    )
    mjvec = {c["envs"]: c["steps_per_s"] for c in cfgs if c["api"] == "SyncVectorEnv"}
    print(
        "\n| engine | API | envs | threads | bed | env-steps/s | x MuJoCo Env | x MuJoCo "
        "SyncVectorEnv (same envs) | resets (early) |"
    )
    print("|---|---|---:|---:|---|---:|---:|---:|---:|")
    for c in cfgs:
        sps = c["steps_per_s"]
        c["ratio_vs_mujoco_env"] = sps / mj1
        c["ratio_vs_mujoco_sync"] = sps / mjvec[c["envs"]] if c["envs"] in mjvec else None
        rs = f"{c['ratio_vs_mujoco_sync']:.2f}" if c["ratio_vs_mujoco_sync"] else ""
        th = "all (0)" if c["threads"] == 0 else str(c["threads"])
        print(
            f"| {c['side']} | {c['api']} | {c['envs']} | {th} | {'on' if c['bed'] else 'off'} "
            f"| {sps:,.0f} | {c['ratio_vs_mujoco_env']:.2f} | {rs} "
            f"| {c['resets']} ({c['early']}) in {c['steps']:,} |"
        )
    target = next(
        c
        for c in cfgs
        if c["side"] == "masac"
        and c["api"].startswith("VectorEnv")
        and c["envs"] == 16
        and c["threads"] == 1
        and not c["bed"]
    )
    target2 = next(
        c
        for c in cfgs
        if c["side"] == "masac" and c["api"].startswith("VectorEnv") and c["envs"] == 16 and c["threads"] == 0
    )
    print(
        f"\ntarget (vector env at 16 envs >= 3x the MuJoCo Env): "
        f"{target['ratio_vs_mujoco_env']:.2f}x on 1 thread, "
        f"{target2['ratio_vs_mujoco_env']:.2f}x on all cores -> "
        f"{'met' if max(target['ratio_vs_mujoco_env'], target2['ratio_vs_mujoco_env']) >= 3 else 'NOT met'}"
    )
    print(
        "tracking sanity (mean sum|theta - ref| per step, PD): "
        + ", ".join(
            f"{c['side']} {c['api'].split()[0]} {c['envs']}: {c['mean_abs_error']:.4f}"
            for c in cfgs
            if c["threads"] == 1 and c["envs"] in (1, 16) and not c["bed"]
        )
    )

    prof = profile_vector(16)
    want = [
        ("masac", "PettingZoo", 1),
        ("masac", "Gymnasium", 1),
        ("masac", "VectorEnv", 1),
        ("masac", "VectorEnv", 16),
        ("masac", "VectorEnv", 256 if not args.quick else 64),
        ("masac", "AgileEyeBatchEnv", 16),
        ("MuJoCo", "Gymnasium", 1),
        ("MuJoCo", "SyncVectorEnv", 16),
    ]
    fresh = configurations(args.quick)
    over = []
    for side, api, n in want:
        c = next(
            c
            for c in fresh
            if c["side"] == side
            and c["api"].startswith(api)
            and c["envs"] == n
            and c["threads"] == 1
            and not c["bed"]
        )
        over.append(split(c, steps=max(20, 3000 // n) if not args.quick else max(10, 600 // n)))
    print(
        f"\ncProfile, masac vector env, 16 envs, 1 thread: {prof['total_us']:.0f} us per step "
        f"(profiled), of which the native sim step {prof['native_step_us']:.0f} us "
        f"({100 * prof['native_step_us'] / prof['total_us']:.0f} %)"
    )
    for r in prof["top"][:12]:
        print(f"  {r['tottime_us']:8.1f} us  {r['calls_per_step']:5.1f}/step  {r['func']}")
    print("\nsplit of a step (unprofiled; us per step of the whole env, i.e. per vector step):")
    print("| engine | API | envs | step | physics | Python | Python share |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for o in over:
        print(
            f"| {o['side']} | {o['api']} | {o['envs']} | {o['step_us']:,.0f} | "
            f"{o['physics_us']:,.0f} | {o['python_us']:,.0f} | {100 * o['python_share']:.0f} % |"
        )
    total = time.perf_counter() - t_start
    cpu1 = cpu_snapshot()
    others = (cpu1[0] - cpu0[0] - (cpu1[2] - cpu0[2])) / total
    steal = (cpu1[1] - cpu0[1]) / total
    load = dict(other_processes_cores=others, steal_cores=steal, loadavg_end=os.getloadavg())
    print(
        f"\nbenchmark time: {total:.0f} s; meanwhile other processes used {others:.2f} cores "
        f"on average, hypervisor steal {steal:.2f} cores (of {os.cpu_count()})"
    )
    if args.json:
        out = dict(
            machine=machine(),
            mujoco=mujoco.__version__,
            gymnasium=gym.__version__,
            controller=dict(kp=KP, kd=KD),
            rounds=args.rounds,
            seconds=args.seconds,
            rows=[{k: v for k, v in c.items() if k not in ("make", "drive")} for c in cfgs],
            target=dict(
                vector16_1thread=target["ratio_vs_mujoco_env"],
                vector16_all_cores=target2["ratio_vs_mujoco_env"],
                required=3.0,
            ),
            profile={k: v for k, v in prof.items() if k != "text"},
            split=over,
            benchmark_seconds=total,
            box_load=load,
        )
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
