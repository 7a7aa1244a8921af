"""Headless Chromium over the DevTools protocol (websockets, from the lock): load a page, collect
its console errors, uncaught exceptions and requests, decode its images, take screenshots.

Used by the tests marked ``browser`` and to look at a report as a reader meets it:

    python -m tests.chromium baselines/reports/NAME.html --out DIR   # DIR/NAME-top.png, NAME-plots.png

Chromium is Debian's package (``apt-get install chromium``; ``.ci/run`` installs it).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self
from urllib.request import urlopen

from PIL import Image
from websockets.sync.client import connect

CANDIDATES = ("chromium", "chromium-browser", "google-chrome")
WIDTH = 1400


class ChromiumError(RuntimeError):
    pass


def find_chromium() -> str | None:
    return os.environ.get("BRIDGELANG_CHROMIUM") or next(filter(None, map(shutil.which, CANDIDATES)), None)


@dataclass
class PageLoad:
    errors: list[str] = field(default_factory=list)  # console errors, uncaught exceptions, failed loads
    requests: list[str] = field(default_factory=list)  # every URL the page asked for


class Chromium:
    """One headless browser with one page; ``with Chromium() as c: c.open(url)``."""

    def __init__(self, executable: str | None = None, timeout: float = 30.0):
        self.executable = executable or find_chromium()
        if not self.executable:
            raise ChromiumError(f"no Chromium found (looked for {', '.join(CANDIDATES)} on PATH and $BRIDGELANG_CHROMIUM): "
                                "install it with `apt-get install -y --no-install-recommends chromium`")
        self.timeout, self._id, self.events = timeout, 0, []

    def __enter__(self) -> Self:
        self._profile = tempfile.mkdtemp(prefix="bridgelang-chromium-")
        self._proc = subprocess.Popen(
            [self.executable, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
             "--disable-extensions", "--remote-debugging-port=0", f"--user-data-dir={self._profile}",
             f"--window-size={WIDTH},900", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        browser_ws = self._devtools_url()
        port = re.search(r":(\d+)/", browser_ws)[1]
        self._stack = ExitStack()
        self._ws = self._stack.enter_context(connect(self._page_target(port), max_size=None, open_timeout=self.timeout))
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.send(f"{domain}.enable")
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._stack.close()
        finally:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
            shutil.rmtree(self._profile, ignore_errors=True)

    def _devtools_url(self) -> str:
        deadline, seen = time.monotonic() + self.timeout, []
        while time.monotonic() < deadline:
            line = self._proc.stderr.readline()
            if not line and self._proc.poll() is not None:
                break
            seen.append(line.strip())
            if m := re.search(r"DevTools listening on (ws://\S+)", line):
                return m[1]
        raise ChromiumError(f"{self.executable} gave no DevTools address within {self.timeout:.0f} s; it said: "
                            + " | ".join(x for x in seen[-5:] if x))

    def _page_target(self, port: str) -> str:
        with urlopen(f"http://127.0.0.1:{port}/json/list", timeout=self.timeout) as answer:
            pages = [t for t in json.load(answer) if t.get("type") == "page"]
        if not pages:
            raise ChromiumError("Chromium opened no page to drive")
        return pages[0]["webSocketDebuggerUrl"]

    def send(self, method: str, **params) -> dict:
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=self.timeout))
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise ChromiumError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def _wait_for(self, method: str) -> dict:
        for i, msg in enumerate(self.events):
            if msg.get("method") == method:
                return self.events.pop(i)
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            msg = json.loads(self._ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("method") == method:
                return msg
            self.events.append(msg)
        raise ChromiumError(f"no {method} within {self.timeout:.0f} s")

    def open(self, url: str) -> PageLoad:
        """Load ``url`` and wait for its load event; what went wrong while it loaded."""
        self.events.clear()
        answer = self.send("Page.navigate", url=url)
        if answer.get("errorText"):
            raise ChromiumError(f"{url}: {answer['errorText']}")
        self._wait_for("Page.loadEventFired")
        self.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")  # laid out, painted
        return self._page_load()

    def _page_load(self) -> PageLoad:
        load = PageLoad()
        for msg in self.events:
            method, p = msg.get("method"), msg.get("params", {})
            if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                load.errors.append("console: " + " ".join(str(a.get("value", a.get("description"))) for a in p["args"]))
            elif method == "Runtime.exceptionThrown":
                load.errors.append("exception: " + p["exceptionDetails"].get("text", ""))
            elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
                load.errors.append(f"log: {p['entry'].get('text')} ({p['entry'].get('url', '')})")
            elif method == "Network.loadingFailed":
                load.errors.append(f"load failed: {p.get('errorText')}")
            elif method == "Network.requestWillBeSent":
                load.requests.append(p["request"]["url"])
        return load

    def evaluate(self, expression: str):
        answer = self.send("Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in answer:
            raise ChromiumError(f"{expression[:60]}...: {answer['exceptionDetails'].get('text')}")
        return answer["result"].get("value")

    def decode_images(self) -> list[dict]:
        """Every <img>: whether it decoded, and its natural size."""
        return self.evaluate("""Promise.all([...document.images].map(img => img.decode().then(
            () => ({alt: img.alt, ok: true, width: img.naturalWidth, height: img.naturalHeight}),
            e => ({alt: img.alt, ok: false, error: String(e), width: 0, height: 0}))))""")

    def screenshot(self, path: Path, top: float = 0, height: float | None = None) -> Path:
        """A PNG of the page from ``top`` (CSS pixels) down ``height`` (the whole page when None)."""
        full = self.evaluate("document.documentElement.scrollHeight")
        height = min(height or full, full - top)
        shot = self.send("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                         clip={"x": 0, "y": top, "width": WIDTH, "height": height, "scale": 1})
        Path(path).write_bytes(base64.b64decode(shot["data"]))
        return Path(path)

    def top_of(self, selector: str) -> float | None:
        return self.evaluate(f"(e => e && e.getBoundingClientRect().top + scrollY)(document.querySelector({json.dumps(selector)}))")


def blank_share(png: Path) -> float:
    """The share of the picture's pixels that are its commonest colour (1.0: a blank picture)."""
    with Image.open(png) as im:
        small = im.convert("RGB").resize((200, max(1, round(200 * im.height / im.width))))
    counts = small.getcolors(maxcolors=small.width * small.height)
    return max(n for n, _ in counts) / (small.width * small.height)


def shoot_report(page: Path, out: Path) -> list[Path]:
    """The top of a report (1,600 px) and its plots section, as ``NAME-top.png`` and ``NAME-plots.png``."""
    out.mkdir(parents=True, exist_ok=True)
    with Chromium() as browser:
        load = browser.open(page.resolve().as_uri())
        for error in load.errors:
            print(f"{page.name}: {error}", file=sys.stderr)
        shots = [browser.screenshot(out / f"{page.stem}-top.png", 0, 1600)]
        plots = browser.top_of("#plots")
        if plots is not None:
            shots.append(browser.screenshot(out / f"{page.stem}-plots.png", max(0, plots - 10), 1100))
        height = browser.evaluate("document.documentElement.scrollHeight")
    print(f"{page}: {height} px tall, {len(load.errors)} errors; " + ", ".join(map(str, shots)))
    return shots


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pages", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    for page in args.pages:
        shoot_report(page, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
