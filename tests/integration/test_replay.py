"""3-D replay and live view, checked in a real headless browser (Debian's chromium, software
WebGL) with the network off."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from flightstack.runtime.two_process import mavlink_flight
from flightstack.view import read_flight

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None and not sys.platform.startswith("linux"),
    reason="the browser tests run where make test installs chromium (Linux)",
)


def browser() -> str:
    assert CHROMIUM, "chromium is missing: `make test` installs it (apt-get install chromium)"
    return CHROMIUM


def screenshot(url: str, out: Path, offline: bool = True, size=(800, 520)) -> np.ndarray:
    """A PNG of ``url`` after 4 s of virtual time, in a network namespace of its own when
    ``offline`` (no network at all: a page that fetched anything would not draw)."""
    from PIL import Image

    cmd = [
        browser(),
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        f"--window-size={size[0]},{size[1]}",
        "--virtual-time-budget=4000",
        f"--screenshot={out}",
        url,
    ]
    if offline:
        cmd = ["unshare", "-n", *cmd]
    subprocess.run(cmd, capture_output=True, timeout=120, check=True)
    return np.asarray(Image.open(out).convert("RGB"), dtype=np.int16)


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).sum(axis=2) > 30


@pytest.fixture(scope="module")
def nt03_csv(tmp_path_factory) -> Path:
    """8 s of NT03 (the climb) flown in process, as `flightstack sim --csv` writes it."""
    path = tmp_path_factory.mktemp("replay") / "nt03.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "sim", "--task", "nt03", "--duration-s", "8",
         "--csv", str(path), "--replay", str(path.with_suffix(".html"))],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return path


# the browser is heavy (software WebGL on every core): these tests run in the second pass, alone,
# so that they do not starve the other tests' wall-clock loops
@pytest.mark.realtime
@pytest.mark.alone
def test_replay_draws_the_vehicle_and_moves_it_with_the_network_off(nt03_csv, tmp_path):
    html = nt03_csv.with_suffix(".html")  # written by sim --replay
    text = html.read_text()
    # self-contained: no script, style or font is loaded from anywhere
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=", text)
    assert "@import" not in text and "fonts.googleapis" not in text
    url = html.as_uri()
    empty = screenshot(url + "#t=2&bare&empty", tmp_path / "empty.png")
    early = screenshot(url + "#t=2&bare", tmp_path / "early.png")
    late = screenshot(url + "#t=6&bare", tmp_path / "late.png")
    # the vehicle is drawn: pixels differ from the same scene without it
    m_early, m_late = _changed(early, empty), _changed(late, empty)
    assert m_early.sum() > 300 and m_late.sum() > 300, (m_early.sum(), m_late.sum())
    # and it moved: climbing from z = 0.3 m (t = 2 s) to 2 m (t = 6 s), so up on the screen
    c_early = np.argwhere(m_early).mean(axis=0)
    c_late = np.argwhere(m_late).mean(axis=0)
    assert c_early[0] - c_late[0] > 15, (c_early, c_late)


@pytest.mark.realtime
@pytest.mark.alone
def test_replay_marks_the_failed_rotor_from_its_failure_on(tmp_path):
    csv = tmp_path / "fail.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "sim", "--task", "nt01", "--duration-s", "3",
         "--rotor-failure", "3@1.5", "--csv", str(csv)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode in (0, 1), proc.stderr
    # the same flight told nothing of the failure: its columns dropped
    lines = csv.read_text().splitlines()
    keep = [i for i, c in enumerate(lines[0].split(",")) if not c.endswith("_failed")]
    blind = tmp_path / "blind.csv"
    blind.write_text("\n".join(",".join(row.split(",")[i] for i in keep) for row in lines) + "\n")
    shots = {}
    for run in (csv, blind):
        html = run.with_suffix(".html")
        rc = subprocess.run(
            [sys.executable, "-m", "flightstack", "replay", str(run), "--out", str(html)],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert rc.returncode == 0, rc.stderr
        for t in (1.0, 2.5):
            shots[run.stem, t] = screenshot(f"{html.as_uri()}#t={t}&bare", tmp_path / "s.png")
    before = _changed(shots["fail", 1.0], shots["blind", 1.0]).sum()
    after = _changed(shots["fail", 2.5], shots["blind", 2.5]).sum()
    print(f"failed-rotor marker: {before} pixels differ before the failure, {after} after")
    assert before == 0 and after > 100, (before, after)


def test_replay_of_the_stack_tlog_has_the_samples_of_its_csv(tmp_path, hr01):
    result, _, _ = mavlink_flight(tmp_path, "hc", "nt03", "physics", 100.0, 4.0)
    from_csv = read_flight(tmp_path / "offboard.csv")
    from_tlog = read_flight(tmp_path / "offboard.tlog")
    assert len(from_csv.t_s) == len(from_tlog.t_s) == 400
    np.testing.assert_allclose(from_tlog.t_s, from_csv.t_s, atol=1e-9)
    # MAVLink carries float32: the CSV holds the same values in decimal
    np.testing.assert_allclose(from_tlog.p_W, from_csv.p_W, atol=1e-6)
    np.testing.assert_allclose(from_tlog.q_WB, from_csv.q_WB, atol=1e-6)
    np.testing.assert_allclose(from_tlog.p_ref, from_csv.p_ref, atol=1e-6)
    np.testing.assert_allclose(from_tlog.u_hz2, from_csv.u_hz2, rtol=1e-6)
    # the vehicle's own log: its odometry with the commands that answered it (no reference)
    veh = read_flight(tmp_path / "vehicle.tlog", hr01.max_speed_hz)
    assert veh.p_ref is None and veh.u_hz2 is not None and len(veh.t_s) >= 400
    # both replays write; the CLI names what it found
    proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "replay", str(tmp_path / "vehicle.tlog"),
         "--out", str(tmp_path / "v.html")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0 and "no reference in this log" in proc.stderr, proc.stderr
    assert (tmp_path / "v.html").stat().st_size > 500_000


def test_replay_refuses_what_is_not_a_flight(tmp_path):
    bad = tmp_path / "notes.csv"
    bad.write_text("a,b\n1,2\n")
    proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "replay", str(bad)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "not a run CSV" in proc.stderr
    assert "Traceback" not in proc.stderr


def _listening(pid: int) -> list[tuple[str, int]]:
    """(address, port) of the TCP sockets process ``pid`` listens on (IPv4 and IPv6)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:  # LISTEN
                addr, port = f[1].split(":")
                out.append((addr, int(port, 16)))
    return out


