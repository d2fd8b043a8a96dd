"""What a setup search found, as data (``identified.json``), prose (``identify.md``) and a figure.

The same markdown section goes into the thesis report when the campaign runs with
``--setup identified.json``: the best setups, each table cell's residual under the best one, how
the fit moves with each unknown, and a plain verdict per table.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from flightstack.campaign.identify import (
    BY_NAME,
    CAP_DECADES,
    IdentifyError,
    SearchResult,
    Setup,
    Trial,
    check_setup,
    describe,
    full_setup,
    known_columns,
    per_table_best,
)
from flightstack.campaign.plan import KPI_COLS, KPI_HEAD, RMSE_COLS, RMSE_HEAD

# a table is reproduced when every cell lies within this many decades of the printed interval
REPRODUCED_DECADES = 0.1  # a factor 1.26
SCHEMA = "hr01-identified/1"
COLUMN_HEAD = dict(zip(KPI_COLS + RMSE_COLS, KPI_HEAD + RMSE_HEAD))  # the thesis report's


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _trial_data(t: Trial) -> dict[str, Any]:
    return {
        "number": t.number,
        "origin": t.origin,
        "score": _jsonable(t.score),
        "setup": full_setup(t.setup),
        "described": describe(t.setup),
        "cells": [
            {
                "table": c.table,
                "row": c.row,
                "column": c.column,
                "thesis": c.thesis,
                "ours": _jsonable(c.ours),
                "residual": c.residual,
            }
            for c in t.cells
        ],
    }


def result_data(result: SearchResult, target_name: str = "thesis") -> dict[str, Any]:
    """Everything the report needs, as plain JSON data."""
    starts = {}
    for setup, _ in known_columns():
        full = full_setup(setup)
        match = [t for t in result.trials if full_setup(t.setup) == full]
        if match:
            starts[full["reference_derivatives"]] = _trial_data(match[0])
    return {
        "schema": SCHEMA,
        "target": target_name,
        "tables": list(result.target.tables),
        "decimals": result.target.decimals,
        "duration_s": result.target.duration_s,
        "sampler": result.sampler,
        "budget": result.budget,
        "space_size": result.space_size if math.isfinite(result.space_size) else None,
        "trials": len(result.trials),
        "flights": sum(t.flights for t in result.trials),
        "interrupted": result.interrupted,
        "wall_s": result.wall_s,
        "space": [
            {
                "name": u.name,
                "label": u.label,
                "kind": u.kind,
                "range": list(u.values) if u.kind == "choice" else [u.low, u.high],
                "default": u.default,
                "unit": u.unit,
                "when": list(u.when) if u.when else None,
                "searched": u.searched,
                "thesis": u.thesis,
            }
            for u in result.space
        ],
        "best": [_trial_data(t) for t in result.best(3)],
        "starts": starts,
        "sensitivity": result.sensitivity,
        "per_table": per_table_best(result.trials),
    }


def load_setup(path: Path) -> tuple[Setup, dict[str, Any]]:
    """The best setup of an ``identified.json`` (checked), and the whole file."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise IdentifyError(f"{path}: cannot read a setup search result: {exc}") from exc
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise IdentifyError(
            f"{path}: not written by `flightstack experiments identify` (schema {SCHEMA})"
        )
    if not data.get("best"):
        raise IdentifyError(f"{path}: the search finished no trial; run it again")
    setup = data["best"][0]["setup"]
    return check_setup(setup), data


def _fmt(v: float | None) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.4g}"


def _verdicts(best: dict[str, Any]) -> list[tuple[str, bool, float, dict[str, Any]]]:
    """Per table: (table, reproduced, RMS residual, worst cell)."""
    out = []
    tables: dict[str, list[dict[str, Any]]] = {}
    for c in best["cells"]:
        tables.setdefault(c["table"], []).append(c)
    for table, cs in tables.items():
        worst = max(cs, key=lambda c: c["residual"])
        rms = math.sqrt(sum(c["residual"] ** 2 for c in cs) / len(cs))
        out.append((table, worst["residual"] <= REPRODUCED_DECADES, rms, worst))
    return out


