"""Which campaign runs hang on their last bits, and how far they spread.

A run's numbers depend on rounding: another CPU's BLAS kernels, NumPy's SIMD paths or the
compiler's code change its last bits, and a flight near a stability margin (a delay that
almost destabilises it, rotors that saturate) grows them into other KPIs or another outcome
(a rerun on another x86-64 moved 14 of 318 runs by more than 1 %).  So that no verdict of the
report hangs on them, the campaign flies each run that can sit near a margin (in process, with
real rotors or a delayed loop; ideal, undelayed flights stay within ~1e-9 of themselves) once
more with its initial state nudged by a few ulps
(:func:`flightstack.runtime.runner.nudged_state`).  A run whose twin differs (another outcome,
or a KPI by more than :data:`SENSITIVE_REL`) is *sensitive*: it is flown under more nudges,
:data:`ENSEMBLE` flights in all, and the report gives their spread and marks every verdict that
changes within it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import Any

from flightstack.campaign.plan import CampaignRun, run_key

# members of a sensitive run's ensemble: the plain flight and nudges 1 .. ENSEMBLE - 1
ENSEMBLE = 6
# a KPI of the nudged twin further than this (relative) from the plain flight's is sensitive:
# the report's fourth significant digit.  Measured on the thesis campaign (318 runs, 205
# probed): the twins of steady flights moved their KPIs by 1e-16 .. 6e-7, those of flights
# past a margin by 8e-3 .. 9; the bound sits in the gap, 2 decades from either side
SENSITIVE_REL = 1e-4
# a divergence time that moves by more than this [s] is sensitive too
SENSITIVE_T_S = 0.05
KPIS = ("u_norm_hz", "ep_norm_m", "ea_deg", "msi")


def probed(run: CampaignRun) -> bool:
    """Whether ``run`` gets a nudged twin: in process (a MAVLink run's vehicle starts where
    the task says), with saturating or lagging rotors or a delayed loop."""
    c = run.config
    return not run.mavlink and (
        c.saturate or c.motor_lag or c.delay_ms > 0 or c.command_delay_ms > 0
    )


def nudged(run: CampaignRun, nudge: int) -> CampaignRun:
    """``run`` with its initial state nudged (``nudge`` > 0), under its own key."""
    cfg = dataclasses.replace(run.config, nudge=nudge)
    return CampaignRun(run_key(cfg, run.mavlink), cfg, run.mavlink, keep_series=False)


def twins(runs: list[CampaignRun]) -> list[CampaignRun]:
    """The first nudge of every probed run."""
    return [nudged(r, 1) for r in runs if probed(r)]


def more_members(runs: list[CampaignRun]) -> list[CampaignRun]:
    """The rest of the ensembles of ``runs`` (nudges 2 .. ENSEMBLE - 1)."""
    return [nudged(r, k) for r in runs for k in range(2, ENSEMBLE)]


def diverged_at(result: dict[str, Any]) -> float | None:
    """The time a failed run diverged at [s] (inf for another failure), None when it flew."""
    err = result.get("error")
    if not err:
        return None
    m = re.search(r"t = ([0-9.]+) s", err)
    return float(m.group(1)) if m else math.inf


def differs(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two flights of one run tell different stories: one diverges and the other not,
    they diverge at times :data:`SENSITIVE_T_S` apart, or a KPI moves by more than
    :data:`SENSITIVE_REL`."""
    ta, tb = diverged_at(a), diverged_at(b)
    if (ta is None) != (tb is None):
        return True
    if ta is not None and tb is not None and not (ta == tb or abs(ta - tb) <= SENSITIVE_T_S):
        return True
    ka, kb = a.get("kpi"), b.get("kpi")
    if (ka is None) != (kb is None):
        return True
    if ka is None or kb is None:
        return False
    for col in KPIS:
        x, y = float(ka[col]), float(kb[col])
        if not math.isclose(x, y, rel_tol=SENSITIVE_REL, abs_tol=1e-300):
            return True
    return False


