"""The thesis-reproduction report: tables beside the thesis, claims with verdicts, figures, CSV."""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from flightstack.campaign.actuators import section as actuator_section
from flightstack.campaign.gazebo import section as gazebo_section
from flightstack.campaign.identify import IDENTIFIED
from flightstack.campaign.identify_report import section as identify_section
from flightstack.campaign.plan import (
    ACTUATOR_GROUP,
    GAZEBO_GROUP,
    KPI_COLS,
    KPI_HEAD,
    QUICK_DURATION_S,
    RMSE_COLS,
    RMSE_HEAD,
    ROTOR_LOSS_GROUP,
    Group,
    thesis_groups,
    thesis_values,
)
from flightstack.campaign.rotor_loss import section as rotor_loss_section
from flightstack.campaign.sensitivity import Spread, spread_section
from flightstack.tasks import REFERENCE_POLICIES


class Lookup:
    """Aggregated KPIs per (group, thesis row, policy): mean and std over seeds."""

    def __init__(
        self,
        results: dict[str, dict[str, Any]],
        index: dict[tuple[str, str, str, int], str],
        sensitive: set[str] | frozenset[str] = frozenset(),
    ) -> None:
        self.results, self.index, self.sensitive_keys = results, index, sensitive

    def sensitive(self, group: str, row: str, policy: str) -> bool:
        """Whether a run behind the row moves with its last bits (sensitivity.py)."""
        return any(
            k in self.sensitive_keys
            for (g, r, p, _), k in self.index.items()
            if g == group and r == row and p == policy
        )

    def runs(self, group: str, row: str, policy: str) -> list[dict[str, Any]]:
        keys = [
            k for (g, r, p, _), k in self.index.items() if g == group and r == row and p == policy
        ]
        return [self.results[k] for k in keys if k in self.results]

    def planned(self, group: str, row: str, policy: str) -> bool:
        return any(g == group and r == row and p == policy for (g, r, p, _) in self.index)

    def group_planned(self, group: str, policy: str) -> bool:
        return any(g == group and p == policy for (g, _, p, _) in self.index)

    def values(self, group: str, row: str, policy: str, col: str) -> list[float]:
        out = []
        for res in self.runs(group, row, policy):
            k = res.get("kpi")
            if k is None:
                continue
            v = k["rmse"][col] if col in RMSE_COLS else k.get(col)
            if v is not None:  # saturated_share: absent from MAVLink runs and older stores
                out.append(float(v))
        return out

    def mean(self, group: str, row: str, policy: str, col: str) -> float:
        v = self.values(group, row, policy, col)
        return float(np.mean(v)) if v else math.nan

    def errors(self, group: str, row: str, policy: str) -> list[str]:
        return [r["error"] for r in self.runs(group, row, policy) if r.get("error")]


def _fmt(values: list[float]) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.4g}"
    return f"{np.mean(values):.4g} ± {np.std(values, ddof=1):.2g}"