def section(data: dict[str, Any], level: int = 2, figure: str | None = None) -> list[str]:
    """The markdown section (heading at ``level``)."""
    h = "#" * level
    tables = ", ".join(data["tables"])
    size = data.get("space_size")
    if data["sampler"] != "exhaustive":
        how = "Optuna TPE, multivariate, starting from our three columns"
    elif size is not None and size > data["budget"]:
        how = f"the first {data['budget']} of the space's {size:.0f} setups: `--budget` cut it"
    else:
        how = "every setup of the space"
    lines = [
        f"{h} Which setup explains the thesis' numbers",
        "",
        f"A search over the unknowns of the thesis' Simulink runs (`flightstack experiments "
        f"identify`), scored against Tables {tables}. The score is the distance in decades "
        f"between our KPIs and the printed cells: a cell printed with {data['decimals']} decimals "
        "is the interval T ± 0.5·10⁻ᵈ, its residual the log10 distance of our value to it (0 "
        f"inside, at most {CAP_DECADES:g}, the cap a failed or diverged flight gets); the score "
        "is the root mean square over the cells, every table weighted equally. "
        f"Sampler: {data['sampler']} ({how}); "
        f"{data['trials']} setups scored ({data['flights']} flights) in {data['wall_s']:.0f} s"
        + (" — **interrupted**, so this is what finished" if data["interrupted"] else "")
        + ".",
        "",
    ]
    if data.get("duration_s"):
        lines += [
            f"Quick mode: flights cut to {data['duration_s']:g} s and a small space; the "
            "numbers are not comparable with the thesis.",
            "",
        ]
    lines += [
        "The unknowns and why each is open:",
        "",
        "| unknown | searched over | our default | what the thesis says |",
        "|---|---|---|---|",
    ]
    for u in data["space"]:
        rng = (
            ", ".join(str(v) for v in u["range"])
            if u["kind"] == "choice"
            else f"{u['range'][0]:g}…{u['range'][1]:g} {u['unit']}".strip()
            + (" (log)" if u["kind"] == "log" else "")
        )
        cond = f" (when {u['when'][0]} is {', '.join(map(str, u['when'][1]))})" if u["when"] else ""
        if not u.get("searched", True):
            rng += " (not searched; scanned at the best setup)"
        lines.append(
            f"| {u['label']} (`{u['name']}`){cond} | {rng} | {u['default']} | {u['thesis']} |"
        )
    lines += ["", "Best setups found, beside our three columns:", ""]
    lines += ["| rank | score [decades] | setup |", "|---|---|---|"]
    for i, b in enumerate(data["best"], 1):
        lines.append(f"| {i} | {_fmt(b['score'])} | {b['described']} |")
    for policy, s in data.get("starts", {}).items():
        lines.append(f"| our `{policy}` | {_fmt(s['score'])} | {s['described']} |")
    lines.append("")
    if figure:
        lines += [f"![{figure}]({figure})", ""]
    if not data["best"]:
        return lines + ["No setup finished.", ""]
    best = data["best"][0]
    lines += [
        "Residual per cell under the best setup (ours, and in brackets the residual in "
        "decades; a cell inside the printed interval shows 0):",
        "",
    ]
    by_table: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for c in best["cells"]:
        by_table.setdefault(c["table"], {}).setdefault(c["row"], {})[c["column"]] = c
    for table, rows in by_table.items():
        cols = list(next(iter(rows.values())).keys())
        lines += [
            f"**Table {table}**",
            "",
            "| row | source | " + " | ".join(COLUMN_HEAD.get(c, c) for c in cols) + " |",
            "|---|---|" + "---|" * len(cols),
        ]
        for row, cs in rows.items():
            lines.append(
                f"| {row} | thesis | " + " | ".join(f"{cs[c]['thesis']:.4f}" for c in cols) + " |"
            )
            lines.append(
                f"| {row} | best setup | "
                + " | ".join(f"{_fmt(cs[c]['ours'])} ({cs[c]['residual']:.2f})" for c in cols)
                + " |"
            )
        lines.append("")
    lines += [
        "Verdict per table (reproduced: every cell within "
        f"{REPRODUCED_DECADES:g} decades, a factor {10**REPRODUCED_DECADES:.2f}, of its printed interval):",
        "",
    ]
    for table, ok, rms, worst in _verdicts(best):
        unit = (
            "m"
            if worst["column"].endswith("_m")
            else ("°" if worst["column"].endswith("_deg") else "")
        )
        w = (
            f"worst cell {worst['row']} {COLUMN_HEAD.get(worst['column'], worst['column'])}: ours "
            f"{_fmt(worst['ours'])}{unit and ' ' + unit} against {worst['thesis']:.4f}, "
            f"{worst['residual']:.2f} decades"
        )
        if ok:
            lines.append(
                f"- Table {table}: **reproduced** by the best setup (RMS {rms:.3f} decades; {w})."
            )
        else:
            lines.append(
                f"- Table {table}: **not reproduced** — no setup the search found brings every cell "
                f"within {REPRODUCED_DECADES:g} decades (RMS {rms:.2f} decades; {w})."
            )
    lines.append("")
    per = data.get("per_table") or {}
    if per:
        lines += [
            "Each table on its own: the setup among all those scored that fits it best (RMS of "
            "its cells), against the best setup's fit of it. Tables that each find a close "
            "setup, but not the same one, contradict each other under any single setup:",
            "",
            "| table | best setup's RMS [decades] | best on its own [decades] | that setup |",
            "|---|---|---|---|",
        ]
        rms_best = {t: rms for t, _, rms, _ in _verdicts(best)}
        for table in data["tables"]:
            if table in per:
                p = per[table]
                lines.append(
                    f"| {table} | {rms_best.get(table, math.nan):.3f} | {p['rms']:.3f} | "
                    f"trial {p['number']}: {p['described']} |"
                )
        lines.append("")
    if data["sensitivity"]:
        base = data["sensitivity"][0].get("base_score", best["score"])
        lines += [
            "How sensitive the fit is to each unknown (one at a time from the best setup the "
            f"search found, score {base:.4f}; the rise of the score over it, in decades; a "
            "negative rise is a better setup the search had missed, and the best setups "
            "above include it):",
            "",
            "| unknown | best value | largest rise | scores at the values tried |",
            "|---|---|---|---|",
        ]
        for r in data["sensitivity"]:
            tried = ", ".join(f"{_val(x['value'])}: {_fmt(x['score'])}" for x in r["tried"])
            lines.append(
                f"| {BY_NAME[r['unknown']].label} | {_val(r['best_value'])} | "
                f"{r['max_rise']:+.3f} | {tried} |"
            )
        lines.append("")
    return lines


