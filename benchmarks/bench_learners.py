"""Learner throughput: masac's SAC / MASAC against Stable-Baselines3's SAC, in one run.

Every learner trains on the same robot and task (masac's Gymnasium env for SB3, the batch env
with one robot for masac), with the same networks (two hidden layers of 128 ReLU units for
actor and critics), batch 256 and torch on the same number of threads. Two rates per learner:

- ``updates/s``: gradient updates per second of the update alone (SB3's ``model.train`` and
  masac's ``train_step`` in a loop, batches sampled from a filled replay buffer);
- ``training``: environment steps per second of ``learn`` with one gradient update per
  environment step (acting, simulating and storing included), the rate a user sees.

The learners take turns, ``--rounds`` times (the median is reported), so that a change of the
machine's load during the run hits them all alike. masac runs in each ``--precision`` (and,
with ``--compile``, with its losses compiled as well; ``auto`` is named by what it resolves to,
with the native kernel), and the native update (``bf16-fused``) on each ``--kernels`` kernel
(``MASAC_SIMD``: ``avx512``, ``avx2``, ...; default: the one this CPU picks). The CPU's model
name, family and model, and its AMX / AVX-512 / AVX2 units (``masac.machine``) head the
output. ``--profile`` adds where one update spends its time (buffer, forward, backward, optimiser; the kernels' share of each from
torch.profiler, the rest being dispatch, autograd bookkeeping and Python; for
``precision="bf16-fused"`` the native step's own clock of its parts).

    python benchmarks/bench_learners.py [--threads 1 2] [--precision fp32 bf16] [--compile]
        [--kernels avx512 avx2] [--rounds 5] [--updates 300] [--steps 300] [--profile]
        [--json FILE]

``--learning STEPS`` instead trains MASAC-EA (the defaults of ``masac train``: 8 robots,
``MASACConfig``) for STEPS steps with each ``--seeds`` seed in each ``--precision``, and
evaluates every model on the same episodes (``masac.evaluation.Scenario`` with
:data:`LEARNING_EPISODES` episodes): the paired check
that an arithmetic learns as well as float32, with the training wall-clock of each run. The
results go into ``--json`` under ``learning`` (the file's other keys are kept).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from collections import defaultdict
from dataclasses import asdict

import gymnasium
import masac.envs  # noqa: F401  (registers masac/AgileEye-v0)
import numpy as np
import torch
from masac.agents import MASAC
from masac.agents.config import FUSED_OPERANDS, PRECISIONS
from masac.envs import AgileEyeBatchEnv

HIDDEN = (128, 128)
#: episodes of ``--learning``'s evaluation: the 4 its figures in BENCHMARKS.md were measured on
#: (the commands' standard scenario, ``Scenario()``, has 8)
LEARNING_EPISODES = 4
BATCH = 256


class SB3Learner:
    name = "SB3 SAC (1 agent, 3 motors)"

    def __init__(self, warmup: int):
        from stable_baselines3 import SAC
        from stable_baselines3.common.logger import Logger

        env = gymnasium.make("masac/AgileEye-v0")
        self.model = SAC(
            "MlpPolicy",
            env,
            learning_starts=warmup,
            batch_size=BATCH,
            seed=0,
            verbose=0,
            policy_kwargs=dict(net_arch=list(HIDDEN)),
            train_freq=1,
            gradient_steps=1,
            device="cpu",
        )
        # no outputs: SB3's default logger would leave an empty SB3-<date> folder in /tmp
        self.model.set_logger(Logger(folder=None, output_formats=[]))
        self.model.learn(total_timesteps=warmup + 10)  # fill the buffer, warm up

    def updates(self, n: int) -> float:
        t0 = time.perf_counter()
        self.model.train(gradient_steps=n, batch_size=BATCH)
        return n / (time.perf_counter() - t0)

    def training(self, steps: int) -> float:
        t0 = time.perf_counter()
        self.model.learn(total_timesteps=steps, reset_num_timesteps=False)
        return steps / (time.perf_counter() - t0)


class MasacLearner:
    def __init__(
        self, agents: str, warmup: int, threads: int, precision: str, compile: bool, kernel: str | None
    ):
        env = AgileEyeBatchEnv(1, agents=agents, seed=0)
        forced = os.environ.get("MASAC_SIMD")
        if kernel is not None:  # the learner takes its kernel when built and at its first update
            os.environ["MASAC_SIMD"] = kernel
        try:
            self.model = MASAC(
                env,
                seed=0,
                hidden=HIDDEN,
                batch_size=BATCH,
                learning_starts=warmup,
                gradient_steps=1,
                torch_threads=threads,
                precision=precision,
                compile=compile,
            )
            self.model.learn(warmup + 10)  # fill the buffer, warm up (and compile)
        finally:
            if forced is None:
                os.environ.pop("MASAC_SIMD", None)
            else:
                os.environ["MASAC_SIMD"] = forced
        kind = "MASAC (3 agents)" if agents == "per_limb" else "SAC (1 agent, 3 motors)"
        m = self.model
        self.name = f"masac {kind}, {m.precision}" + (f" on {m.kernel}" if m.kernel else "")
        self.name += ", compiled" if compile else ""

    def updates(self, n: int) -> float:
        # under the learner's own thread settings, as in learn (torch on one thread on the
        # native path)
        with self.model._torch_threads():
            t0 = time.perf_counter()
            for _ in range(n):
                self.model._train_step()
            return n / (time.perf_counter() - t0)

    def training(self, steps: int) -> float:
        u0, t0 = self.model.num_updates, time.perf_counter()
        self.model.learn(steps, reset_num_timesteps=False)
        dt = time.perf_counter() - t0
        assert self.model.num_updates - u0 == steps
        return steps / dt


def profile_split(model: MASAC, n: int) -> dict[str, float]:
    """Milliseconds per update in each part of :meth:`MASAC._train_step` (the same calls in
    the same order, timed section by section), and the kernels' share from torch.profiler."""
    from torch.profiler import ProfilerActivity, profile

    sections: dict[str, float] = defaultdict(float)
    c = model.config

    def step(clock: bool):
        t = time.perf_counter()

        def mark(name):
            nonlocal t
            if clock:
                now = time.perf_counter()
                sections[name] += now - t
                t = now

        b = model._batch()
        alpha = model.log_alpha.exp().detach()
        mark("buffer (sample, compose, tensors)")
        critic_loss, q = model._loss(
            "critic", b["inputs"], b["action"], b["reward"], b["discount"], b["noise"], alpha
        )
        mark("forward")
        model.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        mark("backward")
        model.critic_opt.step()
        mark("optimiser (Adam, Polyak)")
        actor_loss, logp = model._loss("actor", b["inputs"], b["noise"], alpha)
        mark("forward")
        model.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        mark("backward")
        model.actor_opt.step()
        model.log_alpha.grad = -(logp + model.target_entropy).mean(-1)
        model.alpha_opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(model._target_params, model._critic_params, c.tau)
        mark("optimiser (Adam, Polyak)")

    threads = torch.get_num_threads()
    torch.set_num_threads(c.torch_threads or threads)
    try:
        for _ in range(10):
            step(False)
        t0 = time.perf_counter()
        for _ in range(n):
            step(True)
        total = (time.perf_counter() - t0) / n * 1e3
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(n):
                step(False)
    finally:
        torch.set_num_threads(threads)
    events = prof.key_averages()
    kernels = sum(e.self_cpu_time_total for e in events if e.key.startswith("aten::")) / n / 1e3
    matmul = (
        sum(e.self_cpu_time_total for e in events if e.key in ("aten::bmm", "aten::baddbmm", "aten::mm"))
        / n
        / 1e3
    )
    adam = sum(e.self_cpu_time_total for e in events if e.key == "aten::_fused_adam_") / n / 1e3
    out = {k: v / n * 1e3 for k, v in sections.items()}
    out["total"] = total
    out["profiled: aten kernels (all)"] = kernels
    out["profiled: matrix products"] = matmul
    out["profiled: fused Adam kernel"] = adam
    return out


