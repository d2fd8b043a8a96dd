"""Two processes taking turns over UDP (what lockstep is), waiting three ways, one run.

Each side does ~90 µs of NumPy work per turn, then sends a datagram to the other and waits for
the answer: with ``select`` (it falls asleep), by a pure busy poll, or by
:func:`mavlink_bridge.link.wait_any` (polls, yielding the CPU, then blocks).  One pair alone,
then two pairs at once (four processes on a 2-core machine: the campaign's case).  Prints the
median time per turn of each pair.

Run: ``.venv/bin/python bench/bench_turns.py [--turns 3000]``
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import time

import numpy as np

from mavlink_bridge.link import wait_any

SPIN_S = 0.002


def _work() -> None:
    x = np.arange(6.0)
    for _ in range(20):
        np.all(np.isfinite(x))
        np.clip(x, 0.0, 1.0)


def _wait(s: socket.socket, mode: str) -> None:
    if mode == "select":
        select.select([s], [], [], 5.0)
    elif mode == "busy poll":
        while not select.select([s], [], [], 0.0)[0]:
            pass
    else:
        wait_any([s], 5.0, SPIN_S)


def _pair(mode: str, turns: int) -> float:
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    if os.fork() == 0:
        for _ in range(turns):
            _wait(b, mode)
            data, _ = b.recvfrom(2048)
            _work()
            b.sendto(data, a.getsockname())
        os._exit(0)
    msg = bytes(250)
    t0 = time.perf_counter()
    for _ in range(turns):
        _work()
        a.sendto(msg, b.getsockname())
        _wait(a, mode)
        a.recvfrom(2048)
    os.wait()
    return (time.perf_counter() - t0) / turns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turns", type=int, default=3000)
    args = parser.parse_args()
    t0 = time.perf_counter()
    for _ in range(args.turns):
        _work()
    print(f"work alone: {(time.perf_counter() - t0) / args.turns * 1e6:.0f} µs per side per turn")
    print("| wait | one pair | two pairs at once |\n|---|---|---|")
    for mode in ("select", "busy poll", "wait_any (poll + yield, then block)"):
        alone = _pair(mode, args.turns)
        r, w = os.pipe()
        for _ in range(2):
            if os.fork() == 0:
                os.write(w, f"{_pair(mode, args.turns) * 1e6:.0f} ".encode())
                os._exit(0)
        for _ in range(2):
            os.wait()
        both = os.read(r, 100).decode().split()
        print(f"| {mode} | {alone * 1e6:.0f} µs | {' / '.join(both)} µs |", flush=True)


if __name__ == "__main__":
    main()
