"""Headless Chromium over the Chrome DevTools protocol: open a page, run JavaScript, press keys,
click and take screenshots. The viewer's browser tests and its screenshots use it.

It drives a Chromium that is already installed (Debian's ``chromium`` package; another with
``$JAXCOLLIDE_CHROMIUM``) and never downloads one. The protocol goes over one WebSocket
(``websockets``, which viser depends on), so nothing else is needed.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

# The flags every start uses: no sandbox (root in a container), software rendering, and nothing
# that reaches the network on its own.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # WebGL on the CPU (SwiftShader): without a GPU the viewer's canvas needs it.
    "--enable-unsafe-swiftshader",
    "--hide-scrollbars",
    "--mute-audio",
)

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """The Chromium to drive: ``$JAXCOLLIDE_CHROMIUM``, else the first of :data:`CANDIDATES` on
    the ``PATH``, else ``/usr/bin/chromium``; None when there is none."""
    env = os.environ.get("JAXCOLLIDE_CHROMIUM")
    if env:
        return env if os.access(env, os.X_OK) else None
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


class BrowserError(RuntimeError):
    """The browser did not start, a command failed, or a wait timed out."""


class Browser:
    """One headless Chromium with one page, ``width`` x ``height`` CSS pixels.

    Use as a context manager (or call :meth:`close`); the browser's profile lives in a fresh
    temporary directory that is removed at the end.
    """

    def __init__(self, executable: str | None = None, width: int = 1000, height: int = 700):
        from websockets.sync.client import connect

        exe = executable or find_chromium()
        if exe is None:
            raise BrowserError(
                "no Chromium found: install Debian's chromium (apt-get install -y chromium) or set "
                "JAXCOLLIDE_CHROMIUM"
            )
        self.width, self.height = int(width), int(height)
        self._dir = tempfile.mkdtemp(prefix="jaxcollide-chromium-")
        self._log = open(os.path.join(self._dir, "stderr.log"), "w")
        args = [exe, *FLAGS, f"--user-data-dir={self._dir}", "--remote-debugging-port=0",
                f"--window-size={self.width},{self.height}", "about:blank"]  # fmt: skip
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=self._log)
        self._ids = itertools.count(1)
        self._ws = None
        try:
            port_file = Path(self._dir, "DevToolsActivePort")
            end = time.monotonic() + 30.0
            while not (port_file.exists() and len(port_file.read_text().split()) >= 2):
                if self._proc.poll() is not None or time.monotonic() > end:
                    raise BrowserError(f"{exe} did not start: {self._stderr_tail()}")
                time.sleep(0.05)
            port, path = port_file.read_text().split()[:2]
            self._ws = connect(f"ws://127.0.0.1:{port}{path}", max_size=2**28, open_timeout=30)
            target = self._call("Target.createTarget", url="about:blank")["targetId"]
            self._session = self._call("Target.attachToTarget", targetId=target, flatten=True)[
                "sessionId"
            ]
            self.send("Page.enable")
            self.send("Runtime.enable")
            self.send("Emulation.setDeviceMetricsOverride", width=self.width,
                      height=self.height, deviceScaleFactor=1, mobile=False)  # fmt: skip
        except BaseException:
            self.close()
            raise

    def _stderr_tail(self) -> str:
        self._log.flush()
        text = Path(self._dir, "stderr.log").read_text(errors="replace").strip()
        return text.splitlines()[-1] if text else "no output"

    def _call(self, method: str, session: str | None = None, **params):
        msg_id = next(self._ids)
        msg = {"id": msg_id, "method": method, "params": params}
        if session is not None:
            msg["sessionId"] = session
        self._ws.send(json.dumps(msg))
        while True:  # events arrive in between; only the answer matters here
            reply = json.loads(self._ws.recv(timeout=60))
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error'].get('message', reply['error'])}")
                return reply.get("result", {})

    def send(self, method: str, **params):
        """Send one DevTools command to the page; returns its result."""
        return self._call(method, self._session, **params)

    def goto(self, url: str, timeout: float = 30.0) -> None:
        """Open ``url`` and wait until the document has loaded."""
        self.send("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'", timeout)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (promises are awaited)."""
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True,
                      awaitPromise=True)  # fmt: skip
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            raise BrowserError(f"JavaScript error: {d.get('exception', {}).get('description', d)}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 30.0, poll: float = 0.05):
        """Wait until ``expression`` is truthy in the page; returns its value."""
        end = time.monotonic() + timeout
        while True:
            try:
                value = self.evaluate(expression)
            except BrowserError:
                value = None
            if value:
                return value
            if time.monotonic() > end:
                raise BrowserError(f"timed out after {timeout:g} s waiting for: {expression}")
            time.sleep(poll)

    def screenshot(self) -> bytes:
        """A PNG of the page as it is shown now."""
        data = self.send("Page.captureScreenshot", format="png")["data"]
        return base64.b64decode(data)

    def click(self, x: float, y: float) -> None:
        """A left click at page coordinates ``(x, y)`` (CSS pixels)."""
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left",
                      buttons=1 if kind == "mousePressed" else 0, clickCount=1)  # fmt: skip

    def press(self, key: str, code: str | None = None, key_code: int = 0) -> None:
        """Press and release one key (a DOM ``key`` name such as ``"ArrowRight"`` or ``"End"``)
        in the focused element."""
        for kind in ("rawKeyDown", "keyUp"):
            self.send("Input.dispatchKeyEvent", type=kind, key=key, code=code or key,
                      windowsVirtualKeyCode=key_code, nativeVirtualKeyCode=key_code)  # fmt: skip

    def close(self) -> None:
        """Stop the browser and remove its profile."""
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:  # closing a dead connection
                pass
            self._ws = None
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._log.close()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# JavaScript: hide everything but the 3-D canvas (the panel and its plots, notifications), for
# pictures of the scene alone.
CANVAS_ONLY = (
    "(() => { let s = document.getElementById('jaxcollide-canvas-only');"
    " if (!s) { s = document.createElement('style'); s.id = 'jaxcollide-canvas-only';"
    " s.textContent = 'body * { visibility: hidden !important; }"
    " canvas { visibility: visible !important; }"
    " .uplot, .uplot * { visibility: hidden !important; }';"
    " document.head.appendChild(s); } return true; })()"
)

