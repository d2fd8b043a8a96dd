"""The report's section "Real actuators": every controller under bounded and lagging rotors.

The runs (``plan.actuator_rows``) fly each controller on NT01 (numerical gains, 1 kHz) and on
NT03 (physics gains, 100 Hz control, 1 kHz physics, in process) with ideal rotors, speed
saturation, motor lag and both, under the ``exact`` and ``smooth`` reference policies, once
with the thesis' laws unchanged (protection off) and once with actuator protection
(SPEC section 14, docs/actuators.md).  This module tabulates them, states the acceptance
checks of the protection and draws one figure.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

from flightstack.campaign.plan import ACTUATOR_CONTROLLERS, ACTUATOR_SETTINGS

# mean(row_key, policy, column) -> value (NaN when missing); errors(row_key, policy) -> list;
# flown(row_key, policy) -> whether the campaign planned the run (--quick flies a corner)
Mean = Callable[[str, str, str], float]
Errors = Callable[[str, str], list[str]]
Flown = Callable[[str, str], bool]

# the acceptance bound of the protected HC and FC on NT01 with saturation and lag [m]
EP_BOUND_M = 0.02


def _diverged_at(errors: list[str]) -> str | None:
    if not errors:
        return None
    m = re.search(r"t = ([0-9.]+) s", errors[0])
    return f"diverged at {float(m.group(1)):.1f} s" if m else "failed"


def _cells(mean: Mean, errors: Errors, key: str, policy: str) -> list[str]:
    bad = _diverged_at(errors(key, policy))
    if bad:
        return [f"**{bad}**", "—", "—", "—", "—"]
    ep, ea, msi, sat = (
        mean(key, policy, c) for c in ("ep_norm_m", "ea_deg", "msi", "saturated_share")
    )
    if math.isnan(ep):
        return ["not run", "—", "—", "—", "—"]
    return ["ok", f"{1e3 * ep:.3g}", f"{ea:.3g}", f"{msi:.3g}", f"{100 * sat:.2g}"]


def section(
    means: list[Mean],
    errors: list[Errors],
    flown: Flown,
    policies: tuple[str, ...],
    out: Path,
    quick: bool,
    sensitive: Flown | None = None,
) -> list[str]:
    """Markdown lines of the section and its figure in ``out``.

    ``means[0]``/``errors[0]`` are the campaign's; the others the same with its sensitive runs
    replaced by their nudged flights (sensitivity.py): a flight counts as diverged when it
    diverges in all of them, a sensitive flight that does not is counted apart (whether it
    crosses the divergence bound is its last bits' matter), and a check that they decide
    differently is *sensitive*; ``sensitive`` (row key, policy) marks the cells whose runs move
    with their last bits (†)."""
    mean, error = means[0], errors[0]
    lines = [
        "Beyond the thesis: every controller with bounded rotor speeds (`saturation`), "
        "first-order motor lag from the URDF (`lag`) and both, beside ideal rotors; NT01 with the "
        "numerical gains at 1 kHz, NT03 with the physics gains at 100 Hz (in process, 1 kHz "
        "physics, ground). *off*: the thesis' laws unchanged; *on*: actuator protection (a "
        "bounded allocation that keeps torque before collective force, anti-windup of every "
        "integrating state, GC gains fit for the URDF's motor lag; docs/actuators.md). "
        "‖e_p‖ in mm; *sat %*: share of control instants with a rotor command on or beyond "
        "[0, u_max]; †: the run's numbers move with its last bits (see the section on them).",
        "",
    ]
    mine = tuple(p for p in policies if p in ("exact", "smooth"))
    head = "‖e_p‖ [mm] | e_a [°] | MSI | sat %"
    diverged = {"off": 0, "on": 0}
    unsure = {"off": 0, "on": 0}
    total = 0
    for task in ("nt01", "nt03"):
        lines += [
            f"**{task.upper()}**",
            "",
            f"| controller | rotors | policy | off | {head} | on | {head} |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for c in ACTUATOR_CONTROLLERS:
            for name, _, _ in ACTUATOR_SETTINGS:
                for policy in mine:
                    if not flown(f"{task}/{c}/{name}/off", policy):
                        continue
                    row = [c, name, policy]
                    for prot in ("off", "on"):
                        key = f"{task}/{c}/{name}/{prot}"
                        cells = _cells(mean, error, key, policy)
                        lost = [bool(_diverged_at(err(key, policy))) for err in errors]
                        moves = sensitive is not None and sensitive(key, policy)
                        if moves:
                            cells[0] += " †" + (
                                f" (diverges in {sum(lost)} of {len(lost)})"
                                if any(lost) and not all(lost)
                                else ""
                            )
                        # a flight past its margin that stays under the divergence bound in a
                        # few nudged flights would cross it in others: its outcome is its
                        # last bits', unless every flight of the ensemble diverges
                        diverged[prot] += all(lost)
                        unsure[prot] += moves and not all(lost)
                        row += cells
                    total += 1
                    lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    lines += _checks(means, errors, mine, diverged, unsure, total, quick)
    fig = figure(mean, error, mine, out)
    if fig:
        lines += [f"![{fig}]({fig})", ""]
    return lines


def _checks(
    means: list[Mean],
    errors: list[Errors],
    policies: tuple[str, ...],
    diverged: dict[str, int],
    unsure: dict[str, int],
    total: int,
    quick: bool,
) -> list[str]:
    def maybe(prot: str) -> str:
        return (
            f" (and {unsure[prot]} † whose last bits decide whether they do)"
            if unsure[prot]
            else ""
        )

    lines = [
        f"Diverged: {diverged['off']} of {total} flights with protection off{maybe('off')}, "
        f"{diverged['on']} of {total} with it on{maybe('on')}"
        + (
            " (quick: HC and GC, ideal rotors and both effects, short durations; most steps "
            "of NT01 happen after them)."
            if quick
            else "."
        ),
        "",
    ]
    worst = [_worst_protected(m, e, policies) for m, e in zip(means, errors)]
    if worst[0] is not None:
        w = worst[0]
        held = {x <= EP_BOUND_M for x in worst if x is not None}
        verdict = "sensitive †" if len(held) > 1 else ("holds" if w <= EP_BOUND_M else "fails")
        lines += [
            f"Protected HC and FC on NT01 with saturation and lag: largest ‖e_p‖ "
            f"{1e3 * w:.3g} mm (bound {1e3 * EP_BOUND_M:g} mm: {verdict}).",
            "",
        ]
    mean = means[0]
    # the cost of protection where nothing saturates: the ideal rows, on against off
    costs = []
    for task in ("nt01", "nt03"):
        for c in ACTUATOR_CONTROLLERS:
            for policy in policies:
                off, on = (
                    mean(f"{task}/{c}/ideal/{p}", policy, "ep_norm_m") for p in ("off", "on")
                )
                if off > 0 and not math.isnan(on) and not math.isnan(off):
                    costs.append((on / off, f"{c} {task} {policy}"))
    if costs:
        same = [label for ratio, label in costs if abs(ratio - 1.0) < 1e-9]
        other = [f"{label} ×{ratio:.3g}" for ratio, label in costs if abs(ratio - 1.0) >= 1e-9]
        lines += [
            "Cost on ideal rotors (‖e_p‖ with protection on / off): "
            f"identical in {len(same)} of {len(costs)} flights (nothing saturated, the laws are "
            "untouched)" + (f"; different: {', '.join(other)}." if other else "."),
            "",
        ]
    return lines


def _worst_protected(mean: Mean, errors: Errors, policies: tuple[str, ...]) -> float | None:
    """The largest ‖e_p‖ of the protected HC and FC on NT01 with both effects (inf when one
    diverged), None when none was flown."""
    worst = []
    for c in ("hc", "fc"):
        for policy in policies:
            ep = mean(f"nt01/{c}/both/on", policy, "ep_norm_m")
            worst.append(ep if not errors(f"nt01/{c}/both/on", policy) else math.inf)
    return max(worst) if worst else None


def figure(mean: Mean, errors: Errors, policies: tuple[str, ...], out: Path) -> str | None:
    """‖e_p‖ on NT01 per controller and rotor setting, protection off against on."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not policies:
        return None
    fig, axes = plt.subplots(
        1, len(policies), figsize=(6 * len(policies), 4), constrained_layout=True, squeeze=False
    )
    drawn = False
    ceiling = 10.0  # diverged flights drawn at the divergence bound [m]
    for ax, policy in zip(axes[0], policies):
        width = 0.8 / (2 * len(ACTUATOR_SETTINGS))
        for j, (name, _, _) in enumerate(ACTUATOR_SETTINGS):
            for k, prot in enumerate(("off", "on")):
                xs, ys, hatch = [], [], []
                for i, c in enumerate(ACTUATOR_CONTROLLERS):
                    key = f"nt01/{c}/{name}/{prot}"
                    v = ceiling if errors(key, policy) else mean(key, policy, "ep_norm_m")
                    if math.isnan(v):
                        continue
                    xs.append(i + (2 * j + k - len(ACTUATOR_SETTINGS)) * width)
                    ys.append(max(v, 1e-6))
                    hatch.append(v == ceiling)
                if xs:
                    bars = ax.bar(
                        xs,
                        ys,
                        width,
                        color=f"C{j}",
                        alpha=0.35 if prot == "off" else 1.0,
                        label=f"{name}, {prot}",
                    )
                    for b, h in zip(bars, hatch):
                        if h:
                            b.set_hatch("xx")
                    drawn = True
        ax.set_yscale("log")
        ax.set_xticks(range(len(ACTUATOR_CONTROLLERS)), ACTUATOR_CONTROLLERS)
        ax.set_ylabel("‖e_p‖ [m]  (hatched: diverged)")
        ax.set_title(f"NT01, {policy} references")
        ax.axhline(EP_BOUND_M, color="k", lw=0.8, ls="--")
    if drawn:
        axes[0][-1].legend(fontsize=7, ncol=2)
    fig.suptitle("Real actuators: protection off (pale) against on (solid)")
    name = "fig_actuators.png"
    if drawn:
        fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name if drawn else None
