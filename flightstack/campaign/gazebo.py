"""The report's section "What explains Table 4.18": each candidate effect, its verdicts, a figure.

The thesis explains its Gazebo result (HC better than FC on attitude, FC slightly better on
position; Tables 4.18/4.19) by the physics engine breaking the FC's linear model.  The runs
(``plan.GAZEBO_EFFECTS``) fly HC and FC on physics NT03 in process under each effect alone and
all together; this module judges, per effect and reference policy, whether both claims hold.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from flightstack.campaign.plan import GAZEBO_EFFECTS, Effect

# mean(row_key, policy, column) -> value (NaN when the run is missing or failed)
Mean = Callable[[str, str, str], float]


def verdicts(mean: Mean, effect: Effect, policy: str) -> tuple[bool, bool]:
    """(HC beats FC on attitude, FC better on position) for one effect and policy."""
    ea_hc, ea_fc = (mean(f"{effect.name}/{c}", policy, "ea_deg") for c in ("HC", "FC"))
    ep_hc, ep_fc = (mean(f"{effect.name}/{c}", policy, "ep_norm_m") for c in ("HC", "FC"))
    return ea_hc < ea_fc, ep_fc < ep_hc


def robust(means: list[Mean], effect: Effect, policy: str) -> tuple[bool | None, bool | None]:
    """:func:`verdicts` taken on every variant of the campaign (its sensitive runs replaced
    by their nudged flights, sensitivity.py); None where they disagree.  A missing value is
    no verdict (False)."""
    seen = []
    for mean in means:
        vals = [
            mean(f"{effect.name}/{c}", policy, col)
            for col in ("ep_norm_m", "ea_deg")
            for c in ("HC", "FC")
        ]
        seen.append(
            (False, False) if any(math.isnan(v) for v in vals) else verdicts(mean, effect, policy)
        )
    return tuple(  # type: ignore[return-value]
        seen[0][i] if all(v[i] == seen[0][i] for v in seen) else None for i in (0, 1)
    )


def _yes(v: bool | None) -> str:
    return "sensitive †" if v is None else ("yes" if v else "no")


def _cell(v: float) -> str:
    return "—" if math.isnan(v) else f"{v:.4g}"


def section(
    means: list[Mean],
    policies: tuple[str, ...],
    out: Path,
    sensitive: Callable[[str, str], bool] | None = None,
) -> list[str]:
    """Markdown lines of the section (table, verdicts, conclusion) and its figure in ``out``.

    ``means[0]`` is the campaign's; ``means[1:]`` the same with its sensitive runs replaced
    by their nudged flights (a verdict on which they disagree is *sensitive*); ``sensitive``
    (row key, policy) marks the rows whose runs move with their last bits."""
    mean = means[0]
    lines = [
        "HC and FC on NT03 with the `physics` gains in process (100 Hz control, 1 kHz physics, "
        "motor lag and saturation, ground), each candidate effect alone and all together. Thesis "
        "(Gazebo): HC better on attitude (e_a 0.433° vs 2.1°), FC slightly better on position.",
        "",
        "| effect | policy | ‖e_p‖ HC [m] | ‖e_p‖ FC [m] | e_a HC [°] | e_a FC [°] "
        "| HC beats FC on attitude | FC better on position |",
        "|---|---|---|---|---|---|---|---|",
    ]
    reproduced: list[str] = []
    unsure: list[str] = []
    for e in GAZEBO_EFFECTS:
        for policy in policies:
            vals = [
                mean(f"{e.name}/{c}", policy, col)
                for col in ("ep_norm_m", "ea_deg")
                for c in ("HC", "FC")
            ]
            att, pos = robust(means, e, policy)
            if att and pos:
                reproduced.append(f"{e.label} ({policy})")
            elif att is not False and pos is not False:
                unsure.append(f"{e.label} ({policy})")
            moves = sensitive is not None and any(
                sensitive(f"{e.name}/{c}", policy) for c in ("HC", "FC")
            )
            lines.append(
                f"| {e.label}{' †' if moves else ''} | {policy} | "
                + " | ".join(_cell(v) for v in vals)
                + f" | {_yes(att)} | {_yes(pos)} |"
            )
    if unsure:
        lines += [
            "",
            "Sensitive (both claims hold in some of the nudged flights of their runs, not in "
            "all; their last bits decide): " + "; ".join(unsure) + ".",
        ]
    lines.append("")
    if reproduced:
        lines.append("Both thesis claims hold under: " + "; ".join(reproduced) + ".")
        if all(label.startswith("delay") for label in reproduced):
            lines += [
                "",
                "Only a transport delay reproduces the ordering. What the thesis attributes to "
                "the physics engine breaking the FC's linearity assumption is reproduced here by "
                "the loop's delay alone, on a plant whose FC model is otherwise as valid as in "
                "the numerical tests (the aerodynamics and the wind do not flip it): the FC's LQR "
                "gain, designed for an undelayed model, loses its margin to delay before the "
                "HC's cascade does. Table 4.18 then speaks for the HC's tolerance of delay, not "
                "against the FC's linear model, and the case for the HC outdoors rests on the "
                "delay of the loop it runs in.",
            ]
    else:
        lines.append(
            "Under no effect, alone or together, do both thesis claims hold, so none of them "
            "explains the thesis' Gazebo ordering by itself."
        )
    flipped = [e for e in GAZEBO_EFFECTS if any(robust(means, e, p)[0] for p in policies)]
    fc_lost = all(robust(means, e, p)[1] is False for e in flipped for p in policies)
    if flipped and not reproduced and fc_lost:
        lines += [
            "",
            "The attitude ordering flips (HC better) only under "
            + ", ".join(e.label for e in flipped)
            + ", and there the FC has lost its position tracking too: the delay is past the "
            "margin of its LQR gain, designed for an undelayed model, while the HC's cascade "
            "still flies. Rotor aerodynamics, wind, turbulence and sensor noise all leave the "
            "FC the better attitude. What the thesis attributes to the physics engine breaking "
            "the FC's linearity assumption is not reproduced by the physical effects modelled "
            "here; a loop delay close to the FC's stability margin is the one mechanism found "
            "that takes the FC's attitude below the HC's, so the case for the HC outdoors is "
            "its tolerance of delay, which Table 4.18 alone does not establish.",
        ]
    for policy in policies:
        flips = [
            e.delay_ms
            for e in GAZEBO_EFFECTS
            if e.name.startswith("delay") and robust(means, e, policy)[0]
        ]
        lines.append(
            f"- `{policy}`: "
            + (
                f"HC beats FC on attitude from a delay of {min(flips):g} ms on"
                if flips
                else "no delay up to 50 ms makes HC beat FC on attitude"
            )
            + "."
        )
    lines.append("")
    fig = figure(mean, policies, out)
    if fig:
        lines += [f"![{fig}]({fig})", ""]
    return lines


def figure(mean: Mean, policies: tuple[str, ...], out: Path) -> str | None:
    """e_a(HC) - e_a(FC) against delay and against wind, one line per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    delays = [e for e in GAZEBO_EFFECTS if e.name == "none" or e.name.startswith("delay")]
    winds = [e for e in GAZEBO_EFFECTS if e.name in ("aero", "wind2", "wind5")]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    drawn = False
    for policy in policies:
        for ax, effects, x in ((ax1, delays, "delay_ms"), (ax2, winds, "wind_m_s")):
            xs, ys = [], []
            for e in effects:
                d = mean(f"{e.name}/HC", policy, "ea_deg") - mean(f"{e.name}/FC", policy, "ea_deg")
                if not math.isnan(d):
                    xs.append(getattr(e, x))
                    ys.append(d)
            if xs:
                ax.plot(xs, ys, "o-", label=policy)
                drawn = True
    for ax, label in (
        (ax1, "odometry delay [ms]"),
        (ax2, "mean wind [m/s] (with aero, turbulence)"),
    ):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("e_a(HC) − e_a(FC) [deg]  (< 0: HC better)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    ax1.set_yscale("symlog", linthresh=1.0)  # tenths of a degree and a lost vehicle on one axis
    fig.suptitle("What explains Table 4.18: HC minus FC attitude error on physics NT03")
    name = "fig_gazebo_effects.png"
    if drawn:
        fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name if drawn else None