def _table(
    look: Lookup,
    group: Group,
    cols: tuple[str, ...],
    head: tuple[str, ...],
    table: str,
    thesis: dict[str, Any],
    policies: tuple[str, ...],
    physics_u: bool,
) -> list[str]:
    head_row = list(head)
    if physics_u and cols == KPI_COLS:
        head_row[0] = "‖u‖ [Hz] (thesis: ‖ω‖ [rad/s])"
    lines = [
        f"**Table {table}**: {thesis[table]['title']}",
        "",
        "| run | source | " + " | ".join(head_row) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for row in group.rows:
        tv = thesis[table].get(row.thesis_key)
        if tv is not None:
            lines.append(f"| {row.label} | thesis | " + " | ".join(f"{x:.7g}" for x in tv) + " |")
        for p in policies:
            if not look.planned(group.name, row.thesis_key, p):
                continue
            cells = []
            for c in cols:
                col = "omega_norm_rad_s" if (physics_u and c == "u_norm_hz") else c
                cells.append(_fmt(look.values(group.name, row.thesis_key, p, col)))
            errs = look.errors(group.name, row.thesis_key, p)
            note = " †" if look.sensitive(group.name, row.thesis_key, p) else ""
            note += f" ⚠ {errs[0][:80]}" if errs else ""
            lines.append(f"| {row.label} | ours, {p}{note} | " + " | ".join(cells) + " |")
    lines.append("")
    if physics_u and cols == KPI_COLS:
        lines.append(
            "(For Table 4.18 the first column of our rows is ‖ω‖ in rad/s, the thesis' unit.)"
        )
        lines.append("")
    return lines


@dataclass(frozen=True)
class Claim:
    """A statement the thesis draws from a table, and how our numbers decide it."""

    group: str
    text: str
    decide: Callable[[Lookup, str], tuple[bool, str]]


def _g(name: str) -> str:
    return next(g.name for g in thesis_groups() if g.name.startswith(name))


def _claims() -> list[Claim]:
    g43, gm, gi, gf, gt = (
        _g(n) for n in ("Original", "Mass", "Inertia", "Constant force", "Constant torque")
    )
    t1, t2, t3, ph = (_g(n) for n in ("Test 01", "Test 02", "Test 03", "Physics"))

    def ratio_ep(lk: Lookup, p: str) -> tuple[bool, str]:
        old, new = lk.mean(g43, "HC_old", p, "ep_norm_m"), lk.mean(g43, "HC_new", p, "ep_norm_m")
        r = old / new
        return (
            r >= 5.0,
            f"‖e_p‖ HC_old/HC_new = {old:.3g}/{new:.3g} = {r:.2f} (thesis 5.5; needs ≥ 5)",
        )

    def same_u(lk: Lookup, p: str) -> tuple[bool, str]:
        old, new = lk.mean(g43, "HC_old", p, "u_norm_hz"), lk.mean(g43, "HC_new", p, "u_norm_hz")
        d = abs(old - new) / new
        return d < 0.005, f"‖u‖ {old:.4f} vs {new:.4f} Hz ({100 * d:.3f} %; needs < 0.5 %)"

    def mass_robust(lk: Lookup, p: str) -> tuple[bool, str]:
        z0, z20 = lk.mean(gm, "HC", p, "z_m"), lk.mean(gm, "HC_+20%", p, "z_m")
        xo = lk.mean(g43, "HC_old", p, "x_m")
        x20 = lk.mean(gm, "HC_+20%", p, "x_m")
        ok = z20 > z0 and x20 < xo
        return (
            ok,
            f"z RMSE {z0:.3g} → {z20:.3g} m; x RMSE at +20 % {x20:.3g} m vs HC_old nominal {xo:.3g} m",
        )

    def inertia_pos(lk: Lookup, p: str) -> tuple[bool, str]:
        a, b = lk.mean(gi, "HC", p, "x_m"), lk.mean(gi, "HC_+20%", p, "x_m")
        d = abs(b - a)
        return d < max(
            0.05 * a, 1e-4
        ), f"x RMSE {a:.4g} → {b:.4g} m (needs a change < 5 % or < 0.1 mm)"

    def force_att(lk: Lookup, p: str) -> tuple[bool, str]:
        r0, r5 = lk.mean(gf, "HC", p, "roll_deg"), lk.mean(gf, "HC_0.5", p, "roll_deg")
        x0, x5 = lk.mean(gf, "HC", p, "x_m"), lk.mean(gf, "HC_0.5", p, "x_m")
        ok = r5 > 2 * r0 and abs(x5 - x0) < max(0.2 * x0, 1e-3)
        return ok, (
            f"roll RMSE {r0:.3g} → {r5:.3g}°, x RMSE {x0:.3g} → {x5:.3g} m "
            "(needs roll ×2 or more and x within 20 % or 1 mm)"
        )

    def torque_yaw(lk: Lookup, p: str) -> tuple[bool, str]:
        y0, y1 = lk.mean(gt, "HC", p, "yaw_deg"), lk.mean(gt, "HC_1", p, "yaw_deg")
        r0, r1 = lk.mean(gt, "HC", p, "roll_deg"), lk.mean(gt, "HC_1", p, "roll_deg")
        ok = y1 > y0 and abs(r1 - r0) < max(0.1 * r0, 0.01)
        return (
            ok,
            f"yaw RMSE {y0:.3g} → {y1:.3g}°, roll {r0:.3g} → {r1:.3g}° (needs yaw up, roll within 10 % or 0.01°)",
        )

    def best(group: str, rows: tuple[str, ...], col: str, who: str, lowest: bool = True):
        def f(lk: Lookup, p: str) -> tuple[bool, str]:
            vals = {r: lk.mean(group, r, p, col) for r in rows}
            pick = min(vals, key=vals.get) if lowest else max(vals, key=vals.get)  # type: ignore[arg-type]
            text = ", ".join(f"{r} {v:.3g}" for r, v in vals.items())
            return pick == who, f"{col}: {text}"

        return f

    def gc_least_robust(lk: Lookup, p: str) -> tuple[bool, str]:
        growth = {
            c: lk.mean(t2, c, p, "ep_norm_m") / lk.mean(t1, c, p, "ep_norm_m")
            for c in ("HC", "FC", "GC")
        }
        text = ", ".join(f"{c} ×{v:.3g}" for c, v in growth.items())
        return max(growth, key=growth.get) == "GC", f"‖e_p‖ growth with noise: {text}"  # type: ignore[arg-type]

    return [
        Claim(
            g43,
            "The improved HC cuts the position error norm by an order of magnitude (Table 4.3).",
            ratio_ep,
        ),
        Claim(g43, "Both HC versions spend the same control effort (Table 4.3).", same_u),
        Claim(
            gm,
            "A heavier plant raises z RMSE, yet the HC stays better than HC_old nominal (Table 4.5).",
            mass_robust,
        ),
        Claim(
            gi, "Inertia uncertainty leaves the position RMSE unchanged (Table 4.6).", inertia_pos
        ),
        Claim(gf, "A constant force degrades attitude, not position (Table 4.7).", force_att),
        Claim(gt, "A constant torque shows up in yaw only (Table 4.8).", torque_yaw),
        Claim(
            t1,
            "In Test 01 the GC has the lowest position error (Table 4.10).",
            best(t1, ("HC", "FC", "GC"), "ep_norm_m", "GC"),
        ),
        Claim(
            t1,
            "In Test 01 the HC has the highest attitude error (Table 4.10).",
            best(t1, ("HC", "FC", "GC"), "ea_deg", "HC", lowest=False),
        ),
        Claim(
            t2,
            "With noise the FC has the lowest position error (Table 4.13).",
            best(t2, ("HC", "FC", "GC"), "ep_norm_m", "FC"),
        ),
        Claim(t2, "The GC is the least robust to noise (Tables 4.10 → 4.13).", gc_least_robust),
        Claim(
            t3,
            "On NT02 with noise the FC beats the HC on position (Table 4.15).",
            best(t3, ("HC", "FC"), "ep_norm_m", "FC"),
        ),
        Claim(
            ph,
            "In the physics-based run the HC beats the FC on attitude (Table 4.18).",
            best(ph, ("HC", "FC"), "ea_deg", "HC"),
        ),
        Claim(
            ph,
            "In the physics-based run the FC is slightly better on position (Table 4.18).",
            best(ph, ("HC", "FC"), "ep_norm_m", "FC"),
        ),
    ]


def _decide(look: Lookup, claim: Claim, p: str) -> tuple[str, str]:
    try:
        ok, why = claim.decide(look, p)
        mark = "reproduced" if ok else "not reproduced"
    except (ZeroDivisionError, ValueError, KeyError, TypeError):
        mark, why = "undecided", "runs missing or failed"
    if isinstance(why, str) and "nan" in why:
        mark = "undecided"
    return mark, why


def _verdicts(looks: list[Lookup], claim: Claim, policies: tuple[str, ...]) -> list[str]:
    """The claim's verdict per policy; ``looks[1:]``: the campaign with its sensitive runs
    replaced by their nudged flights, whose verdicts must agree with ``looks[0]``'s, or the
    verdict is *sensitive*."""
    lines = [f"- {claim.text}"]
    for p in policies:
        if not looks[0].group_planned(claim.group, p):
            continue
        decided = [_decide(look, claim, p) for look in looks]
        mark, why = decided[0]
        marks = [m for m, _ in decided]
        if len(set(marks)) > 1:
            n = sum(m == "reproduced" for m in marks)
            why = (
                f"reproduced in {n} of {len(marks)} flights of its runs nudged by a few ulps "
                f"(†; the plain flights: {mark}, {why})"
            )
            mark = "sensitive"
        lines.append(f"  - `{p}`: **{mark}**: {why}")
    return lines


def _figures(
    results: dict[str, dict[str, Any]], index, out: Path, workers: int = 1
) -> dict[str, list[str]]:
    """The tracking figures and 3-D replays of the figure groups, by group name, written by up
    to ``workers`` processes."""
    plan = {
        "4.3": ("fig_hc_original_vs_improved.png", "NT01: HC_old vs HC_new (exact)", None),
        "4.10": ("fig_test01.png", "Test 01: NT01 ideal (exact)", None),
        "4.13": ("fig_test02_noise.png", "Test 02: NT01 with noise (exact, seed 1)", None),
        "4.15": ("fig_test03_nt02.png", "Test 03: NT02 with noise (exact, seed 1)", None),
        "4.18": ("fig_nt03_takeoff.png", "NT03 take-off and entry, MAVLink (exact)", (0.0, 20.0)),
    }
    jobs: list[tuple[str, Callable[..., str], tuple]] = []  # (group, writer, its arguments)
    for group in thesis_groups():
        if group.kpi_table not in plan:
            continue
        name, title, window = plan[group.kpi_table]
        runs = []
        for row in group.rows:
            key = index.get((group.name, row.thesis_key, "exact", 1 if row.noisy else 0))
            res = results.get(key) if key else None
            if res and res.get("series"):
                runs.append((row.label, SimpleNamespace(**res["series"])))
        if not runs:
            continue
        jobs.append((group.name, _tracking, (runs, out / name, title, window)))
        if group.kpi_table == "4.18":
            jobs += [(group.name, _replay, args) for args in _replays(group, results, index, out)]
        if group.kpi_table == "4.18" and max(float(r.t_s[-1]) for _, r in runs) > 20.0:
            circle = (
                runs,
                out / "fig_nt03_circle.png",
                "NT03 circle, MAVLink (exact)",
                (20.0, 1e9),
            )
            jobs.append((group.name, _tracking, circle))
    made: dict[str, list[str]] = {}
    for (group_name, _, _), name in zip(jobs, _write_all(jobs, workers), strict=True):
        made.setdefault(group_name, []).append(name)
    return made


def _tracking(runs: list, path: Path, title: str, window: tuple | None) -> str:
    from flightstack.plots import tracking_figure

    return tracking_figure(runs, path, title, window).name


def _replay(flight: Any, path: Path) -> str:
    from flightstack.view import write_replay

    write_replay(flight, path)
    return path.name


def _call(job: tuple[str, Callable[..., str], tuple]) -> str:
    return job[1](*job[2])


def _write_all(jobs: list[tuple[str, Callable[..., str], tuple]], workers: int) -> list[str]:
    """Each job's file name, in order: in this process, or on ``workers`` forked copies of it
    (which inherit matplotlib and meshcat imported here) where the platform forks."""
    import multiprocessing
    import os

    if workers <= 1 or len(jobs) < 2 or not hasattr(os, "fork"):
        return [_call(job) for job in jobs]
    from concurrent.futures import ProcessPoolExecutor

    import flightstack.plots  # noqa: F401 - imported once, before the copies
    import flightstack.view.html  # noqa: F401
    import flightstack.view.scene  # noqa: F401

    fork = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=fork) as pool:
        return list(pool.map(_call, jobs))


