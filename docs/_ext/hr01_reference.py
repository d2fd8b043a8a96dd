"""Reference tables of the guide, built from the code that owns them, so they cannot drift.

Directives (each a table):

``px4-params``
    every parameter ``flightstack px4-params`` writes for HR01, with its value, type and the
    reason written beside it (:func:`mavlink_bridge.px4.param_files.px4_param_table`);
``mavlink-streams``
    the messages the simulated vehicle streams unasked, per MAVLink mode, at PX4 v1.14's rates
    (:data:`mavlink_bridge.px4.streams.RATES_HZ`), with their size on the wire;
``mavlink-received``
    every message the vehicle reads and what it does with it
    (:data:`mavlink_bridge.vehicle.RECEIVED_MESSAGES`);
``mavlink-commands``
    every command it obeys or answers, and the module that does
    (:data:`mavlink_bridge.px4.commander.COMMANDER_COMMANDS`,
    :data:`mavlink_bridge.px4.mavlink_receiver.RECEIVER_COMMANDS`, the failure injector).
"""

from __future__ import annotations

from typing import Any

from docutils import nodes
from docutils.parsers.rst import Directive


def _table(header: list[str], rows: list[list[str]], widths: list[int]) -> nodes.table:
    table = nodes.table(classes=["hr01-reference"])
    group = nodes.tgroup(cols=len(header))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    group += head
    head += _row(header)
    body = nodes.tbody()
    group += body
    for r in rows:
        body += _row(r)
    return table


def _row(cells: list[str]) -> nodes.row:
    row = nodes.row()
    for text in cells:
        entry = nodes.entry()
        para = nodes.paragraph()
        # ``code`` spans in the code's own words become literals
        for i, part in enumerate(str(text).split("``")):
            if part:
                para += nodes.literal(part, part) if i % 2 else nodes.Text(part)
        entry += para
        row += entry
    return row


def _hr01() -> Any:
    from dynamics.vehicle import default_urdf_path, load_vehicle

    return load_vehicle(default_urdf_path())


class Px4Params(Directive):
    def run(self) -> list[nodes.Node]:
        from mavlink_bridge.px4.param_files import _fmt, px4_names, px4_param_table
        from mavlink_bridge.px4.params import INT32, MOCAP_LATENCY_MS, PX4_PARAMS_RATE_HZ

        table = px4_param_table(_hr01(), PX4_PARAMS_RATE_HZ, MOCAP_LATENCY_MS)
        rows = []
        for name in px4_names(table):
            p = table.param(name)
            kind = "int32" if p.kind == INT32 else "float"
            rows.append([f"``{name}``", _fmt(p.value, p.kind), kind, p.doc])
        return [_table(["parameter", "value", "type", "why"], rows, [18, 12, 6, 64])]


class MavlinkStreams(Directive):
    def run(self) -> list[nodes.Node]:
        from pymavlink.dialects.v20 import common as m2

        from mavlink_bridge.px4.streams import (
            MODE_NAMES,
            MODE_NORMAL,
            MODE_ONBOARD,
            RATES_HZ,
            wire_size,
        )

        names = {msg_id: cls.msgname for msg_id, cls in m2.mavlink_map.items()}
        ids = sorted({*RATES_HZ[MODE_NORMAL], *RATES_HZ[MODE_ONBOARD]}, key=lambda i: names[i])

        def rate(mode: int, msg_id: int) -> str:
            hz = RATES_HZ[mode].get(msg_id)
            return "off" if not hz else f"{hz:g} Hz"

        rows = [
            [
                f"``{names[i]}``",
                str(i),
                rate(MODE_NORMAL, i),
                rate(MODE_ONBOARD, i),
                str(wire_size(i)),
            ]
            for i in ids
        ]
        header = [
            "message",
            "id",
            f"{MODE_NAMES[MODE_NORMAL]} link",
            f"{MODE_NAMES[MODE_ONBOARD]} link",
            "bytes on the wire",
        ]
        return [_table(header, rows, [30, 8, 14, 14, 12])]


class MavlinkReceived(Directive):
    def run(self) -> list[nodes.Node]:
        from mavlink_bridge.vehicle import RECEIVED_MESSAGES

        rows = [[f"``{name}``", doc] for name, doc in RECEIVED_MESSAGES.items()]
        return [_table(["message", "what the vehicle does"], rows, [30, 70])]


class MavlinkCommands(Directive):
    def run(self) -> list[nodes.Node]:
        from pymavlink.dialects.v20 import common as m2

        from mavlink_bridge.px4.commander import COMMANDER_COMMANDS
        from mavlink_bridge.px4.mavlink_receiver import INFO_COMMANDS, RECEIVER_COMMANDS

        enum = m2.enums["MAV_CMD"]
        who = {c: "commander (modes, arming, take-off, landing)" for c in COMMANDER_COMMANDS}
        who.update({c: "receiver (asks or sets a stream)" for c in RECEIVER_COMMANDS})
        who[m2.MAV_CMD_INJECT_FAILURE] = "failure injector (needs SYS_FAILURE_EN = 1)"
        rows = []
        for c in sorted(who, key=lambda c: enum[c].name):
            open_to_all = "yes" if c in INFO_COMMANDS else "no"
            rows.append([f"``{enum[c].name}``", str(c), who[c], open_to_all])
        header = ["command", "id", "handled by", "answered outside --allow-systems"]
        return [_table(header, rows, [36, 8, 40, 16])]


def setup(app: Any) -> dict[str, Any]:
    app.add_directive("px4-params", Px4Params)
    app.add_directive("mavlink-streams", MavlinkStreams)
    app.add_directive("mavlink-received", MavlinkReceived)
    app.add_directive("mavlink-commands", MavlinkCommands)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
