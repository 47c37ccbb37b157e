"""A headless Chromium driven over the Chrome DevTools Protocol, for the tests of the HTML pages.

``Browser()`` starts ``chromium --headless`` on a private profile (a temporary folder) with the
debugging port chosen by Chromium (read from ``DevToolsActivePort``), connects to its page target
with ``websockets.sync.client`` and collects, from then on, every error the page reports: uncaught
exceptions (``Runtime.exceptionThrown``), ``console.error`` (``Runtime.consoleAPICalled``) and the
browser's own error entries (``Log.entryAdded``: a failed load, a refused script). ``load(path)``
opens a local file and waits for its load event; ``evaluate(js)`` returns a JavaScript value.
``close()`` (or leaving the ``with`` block) always kills the browser (its process group: the
renderer and helper processes too) and removes its profile.
Every wait is bounded (``timeout``, s).

:func:`unavailable` says why no browser test can run here (no Chromium, no ``websockets``, or a
Chromium that does not start or cannot evaluate on about:blank), or None.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

#: The flags of every start: no GPU, no network of its own, nothing that phones home.
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--remote-debugging-port=0")


def chromium_path() -> str | None:
    """``chromium`` on PATH, else /usr/bin/chromium if it exists, else None."""
    found = shutil.which("chromium")
    if found:
        return found
    return "/usr/bin/chromium" if os.access("/usr/bin/chromium", os.X_OK) else None


class BrowserError(RuntimeError):
    """The browser did not start, or did not answer in time."""


class Browser:
    """One headless Chromium and a DevTools connection to its page (see the module doc)."""

    def __init__(self, timeout: float = 30.0) -> None:
        from websockets.sync.client import connect

        exe = chromium_path()
        if exe is None:
            raise BrowserError("no chromium on PATH and no /usr/bin/chromium")
        self.timeout = float(timeout)
        self.errors: list[str] = []
        self._ids = itertools.count(1)
        self._events: list[dict[str, Any]] = []
        self._profile = Path(tempfile.mkdtemp(prefix="forcetrack-chromium-"))
        self._log = (self._profile / "stderr.txt").open("wb")
        self._ws: Any = None
        self._stack = contextlib.ExitStack()
        # its own process group: close() ends the browser and every process it started, by the group's id
        try:
            self._proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={self._profile}", "about:blank"],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self._log,
                                          start_new_session=hasattr(os, "killpg"))
        except OSError:
            self._log.close()
            shutil.rmtree(self._profile, ignore_errors=True)
            raise
        try:
            port = self._port()
            # our own socket to the loopback: no proxy from the environment in the way
            sock = socket.create_connection(("127.0.0.1", port), timeout=self.timeout)
            self._ws = self._stack.enter_context(connect(self._page_url(port), sock=sock, max_size=None,
                                                         open_timeout=self.timeout, close_timeout=2.0))
            for domain in ("Runtime", "Log", "Page"):
                self.send(f"{domain}.enable")
        except BaseException:
            self.close()
            raise

    # -- start -------------------------------------------------------------------------------

    def _stderr_tail(self) -> str:
        self._log.flush()
        text = (self._profile / "stderr.txt").read_text(errors="replace").strip().splitlines()
        return text[-1] if text else "(no output)"

    def _port(self) -> int:
        marker = self._profile / "DevToolsActivePort"
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            if self._proc.poll() is not None:
                raise BrowserError(f"chromium exited with code {self._proc.returncode}: {self._stderr_tail()}")
            if marker.is_file():
                first = marker.read_text().splitlines()[:1]
                if first and first[0].strip().isdigit():
                    return int(first[0])
            time.sleep(0.05)
        raise BrowserError(f"chromium wrote no DevToolsActivePort in {self.timeout:g} s: {self._stderr_tail()}")

    def _page_url(self, port: int) -> str:
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # loopback, no proxy
            with opener.open(f"http://127.0.0.1:{port}/json", timeout=self.timeout) as r:
                targets = json.loads(r.read())
            pages = [t for t in targets if t.get("type") == "page" and "webSocketDebuggerUrl" in t]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
            time.sleep(0.05)
        raise BrowserError(f"chromium showed no page target in {self.timeout:g} s")

    # -- the protocol ------------------------------------------------------------------------

    def _receive(self, deadline: float) -> dict[str, Any]:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        msg = json.loads(self._ws.recv(timeout=left))
        method = msg.get("method")
        p = msg.get("params", {})
        if method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            desc = d.get("exception", {}).get("description") or d.get("text", "")
            self.errors.append(f"exception: {desc.splitlines()[0] if desc else d}")
        elif method == "Runtime.consoleAPICalled" and p.get("type") == "error":
            self.errors.append("console.error: " + " ".join(str(a.get("value", a.get("description", "")))
                                                            for a in p.get("args", [])))
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            self.errors.append(f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}".rstrip())
        if method is not None:
            self._events.append(msg)
        return msg

    def send(self, method: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        """Call a DevTools method; returns its result (raises BrowserError on a protocol error)."""
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params or {}}))
        deadline = time.monotonic() + self.timeout
        try:
            while True:
                msg = self._receive(deadline)
                if msg.get("id") == i:
                    if "error" in msg:
                        raise BrowserError(f"{method}: {msg['error']}")
                    return msg.get("result", {})
        except TimeoutError:
            raise BrowserError(f"{method}: no answer in {self.timeout:g} s") from None

    def wait_event(self, method: str) -> dict[str, Any]:
        """The next event ``method`` (one already received since the last wait counts)."""
        deadline = time.monotonic() + self.timeout
        try:
            while True:
                for k, ev in enumerate(self._events):
                    if ev["method"] == method:
                        del self._events[: k + 1]
                        return ev.get("params", {})
                self._receive(deadline)
        except TimeoutError:
            raise BrowserError(f"no {method} in {self.timeout:g} s") from None

    # -- what the tests use ------------------------------------------------------------------

    def load(self, path: str | Path) -> None:
        """Open a local file and wait for its load event."""
        self._events.clear()
        self.send("Page.navigate", {"url": Path(path).resolve().as_uri()})
        self.wait_event("Page.loadEventFired")

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression (a promise is awaited)."""
        r = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                           "awaitPromise": True})
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            raise BrowserError(f"evaluate: {d.get('exception', {}).get('description') or d.get('text')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str) -> Any:
        """Evaluate ``expression`` until it is truthy (every 0.1 s, at most ``timeout``); its value."""
        end = time.monotonic() + self.timeout
        while True:
            value = self.evaluate(expression)
            if value or time.monotonic() > end:
                return value
            time.sleep(0.1)

    def close(self) -> None:
        """Kill the browser and remove its profile (safe to call twice)."""
        if self._ws is not None:
            try:
                self._stack.close()
            except Exception:  # noqa: BLE001 - the browser is killed next anyway
                pass
            self._ws = None
        if hasattr(os, "killpg") and self._proc.returncode is None:  # not yet reaped: the group is ours
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        elif self._proc.poll() is None:
            self._proc.kill()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        self._log.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@functools.cache
def unavailable() -> str | None:
    """Why the browser tests cannot run here (one line), or None: Chromium and ``websockets`` are
    there, Chromium starts and evaluates on about:blank."""
    if chromium_path() is None:
        return "no Chromium (chromium on PATH or /usr/bin/chromium; Debian: apt-get install chromium)"
    try:
        import websockets.sync.client  # noqa: F401
    except ImportError:
        return "the websockets package is missing (pip install -e '.[test]')"
    try:
        with Browser(timeout=20.0) as b:
            if b.evaluate("1 + 1") != 2:
                return "Chromium started but did not evaluate 1 + 1"
    except (BrowserError, OSError) as exc:
        return f"Chromium cannot run here: {' '.join(str(exc).split())}"
    return None
