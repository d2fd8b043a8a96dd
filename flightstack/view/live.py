"""The live view of a running flight: meshcat's viewer in a browser, fed at ~30 Hz.

Three processes, so the control loop never waits on the view: the flight writes its latest
sample into a small shared-memory block (:meth:`LiveView.publish`, a few microseconds, no
lock: a torn sample is at worst one frame of a wrong pose), a *feeder* process
(``python -m flightstack.view.live``) reads the block
at ~30 Hz and sends meshcat commands over ZeroMQ, and meshcat's server
(:mod:`flightstack.view.live_server`, bound to 127.0.0.1 only) serves the viewer page and
forwards the commands to every open browser.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

VIEW_HZ = 30.0
TRAIL_EVERY_S = 0.5  # the flown path is redrawn this often
HEADER = 9  # seq, t, p (3), q (4)


class LiveViewError(RuntimeError):
    """The live view could not start (its server did not come up)."""


def _start_server(timeout_s: float = 20.0) -> tuple[subprocess.Popen, str, str]:
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "flightstack.view.live_server"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    assert proc.stdout is not None
    urls: dict[str, str] = {}
    deadline = time.monotonic() + timeout_s
    while len(urls) < 2 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        key, _, value = line.strip().partition("=")
        if key in ("zmq_url", "web_url"):
            urls[key] = value
    if len(urls) < 2:
        proc.kill()
        raise LiveViewError("the live view's server (meshcat) did not start")
    return proc, urls["zmq_url"], urls["web_url"]


def _feed(zmq_url: str, urdf: str, p_ref: Vec | None, block: Vec, n_rotors: int) -> None:
    """The feeder process: the static scene once, then the latest sample at ``VIEW_HZ``."""
    import meshcat

    from dynamics.vehicle import load_vehicle
    from flightstack.view.scene import (
        body_pose,
        camera,
        draw_path,
        draw_vehicle,
        rotor_scales,
    )

    vehicle = load_vehicle(urdf)
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors])
    vis = meshcat.Visualizer(zmq_url=zmq_url)
    draw_vehicle(vis, vehicle, Path(urdf))
    draw_path(vis, "reference", p_ref)
    camera(vis, p_ref if p_ref is not None else np.array([[2.0, 2.0, 2.0]]))
    last_seq, trail, last_trail = -1.0, [], -1e9
    period = 1.0 / VIEW_HZ
    while True:
        t0 = time.monotonic()
        sample = block.copy()
        seq = sample[0]
        if seq != last_seq:
            last_seq = seq
            p, q = sample[2:5], sample[5:9]
            vis["hr01"].set_transform(body_pose(p, q))
            if n_rotors:
                lengths, bound = rotor_scales(sample[HEADER : HEADER + n_rotors], u_max)
                for i in range(n_rotors):
                    vis[f"hr01/thrust/{i}"].set_property("scale", [1.0, lengths[i], 1.0])
                    s = 1.0 if bound[i] else 1e-4
                    vis[f"hr01/saturated/{i}"].set_property("scale", [s, s, s])
            if t0 - last_trail >= TRAIL_EVERY_S:
                trail.append(p.copy())
                trail = trail[-4000:]
                draw_path(vis, "flown", np.array(trail))
                last_trail = t0
        time.sleep(max(0.0, period - (time.monotonic() - t0)))


class LiveView:
    """Serve a running flight on 127.0.0.1 (``url``); :meth:`publish` every cycle."""

    def __init__(self, urdf: str | Path, n_rotors: int, p_ref: Vec | None = None) -> None:
        self.server, self.zmq_url, self.url = _start_server()
        self._n = n_rotors
        self._shm = shared_memory.SharedMemory(create=True, size=8 * (HEADER + n_rotors))
        self._view: Vec = np.ndarray((HEADER + n_rotors,), dtype=np.float64, buffer=self._shm.buf)
        self._view[:] = 0.0
        self._view[5] = 1.0  # identity attitude until the first sample
        self._seq = 0
        self._tmp = tempfile.TemporaryDirectory(prefix="hr01-view-")
        args = [
            sys.executable, "-m", "flightstack.view.live", "--zmq-url", self.zmq_url,
            "--urdf", str(urdf), "--shm", self._shm.name, "--n-rotors", str(n_rotors),
        ]  # fmt: skip
        if p_ref is not None:
            ref = Path(self._tmp.name) / "reference.npy"
            np.save(ref, np.asarray(p_ref, dtype=float))
            args += ["--reference", str(ref)]
        self.feeder = subprocess.Popen(
            args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )

    def publish(self, t_s: float, p_W: Vec, q_WB: Vec, u_hz2: Vec | None = None) -> None:
        """The latest sample (called from the control loop: a copy into shared memory)."""
        v = self._view
        v[1] = t_s
        v[2:5] = p_W
        v[5:9] = q_WB
        if u_hz2 is not None and self._n:
            v[HEADER:] = u_hz2
        self._seq += 1
        v[0] = self._seq

    def close(self) -> None:
        for proc in (self.feeder, self.server):
            proc.kill()
            proc.wait(timeout=5.0)
        del self._view
        self._shm.close()
        try:
            self._shm.unlink()
        except FileNotFoundError:  # already gone
            pass
        self._tmp.cleanup()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    """The feeder: ``python -m flightstack.view.live --zmq-url URL --urdf F --shm NAME ...``."""
    import argparse

    p = argparse.ArgumentParser(description="feed a live view from a flight's shared sample")
    p.add_argument("--zmq-url", required=True)
    p.add_argument("--urdf", required=True)
    p.add_argument("--shm", required=True)
    p.add_argument("--n-rotors", type=int, required=True)
    p.add_argument("--reference", default=None)
    args = p.parse_args(argv)
    shm = shared_memory.SharedMemory(name=args.shm)
    # the flight's process owns the block: this one's resource tracker must not remove it
    from multiprocessing import resource_tracker

    resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    block: Vec = np.ndarray((HEADER + args.n_rotors,), dtype=np.float64, buffer=shm.buf)
    p_ref = np.load(args.reference) if args.reference else None
    try:
        _feed(args.zmq_url, args.urdf, p_ref, block, args.n_rotors)
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
