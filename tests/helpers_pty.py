"""A child process on a real pseudo-terminal, read as a person reads the screen (pexpect)."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pexpect

ROOT = Path(__file__).resolve().parents[1]
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Za-z0-9]|\r")


def _as_a_shell_starts_a_job() -> None:
    """In the child before exec: the default dispositions a shell gives a foreground job. An
    ignored signal is inherited through exec, and Python installs no KeyboardInterrupt for a
    SIGINT it finds ignored: a test process that ignores SIGINT (a test before it in the same
    xdist worker, or a parent that did) would otherwise make the terminal's ^C do nothing."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_DFL)


class Terminal:
    """A child process on a pty; :meth:`wait_for` reads until a text shows on its screen."""

    def __init__(self, args: list[str]) -> None:
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES", "NO_COLOR")}
        env.update(TERM="xterm-256color", PYTHONPATH=str(ROOT))
        self.child = pexpect.spawn(sys.executable, ["-m", "app.cli", *args], cwd=str(ROOT),
                                   env=env, encoding="utf-8", dimensions=(40, 120),
                                   timeout=60, preexec_fn=_as_a_shell_starts_a_job)
        self.seen = ""  # everything shown so far, escape sequences removed

    def _read(self) -> None:
        self.seen += ANSI.sub("", self.child.before or "") + ANSI.sub(
            "", self.child.after if isinstance(self.child.after, str) else "")

    def wait_for(self, text: str) -> str:
        """Read until ``text`` (a regular expression) is on the screen; the text up to it."""
        mark = len(self.seen)
        while not re.search(text, self.seen[mark:]):
            try:
                self.child.expect(r".+", timeout=20)
            except pexpect.EOF:
                self._read()
                if re.search(text, self.seen[mark:]):
                    break
                raise AssertionError(f"the run ended before {text!r}; screen: {self.seen}") \
                    from None
            except pexpect.TIMEOUT:
                raise AssertionError(f"no {text!r} on the screen: {self.seen}") from None
            self._read()
        return self.seen[mark:]

    def quiet(self, text: str, seconds: float = 1.0) -> bool:
        """True if ``text`` does not show within ``seconds`` (the program waits for an answer)."""
        mark = len(self.seen)
        try:
            while True:
                self.child.expect(r".+", timeout=seconds)
                self._read()
                if re.search(text, self.seen[mark:]):
                    return False
        except pexpect.TIMEOUT:
            return True

    def answer(self, line: str) -> None:
        self.child.send(line + "\r")

    def abort_run(self) -> int:
        """Answer ``q`` (abort) and wait for ``volmap run`` to say so; its exit status."""
        self.answer("q")
        self.wait_for(r"volmap run: aborted")
        return self.exit_status()

    def exit_status(self) -> int:
        try:
            self.child.expect(pexpect.EOF, timeout=60)
        except pexpect.EOF:
            pass
        self._read()
        self.child.close()
        return self.child.exitstatus

    def close(self) -> None:
        if self.child.isalive():
            self.child.kill(9)  # this child only, by its pid
        self.child.close(force=True)
