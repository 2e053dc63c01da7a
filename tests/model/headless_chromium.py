"""A small headless-Chromium driver over the DevTools protocol (tornado's websocket client, no extra package).

:func:`load_and_shoot` opens a page, waits for a JavaScript condition, collects the console errors and the
uncaught exceptions, and returns a PNG screenshot.
"""
from __future__ import annotations

import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from tornado.ioloop import IOLoop
from tornado.websocket import websocket_connect

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """One headless Chromium process (WebGL by SwiftShader), killed on exit."""

    def __init__(self, exe: str, width: int = 1000, height: int = 700):
        self.profile = tempfile.TemporaryDirectory(prefix="pm-chromium-")
        self.proc = subprocess.Popen(
            [exe, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
             "--no-first-run", "--disable-extensions", f"--window-size={width},{height}",
             "--remote-debugging-port=0", f"--user-data-dir={self.profile.name}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        port_file = Path(self.profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + 30
        while not (port_file.exists() and port_file.read_text().strip()):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                self.close()
                raise RuntimeError("headless Chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        self.port = int(port_file.read_text().split()[0])

    def page_ws(self) -> str:
        with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=10) as r:
            pages = [p for p in json.load(r) if p.get("type") == "page"]
        return pages[0]["webSocketDebuggerUrl"]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        self.profile.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


async def _session(ws_url: str, url: str, ready_js: str, timeout: float):
    ws = await websocket_connect(ws_url, max_message_size=256 * 1024 * 1024)
    ids = iter(range(1, 10**9))
    errors: list[str] = []

    async def call(method, **params):
        i = next(ids)
        ws.write_message(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(await ws.read_message())
            if msg.get("method") == "Runtime.consoleAPICalled" and msg["params"]["type"] in ("error", "assert"):
                errors.append(" ".join(str(a.get("value", a.get("description", ""))) for a in msg["params"]["args"]))
            elif msg.get("method") == "Runtime.exceptionThrown":
                d = msg["params"]["exceptionDetails"]
                errors.append(d.get("exception", {}).get("description") or d.get("text", "exception"))
            elif msg.get("method") == "Log.entryAdded" and msg["params"]["entry"]["level"] == "error":
                errors.append(msg["params"]["entry"]["text"])
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    await call("Runtime.enable")
    await call("Log.enable")
    await call("Page.enable")
    await call("Page.navigate", url="about:blank")       # the same page at another #t= would not reload
    await call("Page.navigate", url=url)
    deadline = time.monotonic() + timeout
    while True:
        r = await call("Runtime.evaluate", expression=f"Boolean({ready_js})", returnByValue=True)
        if r["result"].get("value"):
            break
        if time.monotonic() > deadline:
            raise TimeoutError(f"{url}: {ready_js} not true after {timeout} s (console errors: {errors})")
        await call("Runtime.evaluate", expression="new Promise(r => setTimeout(r, 100))", awaitPromise=True)
    # two animation frames: the scene is drawn after the last seek
    await call("Runtime.evaluate", expression="new Promise(r => requestAnimationFrame(() => "
               "requestAnimationFrame(r)))", awaitPromise=True)
    shot = await call("Page.captureScreenshot", format="png")
    label = await call("Runtime.evaluate", expression="(document.getElementById('posturemap-label')||{}).textContent",
                       returnByValue=True)
    ws.close()
    return base64.b64decode(shot["data"]), errors, label["result"].get("value")


def load_and_shoot(browser: Browser, url: str, ready_js: str = "window.posturemapReady", timeout: float = 30.0):
    """(PNG bytes, console errors and uncaught exceptions, the page's corner label) of ``url`` once
    ``ready_js`` is true."""
    return IOLoop.current().run_sync(lambda: _session(browser.page_ws(), url, ready_js, timeout))
