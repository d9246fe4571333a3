"""The ``masac`` command line.

``masac demo``  the main job on a small default (see ``masac demo --help``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def _table(headers: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(out)


def cmd_demo(args: argparse.Namespace) -> int:
    """Kinematics of a sample pointing trajectory: motor angles by IK, the FK round trip, the
    singularity index; prints a summary table and writes a plot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from masac import kinematics as kin

    t = np.linspace(0.0, 20.0, 2001)
    euler = np.stack([0.35 * np.sin(2 * np.pi * 0.1 * t),
                      0.5 * np.sin(2 * np.pi * 0.23 * t + 0.4),
                      0.5 * np.sin(2 * np.pi * 0.17 * t + 1.1)], axis=-1)
    R = kin.camera_euler_to_R(euler)
    theta = kin.ik(R)
    fk_err = np.abs(kin.fk(theta, R) - R).max()
    s2 = kin.singularity_index(R)
    cond = np.linalg.cond(kin.jacobian(theta, R))
    rows = [[f"motor {i + 1}", f"{theta[:, i].min():+.3f}", f"{theta[:, i].max():+.3f}"] for i in range(3)]
    print(_table(["", "min theta (rad)", "max theta (rad)"], rows))
    print(f"\nFK(IK(R)) max error {fk_err:.1e}; singularity index s2 in [{s2.min():.3f}, {s2.max():.3f}];"
          f" cond(J) <= {cond.max():.2f}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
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
    path = out / "kinematics_demo.png"
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="masac", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="the main job on a small default")
    p.add_argument("--out", default="out", help="folder for plots (default: out)")
    p.set_defaults(func=cmd_demo)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