@pytest.mark.realtime
@pytest.mark.alone
def test_live_view_serves_127_0_0_1_only_and_follows_the_flight(tmp_path, hr01_path):
    from flightstack.view.live import LiveView

    with LiveView(hr01_path, 6, np.array([[2.0, 0.0, 1.0], [0.0, 2.0, 1.0]])) as view:
        assert view.url.startswith("http://127.0.0.1:")
        sockets = _listening(view.server.pid)
        assert len(sockets) >= 2  # the viewer page and ZeroMQ
        assert all(addr == "0100007F" for addr, _ in sockets), sockets  # 127.0.0.1, no IPv6
        page = urllib.request.urlopen(view.url, timeout=10).read()
        assert b"MeshCat" in page
        shots = []
        for z in (0.3, 2.5):
            for k in range(20):  # a few frames at the view's 30 Hz
                view.publish(0.1 * k, np.array([2.0, 0.0, z]), np.array([1.0, 0, 0, 0]),
                             np.full(6, 4000.0))  # fmt: skip
                time.sleep(0.02)
            time.sleep(0.3)
            shots.append(screenshot(view.url, tmp_path / f"live{z}.png", offline=False))
        assert _changed(shots[0], shots[1]).sum() > 300


@pytest.mark.realtime
def test_a_live_view_costs_the_real_time_loop_no_control_cycle(tmp_path):
    """``vehicle --view`` at 250 Hz in real time: the same bounds as the real-time flights
    without it (test_mavlink.py: misses <= 0.5 %, no run of misses longer than 100 ms)."""
    from tests.integration.procs import assert_real_time, fly_to_end

    rt = ["--rt-priority", "10"]
    off, veh, rc = fly_to_end(
        tmp_path,
        ["--task", "nt03", "--rate-hz", "250", "--duration-s", "20", *rt],
        ["--rate-hz", "250", "--exit-when-landed", "--view", *rt],
        "view250",
        timeout_s=120,
    )
    assert rc == 0, "".join(off.err)
    assert any(line.startswith("view: http://127.0.0.1:") for line in veh.err), veh.err
    stats = veh.wait_event("exit", 1)["stats"]
    cycles = off.stdout_json()["cycles"]
    print(f"250 Hz with the view: {stats['missed_cycles']} missed of {cycles} cycles")
    assert cycles + stats["overrun_periods"] >= 20 * 250 - 2, stats
    assert_real_time(stats, cycles, 0.005)
    assert stats["longest_miss_run"] <= 25, stats


def test_offboard_view_follows_a_lockstep_flight(tmp_path):
    from tests.integration.procs import fly_to_end

    off, _, rc = fly_to_end(
        tmp_path,
        ["--task", "nt03", "--duration-s", "3", "--view"],
        ["--lockstep", "--exit-when-landed"],
        "offview",
        timeout_s=120,
    )
    assert rc == 0, "".join(off.err)
    assert any(line.startswith("view: http://127.0.0.1:") for line in off.err), off.err
    assert off.stdout_json()["cycles"] == 300
