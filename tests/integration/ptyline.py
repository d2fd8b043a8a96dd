"""A serial cable between two processes: two pseudo-terminals whose master ends a thread joins
byte for byte.  Each process opens its end by name (``/dev/pts/N``) through the product's
``serial:`` link, as the stack opens ``/dev/serial0`` on a Raspberry Pi; what crosses can be
corrupted (line noise) or stopped (the cable pulled), and the far ends hung up.

Like a wire without flow control the line never holds a byte back: what the reading side's
buffer cannot take is lost (a UART's receive buffer overflowing), so a writer never waits on
a reader that has gone.  The baud rate's timing is the processes' own ``--baud`` emulation.
"""

from __future__ import annotations

import os
import select
import threading
import tty

import numpy as np


class PtyLine:
    """Two pseudo-terminal devices, :attr:`a` and :attr:`b`, joined like a cable."""

    def __init__(self, noise_every_s: float = 0.0, noise_bytes: int = 64, seed: int = 0) -> None:
        self._masters: list[int] = []
        self._slaves: list[int] = []  # held open, so that a process may close and reopen
        paths = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self._masters.append(master)
            self._slaves.append(slave)
            paths.append(os.ttyname(slave))
        self.a, self.b = paths
        self.noise_every_s = noise_every_s
        self.noise_bytes = noise_bytes
        self._rng = np.random.default_rng(seed)
        self.carried = [0, 0]  # bytes a -> b, b -> a
        self.lost = [0, 0]
        self.noise_bursts = 0
        self._pulled = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> PtyLine:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def pull(self) -> None:
        """The cable pulled: from now on nothing crosses, either way (the devices stay)."""
        self._pulled.set()

    def hang_up(self) -> None:
        """Both far ends gone (the relay's masters closed): each device reads as hung up."""
        self.close()

    def _run(self) -> None:
        import time

        # a cable carries bytes as they come: the relay asks for the real-time class the two
        # processes fly under (--rt-priority 10), so that it does not wait behind them
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (OSError, AttributeError):
            pass  # not permitted: the relay runs in the normal class
        next_noise = time.monotonic() + self.noise_every_s
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(self._masters, [], [], 0.05)
            except (OSError, ValueError):  # closed under us
                return
            for i, master in enumerate(self._masters):
                if master not in ready:
                    continue
                try:
                    data = os.read(master, 65536)
                except OSError:
                    continue
                if self._pulled.is_set():
                    continue
                if self.noise_every_s > 0 and time.monotonic() >= next_noise:
                    cut = int(self._rng.integers(0, len(data) + 1))
                    junk = self._rng.integers(0, 256, self.noise_bytes, dtype=np.uint8).tobytes()
                    data = data[:cut] + junk + data[cut:]
                    self.noise_bursts += 1
                    next_noise = time.monotonic() + self.noise_every_s
                self._forward(i, data)

    def _forward(self, i: int, data: bytes) -> None:
        other = self._masters[1 - i]
        try:
            n = os.write(other, data)
        except (BlockingIOError, OSError):
            n = 0
        self.carried[i] += n
        self.lost[i] += len(data) - n

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        for fd in self._masters + self._slaves:
            try:
                os.close(fd)
            except OSError:
                pass
        self._masters, self._slaves = [], []
