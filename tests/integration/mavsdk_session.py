"""A MAVSDK session against the simulated vehicle, run inside its own network namespace.

Started by ``test_ground_stations.py`` as ``unshare -n python mavsdk_session.py DIR [failure]``
(``failure``: the Failure plugin's session, test_failure_injection.py): brings
the namespace's loopback up, starts ``flightstack vehicle`` sending to 127.0.0.1:14540 and the
gRPC ``mavsdk_server`` bundled with MAVSDK-Python (listening on all interfaces of this
namespace only), drives it through MAVSDK-Python (telemetry, info, param, action, offboard),
stops both processes and prints one JSON line with what it saw.  Exit code 0 unless the
session itself broke.
"""

from __future__ import annotations

import asyncio
import fcntl
import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

SIOCGIFFLAGS, SIOCSIFFLAGS, IFF_UP = 0x8913, 0x8914, 0x1


def loopback_up() -> None:
    """A new network namespace's lo is down: bring it up (what ``ip link set lo up`` does)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        ifr = struct.pack("16sH14s", b"lo", 0, b"")
        flags = struct.unpack("16sH14s", fcntl.ioctl(s, SIOCGIFFLAGS, ifr))[1]
        fcntl.ioctl(s, SIOCSIFFLAGS, struct.pack("16sH14s", b"lo", flags | IFF_UP, b""))


async def first(gen, timeout_s: float):
    async def get():
        async for v in gen:
            return v

    return await asyncio.wait_for(get(), timeout_s)


def start_mavsdk_server(work: Path) -> subprocess.Popen:
    """The gRPC mavsdk_server bundled with the wheel, started here so that its output and its
    end are ours (inside this namespace it may listen on all interfaces: there are no others)."""
    import mavsdk_grpc

    binary = Path(mavsdk_grpc.__file__).parent / "bin" / "mavsdk_server"
    return subprocess.Popen(
        [
            str(binary),
            "-p",
            str(GRPC_PORT),
            "--sysid",
            "245",
            "--compid",
            "190",
            "udpin://127.0.0.1:14540",
        ],
        stdin=subprocess.DEVNULL,
        stdout=(work / "mavsdk_server.log").open("w"),
        stderr=subprocess.STDOUT,
    )


GRPC_PORT = 50051


async def session(out: dict) -> None:
    from mavsdk_grpc import System

    drone = System(mavsdk_server_address="127.0.0.1", port=GRPC_PORT)
    await drone.connect()
    await first(_connected(drone), 30)
    tel = drone.telemetry
    out["first_s"] = {}
    for name, gen in (
        ("attitude", tel.attitude_euler()),
        ("position", tel.position()),
        ("home", tel.home()),
        ("flight_mode", tel.flight_mode()),
        ("armed", tel.armed()),
        ("landed_state", tel.landed_state()),
        ("health", tel.health()),
    ):
        t0 = time.monotonic()
        value = await first(gen, 10)
        out["first_s"][name] = round(time.monotonic() - t0, 3)
        if name == "home":
            out["home_lat"] = value.latitude_deg
        elif name == "flight_mode":
            out["flight_mode"] = value.name
        elif name == "health":
            out["health_all_ok"] = all(
                getattr(value, f)
                for f in (
                    "is_gyrometer_calibration_ok",
                    "is_accelerometer_calibration_ok",
                    "is_magnetometer_calibration_ok",
                    "is_local_position_ok",
                    "is_global_position_ok",
                    "is_home_position_ok",
                    "is_armable",
                )
            )
    version = await asyncio.wait_for(drone.info.get_version(), 10)
    out["version"] = {
        "flight_sw_major": version.flight_sw_major,
        "flight_sw_minor": version.flight_sw_minor,
        "flight_sw_patch": version.flight_sw_patch,
    }
    out["version_type"] = version.flight_sw_version_type.name
    params = await asyncio.wait_for(drone.param.get_all_params(), 30)
    out["params"] = len(params.float_params) + len(params.int_params)
    out["actions"] = {}
    alt = [0.0]

    async def watch_altitude():
        async for p in tel.position():
            alt[0] = max(alt[0], p.relative_altitude_m)

    watcher = asyncio.ensure_future(watch_altitude())
    for step, call, settle in (
        ("arm", drone.action.arm, 0.5),
        ("takeoff", drone.action.takeoff, 6.0),
        ("hold", drone.action.hold, 1.0),
        ("land", drone.action.land, 0.0),
    ):
        try:
            await asyncio.wait_for(call(), 10)
            out["actions"][step] = "ok"
        except Exception as exc:  # noqa: BLE001 - reported, the test judges
            out["actions"][step] = repr(exc)
        await asyncio.sleep(settle)
    t0 = time.monotonic()
    async for state in tel.landed_state():
        if state.name == "ON_GROUND" or time.monotonic() - t0 > 30:
            out["landed"] = state.name
            break
    try:
        await asyncio.wait_for(drone.action.disarm(), 10)
        out["actions"]["disarm"] = "ok"
    except Exception as exc:  # noqa: BLE001 - auto-disarm may have come first: PX4 accepts
        out["actions"]["disarm"] = repr(exc)
    out["max_rel_alt_m"] = alt[0]
    watcher.cancel()
    await offboard_session(drone, out)


async def _start(off) -> str:
    """``offboard.start()``: "ok", or what it raised (reported; the test judges)."""
    try:
        await asyncio.wait_for(off.start(), 10)
        return "ok"
    except Exception as exc:  # noqa: BLE001
        return repr(exc)


async def offboard_session(drone, out: dict) -> None:
    """MAVSDK's Offboard plugin: a position setpoint flown in OFFBOARD, stop -> Hold, then an
    attitude setpoint (scalar thrust) flown briefly, stop -> Hold."""
    from mavsdk_grpc.offboard import Attitude, PositionNedYaw

    tel, off = drone.telemetry, drone.offboard
    res = out["offboard"] = {}
    await asyncio.wait_for(drone.action.arm(), 10)
    await asyncio.wait_for(drone.action.takeoff(), 10)
    await asyncio.sleep(5.0)
    start = await first(tel.position_velocity_ned(), 5)
    n0, e0 = start.position.north_m, start.position.east_m
    await off.set_position_ned(PositionNedYaw(n0 + 1.0, e0, -3.0, 90.0))
    res["start_position"] = await _start(off)
    res["mode_after_start"] = (await first(tel.flight_mode(), 5)).name
    await asyncio.sleep(6.0)
    pv = await first(tel.position_velocity_ned(), 5)
    res["position_error_m"] = (
        (pv.position.north_m - n0 - 1.0) ** 2
        + (pv.position.east_m - e0) ** 2
        + (pv.position.down_m + 3.0) ** 2
    ) ** 0.5
    await asyncio.wait_for(off.stop(), 10)
    await asyncio.sleep(1.5)
    res["mode_after_stop"] = (await first(tel.flight_mode(), 5)).name
    yaw0 = (await first(tel.attitude_euler(), 5)).yaw_deg
    await off.set_attitude(Attitude(0.0, 0.0, yaw0 + 30.0, 1.0))
    res["start_attitude"] = await _start(off)
    await asyncio.sleep(1.0)
    res["yaw_change_deg"] = (await first(tel.attitude_euler(), 5)).yaw_deg - yaw0
    await asyncio.wait_for(off.stop(), 10)
    await asyncio.sleep(1.5)
    res["mode_after_attitude_stop"] = (await first(tel.flight_mode(), 5)).name
    await asyncio.wait_for(drone.action.land(), 10)
    await lift_session(drone, out)


async def _on_ground_disarmed(drone, timeout_s: float = 40.0) -> bool:
    t0 = time.monotonic()
    async for armed in drone.telemetry.armed():
        if not armed:
            return True
        if time.monotonic() - t0 > timeout_s:
            return False
    return False


async def lift_session(drone, out: dict) -> None:
    """From the ground: ``set_attitude`` with a scalar thrust between HR01's hover (0.37 with
    v1.14's per-axis normalisation) and 1 lifts it; ``set_position_ned`` then holds it."""
    from mavsdk_grpc.offboard import Attitude, PositionNedYaw

    tel, off = drone.telemetry, drone.offboard
    res = out["lift"] = {"landed_first": await _on_ground_disarmed(drone)}
    await asyncio.wait_for(drone.action.arm(), 10)
    yaw = (await first(tel.attitude_euler(), 5)).yaw_deg
    start = await first(tel.position_velocity_ned(), 5)
    await off.set_attitude(Attitude(0.0, 0.0, yaw, 0.42))
    res["start"] = await _start(off)
    await asyncio.sleep(1.5)
    res["lifted_m"] = -(await first(tel.position_velocity_ned(), 5)).position.down_m
    n0, e0 = start.position.north_m, start.position.east_m
    await off.set_position_ned(PositionNedYaw(n0, e0, -2.5, yaw))
    await asyncio.sleep(6.0)
    pv = await first(tel.position_velocity_ned(), 5)
    res["hold_error_m"] = (
        (pv.position.north_m - n0) ** 2
        + (pv.position.east_m - e0) ** 2
        + (pv.position.down_m + 2.5) ** 2
    ) ** 0.5
    await asyncio.wait_for(off.stop(), 10)
    await asyncio.wait_for(drone.action.land(), 10)
    res["disarmed_after_landing"] = await _on_ground_disarmed(drone)


