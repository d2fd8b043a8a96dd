"""MAVLink endpoints over real UDP sockets: sequence numbers, peer filtering, signing."""

from __future__ import annotations

import hashlib
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mavlink_bridge import codec
from mavlink_bridge.link import (
    STRANGER_BURST,
    LinkError,
    MavEndpoint,
    StrangerBudget,
    first_message_id,
    load_signing_key,
)


def _pair(key_a=None, key_b=None, peers_b=(1,)):
    a = MavEndpoint("udp:127.0.0.1:0", 1, 191, peer_systems=None, signing_key=key_a).open()
    b = MavEndpoint(
        f"udpout:127.0.0.1:{a.local_port}", 1, 1, peer_systems=peers_b, signing_key=key_b
    ).open()
    return a, b


def _receive(ep, n, timeout_s=2.0):
    out, deadline = [], time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += ep.poll(0.05)
    return out


def test_every_message_sent_carries_the_next_sequence_number():
    a, b = _pair()
    try:
        for _ in range(300):  # wraps past 255
            assert b.send(codec.stack_heartbeat())
        got = _receive(a, 300)
        seqs = [m.get_seq() for m in got]
        assert len(seqs) == 300 and seqs == [i % 256 for i in range(300)]
        assert b.sequence == 300 % 256
    finally:
        a.close()
        b.close()


def test_a_message_that_never_left_uses_no_number():
    ep = MavEndpoint("udp:127.0.0.1:0", 1, 1).open()  # listening, no peer yet
    try:
        assert not ep.send(codec.stack_heartbeat()) and ep.sequence == 0
        ep.skip_sequence()  # a message "lost on the way" does use one
        assert ep.sequence == 1
    finally:
        ep.close()


def test_signed_links_accept_signed_and_count_the_rest(tmp_path):
    key = hashlib.sha256(b"hr01").digest()
    a, b = _pair(key_a=key, key_b=key)
    unsigned = MavEndpoint(f"udpout:127.0.0.1:{a.local_port}", 1, 1).open()
    wrong = MavEndpoint(
        f"udpout:127.0.0.1:{a.local_port}", 1, 1, signing_key=hashlib.sha256(b"x").digest()
    ).open()
    try:
        for ep in (b, unsigned, wrong):
            for _ in range(5):
                ep.send(codec.arm_command(True))
        got = _receive(a, 5)
        time.sleep(0.2)
        got += a.poll(0.0)
        assert len(got) == 5 and all(m.get_type() == "COMMAND_LONG" for m in got)
        assert a.stats.bad_signature == 10 and a.stats.bad_data == 0
    finally:
        for ep in (a, b, unsigned, wrong):
            ep.close()


