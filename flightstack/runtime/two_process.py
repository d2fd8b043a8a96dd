"""The two-process flight: the simulated vehicle and the offboard stack as real processes.

The offboard stack listens on an ephemeral UDP port of 127.0.0.1; the vehicle (lockstep,
physics mode) sends to it.  Used by ``flightstack demo`` and by the campaign's physics-based
runs; :func:`read_run_csv` reads the ``offboard.csv`` either writes.

Each process is ``flightstack offboard ...`` / ``flightstack vehicle ...``, started one of two
ways: ``exec`` (a new interpreter, ``python -m flightstack``: ~0.5 s of imports and ~0.3 s of
kernel-cache loading each) or ``fork`` (a copy of the calling process, which has imported the
modules and loaded the kernels once, running the same command-line entry point; POSIX only,
and only from a process with no other threads that matter: the campaign's pool workers).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np


def read_run_csv(path: Path) -> SimpleNamespace:
    """The columns of a run CSV (``RunResult.write_csv``) as arrays."""
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {name: data[:, i] for i, name in enumerate(header)}

    def stack(names: list[str]) -> np.ndarray:
        return np.column_stack([col[n] for n in names])

    return SimpleNamespace(
        t_s=col["t_s"],
        p_W=stack(["p_x_m", "p_y_m", "p_z_m"]),
        q_WB=stack(["q_w", "q_x", "q_y", "q_z"]),
        p_r=stack(["p_ref_x_m", "p_ref_y_m", "p_ref_z_m"]),
        q_r=stack(["q_ref_w", "q_ref_x", "q_ref_y", "q_ref_z"]),
        u_hz2=stack(
            sorted(
                (c for c in header if c.startswith("u") and c.endswith("_hz2")),
                key=lambda c: int(c[1:-4]),
            )
        ),
    )


START_METHODS = ("exec", "fork")


def _start(
    args: list[str], stdin: int | None = None, how: str = "exec", python: Sequence[str] = ()
) -> Any:
    if how == "fork":
        return _Forked(args, stdin == subprocess.PIPE)
    return subprocess.Popen(
        [*(python or [sys.executable]), "-m", "flightstack", *args],
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


# the command line's entry point, ``main(argv) -> exit code``: registered by flightstack.cli
# when it is imported (this layer does not import the command line above it)
_ENTRY: list[Callable[[list[str]], int]] = []


def register_entry(main: Callable[[list[str]], int]) -> None:
    """Make ``main`` the entry point that forked copies run (:mod:`flightstack.cli` does)."""
    _ENTRY[:] = [main]


def prepare_fork() -> bool:
    """Whether ``start="fork"`` can run here (POSIX, and the command line's entry point
    registered: :mod:`flightstack.cli` imported); if so, import what both processes run and
    load their kernels in this process, once, so that the forked copies fly at once."""
    if not (_ENTRY and hasattr(os, "fork")):
        return False
    import flightstack.runtime.offboard  # noqa: F401
    import mavlink_bridge.vehicle  # noqa: F401
    from flightstack.control.kernels import warm_up as law_kernels
    from mavlink_bridge.px4.kernels import warm_up as px4_kernels

    px4_kernels()
    law_kernels()
    return True


class _Forked:
    """``flightstack ARGS`` in a forked copy of this process, with the part of
    :class:`subprocess.Popen`'s interface :func:`mavlink_flight` uses (text pipes for stdout
    and stderr, optionally stdin)."""

    def __init__(self, args: list[str], stdin: bool) -> None:
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        in_r, in_w = os.pipe() if stdin else (os.open(os.devnull, os.O_RDONLY), -1)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the copy: its stdio on the pipes, the command line, exit
            code = 1
            try:
                for fd, target in ((in_r, 0), (out_w, 1), (err_w, 2)):
                    os.dup2(fd, target)
                for fd in (in_r, in_w, out_r, out_w, err_r, err_w):
                    if fd > 2:
                        os.close(fd)
                # fresh stdio objects on the pipes (a pool worker's sys.stdin is not fd 0)
                sys.stdin = open(0, closefd=False)  # noqa: SIM115
                sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115
                sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
                signal.signal(signal.SIGINT, signal.default_int_handler)
                code = _ENTRY[0](args)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 1
            except BaseException:  # noqa: BLE001 - reported on the copy's stderr
                traceback.print_exc()
            finally:
                try:
                    sys.stdout.flush()
                    sys.stderr.flush()
                finally:
                    os._exit(code)
        os.close(out_w)
        os.close(err_w)
        os.close(in_r)
        self.pid = pid
        self.args = args
        self.returncode: int | None = None
        self.stdout = os.fdopen(out_r, "r")
        self.stderr = os.fdopen(err_r, "r")
        self.stdin = os.fdopen(in_w, "w") if stdin else None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if timeout is not None:
            end = time.monotonic() + timeout
            while self.poll() is None:
                if time.monotonic() > end:
                    raise subprocess.TimeoutExpired(self.args, timeout)
                time.sleep(0.005)
        if self.returncode is None:
            _, status = os.waitpid(self.pid, 0)
            self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def _signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self._signal(signal.SIGKILL)

    def terminate(self) -> None:
        self._signal(signal.SIGTERM)

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        if self.stdin is not None and not self.stdin.closed:
            self.stdin.close()
        got: dict[str, str] = {}

        def drain(name: str) -> None:
            got[name] = getattr(self, name).read()

        readers = [
            threading.Thread(target=drain, args=(n,), daemon=True) for n in ("stdout", "stderr")
        ]
        for t in readers:
            t.start()
        end = None if timeout is None else time.monotonic() + timeout
        for t in readers:
            t.join(None if end is None else max(0.0, end - time.monotonic()))
            if t.is_alive():
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        self.wait()
        self.stdout.close()
        self.stderr.close()
        return got["stdout"], got["stderr"]


# how long a flight process may take from its start (imports, its URDF) to opening its link,
# kernel compilation excluded: that is waited for as long as it takes, up to COMPILE_LIMIT_S
START_TIMEOUT_S = 30.0
COMPILE_LIMIT_S = 1800.0


def _port_from(proc: Any, timeout_s: float = START_TIMEOUT_S) -> tuple[int, int | None]:
    """The stack's ports from its ``listening`` event.  Its stderr is read by a thread (a
    blocking read never outlives the timer), and the timer stops while the stack says it is
    compiling its kernels (a first run: a slow or busy machine waits longer, nothing fails)."""
    from dynamics.kernels import COMPILED_EVENT, COMPILING_EVENT

    assert proc.stderr is not None
    lines: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        for line in iter(proc.stderr.readline, ""):
            lines.put(line)
            if '"listening"' in line:
                return  # the rest is communicate()'s
        lines.put(None)  # its stderr closed: it is exiting

    threading.Thread(target=read, daemon=True).start()
    said: list[str] = []
    deadline, compiling_since = time.monotonic() + timeout_s, None
    while True:
        now = time.monotonic()
        end = deadline if compiling_since is None else compiling_since + COMPILE_LIMIT_S
        try:
            line = lines.get(timeout=max(0.0, end - now))
        except queue.Empty:
            what = "compiled its kernels" if compiling_since is not None else "reported its port"
            limit = COMPILE_LIMIT_S if compiling_since is not None else timeout_s
            raise RuntimeError(
                f"the offboard stack neither {what} nor exited in {limit:.0f} s; it said: "
                f"{''.join(said).strip()[-500:]}"
            ) from None
        if line is None:
            break
        said.append(line)
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            continue
        event = obj.get("event") if isinstance(obj, dict) else None
        if event == COMPILING_EVENT:
            compiling_since = time.monotonic()
            print("flightstack: the offboard stack compiles its kernels (first run on this "
                  "machine); waiting for it", file=sys.stderr, flush=True)
        elif event == COMPILED_EVENT and compiling_since is not None:
            compiling_since, deadline = None, time.monotonic() + timeout_s
        elif event == "listening":
            return int(obj["local_port"]), obj.get("mocap_port")
    try:
        code = proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        raise RuntimeError("the offboard stack closed its stderr but did not exit") from None
    raise RuntimeError(
        f"the offboard stack failed (exit {code}) before it listened: {''.join(said).strip()[-500:]}"
    )


def _outlive(off: Any, veh: Any, timeout_s: float) -> tuple[str, str]:
    """The stack's (stdout, stderr) once it has exited, as ``communicate`` gives them; a
    vehicle that exits first with an error ends the wait (the stack waits for its heartbeat
    as long as the vehicle's first compile may take) and is reported with its own words."""
    got: dict[str, str] = {}

    def drain(name: str) -> None:
        got[name] = getattr(off, name).read()

    readers = [threading.Thread(target=drain, args=(n,), daemon=True) for n in ("stdout", "stderr")]
    for t in readers:
        t.start()
    end = time.monotonic() + timeout_s
    while any(t.is_alive() for t in readers):
        if time.monotonic() > end:
            raise subprocess.TimeoutExpired(off.args, timeout_s)
        code = veh.poll()
        if code not in (None, 0):
            off.kill()
            try:
                _, said = veh.communicate(timeout=10)
            except (subprocess.TimeoutExpired, ValueError, OSError):
                said = ""
            raise RuntimeError(f"the vehicle failed (exit {code}): {(said or '').strip()[-500:]}")
        for t in readers:
            t.join(0.05)
    off.wait()
    return got["stdout"], got["stderr"]


LOCKSTEP_ODOMETRY_TIMEOUT_S = 5.0
LOCKSTEP_SPIN_WAIT_MS = 2.0
LOCKSTEP_PRESTREAM_S = 0.3  # long enough to measure the ODOMETRY rate (30 samples at 100 Hz)
_LOCKSTEP_STACK = (
    # lockstep: vehicle time waits for the stack, so a wall-clock gap (a loaded machine not
    # running the vehicle for a moment) is not stale odometry
    "--odometry-timeout-s",
    str(LOCKSTEP_ODOMETRY_TIMEOUT_S),
    # the two processes take turns: poll for the next sample before blocking
    "--spin-wait-ms",
    str(LOCKSTEP_SPIN_WAIT_MS),
    # the simulated vehicle, like PX4's commander, asks for one recent setpoint
    "--prestream-s",
    str(LOCKSTEP_PRESTREAM_S),
)


def mavlink_flight(
    out: Path,
    controller: str = "hc",
    task: str = "nt03",
    gains: str = "physics",
    rate_hz: float = 100.0,
    duration_s: float | None = None,
    reference_derivatives: str = "exact",
    timeout_s: float = 600.0,
    setpoint: str = "motors",
    actuator_protection: bool = True,
    start: str = "exec",
    stack_python: Sequence[str] = (),
    stack_log: Path | None = None,
    odometry: str = "estimate",
    state: str = "px4",
    vehicle_args: Sequence[str] = (),
    lockstep: bool = True,
    stack_args: Sequence[str] = (),
) -> tuple[dict, list[dict], float]:
    """Fly ``task`` with the offboard stack and the lockstep vehicle as two processes.

    ``setpoint``: ``motors`` (HIL_ACTUATOR_CONTROLS) or ``attitude`` (SET_ATTITUDE_TARGET
    through the vehicle's emulation of PX4's inner loop).

    ``start``: ``exec`` or ``fork`` (module docstring; :func:`prepare_fork` once first).

    ``stack_python``: the command that runs the offboard stack's Python (default: this one),
    for a stack elsewhere (``bench/pi_check.py``: inside an arm64 userland, through chroot);
    ``stack_log``: its log folder as that Python sees it (default ``out``).

    ``odometry``: what the vehicle's ODOMETRY carries, ``estimate`` (PX4's estimator stand-in
    on the IMU and the forwarded motion capture; the motion-capture system then sends to the
    stack, which forwards it) or ``truth`` (ground truth, no motion capture: the thesis'
    Gazebo setting); ``state``: what the controller flies on (``px4`` or ``mocap``);
    ``vehicle_args``, ``stack_args``: more options of ``flightstack vehicle`` and ``offboard``;
    ``lockstep`` False: the
    vehicle runs on the wall clock (the stack with its real-time defaults).

    Returns the offboard's JSON result, the vehicle's events and the wall time.  The offboard
    listens on an ephemeral port of 127.0.0.1; logs go to ``out``.
    """
    if state == "mocap" and odometry != "estimate":
        raise ValueError("state mocap needs the motion capture, which runs with odometry estimate")
    if start not in START_METHODS:
        raise ValueError(f"start must be one of {START_METHODS}, got {start!r}")
    if start == "fork" and stack_python:
        raise ValueError("stack_python starts the stack as a new process: use start='exec'")
    if start == "fork" and not _ENTRY:
        raise ValueError(
            "start='fork' runs the command line's entry point in the copies: import "
            "flightstack.cli first (it registers it), or use start='exec'"
        )
    out.mkdir(parents=True, exist_ok=True)
    extra = [] if duration_s is None else ["--duration-s", str(duration_s)]
    off = _start(
        [
            "offboard",
            "--link",
            "udp:127.0.0.1:0",
            "--controller",
            controller,
            "--task",
            task,
            "--gains",
            gains,
            "--rate-hz",
            str(rate_hz),
            "--log",
            str(stack_log or out),
            "--json",
            "--reference-derivatives",
            reference_derivatives,
            "--setpoint",
            setpoint,
            "--actuator-protection",
            "on" if actuator_protection else "off",
            *(_LOCKSTEP_STACK if lockstep else ()),
            "--mocap",
            "udp:127.0.0.1:0" if odometry == "estimate" else "none",
            "--state",
            state,
            # the vehicle starts beside the stack: its heartbeat comes once its kernels are
            # loaded, or compiled on a first run (a vehicle that fails is seen by _outlive)
            "--heartbeat-timeout-s",
            str(COMPILE_LIMIT_S),
            *extra,
            *stack_args,
        ],
        how=start,
        python=stack_python,
    )
    veh = None
    t0 = time.perf_counter()
    try:
        # both processes start at once (each takes ~0.4 s to import and load): the vehicle
        # reads the stack's port from its stdin when it is ready to open its link
        veh = _start(
            [
                "vehicle",
                "--link",
                "udpout:127.0.0.1:14550",
                "--link-port-from-stdin",
                *(("--lockstep",) if lockstep else ()),
                "--rate-hz",
                str(rate_hz),
                "--exit-when-landed",
                "--tlog",
                str(out / "vehicle.tlog"),
                "--odometry",
                odometry,
                "--mocap",
                "udpout:127.0.0.1:14600" if odometry == "estimate" else "none",
                *vehicle_args,
            ],
            stdin=subprocess.PIPE,
            how=start,
        )
        port, mocap_port = _port_from(off)
        assert veh.stdin is not None
        try:
            veh.stdin.write(f"{port} {mocap_port}\n" if mocap_port else f"{port}\n")
            veh.stdin.flush()  # left open: communicate() closes it
        except BrokenPipeError:
            veh.wait()
            raise RuntimeError(
                f"the vehicle exited (exit {veh.returncode}) before it opened its link: "
                f"{veh.stderr.read().strip()[-500:]}"
            ) from None
        stdout, stderr = _outlive(off, veh, timeout_s)
        wall = time.perf_counter() - t0
        try:
            veh_out, _ = veh.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            veh.terminate()
            veh_out, _ = veh.communicate()
    finally:
        for proc in (off, veh):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    if off.returncode != 0:
        raise RuntimeError(
            f"the offboard stack failed (exit {off.returncode}): {stderr.strip()[-500:]}"
        )
    result = json.loads(stdout.strip().splitlines()[-1])
    events = [json.loads(x) for x in veh_out.splitlines() if x.startswith("{")]
    return result, events, wall