async def failure_session(out: dict) -> None:
    """MAVSDK's Failure plugin: refused while SYS_FAILURE_EN is 0, a motor stopped in the air,
    made well again, one stuck, one that does not exist; then land."""
    from mavsdk_grpc import System
    from mavsdk_grpc.failure import FailureError, FailureType, FailureUnit

    drone = System(mavsdk_server_address="127.0.0.1", port=GRPC_PORT)
    await drone.connect()
    await first(_connected(drone), 30)

    async def inject(kind, instance: int) -> str:
        try:
            await asyncio.wait_for(
                drone.failure.inject(FailureUnit.SYSTEM_MOTOR, kind, instance), 10
            )
            return "ok"
        except FailureError as exc:
            return exc._result.result.name  # noqa: SLF001 - MAVSDK keeps the result there

    # the vehicle starts with SYS_FAILURE_EN 1 (main): the plugin reads it once, when it finds
    # the system (MAVSDK's FailureImpl::enable), and refuses on its own (DISABLED) while it is 0
    async for health in drone.telemetry.health():
        if health.is_armable:
            break
    await asyncio.wait_for(drone.action.arm(), 10)
    await asyncio.wait_for(drone.action.takeoff(), 10)
    await asyncio.sleep(4.0)
    out["off"] = await inject(FailureType.OFF, 2)
    await asyncio.sleep(0.3)
    out["well_again"] = await inject(FailureType.OK, 0)
    out["stuck"] = await inject(FailureType.STUCK, 3)
    out["no_such_motor"] = await inject(FailureType.OFF, 9)
    out["garbage"] = await inject(FailureType.GARBAGE, 1)
    out["cleared"] = await inject(FailureType.OK, 0)
    # SYS_FAILURE_EN 0 again: the plugin still sends (it read 1), the vehicle refuses
    await asyncio.wait_for(drone.param.set_param_int("SYS_FAILURE_EN", 0), 10)
    out["after_disable"] = await inject(FailureType.OFF, 2)
    try:  # whatever a motor off did to the flight, PX4 is asked to land
        await asyncio.wait_for(drone.action.land(), 10)
        out["land"] = "ok"
    except Exception as exc:  # noqa: BLE001 - reported; the test does not judge it
        out["land"] = repr(exc)


