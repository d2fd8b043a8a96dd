"""PX4 v1.14's events interface as emulated (mavlink_bridge.px4.events): ids, the report's
shape and timing, sequence numbers over the wrap, REQUEST_EVENT, and the decoding."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as m2

from mavlink_bridge import dialect
from mavlink_bridge.px4 import events as ev


@pytest.mark.parametrize(
    ("name", "want"),
    [
        # events::ID of v1.14 (px4_platform_common/events.h, Tools/px4events/srcparser.py),
        # computed from PX4's formula for these names when its source was read
        ("check_modes_manual_control", 0x0106ED29),
        ("check_modes_global_pos", 0x0198C273),
        ("check_modes_local_pos", 0x01D31BB9),
        ("commander_arming_check_summary", 0x01A893E0),
        ("check_rc_dl_no_dllink", 0x0167C97B),
    ],
)
def test_event_ids_are_px4_s(name, want):
    assert ev.event_id(name) == want


def _parsed(msg):
    """``msg`` packed by pymavlink and parsed back (the dialect's classes on the wire)."""
    sender = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    got = m2.MAVLink(None).parse_char(bytearray(msg.pack(sender)))
    assert got is not None and got.get_type() == msg.msgname
    return got


GPOS = "No valid global position estimate"
HOLD, OFFBOARD = 1 << 4, 1 << 14


def test_a_report_is_a_summary_and_one_event_per_check_sent_when_the_checks_change():
    r = ev.EventReporter()
    first = r.checks([(GPOS, HOLD), ("No offboard signal", OFFBOARD)], 0.0, t_ms=1234)
    assert [m.id for m in first] == [
        ev.SUMMARY_ID, ev.event_id("check_modes_global_pos"),
        ev.event_id("check_modes_offboard_signal"),
    ]  # fmt: skip
    assert [m.sequence for m in first] == [65525, 65526, 65527]
    assert first[1].log_levels == 0x33 and first[0].log_levels == 0x88  # Error, Protocol
    d = ev.decode(_parsed(first[1]))
    assert (d.name, d.text, d.modes) == ("check_modes_global_pos", GPOS, HOLD)
    assert ev.decode(_parsed(first[0])).modes is None  # the summary
    assert r.checks([(GPOS, HOLD), ("No offboard signal", OFFBOARD)], 5.0) == []  # no change
    assert r.checks([(GPOS, HOLD)], 1.0) == []  # changed, but within 2 s of the last report
    again = r.checks([(GPOS, HOLD)], 2.5)
    assert len(again) == 2 and again[0].sequence == 65528
    forced = r.checks([(GPOS, HOLD)], 2.6, force=True)  # MAV_CMD_RUN_PREARM_CHECKS
    assert len(forced) == 2


def test_sequence_numbers_wrap_and_request_event_answers_from_the_last_twenty():
    r = ev.EventReporter()
    assert r.current_sequence().flags == dialect.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET
    sent = []
    for k in range(20):  # reports of 1 and 2 events in turn: 30 events, over the wrap
        sent += r.checks([(GPOS, HOLD)] if k % 2 else [], 3.0 * k)
    assert len(sent) == 30
    assert [m.sequence for m in sent] == [(65525 + i) & 0xFFFF for i in range(30)]
    cur = _parsed(r.current_sequence())
    assert cur.sequence == 18 and cur.flags == 0
    # the last 20 are kept (65535 on): a range across the wrap comes back as it was
    got = r.request(65535, 2, 255, 190)
    assert [m.sequence for m in got] == [65535, 0, 1, 2] and got[1] is sent[11]
    # one no longer kept: RESPONSE_EVENT_ERROR to the asker, naming the oldest kept
    err = r.request(65530, 65531, 255, 190)
    assert len(err) == 1 and err[0].get_type() == "RESPONSE_EVENT_ERROR"
    e = _parsed(err[0])
    assert (e.target_system, e.sequence, e.sequence_oldest_available) == (255, 65530, 65535)
    assert e.reason == dialect.MAV_EVENT_ERROR_REASON_UNAVAILABLE
    assert r.request(19, 25, 255, 190) == []  # not sent yet: nothing to say


def test_an_event_it_does_not_know_is_not_worded():
    msg = dialect.MAVLink_event_message(0, 0, ev.event_id("some_other_event"), 0, 7, 0x66,
                                        [0] * 40)  # fmt: skip
    assert ev.decode(_parsed(msg)) is None


def test_the_stack_words_the_checks_that_block_offboard_and_asks_for_what_it_missed():
    """OffboardSession's reading of PX4's events: the last report's checks, those blocking
    OFFBOARD (nav_state 14) named in PX4's words, a gap in the numbers asked for again."""
    from flightstack.runtime.offboard import NAV_STATE_OFFBOARD, OffboardSession

    class Ep:
        sent: list = []

        def send(self, msg):
            self.sent.append(msg)

    s = OffboardSession.__new__(OffboardSession)  # only its event handling is exercised
    s.px4_checks, s._event_seq, s.ep = {}, None, Ep()
    r = ev.EventReporter()
    gcs = "No connection to the ground control station"
    report = r.checks([(GPOS, HOLD), (gcs, ev.ALL_MODES)], 0.0)
    for m in report:
        s._px4_event(_parsed(m))
    assert s._px4_reasons(NAV_STATE_OFFBOARD) == [f"Preflight Fail: {gcs}"]  # not Hold's
    assert s.ep.sent == []
    r.checks([], 5.0)  # a report lost on the way (summary only) ...
    last = r.checks([(GPOS, HOLD)], 10.0)
    for m in last:
        s._px4_event(_parsed(m))
    asked = s.ep.sent[0]  # ... is asked for by number
    assert asked.get_type() == "REQUEST_EVENT"
    assert (asked.first_sequence, asked.last_sequence) == (report[-1].sequence + 1,) * 2
    assert s._px4_reasons(NAV_STATE_OFFBOARD) == []  # the newest report: Hold's check only
