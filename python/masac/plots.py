"""Plots in the manner of the paper's figures, written atomically as PNG.

- :func:`plot_training`: training reward against environment steps for several learners, mean and
  spread over training seeds (Fig. 3);
- :func:`plot_tracking`: the platform's camera-frame Euler angles against their reference, one
  panel per angle (Figs. 4-6), and the motor angles against theirs;
- :func:`plot_euler_error`: the summed Euler-angle error of several controllers along the same
  evaluation trajectory, per step and accumulated (Fig. 7);
- :func:`plot_rmse`: the per-motor RMSE of several controllers as grouped bars (Table I);
- :func:`plot_seeds`: each learner's RMSE sum over its training seeds (mean, spread, every seed);
- :func:`subplots`, :func:`save_figure`: a figure of one's own (no pyplot state, no backend
  set) and its atomic write.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from masac.files import atomic_write


def subplots(*args, figsize: tuple[float, float] | None = None, **kwargs):
    """``(figure, axes)`` as ``matplotlib.pyplot.subplots`` returns them, on a figure of its own:
    no pyplot state, no backend chosen for the caller (write it with :func:`save_figure`)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kwargs)


def save_figure(fig, path: str | Path) -> Path:
    """Writes ``fig`` to the PNG ``path`` atomically (a temporary file, then a rename; folders
    are created), with the machine that made it (:func:`masac.machine.cpu_label`) in small
    grey type below its bottom right corner: every figure says which CPU made it. The image is
    cropped to what is drawn (``bbox_inches="tight"``), the line below included, so that the
    line never covers an axis label."""
    from masac.machine import cpu_label

    label = f"made on {cpu_label()}"
    if not any(t.get_text() == label for t in fig.texts):  # saved twice, stamped once
        fig.text(0.995, 0.0, label, ha="right", va="top", fontsize=6, color="0.45")
    return atomic_write(
        path, lambda tmp: fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight", pad_inches=0.08)
    )


