"""The residual detector's cost over a flown run, against the flight's own cost in the same run.

Two in-process runs of the rotor-loss tests (``tests/unit/test_fault.py``): the HC on NT01 with
the plant's inertia 20 % above the model's (no rotor lost: the detector judges every sample of
the 60 s), and rotor 2 stopped at 20 s of a 21-s NT01 (found at 20.04 s).  Each is flown once,
then the detector (``flightstack.fault.detect_in_flight``) runs over it ``--repeat`` times; the
medians are printed beside the flight's (the compiled loop, the baseline), with what the
detector found, so that two versions can be compared by their output as well as their time
(``PYTHONPATH=<other checkout> .venv/bin/python bench/bench_detector.py``).

Run: ``.venv/bin/python bench/bench_detector.py --repeat 3``
"""

from __future__ import annotations

import argparse
import statistics
import time

from dynamics.vehicle import default_urdf_path, load_vehicle
from flightstack.fault import detect_in_flight
from flightstack.runtime.runner import RunConfig, run_closed_loop

CASES = {
    "inertia +20 %, NT01 (60 s)": RunConfig(controller="hc", task="nt01", inertia_scale=1.2),
    "rotor 2 stopped at 20 s": RunConfig(
        controller="hc", task="nt01", rotor_failures=("2@20",), duration_s=21.0
    ),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="detector runs per case (median)")
    args = ap.parse_args()
    vehicle = load_vehicle(default_urdf_path())
    print("| case | samples | flight [s] | detector [s] (median) | detector / flight | found |")
    print("|---|---|---|---|---|---|")
    for name, cfg in CASES.items():
        t0 = time.perf_counter()
        res = run_closed_loop(cfg, vehicle)
        fly_s = time.perf_counter() - t0
        times, det = [], None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            det = detect_in_flight(vehicle, cfg, res, 5, None)
            times.append(time.perf_counter() - t0)
        assert det is not None
        d = det.detection
        found = "none" if d is None else f"rotor {d.rotor + 1} at {d.t_s:.3f} s"
        med = statistics.median(times)
        print(f"| {name} | {len(res.t_s)} | {fly_s:.2f} | {med:.2f} | {med / fly_s:.1f}x | "
              f"{found}, peak isolation {det.peak_isolation:.4f} |")


if __name__ == "__main__":
    main()
