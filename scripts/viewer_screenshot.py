"""The README's picture of the 3D viewer, taken the way tests/test_viewer.py looks at the viewer:
the controllers recorded on one episode, served on loopback, loaded by a headless Chromium,
paused at an instant, and the page saved as a PNG.

    .venv/bin/python scripts/viewer_screenshot.py out/masac-ea.pt pd-gravity \\
        --at 6.0 --out docs/img/viewer.png
    .venv/bin/python scripts/viewer_screenshot.py pd-gravity computed-torque --robot delta \\
        --at 6.0 --out docs/img/viewer_delta.png

Needs masac[viewer] and a chromium on the PATH (scripts/setup.sh installs it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from masac.viewer.browser import Browser
from masac.viewer.server import ViewerServer
from masac.viewer.sources import record_sources
from PIL import Image

#: the notice a browser without a GPU shows (SwiftShader), closed before the picture
CLOSE_NOTICES = "document.querySelectorAll('[role=alert] button').forEach(b => b.click())"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("controllers", nargs="+", help="model files, run folders or baselines")
    p.add_argument("--eval-seed", type=int, default=2024)
    p.add_argument("--episode", type=int, default=0)
    p.add_argument("--at", type=float, default=6.0, help="the instant shown (s)")
    p.add_argument("--seconds", type=float, default=10.0, help="the part of the episode recorded (s)")
    p.add_argument("--size", default="1400x820", help="the page's size in pixels (WxH)")
    p.add_argument(
        "--robot", default=None, help="the robot driven (a name or a robot file; default: the Agile Eye)"
    )
    p.add_argument("--layout", default="side", help="side or overlay")
    p.add_argument("--out", default="docs/img/viewer.png")
    args = p.parse_args()
    width, height = (int(x) for x in args.size.split("x"))
    recordings = record_sources(
        args.controllers, seed=args.eval_seed, episode=args.episode, seconds=args.seconds, robot=args.robot
    )
    with (
        ViewerServer(recordings, port=0, layout=args.layout) as server,
        Browser(width=width, height=height) as browser,
    ):
        browser.goto(server.url)
        if not browser.wait_for(
            "[...document.querySelectorAll('button')].some(b => b.textContent.trim() === 'Play')", 180
        ):
            raise SystemExit("the viewer's page did not load")
        browser.pump(5.0)
        server.seek(int(round(args.at / server.dt)))
        browser.pump(4.0)
        browser.evaluate(CLOSE_NOTICES)
        browser.pump(2.0)
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(browser.screenshot()).save(out, optimize=True)
    summary = ", ".join(f"{r.label} {r.rmse.sum():.4f}" for r in recordings)
    print(f"wrote {out} (RMSE sum on this episode: {summary})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