def _replays(group: Any, results: dict[str, dict[str, Any]], index, out: Path) -> list[tuple]:
    """The arguments of a 3-D replay (HTML) of each physics flight with rotor commands in its
    series."""
    from flightstack.view import Flight

    made = []
    for row in group.rows:
        key = index.get((group.name, row.thesis_key, "exact", 0))
        series = (results.get(key) or {}).get("series") if key else None
        if not series or "u_hz2" not in series:
            continue
        name = f"replay_nt03_{row.thesis_key.lower()}.html"
        flight = Flight(
            series["t_s"], series["p_W"], series["q_WB"], series["p_r"], series["u_hz2"],
            f"NT03 {row.label}, MAVLink (exact)",
        )  # fmt: skip
        made.append((flight, out / name))
    return made


def _copy_figure(identified: dict[str, Any], out: Path) -> str | None:
    """The search's figure, copied beside the report when it lies beside its json."""
    import shutil

    src = Path(identified.get("path", "")).parent / "fig_identify.png"
    if not src.is_file():
        return None
    shutil.copyfile(src, out / src.name)
    return src.name


def write_csv(results: dict[str, dict[str, Any]], runs, path: Path) -> None:
    from flightstack.runtime.runner import RunConfig

    fields = [f.name for f in dataclasses.fields(RunConfig)]
    kcols = ["u_norm_hz", "omega_norm_rad_s", "ep_norm_m", "ea_deg", "msi"]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "key",
                "mavlink",
                *fields,
                *kcols,
                *(f"rmse_{c}" for c in RMSE_COLS),
                "saturated_share",
                "wall_s",
                "error",
            ]
        )
        for run in runs:
            res = results.get(
                run.key, {"kpi": None, "error": "not run (interrupted)", "wall_s": ""}
            )
            k = res.get("kpi")
            kv = (
                [k[c] for c in kcols]
                + [k["rmse"][c] for c in RMSE_COLS]
                + [k.get("saturated_share", "")]
                if k
                else [""] * 12
            )
            w.writerow(
                [
                    run.key,
                    run.mavlink,
                    *(getattr(run.config, f) for f in fields),
                    *kv,
                    res.get("wall_s", ""),
                    res.get("error") or "",
                ]
            )


