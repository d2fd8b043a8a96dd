"""A flight process's start-up as its parent times it: the timer stops while the child says
it compiles its kernels (a first run on a slow or busy machine is slower, not a failure), and
runs otherwise."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dynamics.kernels import COMPILED_EVENT, COMPILING_EVENT
from flightstack.runtime.two_process import _port_from


def _child(*steps: str) -> subprocess.Popen:
    """A process that prints JSON lines or sleeps, one step each ("sleep:S" or an event)."""
    code = ["import json, sys, time"]
    for step in steps:
        if step.startswith("sleep:"):
            code.append(f"time.sleep({float(step[6:])})")
        else:
            code.append(f"print({step!r}, file=sys.stderr, flush=True)")
    return subprocess.Popen(
        [sys.executable, "-c", "\n".join(code)], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip


LISTENING = json.dumps({"event": "listening", "local_port": 4242, "mocap_port": 4343})


def test_a_compile_longer_than_the_timer_is_waited_for():
    p = _child(
        json.dumps({"event": COMPILING_EVENT}), "sleep:1.5",
        json.dumps({"event": COMPILED_EVENT, "s": 1.5}), LISTENING,
    )  # fmt: skip
    try:
        assert _port_from(p, timeout_s=0.5) == (4242, 4343)
    finally:
        p.kill()
        p.communicate()


def test_the_timer_runs_again_after_the_compile_and_a_silent_child_fails():
    for steps in (
        ("sleep:3",),
        (json.dumps({"event": COMPILING_EVENT}), json.dumps({"event": COMPILED_EVENT}), "sleep:3"),
    ):
        p = _child(*steps, LISTENING)
        try:
            with pytest.raises(RuntimeError, match="neither reported its port nor exited in 1 s"):
                _port_from(p, timeout_s=1.0)
        finally:
            p.kill()
            p.communicate()


def test_a_child_that_exits_before_it_listens_says_why():
    p = _child("Traceback: no such URDF")
    with pytest.raises(RuntimeError, match=r"exit 0\) before it listened: Traceback: no such URDF"):
        _port_from(p, timeout_s=10.0)
    p.communicate()


def test_a_vehicle_that_fails_ends_the_wait_for_the_stack_with_its_words():
    from flightstack.runtime.two_process import _outlive

    off = _child("sleep:60")
    veh = subprocess.Popen(
        [sys.executable, "-c", "import sys; print('no such URDF', file=sys.stderr); sys.exit(3)"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        with pytest.raises(RuntimeError, match=r"the vehicle failed \(exit 3\): no such URDF"):
            _outlive(off, veh, timeout_s=30.0)
        assert off.wait(5) != 0  # the stack was stopped, not waited for
    finally:
        off.kill()
        veh.kill()


def test_the_stack_s_output_is_all_there_when_it_exits():
    from flightstack.runtime.two_process import _outlive

    off = subprocess.Popen(
        [sys.executable, "-c", "import sys\nfor i in range(6000): print('{\"event\": \"tick\"}', "
         "file=sys.stderr)"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    veh = _child("sleep:60")  # still flying: no reason to stop
    try:
        out, err = _outlive(off, veh, timeout_s=60.0)
        assert err.count('"tick"') == 6000 and out == ""  # > 64 kB: no pipe filled up
    finally:
        veh.kill()
        veh.communicate()