def plot_training(curves: dict[str, list[list[dict]]], path: str | Path) -> Path:
    """``curves[name]`` holds the ``logs`` of one or more training seeds of a learner
    (``timesteps``, ``reward_per_step``: the mean reward per robot step over each logging
    interval, summed over agents, exploration included). One seed is drawn as a line; several as
    their mean with the band between the best and the worst seed."""
    fig, ax = subplots(figsize=(7, 4))
    for name, runs in curves.items():
        series = []
        for logs in runs:
            t = np.array([e["timesteps"] for e in logs])
            r = -np.array([e["reward_per_step"] for e in logs])
            series.append((t, r))
        if len(series) == 1:
            t, r = series[0]
            ok = np.isfinite(r) & (r > 0)
            ax.plot(t[ok], r[ok], marker="o", ms=3, label=name)
            continue
        n = min(len(t) for t, _ in series)
        t = series[0][0][:n]
        if not all(np.array_equal(s[0][:n], t) for s in series):
            raise ValueError(f"curves: the seeds of {name!r} were logged at different steps")
        r = np.stack([s[1][:n] for s in series])
        ok = np.isfinite(r).all(axis=0) & (r > 0).all(axis=0)
        r = r[:, ok]
        line = ax.plot(t[ok], r.mean(axis=0), marker="o", ms=3, label=f"{name} ({len(series)} seeds)")
        ax.fill_between(t[ok], r.min(axis=0), r.max(axis=0), color=line[0].get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("- reward per step (rad, sum over agents)")
    ax.set_yscale("log")
    ax.set_title("Training: tracking error per step, exploration included (lower is better)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, path)


#: How the plots show a platform pose, by ``EvalResult.pose_name``: the components' names, their
#: unit, the factor from the result's unit to it, and the panel's title.
POSE_AXES = {
    "camera_euler": (("yaw", "pitch", "roll"), "rad", 1.0, "platform, camera-frame Euler angles"),
    "platform_position": (("x", "y", "z"), "mm", 1e3, "platform position"),
}


def plot_tracking(result, path: str | Path) -> Path:
    """The platform's pose (the Agile Eye's camera-frame Euler angles, the Delta's position) and
    the motor angles of episode 0 of an evaluation, with their references."""
    names, unit, scale, title = POSE_AXES[result.pose_name]
    dof = result.theta.shape[1]
    rows = max(dof, len(names))
    fig, axes = subplots(rows, 2, figsize=(11, 7), sharex=True, squeeze=False)
    for i in range(len(names)):
        ax = axes[i, 0]
        ax.plot(result.t, scale * result.pose_ref[:, i], "k--", lw=1.2, label="reference")
        ax.plot(result.t, scale * result.pose[:, i], lw=1.0, label=result.name)
        ax.set_ylabel(f"{names[i]} ({unit})")
        ax.grid(alpha=0.3)
    for i in range(dof):
        ax = axes[i, 1]
        ax.plot(result.t, result.theta_ref[:, i], "k--", lw=1.2, label="reference")
        ax.plot(result.t, result.theta[:, i], lw=1.0, label=result.name)
        ax.set_ylabel(f"theta{i + 1} (rad)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_title(title)
    axes[0, 1].set_title("motor angles")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    m = " / ".join(f"{v:.4f}" for v in result.rmse_mean)
    fig.suptitle(f"{result.name}: RMSE {m}, sum {result.rmse_sum:.4f} rad")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_rmse(results, path: str | Path, paper: dict[str, list[float]] | None = None) -> Path:
    """Grouped bars of per-motor RMSE; ``paper`` adds the paper's Table I rows for reference."""
    rows = [(r.name, r.rmse_mean) for r in results]
    if paper:
        rows += [(f"paper: {k}", np.asarray(v)) for k, v in paper.items()]
    fig, ax = subplots(figsize=(max(6, 1.2 * len(rows)), 4))
    x = np.arange(len(rows))
    dof = max(len(r[1]) for r in rows)
    w = 0.75 / dof
    for i in range(dof):
        ax.bar(x + (i - (dof - 1) / 2) * w, [r[1][i] for r in rows], w, label=f"motor {i + 1}")
    ax.set_xticks(x, [r[0] for r in rows], rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("RMSE (rad)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
    fig.tight_layout()
    return save_figure(fig, path)


def plot_seeds(summaries, path: str | Path) -> Path:
    """One column per controller: every training seed's RMSE sum as a dot, the mean as a bar and
    the standard deviation over seeds as an error bar (baselines have a single 'seed')."""
    fig, ax = subplots(figsize=(max(6, 1.3 * len(summaries)), 4))
    x = np.arange(len(summaries))
    ax.bar(
        x,
        [s.mean for s in summaries],
        0.6,
        yerr=[s.std for s in summaries],
        capsize=4,
        color="#9ecae1",
        edgecolor="#3182bd",
        label="mean ± std over seeds",
    )
    for i, s in enumerate(summaries):
        jitter = np.linspace(-0.12, 0.12, len(s.sums)) if len(s.sums) > 1 else np.zeros(1)
        ax.plot(
            x[i] + jitter, s.sums, "o", color="#08306b", ms=4, label="one training seed" if i == 0 else None
        )
    ax.set_xticks(x, [s.name for s in summaries], rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("RMSE sum over motors (rad)")
    ax.grid(alpha=0.3, axis="y")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("Tracking error by controller, over training seeds (lower is better)")
    fig.tight_layout()
    return save_figure(fig, path)


def euler_error(result) -> np.ndarray:
    """``sum_j |euler_j - euler_ref_j|`` (rad) at each control step of episode 0 (wrapped)."""
    d = np.asarray(result.euler) - np.asarray(result.euler_ref)
    return np.abs((d + np.pi) % (2 * np.pi) - np.pi).sum(axis=-1)


def platform_error(result) -> tuple[np.ndarray, str]:
    """The platform's error at each control step of episode 0 and its unit: the Agile Eye's
    :func:`euler_error` (rad, as the paper's Fig. 7), a position's distance to its reference
    (mm)."""
    if result.pose_name == "camera_euler":
        return euler_error(result), "rad"
    return 1e3 * np.linalg.norm(np.asarray(result.pose) - np.asarray(result.pose_ref), axis=-1), "mm"


def plot_euler_error(results, path: str | Path) -> Path:
    """The paper's Fig. 7: the platform's error (the Agile Eye: summed over its three
    camera-frame Euler angles; a robot that moves its platform in position: the distance, mm) at
    each step of the same evaluation trajectory (episode 0 of every controller), and its running
    integral over time."""
    fig, ax = subplots(2, 1, figsize=(9, 6), sharex=True)
    unit = "rad"
    for r in results:
        e, unit = platform_error(r)
        dt = float(r.t[1] - r.t[0]) if len(r.t) > 1 else 1.0
        ax[0].plot(r.t, e, lw=0.8, label=r.name)
        ax[1].plot(r.t, np.cumsum(e) * dt, lw=1.2, label=r.name)
    ax[0].set_ylabel("sum |Euler error| (rad)" if unit == "rad" else "position error (mm)")
    ax[0].set_yscale("log")
    ax[1].set_ylabel(f"accumulated ({unit} s)")
    ax[1].set_xlabel("t (s)")
    for a in ax:
        a.grid(alpha=0.3)
    ax[1].legend(fontsize=8, loc="upper left")
    what = "Euler-angle error" if unit == "rad" else "position error"
    ax[0].set_title(f"Platform {what} along the same trajectory (lower is better)")
    fig.tight_layout()
    return save_figure(fig, path)