def write_report(
    out: Path,
    results,
    runs,
    index,
    quick: bool,
    seeds: int,
    policies: tuple[str, ...] = REFERENCE_POLICIES,
    identified: dict[str, Any] | None = None,
    workers: int = 1,
    spread: Spread | None = None,
) -> Path:
    """``report.md``, ``kpis.csv`` and the figures in ``out``.

    ``identified``: a setup search's result (``identified.json``): its best setup is the
    policy ``identified`` of the numerical tables, and its section goes into the report.
    ``workers``: processes that write the tracking figures and 3-D replays.
    ``spread``: the last-bits probe (sensitivity.py): its sensitive runs are marked (†) and
    every verdict is taken on each of their nudged flights too.

    The report depends on the results only (no wall time), so a campaign resumed from its
    store writes the same report as one that ran through."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(results, runs, out / "kpis.csv")
    sensitive = spread.sensitive if spread else set()
    variants = spread.variants(results) if spread else [results]
    looks = [Lookup(v, index, sensitive) for v in variants]
    look = looks[0]
    thesis = thesis_values()
    figures = _figures(results, index, out, workers)
    failed = [r for r in results.values() if r.get("error")]
    # failed runs that fly in some of their nudged flights (sensitivity.py)
    moving = sum(
        1
        for r in failed
        if spread and any(not m.get("error") for m in spread.members.get(r["key"], []))
    )
    if quick:
        cut = ", ".join(f"{k} {v:g} s" for k, v in QUICK_DURATION_S.items())
        mode = f"quick (durations cut to {cut}; the numbers are not comparable with the thesis)"
    else:
        mode = "full durations"
    lines = [
        "# HR01: reproduction of the thesis' chapter 4",
        "",
        f"{len(results)} of {len(runs)} runs finished"
        + f"; {len(failed)} failed or diverged"
        + (f" ({moving} of them only in some of their nudged flights: †)" if moving else "")
        + f". Mode: {mode}; seeds per noisy run: {seeds}; "
        f"reference-derivative policies: {', '.join(policies)}.",
        "",
        "The thesis' step timing is unknown, so its numbers are orders of magnitude and orderings to compare "
        "against, not values to match. Each table lists the thesis' row, then ours under each "
        "`reference_derivatives` policy (SPEC §4): `exact` (steps carry no impulse), `numeric` (backward "
        "differences at the control rate, one-sample impulses), `smooth` (critically damped prefilter). "
        "Noisy rows are mean ± standard deviation over the seeds.",
        "",
    ]
    standard = tuple(p for p in policies if p != IDENTIFIED)
    if identified is not None and identified.get("best"):
        b = identified["best"][0]
        lines += [
            f"`{IDENTIFIED}`: the best setup of a search over the thesis' unknown Simulink setup "
            f"({identified.get('path', 'identified.json')}; score {b['score']:.3f} decades against "
            f"Tables {', '.join(identified['tables'])}): {b['described']}. It is a fourth column of "
            "the numerical tables (4.3–4.16) and their claims; its section closes the report.",
            "",
        ]
    claims = _claims()
    for group in thesis_groups():
        lines += [f"## {group.name}", ""]
        if group.name == ACTUATOR_GROUP:
            lines += actuator_section(
                [functools.partial(lk.mean, group.name) for lk in looks],
                [functools.partial(lk.errors, group.name) for lk in looks],
                functools.partial(look.planned, group.name),
                standard,
                out,
                quick,
                functools.partial(look.sensitive, group.name),
            )
            continue
        if group.name == ROTOR_LOSS_GROUP:
            name = group.name

            def value(row: str, col: str, name: str = name) -> Any:
                v = look.values(name, row, "exact", col)
                return v[0] if v else None

            lines += rotor_loss_section(
                value, functools.partial(look.errors, name, policy="exact"), out, quick
            )
            continue
        if group.name == GAZEBO_GROUP:
            lines += gazebo_section(
                [functools.partial(lk.mean, group.name) for lk in looks],
                standard,
                out,
                functools.partial(look.sensitive, group.name),
            )
            continue
        physics = group.kpi_table == "4.18"
        if group.kpi_table:
            lines += _table(
                look, group, KPI_COLS, KPI_HEAD, group.kpi_table, thesis, policies, physics
            )
        if group.rmse_table:
            lines += _table(
                look, group, RMSE_COLS, RMSE_HEAD, group.rmse_table, thesis, policies, False
            )
        for fig in figures.get(group.name, []):
            if fig.endswith(".html"):
                lines += [f"3-D replay: [{fig}]({fig})", ""]
            else:
                lines += [f"![{fig}]({fig})", ""]
        mine = [c for c in claims if c.group == group.name]
        if mine:
            lines += ["Claims:", ""]
            for c in mine:
                lines += _verdicts(looks, c, policies)
            lines.append("")
    if identified is not None:
        lines += identify_section(identified, 2, _copy_figure(identified, out))
    if spread is not None:
        lines += spread_section(spread, results)
    if failed:
        lines += (
            ["## Failed runs", ""]
            + [
                f"- `{r['key']}`{' †' if r['key'] in sensitive else ''}: {r['error']}"
                for r in failed
            ]
            + [""]
        )
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
