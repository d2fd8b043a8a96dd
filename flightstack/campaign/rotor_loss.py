"""The thesis report's "Rotor loss" section: HR01 on five rotors, every rotor stopped at three
moments of physics NT03 under each controller, the stack finding it and flying on
(``rotor_loss="fly-on"``: :mod:`flightstack.fault`, :mod:`flightstack.control.rotor_loss`).

Each row's outcome, from its ``loss_*`` columns (:func:`~flightstack.campaign.execute.
loss_columns`): which rotor was found and how soon, the worst error from the braking-and-holding
reference, and the first touchdown after the loss (the landing, or a fall before it)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightstack.campaign.plan import LOSS_CONTROLLERS, LOSS_MOMENTS, LOSS_PATHS

PATH_NAMES = {"motors": "per rotor", "attitude": "PX4"}

HOLD_M = 0.5  # issue 27's bounds: position kept within this ...
LANDING_M_S = 1.0  # ... and a landing at most this fast


def outcome(row: dict[str, Any]) -> str:
    """One case in words: diverged, the wrong rotor found, fell, or held/wandered and landed."""
    if row.get("diverged"):
        return "diverged"
    if row.get("found") != row["rotor"]:
        return f"found rotor {row.get('found')}" if row.get("found") else "not found"
    speed = row.get("touchdown_speed_m_s")
    if row.get("fell"):
        return f"fell at {speed:.2f} m/s"
    if speed is None:
        return "not landed"
    held = (row.get("hold_error_max_m") or 9.0) < HOLD_M
    landing = "landed" if speed <= LANDING_M_S else "landed hard"
    return ("held" if held else "wandered") + f", {landing} at {speed:.2f} m/s"


def table(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| path | controller | rotor | moment | found in [s] | worst error [m] | outcome |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {PATH_NAMES[r.get('path', 'motors')]} | {r['controller'].upper()} | {r['rotor']} "
            f"| {r['moment']} | {r.get('delay_s')} | {r.get('hold_error_max_m')} | {outcome(r)} |"
        )
    return out


def summary(rows: list[dict[str, Any]]) -> list[str]:
    """One line per controller: how many cases found, held, landed softly."""
    out = []
    for (path, _), c in ((p, c) for p in LOSS_PATHS for c in LOSS_CONTROLLERS):
        sel = [r for r in rows if r["controller"] == c and r.get("path", "motors") == path]
        if not sel:
            continue
        found = sum(r.get("found") == r["rotor"] for r in sel)
        held = sum((r.get("hold_error_max_m") or 9.0) < HOLD_M for r in sel)
        soft = sum(
            r.get("touchdown_speed_m_s") is not None
            and r["touchdown_speed_m_s"] <= LANDING_M_S
            and not r.get("fell")
            for r in sel
        )
        delays = [r["delay_s"] for r in sel if r.get("delay_s") is not None]
        after = f" (after {min(delays)}-{max(delays)} s)" if delays else ""
        out.append(
            f"- {PATH_NAMES[path]}, flying {c.upper()} before the loss: the right rotor found in "
            f"{found} of "
            f"{len(sel)}{after}, held within {HOLD_M} m in {held}, landed at <= {LANDING_M_S} "
            f"m/s with no fall in {soft}"
        )
    return out


def figure(rows: list[dict[str, Any]], path: Path) -> None:
    """The worst error from the reference per case, a panel per moment."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flown = [p for p, _ in LOSS_PATHS if any(r.get("path", "motors") == p for r in rows)]
    fig, axes = plt.subplots(
        len(flown), len(LOSS_MOMENTS), figsize=(12, 3.4 * len(flown)), sharey=True, squeeze=False
    )
    for row_axes, setpoint in zip(axes, flown):
        for ax, (moment, _) in zip(row_axes, LOSS_MOMENTS):
            for j, c in enumerate(LOSS_CONTROLLERS):
                sel = [
                    r for r in rows
                    if r["controller"] == c and r["moment"] == moment
                    and r.get("path", "motors") == setpoint
                ]  # fmt: skip
                x = [r["rotor"] + 0.25 * (j - 1) for r in sel]
                worst = [min(r.get("hold_error_max_m") or 0.0, 3.0) for r in sel]
                ax.bar(x, worst, width=0.25, label=c.upper())
            ax.axhline(HOLD_M, color="k", lw=0.8, ls="--")
            ax.set_title(f"{PATH_NAMES[setpoint]}, lost at: {moment}")
            ax.set_xlabel("rotor lost")
            ax.set_xticks(range(1, 7))
        row_axes[0].set_ylabel("worst error [m] (cut at 3)")
    axes[0][0].legend(title="flying before")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cases(
    value: Callable[[str, str], Any], error: Callable[[str], list[str]]
) -> list[dict[str, Any]]:
    """The rows of the section from a campaign's results: ``value(row_key, column)`` (None when
    absent), ``error(row_key)`` (a run's errors)."""
    rows = []
    every = (
        (p, c, m, n) for p in LOSS_PATHS for c in LOSS_CONTROLLERS for m in LOSS_MOMENTS
        for n in range(1, 7)
    )  # fmt: skip
    for (path, suffix), c, (moment, t_s), rotor in every:
        key = f"{c}/{rotor}/{moment}{suffix}"
        found = value(key, "loss_found")
        if found is None and not error(key):
            continue  # not flown
        rows.append({
            "path": path, "controller": c, "rotor": rotor, "moment": moment, "t_s": t_s,
            "found": None if found is None else int(found),
            "delay_s": value(key, "loss_delay_s"),
            "hold_error_max_m": value(key, "loss_hold_error_max_m"),
            "touchdown_speed_m_s": value(key, "loss_touchdown_speed_m_s"),
            "fell": bool(value(key, "loss_fell")),
            "diverged": any("diverged" in e for e in error(key)),
        })  # fmt: skip
    return rows


def section(
    value: Callable[[str, str], Any], error: Callable[[str], list[str]], out: Path, quick: bool
) -> list[str]:
    """Markdown lines of the section, and its figure in ``out``."""
    lines = [
        "Physics NT03 (100 Hz, saturation and motor lag on), each rotor stopped when hovering "
        "(8 s, rolled -7°), just after the attitude step (33.4 s) and mid-circle (40 s), under "
        "each controller, on both setpoint paths. Per rotor, the residual detector names a "
        "rotor; through PX4's attitude interface, PX4's failure detector (ESC current) removes "
        "the motor from its allocation (CA_FAILURE_MODE 1) and the stack names it from the ESC "
        "telemetry (ESC_STATUS at 50 Hz). The rotor-loss cascade then flies on the other five "
        "(the yaw given up; on PX4's path its attitude and thrust are the setpoint), brakes, "
        "holds 3 s and lands at 0.5 m/s.",
        "",
    ]
    if quick:
        return lines + ["Not flown with `--quick` (the losses happen at 8-40 s).", ""]
    rows = cases(value, error)
    if not rows:
        return lines + ["No run of this group is in the store.", ""]
    figure(rows, out / "fig_rotor_loss.png")
    return lines + ["![worst error per case](fig_rotor_loss.png)", "", *table(rows), "",
                    *summary(rows), ""]  # fmt: skip