@dataclass
class Spread:
    """The campaign's last-bit probe: how many runs it probed and, per sensitive run key, its
    ensemble's results (plain flight first)."""

    probed: int = 0
    members: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    @property
    def sensitive(self) -> set[str]:
        return set(self.members)

    def variants(self, results: dict[str, dict[str, Any]]) -> list[dict[str, dict[str, Any]]]:
        """``results`` once per ensemble member: member k replaces every sensitive run by its
        k-th flight (member 0 is ``results`` itself)."""
        out = [results]
        for k in range(1, ENSEMBLE):
            out.append({**results, **{key: m[k] for key, m in self.members.items()}})
        return out


def sensitive_runs(
    runs: list[CampaignRun], results: dict[str, dict[str, Any]], twin: dict[str, dict[str, Any]]
) -> list[CampaignRun]:
    """The probed runs whose nudged twin tells another story."""
    out = []
    for r in runs:
        t = nudged(r, 1).key
        if probed(r) and r.key in results and t in twin and differs(results[r.key], twin[t]):
            out.append(r)
    return out


def spread(
    runs: list[CampaignRun],
    results: dict[str, dict[str, Any]],
    flown: dict[str, dict[str, Any]],
) -> Spread:
    """The :class:`Spread` of a campaign from its ``results`` and the ``flown`` nudged runs
    (twins and further members); a sensitive run with a member missing (an interrupted
    campaign) is left out."""
    s = Spread(probed=sum(1 for r in runs if probed(r)))
    for r in sensitive_runs(runs, results, flown):
        members = [results[r.key]] + [flown.get(nudged(r, k).key) for k in range(1, ENSEMBLE)]
        if all(m is not None for m in members):
            s.members[r.key] = [m for m in members if m is not None]
    return s


def _range(values: list[float]) -> str:
    if not values:
        return "—"
    lo, hi = min(values), max(values)
    return f"{lo:.4g}" if lo == hi else f"{lo:.4g} – {hi:.4g}"


def spread_section(s: Spread, results: dict[str, dict[str, Any]]) -> list[str]:
    """Markdown lines of the report's section on the last-bits probe."""
    from flightstack.runtime.runner import NUDGE_M

    lines = [
        "## Sensitivity to the last bits",
        "",
        f"{s.probed} runs that can sit near a stability margin (in process, with saturating or "
        "lagging rotors or a delayed loop) were flown a second time from an initial position "
        f"nudged by {NUDGE_M:.2g} m (a few ulps; `nudge` in kpis.csv's columns). "
        f"{len(s.members)} of them tell another story (another outcome, a divergence more than "
        f"{SENSITIVE_T_S:g} s earlier or later, or a KPI moved by more than {SENSITIVE_REL:g} "
        f"relative) and were flown under {ENSEMBLE - 1} nudges in all. They are the runs whose "
        "numbers another CPU changes (other BLAS kernels, SIMD paths or compiled code round "
        "differently): their table rows and cells carry †, the numbers shown are the plain "
        "flight's, and a verdict that differs between the flights of an ensemble is marked "
        "**sensitive** instead of being decided by the last bits of one machine. The other "
        f"runs' KPIs moved by less than {SENSITIVE_REL:g} relative.",
        "",
    ]
    if not s.members:
        return lines
    lines += [
        f"| run | diverged (of {ENSEMBLE}) | ‖e_p‖ [m] | e_a [°] | ‖u‖ [Hz] |",
        "|---|---|---|---|---|",
    ]
    for key in sorted(s.members):
        members = s.members[key]
        times = [t for t in (diverged_at(m) for m in members) if t is not None]
        div = str(len(times))
        if times:
            div += f" (at {_range(times)} s)" if all(math.isfinite(t) for t in times) else ""
        cols = [
            _range([float(m["kpi"][c]) for m in members if m.get("kpi")])
            for c in ("ep_norm_m", "ea_deg", "u_norm_hz")
        ]
        lines.append(f"| `{key}` | {div} | " + " | ".join(cols) + " |")
    lines.append("")
    return lines
