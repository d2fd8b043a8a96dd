"""NT03 on the strict vehicle: what the controller flies on changes the figures, and why.

Run: ``.venv/bin/python bench/bench_strict.py [--real-time] [--controller hc]``

Each flight is NT03 at 100 Hz through ``mavlink_flight`` (two processes, UDP on 127.0.0.1), per
motor and through PX4's attitude interface, on three feedbacks:

* ``truth``: ``vehicle --odometry truth``, the simulator's state (the thesis' Gazebo setting);
* ``px4``: ODOMETRY from the estimator stand-in (simulated IMU + the motion capture the stack
  forwards as external vision), the controller on PX4's estimate (``offboard --state px4``);
* ``mocap``: the same vehicle, the controller on the motion capture's pose directly
  (``offboard --state mocap``), PX4's ODOMETRY only pacing the loop.

The KPIs are the stack's (the state it flew on against the reference), as in every table of
this project.  Lockstep flights are deterministic (one each); ``--real-time`` flies on the
wall clock (nothing else should run then).  Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from flightstack.runtime.runner import physics_nt03
from flightstack.runtime.two_process import mavlink_flight

FEEDBACKS = (("truth", "truth", "px4"), ("px4", "estimate", "px4"), ("mocap", "estimate", "mocap"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="hc")
    parser.add_argument("--real-time", action="store_true")
    parser.add_argument("--setpoints", default="motors,attitude")
    args = parser.parse_args()
    os.chdir(tempfile.gettempdir())
    cfg = physics_nt03(args.controller)
    mode = "real time" if args.real_time else "lockstep"
    print(f"NT03, {args.controller}, 100 Hz, {mode}")
    print("| path | feedback | ‖e_p‖ [m] | e_a [deg] | ‖u‖ [Hz] | cycles |")
    print("|---|---|---|---|---|---|")
    for setpoint in args.setpoints.split(","):
        for name, odometry, state in FEEDBACKS:
            with tempfile.TemporaryDirectory() as d:
                r, _, _ = mavlink_flight(
                    Path(d), cfg.controller, "nt03", cfg.gains, cfg.control_hz,
                    setpoint=setpoint, actuator_protection=cfg.protected, odometry=odometry,
                    state=state, lockstep=not args.real_time,
                )  # fmt: skip
            k = r["kpi"]
            print(
                f"| {setpoint} | {name} | {k['ep_norm_m']:.4f} | {k['ea_deg']:.3f} | "
                f"{k['u_norm_hz']:.1f} | {r['cycles']} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
