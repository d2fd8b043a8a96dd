"""The thesis campaign: quick end to end, the transcribed tables, executors agree, failures."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import pytest

from flightstack.campaign import sensitivity
from flightstack.campaign.execute import execute
from flightstack.campaign.plan import CampaignRun, plan, thesis_values
from flightstack.campaign.report import write_report
from flightstack.runtime.runner import RunConfig

ALL_TABLES = [
    "4.3",
    "4.4",
    "4.5",
    "4.6",
    "4.7",
    "4.8",
    "4.10",
    "4.11",
    "4.13",
    "4.14",
    "4.15",
    "4.16",
    "4.18",
    "4.19",
]
THESIS = Path(__file__).resolve().parents[2].parent / "shared" / "seed" / "000_7383903f7574a4be.txt"


@pytest.mark.heavy(seconds=60)
def test_quick_campaign_writes_every_table_figure_and_row(tmp_path):
    out = tmp_path / "report"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flightstack",
            "experiments",
            "thesis",
            "--quick",
            "--out",
            str(out),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = (out / "report.md").read_text()
    for table in ALL_TABLES:
        assert f"**Table {table}**" in report
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(figures) >= 5
    for fig in figures:
        assert (out / fig).stat().st_size > 10_000
    assert (
        report.count("**reproduced**")
        + report.count("**not reproduced**")
        + report.count("**undecided**")
        >= 39
    )
    rows = list(csv.DictReader((out / "kpis.csv").open()))
    runs, _ = plan(quick=True)
    assert len(rows) == len(runs)
    # only the thesis' laws on real rotors may fail: the actuator table's protection-off rows
    failed = [r for r in rows if r["error"]]
    assert all(r["actuator_protection"] == "False" and "diverged" in r["error"] for r in failed)
    assert "## Real actuators: saturation and motor lag" in report
    # quick: HC and GC x {ideal, both} x 2 tasks x 2 policies
    assert "0 of 16 with it on" in report and (out / "fig_actuators.png").is_file()
    assert {r["reference_derivatives"] for r in rows} == {"exact", "numeric", "smooth"}
    # the figures were written by two processes: one process writes the same bytes (a rebuild
    # from the store, no run flown again)
    again = tmp_path / "again"
    proc = subprocess.run(
        [sys.executable, "-m", "flightstack", "experiments", "thesis", "--quick", "--out",
         str(again), "--workers", "1", "--store", str(out / "results.sqlite"),
         "--compare-to", str(out / "report.md")],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0 and f"{len(runs)} of {len(runs)} runs from" in proc.stderr
    assert "0 different (it draws the same conclusions)" in proc.stdout
    assert (again / "report.md").read_text() == report
    # the last-bits probe: every in-process run with real rotors flew a nudged twin
    assert "## Sensitivity to the last bits" in report
    twins = sum(1 for r in runs if sensitivity.probed(r))
    assert twins > 0 and f"{twins} of {twins} runs from" in proc.stderr
    for fig in figures:
        assert (again / fig).read_bytes() == (out / fig).read_bytes(), fig


def _numbers(line: str) -> list[float]:
    return [
        float(x)
        for x in re.findall(
            r"(?<![\w.])\d+(?:\.\d+)?(?![\w.])", line.replace("<b>", " ").replace("</b>", " ")
        )
    ]


@pytest.mark.skipif(
    not THESIS.is_file(), reason="the thesis text (shared/seed) is not beside this checkout"
)
def test_transcribed_thesis_values_match_the_thesis_text():
    text = THESIS.read_text().splitlines()
    values = thesis_values()
    checked = 0
    for table, data in values.items():
        caption = next(
            i for i, line in enumerate(text) if line.strip().startswith(f"Table {table}:")
        )
        window = text[max(0, caption - 14) : caption]
        for row, vals in data.items():
            if row in ("kind", "title"):
                continue
            assert any(_contains(_numbers(line), vals) for line in window), (
                f"Table {table} row {row}: {vals}"
            )
            checked += 1
    assert checked >= 40


def _contains(nums: list[float], vals: list[float]) -> bool:
    n = len(vals)
    return any(
        all(abs(a - b) < 1e-12 for a, b in zip(nums[i : i + n], vals))
        for i in range(len(nums) - n + 1)
    )


def _sample_runs() -> list[CampaignRun]:
    runs, _ = plan(quick=True, policies=("exact",))
    noisy = next(r for r in runs if r.config.noise)
    plain = [r for r in runs if not r.config.noise and not r.mavlink][:2]
    return [*plain, noisy]


def _kpis(results):
    return {k: v["kpi"] for k, v in results.items()}


def test_serial_pool_and_dask_give_identical_results():
    from dask.distributed import LocalCluster

    runs = _sample_runs()
    serial = execute(runs, workers=1, progress=False)
    pool = execute(runs, workers=2, progress=False)
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    ) as cluster:
        dask = execute(runs, scheduler=cluster.scheduler_address, progress=False)
    assert _kpis(serial) == _kpis(pool) == _kpis(dask)
    assert all(v["error"] is None for v in serial.values())


def test_a_failed_run_is_reported_and_the_campaign_goes_on(tmp_path):
    bad = CampaignRun(
        "bad", RunConfig(task="nt01", duration_s=1.0, gains=str(tmp_path / "missing.toml"))
    )
    good = CampaignRun("good", RunConfig(task="hover", duration_s=0.5))
    results = execute([bad, good], workers=1, progress=False)
    assert "neither a preset" in results["bad"]["error"] and results["good"]["error"] is None
    report = write_report(tmp_path / "r", results, [bad, good], {}, quick=True, seeds=1)
    assert "## Failed runs" in report.read_text() and "missing.toml" in report.read_text()
    rows = list(csv.DictReader((tmp_path / "r" / "kpis.csv").open()))
    assert rows[0]["error"] and not rows[1]["error"]


def test_the_rotor_loss_section_reports_its_runs(tmp_path):
    """Two runs of the report's "Rotor loss" group, flown by the campaign's executor and
    written by its report: their rows (found, worst error, outcome) and the figure; --quick
    leaves the group out and says so."""
    from flightstack.campaign.plan import ROTOR_LOSS_GROUP

    runs, index = plan(policies=("exact",))
    wanted = {"fc/1/hover", "gc/6/attitude step", "hc/1/hover/px4"}
    keys = {k for (g, r, _, _), k in index.items() if g == ROTOR_LOSS_GROUP and r in wanted}
    mine = [r for r in runs if r.key in keys]
    n_group = len([k for (g, *_), k in index.items() if g == ROTOR_LOSS_GROUP])
    assert len(mine) == 3 and n_group == 108  # 6 rotors x 3 moments x 3 controllers x 2 paths
    results = execute(mine, workers=2, progress=False)
    assert all(r["error"] is None and r["kpi"]["loss_found"] for r in results.values()), results
    report = write_report(tmp_path / "r", results, mine, index, quick=False, seeds=1,
                          policies=("exact",)).read_text()  # fmt: skip
    section = report.split(f"## {ROTOR_LOSS_GROUP}")[1].split("\n## ")[0]
    # found in 70 ms here (PX4's path: 60 ms): a control period either way on another CPU's
    # rounding is allowed
    rows = (
        r"\| per rotor \| FC \| 1 \| hover \| ",
        r"\| per rotor \| GC \| 6 \| attitude step \| ",
        r"\| PX4 \| HC \| 1 \| hover \| ",
    )
    for row in rows:
        m = re.search(row + r"([\d.]+) \| ([\d.]+) \| ([^|]+) \|", section)
        assert m and 0.0 < float(m.group(1)) <= 0.09, section
    assert "held, landed at" in section
    assert (tmp_path / "r" / "fig_rotor_loss.png").stat().st_size > 10_000
    assert not any(g == ROTOR_LOSS_GROUP for (g, *_) in plan(quick=True)[1])
