"""HR01 on five rotors: every rotor lost at three moments of physics NT03, under each controller.

Run: ``.venv/bin/python bench/rotor_loss_table.py [--out docs/rotor-loss] [--jobs 2]``

Each run is physics NT03 (100 Hz, saturation and motor lag on) with ``rotor_loss="fly-on"``:
rotor N stops at 8 s (hovering at 2 m, rolled -7°), at 33.4 s (just after the attitude step of
33.3 s, on the circle) or at 40 s (mid-circle, 0.64 m/s); the residual detector names a rotor,
the cascade of ``flightstack/control/rotor_loss.py`` takes over, brakes, holds 3 s and lands at
0.5 m/s.  Writes ``rotor-loss.md`` (the table), ``rotor-loss.json`` and ``rotor-loss.png``
(the worst error from the reference while braking and holding, per case) to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

MOMENTS = (("hover", 8.0), ("attitude step", 33.4), ("mid-circle", 40.0))
CONTROLLERS = ("hc", "fc", "gc")


def one(case: tuple[str, int, str, float]) -> dict:
    from flightstack.runtime.runner import physics_nt03, run_closed_loop

    controller, rotor, moment, t_s = case
    cfg = dataclasses.replace(
        physics_nt03(controller, aero=False), saturate=True, motor_lag=True,
        rotor_failures=(f"{rotor}@{t_s}",), rotor_loss="fly-on",
    )  # fmt: skip
    res = run_closed_loop(cfg)
    r = res.rotor_loss or {}
    det = r.get("detected") or {}
    return {
        "controller": controller, "rotor": rotor, "moment": moment, "t_s": t_s,
        "found": det.get("rotor"), "delay_s": r.get("delay_s"),
        "hold_error_max_m": r.get("hold_error_max_m"), "tilt_deg": r.get("hover_tilt_deg"),
        "touchdown_speed_m_s": r.get("touchdown_speed_m_s"), "fell": r.get("fell"),
        "diverged": res.diverged,
    }  # fmt: skip


def outcome(row: dict) -> str:
    if row["diverged"]:
        return "diverged"
    if row["found"] != row["rotor"]:
        return f"found rotor {row['found']}"
    if row["fell"]:
        return f"fell at {row['touchdown_speed_m_s']:.2f} m/s"
    speed = row["touchdown_speed_m_s"]
    if speed is None:
        return "not landed"
    held = row["hold_error_max_m"] < 0.5
    landing = "landed" if speed <= 1.0 else "landed hard"
    return ("held" if held else "wandered") + f", {landing} at {speed:.2f} m/s"


def table(rows: list[dict]) -> str:
    out = [
        "| controller | rotor | moment | found in [s] | worst error [m] | outcome |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['controller'].upper()} | {r['rotor']} | {r['moment']} | "
            f"{r['delay_s']} | {r['hold_error_max_m']} | {outcome(r)} |"
        )
    return "\n".join(out)


def summary(rows: list[dict]) -> str:
    """One line per controller: how many cases held within 0.5 m and landed at <= 1 m/s."""
    out = []
    for c in CONTROLLERS:
        sel = [r for r in rows if r["controller"] == c]
        found = sum(r["found"] == r["rotor"] for r in sel)
        held = sum((r["hold_error_max_m"] or 9.0) < 0.5 for r in sel)
        soft = sum(r["touchdown_speed_m_s"] is not None and r["touchdown_speed_m_s"] <= 1.0
                   and not r["fell"] for r in sel)  # fmt: skip
        delays = [r["delay_s"] for r in sel if r["delay_s"] is not None]
        out.append(
            f"- flying {c.upper()} before the loss: the right rotor found in {found} of "
            f"{len(sel)} (after {min(delays)}-{max(delays)} s), held within 0.5 m in {held}, "
            f"landed at <= 1 m/s with no fall in {soft}"
        )
    return "\n".join(out)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(MOMENTS), figsize=(12, 3.6), sharey=True)
    for ax, (moment, _) in zip(axes, MOMENTS):
        for j, c in enumerate(CONTROLLERS):
            sel = [r for r in rows if r["controller"] == c and r["moment"] == moment]
            x = [r["rotor"] + 0.25 * (j - 1) for r in sel]
            ax.bar(x, [r["hold_error_max_m"] or 0.0 for r in sel], width=0.25, label=c.upper())
        ax.axhline(0.5, color="k", lw=0.8, ls="--")
        ax.set_title(f"lost at: {moment}")
        ax.set_xlabel("rotor lost")
        ax.set_xticks(range(1, 7))
    axes[0].set_ylabel("worst error from the reference [m]")
    axes[0].legend(title="flying before")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/rotor-loss"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    cases = [(c, n, m, t) for c in CONTROLLERS for m, t in MOMENTS for n in range(1, 7)]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(one, cases))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rotor-loss.json").write_text(json.dumps(rows, indent=1))
    figure(rows, args.out / "rotor-loss.png")
    md = table(rows) + "\n\n" + summary(rows)
    (args.out / "rotor-loss.md").write_text(
        "# HR01 on five rotors\n\nWritten by `bench/rotor_loss_table.py` (its docstring says what "
        "each run is).\n\n![worst error per case](rotor-loss.png)\n\n" + md + "\n"
    )
    print(md)


if __name__ == "__main__":
    main()