async def _connected(drone):
    async for state in drone.core.connection_state():
        if state.is_connected:
            yield state


def main() -> int:
    work = Path(sys.argv[1])
    loopback_up()
    extra = []
    if sys.argv[2:] == ["failure"]:
        (work / "failure.params").write_text("param set-default SYS_FAILURE_EN 1\n")
        extra = ["--params", str(work / "failure.params")]
    veh = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flightstack",
            "vehicle",
            "--link",
            "udpout:127.0.0.1:14540",
            "--mocap",
            "internal",
            "--gps",  # outdoors, as PX4 SITL: action.arm() arms in Hold, which needs a GPS
            *extra,
        ],  # fmt: skip
        stdout=(work / "mavsdk_vehicle.log").open("w"),
        stderr=subprocess.STDOUT,
    )
    server = start_mavsdk_server(work)
    out: dict = {}
    try:
        run = failure_session if sys.argv[2:] == ["failure"] else session
        asyncio.run(asyncio.wait_for(run(out), 200))
    except Exception as exc:  # noqa: BLE001 - the JSON says where it stopped
        out["error"] = repr(exc)
    finally:
        for proc in (veh, server):
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
    print(json.dumps(out))
    return 0 if "error" not in out else 1


if __name__ == "__main__":
    sys.exit(main())