def native_split(model: MASAC, n: int) -> dict[str, float]:
    """Milliseconds per update of ``precision="bf16-fused"``: the batch (sampled, composed,
    as tensors), the native step's parts as it clocks them (the networks' passes, Adam and the
    Polyak averaging, the element-wise rest: inputs, policies, targets, losses, gradients), and
    the rest (Python and the bindings' argument handling)."""
    keys = ("inputs", "action", "reward", "discount", "noise")
    with model._torch_threads():
        for _ in range(10):
            model._train_step()
        native = model._native()
        before, buffer = dict(native.times()), 0.0
        t0 = time.perf_counter()
        for _ in range(n):
            t = time.perf_counter()
            b = model._batch()
            buffer += time.perf_counter() - t
            native.step(*(b[k].numpy() for k in keys))
        total = time.perf_counter() - t0
        after = native.times()
    d = {k: after[k] - before[k] for k in ("passes", "adam", "polyak", "total")}
    ms = 1e3 / n
    return {
        "buffer (sample, compose, tensors)": buffer * ms,
        "network passes (native)": d["passes"] * ms,
        "element-wise: inputs, policies, targets, losses, gradients (native)": (
            d["total"] - d["passes"] - d["adam"] - d["polyak"]
        )
        * ms,
        "optimiser (Adam, Polyak; native)": (d["adam"] + d["polyak"]) * ms,
        "Python and bindings": (total - buffer - d["total"]) * ms,
        "total": total * ms,
    }