def _val(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def figure(data: dict[str, Any], trials_csv: Path, path: Path) -> Path:
    """The score of every trial in order with the running best, and the sensitivity bars."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(trials_csv.open()))
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    search = sorted((int(r["number"]), float(r["score"]), r["origin"]) for r in rows)
    first = [x for x in search if not x[2].startswith("sensitivity")]
    if first:
        n = [x[0] for x in first]
        s = [x[1] for x in first]
        a.plot(n, s, ".", color="0.6", label="setup")
        best, run = math.inf, []
        for v in s:
            best = min(best, v)
            run.append(best)
        a.plot(n, run, "-", color="C0", label="best so far")
        st = [x for x in first if x[2] == "start"]
        if st:
            a.plot([x[0] for x in st], [x[1] for x in st], "o", color="C3", label="our columns")
    a.set_xlabel("trial")
    a.set_ylabel("score [decades]")
    a.set_title("Search")
    a.legend()
    a.grid(alpha=0.3)
    sens = data.get("sensitivity") or []
    if sens:
        names = [BY_NAME[r["unknown"]].label for r in sens][::-1]
        rises = [r["max_rise"] for r in sens][::-1]
        b.barh(names, rises, color="C1")
        b.set_xlabel("largest score rise from the best [decades]")
        b.set_title("Sensitivity (one unknown at a time)")
        b.grid(alpha=0.3, axis="x")
    else:
        b.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_outputs(out: Path, result: SearchResult, target_name: str = "thesis") -> Path:
    """``identified.json``, ``fig_identify.png`` and ``identify.md`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    data = result_data(result, target_name)
    (out / "identified.json").write_text(json.dumps(data, indent=1, default=str))
    fig = None
    if (out / "trials.csv").exists() and result.trials:
        fig = figure(data, out / "trials.csv", out / "fig_identify.png").name
    return write_markdown(out, data, fig)


def write_markdown(out: Path, data: dict[str, Any], fig: str | None) -> Path:
    """``identify.md`` from the search's data (``identified.json``)."""
    lines = ["# HR01: which setup explains the thesis' numbers", ""] + section(data, 2, fig)
    lines += [
        "Files: `trials.csv` (every setup scored, in the order it finished), `cells.csv` (each "
        "setup's value and residual in every cell), `identified.json` "
        "(this section as data). `flightstack experiments thesis --setup identified.json` adds "
        "the best setup as a fourth column beside `exact`/`numeric`/`smooth` and re-judges the "
        "thesis' claims under it.",
        "",
    ]
    path = out / "identify.md"
    path.write_text("\n".join(lines))
    return path
