"""HR01 on five rotors: every rotor lost at three moments of physics NT03, under each controller,
on both setpoint paths.

Run: ``.venv/bin/python bench/rotor_loss_table.py [--out docs/rotor-loss] [--jobs 2]``

The same runs as the thesis report's "Rotor loss" section (``flightstack/campaign/plan.py``'s
``rotor_loss_rows``, its table and figure from ``flightstack/campaign/rotor_loss.py``), flown
alone.  Each run is physics NT03 (100 Hz, saturation and motor lag on) with
``rotor_loss="fly-on"``:
rotor N stops at 8 s (hovering at 2 m, rolled -7°), at 33.4 s (just after the attitude step of
33.3 s, on the circle) or at 40 s (mid-circle, 0.64 m/s); the residual detector names a rotor,
the cascade of ``flightstack/control/rotor_loss.py`` takes over, brakes, holds 3 s and lands at
0.5 m/s.  On PX4's path (``setpoint="attitude"``) the in-process PX4 finds the motor by its
ESC current and removes it from its allocation (CA_FAILURE_MODE 1), the stack names it from the
ESC telemetry and sends the cascade's attitude and thrust.  Writes ``rotor-loss.md`` (the
table), ``rotor-loss.json`` and ``rotor-loss.png``
(the worst error from the reference while braking and holding, per case) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def one(case: tuple[str, str, str, int, str, float]) -> dict:
    """One case, flown (the campaign's row of the same key, flown alone)."""
    from flightstack.campaign.plan import rotor_loss_rows
    from flightstack.runtime.runner import run_closed_loop

    path, suffix, controller, rotor, moment, t_s = case
    key = f"{controller}/{rotor}/{moment}{suffix}"
    row = next(r for r in rotor_loss_rows() if r.thesis_key == key)
    res = run_closed_loop(row.config)
    r = res.rotor_loss or {}
    det = r.get("detected") or {}
    return {
        "path": path, "controller": controller, "rotor": rotor, "moment": moment, "t_s": t_s,
        "found": det.get("rotor"), "delay_s": r.get("delay_s"),
        "hold_error_max_m": r.get("hold_error_max_m"), "tilt_deg": r.get("hover_tilt_deg"),
        "touchdown_speed_m_s": r.get("touchdown_speed_m_s"), "fell": r.get("fell"),
        "diverged": res.diverged,
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/rotor-loss"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    from flightstack.campaign.plan import LOSS_CONTROLLERS, LOSS_MOMENTS, LOSS_PATHS
    from flightstack.campaign.rotor_loss import figure, summary, table

    cases = [
        (p, s, c, n, m, t)
        for p, s in LOSS_PATHS
        for c in LOSS_CONTROLLERS
        for m, t in LOSS_MOMENTS
        for n in range(1, 7)
    ]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, cases))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rotor-loss.json").write_text(json.dumps(rows, indent=1))
    figure(rows, args.out / "rotor-loss.png")
    md = "\n".join(table(rows)) + "\n\n" + "\n".join(summary(rows))
    (args.out / "rotor-loss.md").write_text(
        "# HR01 on five rotors\n\nWritten by `bench/rotor_loss_table.py` (its docstring says what "
        "each run is).\n\n![worst error per case](rotor-loss.png)\n\n" + md + "\n"
    )
    print(md)


if __name__ == "__main__":
    main()
