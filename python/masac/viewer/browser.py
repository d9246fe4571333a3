"""A headless Chromium driven over the DevTools protocol: loads a page, runs JavaScript in it,
presses keys, takes screenshots, and lists every URL the page requested. The viewer's tests and
the README's screenshots (``scripts/viewer_screenshot.py``) look at the viewer through it.

It needs a ``chromium`` (or ``chromium-browser``, ``google-chrome``) on the PATH (Debian's
``chromium`` package: ``scripts/setup.sh`` installs it where it can) and the ``websockets``
package (a dependency of viser). The browser runs with a throw-away profile, renders WebGL in
software (SwiftShader), and is killed by :meth:`Browser.close`.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import urllib.request

import numpy as np

from masac.errors import MissingDependencyError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """The path of a Chromium on the PATH, or None."""
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """One headless Chromium page of ``width`` x ``height`` pixels."""

    def __init__(self, width: int = 1280, height: int = 800, timeout: float = 60.0):
        from websockets.sync.client import connect

        exe = find_chromium()
        if exe is None:
            raise MissingDependencyError(
                "no chromium on the PATH (Debian: apt-get install chromium; scripts/setup.sh does it)"
            )
        # one throw-away folder for all Chromium writes: the profile, and its own temporary
        # files (its singleton socket, /tmp/org.chromium.Chromium.*), which a killed Chromium
        # never removes: close() removes the folder. Short names: the socket's path must stay
        # under the 108 bytes of a Unix socket address
        self._root = tempfile.mkdtemp(prefix="masac-")
        self._profile = os.path.join(self._root, "profile")
        scratch = os.path.join(self._root, "t")
        os.mkdir(scratch)
        self._proc = subprocess.Popen(
            [
                exe,
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu-sandbox",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-dev-shm-usage",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                f"--user-data-dir={self._profile}",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "TMPDIR": scratch},
        )
        try:
            port = self._devtools_port(timeout)
            pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=timeout))
            page = next(p for p in pages if p.get("type") == "page")
            self._ws = connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=timeout)
        except BaseException:
            self.close()
            raise
        self._ids = itertools.count(1)
        self._timeout = timeout
        self.requests: list[str] = []
        self.console: list[str] = []
        self.call("Page.enable")
        self.call("Network.enable")
        self.call("Runtime.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )

    def _devtools_port(self, timeout: float) -> int:
        """The DevTools port Chromium prints on stderr ("DevTools listening on ws://...")."""
        end = time.monotonic() + timeout
        seen = []
        while time.monotonic() < end:
            line = self._proc.stderr.readline()
            if not line:
                if self._proc.poll() is not None:
                    break
                continue
            seen.append(line.strip())
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
            if m:
                return int(m.group(1))
        raise RuntimeError("chromium did not start: " + " | ".join(seen[-5:]))

    def _event(self, msg: dict) -> None:
        method = msg.get("method")
        if method == "Network.requestWillBeSent":
            self.requests.append(msg["params"]["request"]["url"])
        elif method == "Runtime.consoleAPICalled":
            args = msg["params"].get("args", [])
            self.console.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))

    def call(self, method: str, **params):
        """One DevTools command; its result (events that arrive meanwhile are recorded)."""
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        end = time.monotonic() + self._timeout
        while True:
            msg = json.loads(self._ws.recv(timeout=max(0.1, end - time.monotonic())))
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self._event(msg)

    def pump(self, seconds: float) -> None:
        """Lets the page run for ``seconds``, recording its events."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                self._event(json.loads(self._ws.recv(timeout=left)))
            except TimeoutError:
                break

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (promises awaited)."""
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:60]}: {r['exceptionDetails'].get('text')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 60.0, every: float = 0.25):
        """Waits until a JavaScript expression is truthy; returns its value (None on timeout)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                value = self.evaluate(expression)
            except RuntimeError:
                value = None
            if value:
                return value
            self.pump(every)
        return None

    def press(self, key: str, code: str, key_code: int) -> None:
        """A key press (down and up) sent to the focused element."""
        for kind in ("keyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent", type=kind, key=key, code=code, windowsVirtualKeyCode=key_code)

    def screenshot(self) -> np.ndarray:
        """The page as an ``(H, W, 3)`` uint8 picture."""
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))

    def close(self) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            try:
                ws.close()
            except Exception:
                pass
        if self._proc.poll() is None:
            self._proc.kill()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        if self._proc.stderr is not None:
            self._proc.stderr.close()
        shutil.rmtree(self._root, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def canvas_box(browser: Browser) -> dict | None:
    """The largest canvas of the page: ``{x, y, width, height}`` in CSS pixels, or None."""
    return browser.evaluate(
        "(() => { const cs = [...document.querySelectorAll('canvas')];"
        " if (!cs.length) return null;"
        " const c = cs.reduce((a, b) => a.width * a.height >= b.width * b.height ? a : b);"
        " const r = c.getBoundingClientRect();"
        " return {x: r.x, y: r.y, width: r.width, height: r.height}; })()"
    )


def crop(picture: np.ndarray, box: dict) -> np.ndarray:
    """The part of a screenshot inside ``box`` (of :func:`canvas_box`)."""
    x0, y0 = int(box["x"]), int(box["y"])
    return picture[y0 : y0 + int(box["height"]), x0 : x0 + int(box["width"])]
