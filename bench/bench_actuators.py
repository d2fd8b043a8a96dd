"""Real actuators: why the thesis' laws diverge on bounded, lagging rotors, and what the
protection costs per call.

1. Diagnosis flights (in process, NT01, numerical gains, 1 kHz): the HC with speed saturation
   and motor lag around the 48 s yaw step, protection off and on, with its internal states
   (f_c, the angle from q_d to the attitude flown, the integral xi) and the share of rotors on
   their bounds; the GC with motor lag, the thesis' gains against the lag-fit ones.
2. The GC attitude axis' least pole damping against k_r2, with and without HR01's lag.
3. The bounded allocation's cost per call on wrenches beyond reach, beside the plain
   allocation in the same run (medians).

Writes ``actuators.json`` and ``actuators.png`` into ``--out``.  Takes about a minute.

Run: ``.venv/bin/python bench/bench_actuators.py --out docs/actuators``
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from dynamics.allocation import BoundedAllocation  # noqa: E402
from dynamics.vehicle import default_urdf_path, load_vehicle  # noqa: E402
from flightstack.control.gains import (  # noqa: E402
    PRESETS,
    lag_loop_damping,
    lag_time_constant_s,
)
from flightstack.runtime.runner import (  # noqa: E402
    RunConfig,
    build_controller,
    build_plant,
    run_closed_loop,
)
from flightstack.tasks import ReferenceSampler, make_task, reference_row  # noqa: E402


def hc_trace(protected: bool, t_from: float = 46.0, t_to: float = 52.0) -> dict[str, list]:
    """HC, NT01, saturation + lag, exact steps: its states every 10 ms in [t_from, t_to]."""
    cfg = RunConfig(saturate=True, motor_lag=True, actuator_protection=protected)
    vehicle = load_vehicle(default_urdf_path())
    task = make_task("nt01")
    dt, n = 1e-3, int(t_to * 1000)
    table = ReferenceSampler(task, "exact", dt, 10.0).sample(np.arange(n) * dt)
    sim = build_plant(cfg, vehicle, task)
    ctrl = build_controller(cfg, vehicle, sim.allocation)
    sim.reset(task.initial_state, u_hz2=sim.allocation.hover_u(vehicle.mass_kg, 9.80665))
    ctrl.reset(0.0, sim.state, reference_row(table, 0))
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors])
    out: dict[str, list] = {k: [] for k in ("t_s", "e_a_deg", "f_c_n", "qd_q_deg", "xi", "sat")}
    for k in range(n):
        s = sim.state
        u = ctrl.update(k * dt, s, reference_row(table, k))
        if k * dt >= t_from and k % 10 == 0:
            q_r = table["q"][k]
            out["t_s"].append(k * dt)
            out["e_a_deg"].append(2 * math.degrees(math.acos(min(1.0, abs(s.q_WB @ q_r)))))
            out["f_c_n"].append(ctrl.f_c)
            out["qd_q_deg"].append(2 * math.degrees(math.acos(min(1.0, abs(ctrl.q_d @ s.q_WB)))))
            out["xi"].append(float(np.linalg.norm(ctrl.xi)))
            eps = 1e-9 * u_max
            out["sat"].append(float(np.mean((u <= eps) | (u >= u_max - eps))))
        if not np.all(np.isfinite(u)) or np.linalg.norm(s.p_W - table["p"][k]) > 10.0:
            break
        sim.step(u)
    return out


def gc_flights() -> dict[str, dict[str, list]]:
    out = {}
    for name, prot in (("thesis gains", False), ("lag-fit gains", True)):
        r = run_closed_loop(
            RunConfig(controller="gc", motor_lag=True, duration_s=15.0, actuator_protection=prot)
        )
        from flightstack.kpi import attitude_error_rad

        ea = np.degrees(attitude_error_rad(r.q_WB, r.q_r))
        out[name] = {"t_s": r.t_s[::10].tolist(), "e_a_deg": ea[::10].tolist()}
    return out


def damping_curves(tau_s: float) -> dict[str, list]:
    g = PRESETS["numerical"].gc
    k_d = np.linspace(0.5, 150.0, 300)
    return {
        "k_r2": k_d.tolist(),
        "with_lag": [lag_loop_damping(g.k_r1[0], k, g.k_r3[0], tau_s) for k in k_d],
        "zoh_only": [lag_loop_damping(g.k_r1[0], k, g.k_r3[0], 0.0005) for k in k_d],
        "fit": [
            lag_loop_damping(
                PRESETS["numerical-lag"].gc.k_r1[0], k, PRESETS["numerical-lag"].gc.k_r3[0], tau_s
            )
            for k in k_d
        ],
    }


def allocation_cost(repeats: int = 5, n: int = 400) -> dict[str, float]:
    vehicle = load_vehicle(default_urdf_path())
    from dynamics.allocation import Allocation

    alloc = Allocation(vehicle)
    bounded = BoundedAllocation(alloc, np.array([r.max_u_hz2 for r in vehicle.rotors]))
    rng = np.random.default_rng(0)
    cases = []
    while len(cases) < n:
        f = rng.normal(size=3) * 40.0 + np.array([0.0, 0.0, 34.3])
        tau = rng.normal(size=3) * 5.0
        u = alloc.wrench_to_u(f, tau)
        if not bounded.inside(u):
            cases.append((u, f, tau))
    plain, bound = [], []
    for _ in range(repeats):
        for u, f, tau in cases:
            t0 = time.perf_counter()
            alloc.wrench_to_u(f, tau)
            t1 = time.perf_counter()
            bounded.bound(u, f, tau)
            t2 = time.perf_counter()
            plain.append(t1 - t0)
            bound.append(t2 - t1)
    return {
        "plain_median_us": 1e6 * float(np.median(plain)),
        "bounded_median_us": 1e6 * float(np.median(bound)),
        "bounded_p99_us": 1e6 * float(np.percentile(bound, 99)),
        "calls": len(bound),
    }


def figure(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(15, 7.5), constrained_layout=True)
    for label, tr, style in (
        ("protection off", data["hc_off"], "C3"),
        ("protection on", data["hc_on"], "C0"),
    ):
        t = tr["t_s"]
        ax[0][0].plot(t, tr["e_a_deg"], style, label=label)
        ax[0][1].plot(t, tr["f_c_n"], style, label=label)
        ax[0][2].plot(t, tr["qd_q_deg"], style, label=label)
        ax[1][0].plot(t, np.array(tr["sat"]) * 100, style, label=label)
    ax[0][0].set_ylabel("attitude error to q_r [deg]")
    ax[0][1].set_ylabel("f_c [N]")
    ax[0][1].set_yscale("log")
    ax[0][2].set_ylabel("angle from q_d to q [deg]")
    ax[1][0].set_ylabel("rotors on a bound [%]")
    for a in (ax[0][0], ax[0][1], ax[0][2], ax[1][0]):
        a.set_xlabel("t [s]  (yaw step at 48 s)")
        a.legend(fontsize=8)
    ax[0][1].set_title("HC, NT01, saturation + lag, exact steps")
    d = data["damping"]
    ax[1][1].plot(d["k_r2"], d["with_lag"], "C3", label=f"k_r1 1500, lag {data['tau_ms']:.1f} ms")
    ax[1][1].plot(d["k_r2"], d["zoh_only"], "C2", label="k_r1 1500, ideal rotors")
    ax[1][1].plot(d["k_r2"], d["fit"], "C0", label="k_r1 fit (228), lag")
    ax[1][1].axhline(0.5, color="k", lw=0.8, ls="--")
    ax[1][1].axhline(0.0, color="k", lw=0.8)
    ax[1][1].axvline(6.0, color="grey", lw=0.8, ls=":")
    ax[1][1].set_xlabel("k_r2 (thesis: 6, dotted)")
    ax[1][1].set_ylabel("least pole damping, GC attitude axis")
    ax[1][1].legend(fontsize=8)
    for label, tr in data["gc"].items():
        ax[1][2].plot(tr["t_s"], tr["e_a_deg"], label=label)
    ax[1][2].set_yscale("log")
    ax[1][2].set_xlabel("t [s]")
    ax[1][2].set_ylabel("GC attitude error [deg]")
    ax[1][2].set_title("GC, NT01, motor lag")
    ax[1][2].legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("docs/actuators"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    vehicle = load_vehicle(default_urdf_path())
    tau = lag_time_constant_s(vehicle, 1000.0)
    print("diagnosis flights ...", file=sys.stderr)
    data = {
        "tau_ms": 1e3 * tau,
        "hc_off": hc_trace(False),
        "hc_on": hc_trace(True),
        "gc": gc_flights(),
        "damping": damping_curves(tau),
    }
    print("allocation cost ...", file=sys.stderr)
    data["allocation"] = allocation_cost()
    (args.out / "actuators.json").write_text(json.dumps(data))
    figure(data, args.out / "actuators.png")
    off, on = data["hc_off"], data["hc_on"]
    a = data["allocation"]
    print(
        f"HC off: last sample t = {off['t_s'][-1]:.2f} s, f_c max {max(off['f_c_n']):.0f} N, "
        f"q_d-q max {max(off['qd_q_deg']):.0f} deg; on: f_c max {max(on['f_c_n']):.1f} N, "
        f"q_d-q max {max(on['qd_q_deg']):.1f} deg, e_a max {max(on['e_a_deg']):.1f} deg"
    )
    print(
        f"allocation per call, beyond reach: plain {a['plain_median_us']:.1f} us, bounded "
        f"{a['bounded_median_us']:.1f} us median ({a['bounded_p99_us']:.1f} us p99, "
        f"{a['calls']} calls)"
    )
    print(f"wrote {args.out / 'actuators.json'} and {args.out / 'actuators.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
