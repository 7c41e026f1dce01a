"""One headless Chromium for many pages, driven over the DevTools protocol (stdlib only).

The browser is started with ``--remote-debugging-pipe``: it reads commands from its file
descriptor 3 and writes responses and events to its descriptor 4, each message one JSON text
ended by a NUL byte (the Chrome DevTools Protocol, CDP). A page is opened in a new target
(``Target.createTarget``, attached with ``flatten``: the page's commands carry its
``sessionId``), at a given viewport (``Emulation.setDeviceMetricsOverride``, as
``--window-size`` gave the old one-shot runs); what the page says on its console arrives as
events and is kept per page:

- ``Runtime.consoleAPICalled`` of type ``error`` or ``assert`` (``console.error``),
- ``Runtime.exceptionThrown`` (an uncaught exception or unhandled rejection),
- ``Log.entryAdded`` of level ``error`` (the browser's own: a failed load, a blocked request).

Every wait has a timeout, and a browser that exits (crash, kill) wakes every waiter with a
:class:`ChromiumError` naming its exit status and the end of its stderr: a test fails, it
never hangs. :meth:`Chromium.close` asks the browser to close (``Browser.close``), then kills
its process group (the browser was started in a session of its own).

Used by tests/test_report.py (``render``) through the session fixture ``chromium`` of
tests/conftest.py: one browser per pytest(-xdist) process.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

HEADLESS_SHELL = "/usr/lib/chromium/chromium-headless-shell"
"""Debian's ``chromium-headless-shell`` program itself: ``/usr/bin/chromium-headless-shell`` is a
shell script that runs it as its child (no ``exec``), so that the process started would not be
the browser (a kill of it would leave the browser running: tests/test_browser.py)."""

CHROMIUM = next((p for p in (HEADLESS_SHELL, shutil.which("chromium-headless-shell"),
                             shutil.which("chromium"), shutil.which("chromium-browser"))
                 if p and Path(p).exists()), "/usr/bin/chromium")
"""The Chromium program: Chromium's own headless build, Debian's ``chromium-headless-shell``
(the same Blink, V8 and SwiftShader WebGL as the browser, without the desktop browser's UI,
profile services and extensions; .ci/run installs it), else the full ``chromium``. The same
page costs the headless shell ~20 % less CPU (bench/browser_cpu.py; docs/testing.md)."""

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--remote-debugging-pipe",
         "--renderer-process-limit=1")
"""Chromium's flags: headless, no GPU, nothing from the network (every host name resolves to
nothing), no first-run or sync traffic, commands over the pipe; every page in one renderer
process (one V8 isolate: a script compiled for one page is V8's to reuse for the next,
tests/test_report.py ``PAGE_NAME``)."""


def _group_stats(group: int) -> list[list[str]]:
    """/proc/PID/stat of each process in process group ``group``, the fields after the
    command name (state, ppid, pgrp, …: proc(5), from field 3 on)."""
    stats = []
    for entry in Path("/proc").iterdir():
        try:
            stat = (entry / "stat").read_text()
        except (OSError, ValueError):
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[2]) == group:
            stats.append(fields)
    return stats


def alive_in_group(group: int) -> int:
    """How many processes of process group ``group`` still run (zombies not counted: the
    browser's helpers are left to init to reap)."""
    return sum(1 for fields in _group_stats(group) if fields[0] != "Z")


def group_cpu_seconds(group: int) -> float:
    """User + system CPU of the processes in process group ``group`` and of the children
    they reaped (utime, stime, cutime, cstime: proc(5) fields 14-17), in s."""
    ticks = os.sysconf("SC_CLK_TCK")
    return sum(sum(int(f) for f in fields[11:15]) for fields in _group_stats(group)) / ticks


class ChromiumError(RuntimeError):
    """The browser failed: it exited, refused a command, or did not answer in time."""


class Chromium:
    """A headless Chromium process and its DevTools pipe.

    Parameters
    ----------
    executable : str
        The Chromium program (:data:`CHROMIUM`).
    user_dir : Path
        An empty folder for the browser's profile; its stderr goes to ``user_dir/stderr.log``.
    timeout : float
        Seconds to wait for the browser's answer to one command (s).
    """

    def __init__(self, executable: str, user_dir: Path, timeout: float = 60.0) -> None:
        self.timeout = timeout
        self.user_dir = user_dir
        self.plotly_holder: Page | None = None
        """A page its user keeps open for the browser's life (tests/test_report.py)."""
        self._lock = threading.Condition()
        self._next_id = 0
        self._responses: dict[int, dict] = {}
        self._pages: dict[str, Page] = {}
        self._dead: str | None = None
        user_dir.mkdir(parents=True, exist_ok=True)
        self._stderr_path = user_dir / "stderr.log"
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        # the browser expects the pipe on its descriptors 3 (read) and 4 (write): the pipe's
        # ends arrive as the shell's stdin and stdout, which moves them to 3 and 4 and then
        # becomes the browser (exec), its stdin and stdout /dev/null
        script = 'exec "$@" 3<&0 4>&1 </dev/null >/dev/null'
        with open(self._stderr_path, "wb") as stderr:
            self.process = subprocess.Popen(
                ["/bin/sh", "-c", script, "sh", executable, *FLAGS,
                 f"--user-data-dir={user_dir}", "about:blank"],
                stdin=to_browser_r, stdout=from_browser_w, stderr=stderr,
                start_new_session=True)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._reader = threading.Thread(target=self._read, name="chromium-pipe", daemon=True)
        self._reader.start()
        try:
            self.version = self.call("Browser.getVersion")["product"]
        except ChromiumError:
            self.close()  # a browser that started but does not answer is not left running
            raise

    # -- the pipe ------------------------------------------------------------------------
    def _read(self) -> None:
        buffer = b""
        while True:
            try:
                chunk = os.read(self._from_browser, 1 << 20)
            except OSError:
                chunk = b""
            if not chunk:
                break
            buffer += chunk
            *messages, buffer = buffer.split(b"\0")
            for raw in messages:
                self._dispatch(json.loads(raw))
        status = self.process.wait()
        with self._lock:
            self._dead = f"Chromium exited (status {status}); its stderr ends: " \
                         f"{self._stderr_tail()}"
            self._lock.notify_all()

    def _dispatch(self, message: dict) -> None:
        with self._lock:
            if "id" in message:
                self._responses[message["id"]] = message
            else:
                page = self._pages.get(message.get("sessionId", ""))
                if page is not None:
                    page._event(message["method"], message.get("params", {}))
            self._lock.notify_all()

    def _stderr_tail(self) -> str:
        try:
            return self._stderr_path.read_text(encoding="utf-8", errors="replace")[-2000:]
        except OSError:
            return "(no stderr)"

    def _wait(self, ready, what: str, timeout: float):
        """``ready()`` once it is not None, under the lock; ChromiumError on exit or timeout."""
        found = None

        def done() -> bool:
            nonlocal found
            found = ready()
            return found is not None or self._dead is not None

        with self._lock:
            if not self._lock.wait_for(done, timeout):
                raise ChromiumError(f"Chromium did not {what} within {timeout:g} s")
            if found is None:
                raise ChromiumError(f"while waiting to {what}: {self._dead}")
            return found

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float | None = None) -> dict:
        """Send one command and return its result (ChromiumError if the browser refuses it)."""
        with self._lock:
            if self._dead:
                raise ChromiumError(f"{method}: {self._dead}")
            self._next_id += 1
            ident = self._next_id
        message = {"id": ident, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        data = json.dumps(message).encode() + b"\0"
        try:
            while data:
                data = data[os.write(self._to_browser, data):]
        except OSError as e:  # the browser is gone: its reader says why
            self._wait(lambda: None, f"take {method} ({e})", 5.0)
        response = self._wait(lambda: self._responses.pop(ident, None), f"answer {method}",
                              timeout or self.timeout)
        if "error" in response:
            raise ChromiumError(f"{method}: {response['error']}")
        return response.get("result", {})

    @property
    def alive(self) -> bool:
        return self._dead is None

    # -- pages ---------------------------------------------------------------------------
    def open(self, url: str, width: int, height: int, timeout: float = 180.0) -> Page:
        """``url`` loaded (its load event fired) in a new page of ``width`` × ``height`` CSS px
        (device scale 1), in real time."""
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"]
        page = Page(self, target, session)
        with self._lock:
            self._pages[session] = page
        for method in ("Runtime.enable", "Log.enable", "Page.enable"):
            page.call(method)
        page.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
        navigated = page.call("Page.navigate", {"url": url})
        if "errorText" in navigated:
            raise ChromiumError(f"{url}: {navigated['errorText']}")
        self._wait(lambda: True if "Page.loadEventFired" in page.events else None,
                   f"load {url}", timeout)
        return page

    def close(self) -> None:
        """Close the browser (Browser.close, then its process group is killed if need be)."""
        if self.alive:
            try:
                self.call("Browser.close", timeout=10.0)
            except ChromiumError:
                pass
        try:
            self.process.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            pass
        try:  # the browser's own helpers (zygote, GPU, renderers) share its process group
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait()
        for _ in range(1000):  # SIGKILL takes effect soon, not at once: 10 s at most
            if not alive_in_group(self.process.pid):
                break
            time.sleep(0.01)
        self._reader.join(timeout=10.0)
        for fd in (self._to_browser, self._from_browser):
            try:
                os.close(fd)
            except OSError:
                pass


class Page:
    """One page (target) of a :class:`Chromium`; ``console`` holds its console errors."""

    def __init__(self, browser: Chromium, target: str, session: str) -> None:
        self.browser = browser
        self.target = target
        self.session = session
        self.console: list[str] = []
        self.events: set[str] = set()

    def _event(self, method: str, params: dict) -> None:
        """Called by the browser's reader, under its lock."""
        self.events.add(method)
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = [a.get("value", a.get("description", a.get("type"))) for a in
                    params.get("args", [])]
            self.console.append(f"console.{params['type']}: " + " ".join(map(str, args)))
        elif method == "Runtime.exceptionThrown":
            d = params.get("exceptionDetails", {})
            text = d.get("exception", {}).get("description") or d.get("text", "")
            self.console.append(f"uncaught: {text} ({d.get('url', '')}:{d.get('lineNumber')})")
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            e = params["entry"]
            self.console.append(f"log {e.get('source')}: {e.get('text')} {e.get('url', '')}")

    def call(self, method: str, params: dict | None = None, timeout: float | None = None) -> dict:
        return self.browser.call(method, params, self.session, timeout)

    def evaluate(self, expression: str, timeout: float = 180.0) -> Any:
        """The value of a JavaScript expression in the page; a promise is awaited (an
        exception in it is a ChromiumError)."""
        result = self.call("Runtime.evaluate", {"expression": expression, "awaitPromise": True,
                                                "returnByValue": True}, timeout)
        if "exceptionDetails" in result:
            d = result["exceptionDetails"]
            raise ChromiumError(d.get("exception", {}).get("description") or d.get("text"))
        return result["result"].get("value")

    def wait_for_element(self, element_id: str, timeout: float = 180.0) -> str:
        """The text of the element ``element_id`` once the page has it (polled in the page
        every 20 ms)."""
        return self.evaluate(
            "new Promise(function (done) { (function look() {"
            f" var e = document.getElementById({json.dumps(element_id)});"
            " if (e) done(e.textContent); else setTimeout(look, 20); })(); })", timeout)

    def screenshot(self, path: Path) -> None:
        """The viewport as a PNG file."""
        shot = self.call("Page.captureScreenshot", {"format": "png"})
        path.write_bytes(base64.b64decode(shot["data"]))

    def print_pdf(self, timeout: float = 300.0) -> bytes:
        """The page printed to PDF as the browser's print does (``Page.printToPDF``: print
        media, the page's own ``@page`` size and margin boxes, backgrounds), as bytes."""
        printed = self.call("Page.printToPDF", {"printBackground": True,
                                                "preferCSSPageSize": True}, timeout)
        return base64.b64decode(printed["data"])

    def close(self) -> None:
        self.browser.call("Target.closeTarget", {"targetId": self.target})
        with self.browser._lock:
            self.browser._pages.pop(self.session, None)
