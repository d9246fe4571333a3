"""``masac kinematics``: the kinematics of a sample pointing trajectory."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from masac.cli.arguments import add_command, folder, writing
from masac.cli.report import text_table


def add_parser(sub) -> None:
    p = add_command(sub, "kinematics", "the kinematics of a sample pointing trajectory (table and plot)", run)
    p.add_argument("--out", type=folder, default="out", help="output folder (default: out)")


def run(args: argparse.Namespace) -> int:
    """Kinematics of a sample pointing trajectory: IK, the FK round trip, the singularity index."""
    from masac.plots import save_figure, subplots
    from masac.robots.agile_eye import kinematics as kin

    t = np.linspace(0.0, 20.0, 2001)
    euler = np.stack(
        [
            0.35 * np.sin(2 * np.pi * 0.1 * t),
            0.5 * np.sin(2 * np.pi * 0.23 * t + 0.4),
            0.5 * np.sin(2 * np.pi * 0.17 * t + 1.1),
        ],
        axis=-1,
    )
    R = kin.camera_euler_to_R(euler)
    theta = kin.ik(R)
    fk_err = np.abs(kin.fk(theta, R) - R).max()
    s2 = kin.singularity_index(R)
    cond = np.linalg.cond(kin.jacobian(theta, R))
    rows = [[f"motor {i + 1}", f"{theta[:, i].min():+.3f}", f"{theta[:, i].max():+.3f}"] for i in range(3)]
    print(text_table(["", "min theta (rad)", "max theta (rad)"], rows))
    print(
        f"\nFK(IK(R)) max error {fk_err:.1e}; singularity index s2 in [{s2.min():.3f}, {s2.max():.3f}];"
        f" cond(J) <= {cond.max():.2f}"
    )
    fig, ax = subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, name in enumerate(["yaw", "pitch", "roll"]):
        ax[0].plot(t, euler[:, i], label=name)
        ax[1].plot(t, theta[:, i], label=f"theta{i + 1}")
    ax[0].set_ylabel("camera Euler (rad)")
    ax[1].set_ylabel("motor angle (rad)")
    ax[1].set_xlabel("t (s)")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle("Agile Eye: a pointing trajectory and its motor angles (IK)")
    fig.tight_layout()
    with writing():
        path = save_figure(fig, Path(args.out) / "kinematics_demo.png")
    print(f"wrote {path}")
    return 0
