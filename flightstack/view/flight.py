"""A flight to show: time, pose, reference and rotor commands, read from any log we write.

Sources:

* a run CSV (``flightstack sim --csv``, ``offboard.csv``: :meth:`RunResult.write_csv`);
* the stack's ``offboard.tlog``: each control cycle is the ODOMETRY the stack used, then the
  records it writes to its log only (:func:`mavlink_bridge.codec.rotor_record`, the unclipped
  command, and :func:`~mavlink_bridge.codec.reference_record`, the reference and the flight
  time), so its replay has the same samples as the CSV of the same flight;
* the vehicle's ``vehicle.tlog``: every ODOMETRY it sent with the next rotor command it received
  (HIL_ACTUATOR_CONTROLS, clipped to [0, u_max] as sent); it holds no reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings


class FlightError(ValueError):
    """A file that holds no flight we can show."""


@dataclass
class Flight:
    """Samples of one flight.

    Attributes
    ----------
    t_s : (N,) array
        flight time [s]
    p_W : (N, 3) array
        position [m], world ENU
    q_WB : (N, 4) array
        attitude ``[w, x, y, z]``
    p_ref : (N, 3) array or None
        reference position
    u_hz2 : (N, n) array or None
        rotor commands [Hz^2]
    source : str
        what it was read from
    failed : (N, n) bool array or None
        whether each rotor has failed (a simulated rotor failure; None: none planned)
    """

    t_s: Vec
    p_W: Vec
    q_WB: Vec
    p_ref: Vec | None
    u_hz2: Vec | None
    source: str
    failed: Vec | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if n == 0:
            raise FlightError(f"{self.source}: no samples")
        for name in ("p_W", "q_WB", "p_ref", "u_hz2", "failed"):
            arr = getattr(self, name)
            if arr is not None and len(arr) != n:
                raise FlightError(f"{self.source}: {name} has {len(arr)} rows, t_s has {n}")

    @classmethod
    def of_run(cls, result: Any, source: str) -> Flight:
        """The flight of a :class:`~flightstack.runtime.runner.RunResult` (its failed rotors
        included)."""
        return cls(
            result.t_s, result.p_W, result.q_WB, result.p_r, result.u_hz2, source,
            result.rotor_failed(),
        )  # fmt: skip

    def failure_onsets(self) -> list[tuple[int, float]]:
        """``(rotor index, time [s])`` of each rotor that fails in this flight."""
        if self.failed is None:
            return []
        out = []
        for i in range(self.failed.shape[1]):
            k = np.flatnonzero(self.failed[:, i])
            if len(k):
                out.append((i, float(self.t_s[k[0]])))
        return out


def read_flight(path: str | Path, max_speed_hz: Vec | None = None) -> Flight:
    """The flight in ``path`` (a run CSV or a .tlog; ``max_speed_hz`` decodes a vehicle's
    HIL_ACTUATOR_CONTROLS)."""
    path = Path(path)
    if not path.is_file():
        raise FlightError(f"{path}: no such file (a run CSV, offboard.csv or a .tlog)")
    if path.suffix == ".tlog":
        return read_tlog_flight(path, max_speed_hz)
    if path.suffix == ".csv":
        return read_csv_flight(path)
    raise FlightError(f"{path}: expected a .csv (sim --csv, offboard.csv) or a .tlog")


def read_csv_flight(path: Path) -> Flight:
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    need = ["t_s", "p_x_m", "p_y_m", "p_z_m", "q_w", "q_x", "q_y", "q_z"]
    missing = [c for c in need if c not in header]
    if missing:
        raise FlightError(
            f"{path}: not a run CSV (missing columns {missing}); write one with "
            "`flightstack sim --csv` or `flightstack offboard --log DIR`"
        )
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise FlightError(f"{path}: unreadable numbers ({exc})") from exc
    col = {name: data[:, i] for i, name in enumerate(header)}

    def stack(names: list[str]) -> Vec:
        return np.column_stack([col[n] for n in names])

    ref = ["p_ref_x_m", "p_ref_y_m", "p_ref_z_m"]
    rotors = sorted(
        (c for c in header if c.startswith("u") and c.endswith("_hz2")),
        key=lambda c: int(c[1:-4]),
    )
    failed = [f"rotor{i + 1}_failed" for i in range(len(rotors))]
    return Flight(
        t_s=col["t_s"],
        p_W=stack(need[1:4]),
        q_WB=stack(need[4:8]),
        p_ref=stack(ref) if all(c in col for c in ref) else None,
        u_hz2=stack(rotors) if rotors else None,
        source=str(path),
        failed=stack(failed) > 0.5 if rotors and all(c in col for c in failed) else None,
    )


def read_tlog_flight(path: Path, max_speed_hz: Vec | None = None) -> Flight:
    from dynamics.frames import ned_to_enu
    from mavlink_bridge import codec
    from mavlink_bridge.link import LOG_COMPONENT, read_tlog

    records = read_tlog(path)
    # the rotor record names the ODOMETRY sample it answered (time_usec): pair by it, so a
    # batch of two samples received together is not mixed up
    recent: dict[int, Any] = {}
    state_cycles: list[tuple[float, Any, Vec, Vec]] = []
    cycle: tuple[Any, Vec] | None = None
    for _, msg in records:
        kind = msg.get_type()
        logged = msg.get_srcComponent() == LOG_COMPONENT
        if kind == "ODOMETRY" and not logged:
            try:
                odo = codec.decode_odometry(msg)
            except codec.CodecError:
                continue
            recent[odo.time_usec] = odo.state
            if len(recent) > 64:
                recent.pop(next(iter(recent)))
        elif logged and kind == "ACTUATOR_OUTPUT_STATUS" and msg.time_usec in recent:
            n = bin(msg.active).count("1")
            cycle = (recent[msg.time_usec], np.array(msg.actuator[:n], dtype=float))
        elif logged and kind == "POSITION_TARGET_LOCAL_NED" and cycle is not None:
            p_ref = ned_to_enu(np.array([msg.x, msg.y, msg.z], dtype=float))
            state_cycles.append((msg.time_boot_ms * 1e-3, cycle[0], p_ref, cycle[1]))
            cycle = None
    if state_cycles:  # the stack's own log: one sample per control cycle
        t = np.array([c[0] for c in state_cycles])
        return Flight(
            t_s=t,
            p_W=np.array([c[1].p_W for c in state_cycles]),
            q_WB=np.array([c[1].q_WB for c in state_cycles]),
            p_ref=np.array([c[2] for c in state_cycles]),
            u_hz2=np.array([c[3] for c in state_cycles]),
            source=str(path),
        )
    return _vehicle_tlog(records, path, max_speed_hz)


def _vehicle_tlog(records: list, path: Path, max_speed_hz: Vec | None) -> Flight:
    """A vehicle's log: each ODOMETRY it sent, with the rotor command that answered it."""
    from mavlink_bridge import codec

    samples: list[list[Any]] = []
    last_u: Vec | None = None
    for _, msg in records:
        kind = msg.get_type()
        if kind == "ODOMETRY" and msg.get_srcComponent() == codec.VEHICLE_COMPONENT:
            try:
                odo = codec.decode_odometry(msg)
            except codec.CodecError:
                continue
            samples.append([odo.time_usec * 1e-6, odo.state, last_u])
        elif kind == "HIL_ACTUATOR_CONTROLS" and max_speed_hz is not None and samples:
            try:
                last_u = codec.decode_actuators(msg, max_speed_hz)
            except codec.CodecError:
                continue
            samples[-1][2] = last_u
    if not samples:
        raise FlightError(
            f"{path}: no ODOMETRY in this .tlog: not a log of `flightstack vehicle` or "
            "`flightstack offboard`"
        )
    n_rotors = len(max_speed_hz) if max_speed_hz is not None else 0
    us = [s[2] if s[2] is not None else np.zeros(n_rotors) for s in samples]
    t = np.array([s[0] for s in samples])
    return Flight(
        t_s=t - t[0],
        p_W=np.array([s[1].p_W for s in samples]),
        q_WB=np.array([s[1].q_WB for s in samples]),
        p_ref=None,
        u_hz2=np.array(us) if n_rotors else None,
        source=str(path),
    )
