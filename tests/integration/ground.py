"""Third-party MAVLink clients driven from tests: MAVProxy (a ground station, system 255)."""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

from tests.integration.procs import Proc, _default_sigint


class MavProxy:
    """A real ``mavproxy.py`` process on ``udpin:127.0.0.1:PORT``, fed commands on stdin.

    MAVProxy reads commands from a pipe as from a terminal; each printed line is kept, and
    :meth:`expect` waits for one containing a text.
    """

    def __init__(self, port: int, cwd: Path) -> None:
        script = Path(sys.executable).with_name("mavproxy.py")
        self.popen = subprocess.Popen(
            [
                sys.executable,
                str(script),
                "--master",
                f"udpin:127.0.0.1:{port}",
                "--source-system",
                "255",
                "--logfile",
                str(cwd / "mavproxy.tlog"),
                "--state-basedir",
                str(cwd),
            ],
            cwd=cwd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            preexec_fn=_default_sigint,
        )
        self.lines: list[str] = []
        self.beside: list[Proc] = []  # processes whose output a failed expectation shows too
        self._new: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line)
            self._new.put(line)

    def send(self, command: str) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(command + "\n")
        self.popen.stdin.flush()

    def expect(self, text: str, timeout_s: float = 20.0, since: int = 0) -> str:
        """The first line (from index ``since``) containing ``text``; fails with the output."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.lines[since:]:
                if text in line:
                    return line
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"MAVProxy never printed {text!r} in {timeout_s} s; its output:\n"
                    + "".join(self.lines[-60:])
                    + "".join(
                        f"\n{p.args[0]} (exit {p.popen.poll()}), its stderr:\n"
                        + "".join(p.err)[-3000:]
                        for p in self.beside
                    )
                )
            try:
                self._new.get(timeout=0.1)
            except queue.Empty:
                pass

    def command(self, command: str, text: str, timeout_s: float = 20.0) -> str:
        """Send ``command`` and wait for ``text`` among the lines printed after it."""
        mark = len(self.lines)
        self.send(command)
        return self.expect(text, timeout_s, since=mark)

    def close(self) -> None:
        if self.popen.poll() is None:
            try:
                self.send("exit")
                self.popen.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self.popen.kill()
                self.popen.wait(timeout=5)