def run(args) -> dict:
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        learners = [SB3Learner(args.warmup)]
        for precision in args.precision:
            for compile in [False, True] if args.compile else [False]:
                native = precision in FUSED_OPERANDS or (precision == "auto" and not compile)
                for kernel in (args.kernels or [None]) if native else [None]:
                    for agents in ("single", "per_limb"):
                        learners.append(
                            MasacLearner(agents, args.warmup, threads, precision, compile, kernel)
                        )
        rates: dict[str, dict[str, list[float]]] = {
            lr.name: {"updates": [], "training": []} for lr in learners
        }
        for _ in range(args.rounds):
            for lr in learners:
                rates[lr.name]["updates"].append(lr.updates(args.updates))
                rates[lr.name]["training"].append(lr.training(args.steps))
        sb3 = statistics.median(rates[learners[0].name]["updates"])
        sb3_training = statistics.median(rates[learners[0].name]["training"])
        for lr in learners:
            r = rates[lr.name]
            u, t = statistics.median(r["updates"]), statistics.median(r["training"])
            rows.append(
                {
                    "learner": lr.name,
                    "threads": threads,
                    "updates_per_s": u,
                    "updates_per_s_rounds": r["updates"],
                    "ratio_vs_sb3": u / sb3,
                    "training_steps_per_s": t,
                    "training_steps_per_s_rounds": r["training"],
                    "training_ratio_vs_sb3": t / sb3_training,
                }
            )
        if args.profile and threads == args.threads[0]:
            split = {}
            for lr in learners[1:]:
                fused = lr.model.precision in FUSED_OPERANDS
                split[lr.name] = (native_split if fused else profile_split)(lr.model, args.updates)
    out = {
        "machine": platform.processor() or platform.machine(),
        "cpu": cpu_model(),
        "cpus": os.cpu_count(),
        "load_average_at_end": os.getloadavg(),
        "torch": torch.__version__,
        "rounds": args.rounds,
        "updates": args.updates,
        "steps": args.steps,
        "rows": rows,
    }
    if args.profile:
        out["profile_ms_per_update"] = split
    return out