def test_messages_from_other_systems_are_dropped_and_counted():
    a, b = _pair()
    other = MavEndpoint(f"udpout:127.0.0.1:{a.local_port}", 42, 1).open()
    try:
        # b hears only system 1: a's replies from 1 pass, a stranger's do not
        other.send(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
        got = _receive(a, 1)
        assert got and got[0].get_srcSystem() == 42  # a listens to everyone
        to_b = MavEndpoint("udp:127.0.0.1:0", 42, 1, peer_systems=None).open()
        b2 = MavEndpoint(f"udpout:127.0.0.1:{to_b.local_port}", 1, 1).open()
        b2.send(codec.stack_heartbeat())
        _receive(to_b, 1)
        to_b.send(codec.stack_heartbeat())  # system 42 -> b2, which hears only system 1
        time.sleep(0.2)
        assert b2.poll(0.0) == [] and b2.stats.foreign == 1
        to_b.close()
        b2.close()
    finally:
        for ep in (a, b, other):
            ep.close()


def test_signing_key_files(tmp_path):
    raw = tmp_path / "raw.key"
    raw.write_bytes(bytes(range(32)))
    hexkey = tmp_path / "hex.key"
    hexkey.write_text(bytes(range(32)).hex() + "\n")
    phrase = tmp_path / "phrase.key"
    phrase.write_text("correct horse\n")
    assert load_signing_key(raw) == load_signing_key(hexkey) == bytes(range(32))
    assert load_signing_key(phrase) == hashlib.sha256(b"correct horse").digest()
    empty = tmp_path / "empty.key"
    empty.write_text("  \n")
    with pytest.raises(LinkError, match="empty"):
        load_signing_key(empty)
    with pytest.raises(LinkError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")


def test_wait_any_finds_a_datagram_while_polling_and_after_it():
    import socket
    import threading

    from mavlink_bridge.link import wait_any

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with rx, tx:
        rx.bind(("127.0.0.1", 0))
        tx.bind(("127.0.0.1", 0))
        assert wait_any([rx], 0.02, spin_s=0.01) == []  # nothing: polls, then blocks, then gives up
        tx.sendto(b"x", rx.getsockname())
        assert wait_any([rx], 1.0, spin_s=0.01) == [rx]  # already there: found while polling
        rx.recv(16)
        # arriving after the polling time: the blocking select still sees it
        timer = threading.Timer(0.05, lambda: tx.sendto(b"y", rx.getsockname()))
        timer.start()
        assert wait_any([rx], 30.0, spin_s=0.005) == [rx]  # a timeout would give []
        timer.join()


def test_sequence_gaps_count_as_lost_messages():
    """The peers' sequence numbers say how much was lost on the way (wrapping at 256)."""
    from pymavlink.dialects.v20 import common as m2

    from mavlink_bridge.link import MavEndpoint, free_udp_port

    port = free_udp_port()
    rx = MavEndpoint(f"udpin:127.0.0.1:{port}", 1, 191, peer_systems=(1,)).open()
    tx = MavEndpoint(f"udpout:127.0.0.1:{port}", 1, 1, peer_systems=(1,)).open()
    try:
        hb = m2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
        for k in range(300):
            if k % 10 == 3:
                tx.skip_sequence()  # "lost on the way"
            else:
                tx.send(hb)
        got = []
        for _ in range(50):
            got += rx.poll(0.02)
            if len(got) >= 270:
                break
        assert len(got) == 270 and rx.stats.seq_lost == 30
    finally:
        rx.close()
        tx.close()


def test_the_stranger_budget_is_a_token_bucket():
    bucket = StrangerBudget(rate_hz=100.0, burst=10)
    assert bucket.take(25, 0.0) == 10  # a burst at most
    assert bucket.take(25, 0.0) == 0  # nothing left at the same instant
    assert bucket.take(25, 0.05) == 5  # 100 a second come back
    assert bucket.take(1, 10.0) == 1 and bucket.tokens == 9.0  # full again, never over
    with pytest.raises(LinkError, match="positive rate"):
        StrangerBudget(rate_hz=0.0)


def test_first_message_id_reads_the_header_alone():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    beat = bytes(codec.stack_heartbeat().pack(mav))
    assert first_message_id(beat) == mavlink2.MAVLINK_MSG_ID_HEARTBEAT
    cmd = bytes(codec.arm_command(True).pack(mav))
    assert first_message_id(cmd) == mavlink2.MAVLINK_MSG_ID_COMMAND_LONG == 76
    v1 = bytes([0xFE, 9, 0, 1, 1, 0]) + bytes(11)
    assert first_message_id(v1) == 0 and first_message_id(b"\x00garbage") == -1


def test_a_flood_from_a_stranger_is_shed_and_the_peer_is_read_first():
    """Every datagram from the peer's address is read; a stranger's beyond the budget are
    dropped unread and counted by message id, whoever they claim to be (system 1 here)."""
    a, b = _pair()
    stranger = MavEndpoint(f"udpout:127.0.0.1:{a.local_port}", 1, 1).open()
    try:
        b.send(codec.stack_heartbeat())
        assert _receive(a, 1)  # a adopts b as its peer
        flood = 3 * STRANGER_BURST
        for i in range(flood):
            stranger.send(codec.arm_command(True))
            if i % 50 == 0:
                b.send(codec.stack_heartbeat())
        time.sleep(0.2)
        got = a.poll(0.0)
        kinds = [m.get_type() for m in got]
        peer = flood // 50
        assert kinds[:peer] == ["HEARTBEAT"] * peer  # the peer's first, all of them
        # what the budget allowed (a burst, plus the rate over the sending time), no more
        read = len(got) - peer
        assert STRANGER_BURST <= read < STRANGER_BURST + flood // 4
        assert a.stats.shed == flood - read
        assert a.stats.shed_by_id == {mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: flood - read}
        assert a.stats.as_dict()["shed_by_id"] == {"76": flood - read}
    finally:
        for ep in (a, b, stranger):
            ep.close()