# JavaScript: undo CANVAS_ONLY.
CANVAS_ONLY_OFF = "document.getElementById('jaxcollide-canvas-only')?.remove(); true"

# JavaScript: hide viser's notifications (such as the one about software WebGL).
NO_NOTIFICATIONS = (
    "(() => { const s = document.createElement('style');"
    " s.textContent = '.mantine-Notifications-root { display: none !important; }';"
    " document.head.appendChild(s); return true; })()"
)

# JavaScript: true once the page's viewer has drawn its 3-D canvas.
CANVAS_READY = "document.querySelectorAll('canvas').length > 0"


def wait_until_stable(browser: Browser, timeout: float = 30.0, settle: float = 0.4) -> bytes:
    """Screenshots until two, ``settle`` seconds apart, are identical (animations and loading
    done); returns the last. BrowserError on timeout."""
    end = time.monotonic() + timeout
    last = browser.screenshot()
    while time.monotonic() < end:
        time.sleep(settle)
        shot = browser.screenshot()
        if shot == last:
            return shot
        last = shot
    raise BrowserError(f"the page kept changing for {timeout:g} s")


def screenshot(url: str, path: str | os.PathLike, width: int = 1200, height: int = 800,
               executable: str | None = None, timeout: float = 60.0) -> None:  # fmt: skip
    """Write a PNG of the page at ``url`` (a running viewer, or an exported ``file://`` page)
    once it has finished drawing."""
    with Browser(executable, width, height) as b:
        b.goto(url, timeout)
        b.wait_for(CANVAS_READY, timeout)
        b.evaluate(NO_NOTIFICATIONS)
        Path(path).write_bytes(wait_until_stable(b, timeout))