def cpu_model() -> dict:
    """The CPU (:meth:`masac.machine.CpuInfo.label`: model name, family and model, the vector
    units that pick masac's native kernel) and the native kernels it runs, the fastest first."""
    from masac.agents.native_mlp import native_kernels
    from masac.machine import cpu_info

    return {"model_name": cpu_info().label(), "native_kernels": native_kernels()}


def learning_check(args) -> dict:
    """Trains MASAC-EA with each seed in each precision and evaluates each on the same
    episodes: the RMSE sum (rad, summed over the motors, mean over the episodes) per run."""
    from masac.evaluation import Scenario, evaluate
    from masac.training import env_for, make_controller

    runs = []
    for seed in args.seeds:
        for precision in args.precision:
            env = env_for("masac-ea", 8, seed=seed)
            model = make_controller("masac-ea", env, seed=seed, precision=precision)
            t0 = time.perf_counter()
            model.learn(args.learning)
            seconds = time.perf_counter() - t0
            scenario = Scenario(episodes=LEARNING_EPISODES)
            result = evaluate(model, scenario.env(model.env.spec_dict()), seed=scenario.seed)
            runs.append(
                {
                    "seed": seed,
                    "precision": precision,
                    "steps": args.learning,
                    "updates": model.num_updates,
                    "train_seconds": seconds,
                    "rmse_sum": float(result.rmse_sum),
                    "completed": int(result.completed.sum()),
                    "episodes": int(result.completed.size),
                }
            )
            print(json.dumps(runs[-1]), flush=True)
    scenario = asdict(Scenario(episodes=LEARNING_EPISODES))
    return {"runs": runs, "scenario": scenario, "load_average_at_end": os.getloadavg()}


def _write_json(path: str, update: dict) -> None:
    """Merges ``update`` into the JSON file at ``path`` (atomically)."""
    old = {}
    if os.path.exists(path):
        with open(path) as f:
            old = json.load(f)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(old | update, f, indent=2)
    os.replace(tmp, path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--precision", nargs="+", default=["fp32", "bf16", "bf16-fused"], choices=list(PRECISIONS))
    p.add_argument("--compile", action="store_true", help="also run masac with compile=True")
    p.add_argument(
        "--kernels",
        nargs="+",
        default=None,
        choices=["amx", "avx512-bf16", "avx512", "avx2", "portable"],
        help="native kernels to run bf16-fused (and auto) on (MASAC_SIMD); default: the CPU's pick",
    )
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--updates", type=int, default=300, help="updates per learner and round")
    p.add_argument("--steps", type=int, default=300, help="training env steps per learner and round")
    p.add_argument("--warmup", type=int, default=1000)
    p.add_argument("--profile", action="store_true")
    p.add_argument("--json", default=None)
    p.add_argument("--learning", type=int, default=None, metavar="STEPS")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    a = p.parse_args()
    if a.learning is not None:
        out = learning_check(a)
        if a.json:
            _write_json(a.json, {"learning": out})
        return
    out = run(a)
    cpu = out["cpu"]
    print(
        f"CPU: {cpu['model_name']} (native kernels: {', '.join(cpu['native_kernels'])}), "
        f"{out['cpus']} CPUs, torch {out['torch']}, "
        f"load average at the end {out['load_average_at_end'][0]:.1f}"
    )
    print("| learner | threads | updates/s | vs SB3 | training env steps/s | vs SB3 |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in out["rows"]:
        print(
            f"| {r['learner']} | {r['threads']} | {r['updates_per_s']:.0f} | {r['ratio_vs_sb3']:.2f} "
            f"| {r['training_steps_per_s']:.0f} | {r['training_ratio_vs_sb3']:.2f} |"
        )
    for name, split in out.get("profile_ms_per_update", {}).items():
        print(f"{name}: " + ", ".join(f"{k} {v:.2f} ms" for k, v in split.items()))
    if a.json:
        _write_json(a.json, out)


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
