"""The serial transport on real pseudo-terminals (os.openpty): framing through line noise,
a full output buffer that never blocks the sender, a hung-up device that neither blocks
nor busy-loops, and the errors of a missing or held device."""

from __future__ import annotations

import os
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import codec
from mavlink_bridge.link import SERIAL_RETRY_S, LinkError, MavEndpoint, wait_any


@pytest.fixture
def pty():
    """(master fd, the slave's device path); the test's own pseudo-terminal."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)  # the endpoint opens it by name, as the stack opens /dev/serial0
    yield master, path
    try:
        os.close(master)
    except OSError:
        pass


def _frames(n: int) -> bytes:
    """``n`` HEARTBEATs from system 1 as bytes on the wire."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    return b"".join(codec.stack_heartbeat().pack(mav) for _ in range(n))


def _drain(master: int) -> bytes:
    out = b""
    while wait_any([master], 0.05):
        out += os.read(master, 65536)
    return out


def test_messages_cross_a_serial_line_and_line_noise_is_skipped(pty):
    master, path = pty
    ep = MavEndpoint(f"serial:{path}:921600", 1, 191, peer_systems=None).open()
    try:
        noise = bytes(range(256)) * 3  # every byte value, the MAVLink 2 start byte included
        os.write(master, _frames(5) + noise + _frames(50))
        got: list = []
        deadline = time.monotonic() + 2.0
        while len(got) < 55 and time.monotonic() < deadline:
            got += ep.poll(0.05)
        # a false start byte makes the parser take up to 280 bytes (a MAVLink 2 frame's
        # largest) as one frame, whose CRC then fails: the 21-byte frames after the burst that
        # fall into it go with it, as in PX4's parser (mavlink_parse_char restarts after the
        # bad frame); no noise is ever taken for a message
        assert {m.get_type() for m in got} == {"HEARTBEAT"}
        assert 55 - (280 // 21 + 1) <= len(got) <= 55
        assert ep.stats.bad_data > 0  # the noise was counted
        assert ep.send(codec.stack_heartbeat())
        assert b"\xfd" in _drain(master)  # and the other way
    finally:
        ep.close()


def test_a_full_line_drops_messages_instead_of_blocking(pty):
    """Nobody reads the other end (a stack that has exited): the device's buffer fills and
    the sender goes on, dropping and counting, as a UART without flow control loses bytes."""
    master, path = pty
    ep = MavEndpoint(f"serial:{path}:921600", 1, 191, peer_systems=None).open()
    try:
        t0 = time.monotonic()
        sent = [ep.send(codec.stack_heartbeat()) for _ in range(20_000)]  # ~420 kB
        assert time.monotonic() - t0 < 30.0  # never waits for a reader (typically ~0.1 s)
        assert sent[0] and not all(sent)
        assert ep._transport.tx_dropped == sent.count(False)  # type: ignore[union-attr]
        _drain(master)
        assert ep.send(codec.stack_heartbeat())  # read again: the line carries again
    finally:
        ep.close()


def test_a_hung_up_device_waits_quietly_and_is_tried_again(pty):
    """The other end closed (a pseudo-terminal's peer gone, a USB adapter pulled): the
    endpoint neither raises, nor blocks, nor wakes a waiting loop more than every
    SERIAL_RETRY_S."""
    master, path = pty
    ep = MavEndpoint(f"serial:{path}:921600", 1, 191, peer_systems=None).open()
    try:
        os.close(master)
        assert ep.poll(0.0) == []
        transport = ep._transport
        assert transport.hung_up  # type: ignore[union-attr]
        assert not ep.send(codec.stack_heartbeat())
        wakeups, t_end = 0, time.monotonic() + 1.0
        cpu0 = time.process_time()
        while time.monotonic() < t_end:
            ep.poll(0.1)
            wakeups += 1
        # the 0.1-s waits, and one early wake-up per retry of the device: no busy loop
        assert wakeups <= 1.0 / 0.1 + 1.0 / SERIAL_RETRY_S + 2
        assert time.process_time() - cpu0 < 0.5
    finally:
        ep.close()


def test_a_missing_or_held_device_is_a_clear_error(tmp_path, pty):
    with pytest.raises(LinkError, match=r"no serial device .*ttyNOPE"):
        MavEndpoint(f"serial:{tmp_path}/ttyNOPE:921600", 1, 191).open()
    _, path = pty
    first = MavEndpoint(f"serial:{path}:921600", 1, 191).open()
    try:
        with pytest.raises(LinkError, match=f"another process holds {path}"):
            MavEndpoint(f"serial:{path}:921600", 1, 191).open()
    finally:
        first.close()
