"""Learner throughput: masac's SAC / MASAC against Stable-Baselines3's SAC, in one run.

Both train on the same robot and task (masac's Gymnasium env for SB3, the batch env for masac),
with the same networks (two hidden layers of 128 ReLU units for actor and critics), batch 256,
one gradient step per environment step, torch on one thread. Reported: gradient updates per second
(the learners' cost) and environment steps per second during training (updates included).

    python benchmarks/bench_learners.py [--steps 3000]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import gymnasium
import masac.envs  # noqa: F401  (registers masac/AgileEye-v0)
import torch
from masac.agents import MASAC
from masac.envs import AgileEyeBatchEnv


def bench_sb3(steps: int, warmup: int) -> dict:
    from stable_baselines3 import SAC

    env = gymnasium.make("masac/AgileEye-v0")
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=warmup,
        batch_size=256,
        seed=0,
        verbose=0,
        policy_kwargs=dict(net_arch=[128, 128]),
        train_freq=1,
        gradient_steps=1,
    )
    model.learn(total_timesteps=warmup + 10)  # fill the buffer, warm up
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    return {
        "learner": "SB3 SAC (1 agent, 3 motors)",
        "updates_per_s": steps / dt,
        "env_steps_per_s": steps / dt,
    }


def bench_masac(agents: str, steps: int, warmup: int, num_envs: int = 1) -> dict:
    env = AgileEyeBatchEnv(num_envs, agents=agents, seed=0)
    model = MASAC(
        env, seed=0, hidden=(128, 128), batch_size=256, learning_starts=warmup, gradient_steps=num_envs
    )
    model.learn(warmup + 10 * num_envs)  # fill the buffer, warm up
    u0, t0 = model.num_updates, time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    name = "masac SAC (1 agent, 3 motors)" if agents == "single" else "masac MASAC (3 agents)"
    return {
        "learner": name + (f", {num_envs} envs" if num_envs > 1 else ""),
        "updates_per_s": (model.num_updates - u0) / dt,
        "env_steps_per_s": steps / dt,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--json", default=None)
    a = p.parse_args()
    torch.set_num_threads(1)
    rows = [
        bench_sb3(a.steps, a.warmup),
        bench_masac("single", a.steps, a.warmup),
        bench_masac("per_limb", a.steps, a.warmup),
        bench_masac("per_limb", a.steps, a.warmup, 8),
    ]
    sb3 = rows[0]["updates_per_s"]
    print(f"machine: {platform.processor() or platform.machine()}, torch {torch.__version__}, 1 thread")
    print("| learner | updates/s | env steps/s | updates/s vs SB3 SAC |")
    print("|---|---:|---:|---:|")
    for r in rows:
        r["ratio_vs_sb3"] = r["updates_per_s"] / sb3
        print(
            f"| {r['learner']} | {r['updates_per_s']:.0f} | {r['env_steps_per_s']:.0f} | {r['ratio_vs_sb3']:.2f} |"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "steps": a.steps}, f, indent=2)


if __name__ == "__main__":
    main()
