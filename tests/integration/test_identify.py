"""The setup search end to end: a planted setup is found again, TPE starts from our columns
and keeps its budget, the store spares repeated flights, the CLI writes its files, Ctrl-C keeps
what finished, and the thesis report takes the best setup as a fourth column."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import pytest

from flightstack.campaign.identify import (
    DEFAULT_TABLES,
    QUICK_BUDGET,
    QUICK_DURATION_S,
    IdentifyError,
    full_setup,
    planted_target,
    search,
)
from flightstack.campaign.identify_report import load_setup, result_data, section, write_outputs
from flightstack.campaign.store import ResultStore
from tests.integration.procs import Proc

PLANTED = {"reference_derivatives": "numeric", "delay_periods": 1, "control_hz": 500.0}


@pytest.fixture(scope="module")
def planted():
    return planted_target(PLANTED, DEFAULT_TABLES, QUICK_DURATION_S)


def test_a_planted_setup_is_found_again(planted, tmp_path):
    """The "thesis" numbers are our own KPIs under a known setup of the quick space; the
    enumerated search must put exactly that setup first, at a score of zero, and every other
    setup of the space above it (the tables tell them apart)."""
    with ResultStore(tmp_path / "store.sqlite") as store:
        result = search(
            planted, QUICK_BUDGET, workers=2, store=store, quick=True, out=tmp_path,
            progress=False,
        )  # fmt: skip
    assert result.sampler == "exhaustive" and not result.interrupted
    best, second = result.best(2)
    assert full_setup(best.setup) == full_setup(PLANTED)
    assert best.score == 0.0
    assert second.score > 0.01
    # one at a time, every unknown moved away from the planted value makes the fit worse
    assert {r["unknown"] for r in result.sensitivity} == set(PLANTED)
    assert all(r["min_rise"] > 0 for r in result.sensitivity)
    write_outputs(tmp_path, result, "planted")
    setup, data = load_setup(tmp_path / "identified.json")
    assert setup == full_setup(PLANTED) and data["best"][0]["score"] == 0.0
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert len(rows) == len(result.trials) >= QUICK_BUDGET
    report = (tmp_path / "identify.md").read_text()
    assert "reference derivatives" in report and "**reproduced** by the best setup" in report


def test_tpe_starts_from_our_columns_and_keeps_its_budget(planted, tmp_path):
    """On the full space (continuous unknowns, so TPE) the first three trials are our
    campaign's columns, the budget counts only setups that could be flown, and the rest are
    the sampler's own, distinct setups."""
    budget = 7
    result = search(
        planted, budget, workers=2, quick=False, out=tmp_path, progress=False,
        sensitivity=False, seed=3,
    )  # fmt: skip
    assert result.sampler == "tpe"
    assert len(result.trials) == budget
    starts = sorted((t for t in result.trials if t.origin == "start"), key=lambda t: t.number)
    assert [full_setup(t.setup)["reference_derivatives"] for t in starts] == [
        "exact", "numeric", "smooth",
    ]  # fmt: skip
    assert [t.number for t in starts] == [0, 1, 2]
    assert sorted(t.number for t in result.trials) == list(range(budget))
    # after the three starts the sampler proposes setups of its own, each one different
    searched = [json.dumps(full_setup(t.setup), sort_keys=True) for t in result.trials
                if t.origin == "search"]  # fmt: skip
    assert len(searched) == budget - 3 and len(set(searched)) == len(searched)
    assert not any(s in searched for s in (json.dumps(full_setup(t.setup), sort_keys=True)
                                           for t in starts))  # fmt: skip
    for t in result.trials:  # every trial scores every cell of the four tables
        assert {c.table for c in t.cells} == set(DEFAULT_TABLES)


def test_a_repeated_search_flies_nothing_it_flew_before(planted, tmp_path):
    store_path = tmp_path / "store.sqlite"
    runs = []
    for _ in range(2):
        with ResultStore(store_path) as store:
            runs.append(
                search(
                    planted,
                    4,
                    workers=1,
                    store=store,
                    quick=True,
                    progress=False,
                    sensitivity=False,
                    sampler="exhaustive",
                )  # fmt: skip
            )
    first, again = runs
    text = "\n".join(section(result_data(first)))
    assert "the first 4 of the space's 18 setups: `--budget` cut it" in text
    assert sum(t.flights for t in first.trials) > 0
    assert sum(t.flights for t in again.trials) == 0
    assert [t.score for t in first.trials] == [t.score for t in again.trials]


def test_a_dask_cluster_scores_like_the_pool(planted):
    from dask.distributed import LocalCluster

    pool = search(planted, 3, workers=2, quick=True, progress=False, sensitivity=False)
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    ) as cluster:
        dask = search(
            planted, 3, scheduler=cluster.scheduler_address, quick=True, progress=False,
            sensitivity=False,
        )  # fmt: skip
    assert sorted(t.score for t in pool.trials) == sorted(t.score for t in dask.trials)


def test_the_search_refuses_what_it_cannot_do(planted):
    with pytest.raises(IdentifyError, match="--budget must be >= 1"):
        search(planted, 0, progress=False)
    with pytest.raises(IdentifyError, match="needs a discrete space"):
        search(planted, 5, quick=False, sampler="exhaustive", progress=False)


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "flightstack", "experiments", *args],
        capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


@pytest.mark.heavy(seconds=36)
def test_the_command_line_search_and_the_fourth_column_of_the_report(tmp_path):
    found = tmp_path / "identify"
    proc = _cli("identify", "--quick", "--out", str(found))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "identify: wrote" in proc.stderr
    for name in ("identify.md", "identified.json", "trials.csv", "fig_identify.png"):
        assert (found / name).is_file(), name
    data = json.loads((found / "identified.json").read_text())
    assert data["sampler"] == "exhaustive" and data["trials"] >= QUICK_BUDGET
    # `sim --setup` flies the best setup: the KPIs of the search's own Table 4.10 HC cells
    proc = subprocess.run(
        [
            sys.executable, "-m", "flightstack", "sim", "--setup", str(found / "identified.json"),
            "--duration-s", str(QUICK_DURATION_S), "--json",
        ],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    kpi = json.loads(proc.stdout)["kpi"]
    cells = {
        c["column"]: c["ours"]
        for c in data["best"][0]["cells"]
        if c["table"] == "4.10" and c["row"] == "HC"
    }
    assert kpi["ep_norm_m"] == cells["ep_norm_m"] and kpi["ea_deg"] == cells["ea_deg"]
    report_dir = tmp_path / "thesis"
    proc = _cli(
        "thesis", "--quick", "--policies", "exact", "--setup", str(found / "identified.json"),
        "--out", str(report_dir),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = (report_dir / "report.md").read_text()
    assert "## Which setup explains the thesis' numbers" in report
    assert "| HC_old (hc-original) | ours, identified |" in report  # Table 4.3's fourth column
    assert "| HC | ours, identified |" in report  # and the mass table's (same setup)
    assert "`identified`: **" in report  # claims re-judged under the best setup
    physics = report.split("## Physics-based NT03")[1].split("\n## ")[0]
    assert "identified" not in physics  # the physics flights have a setup of their own
    assert (report_dir / "fig_identify.png").is_file()


def test_bad_input_is_refused_with_a_clear_message(tmp_path):
    proc = _cli("identify", "--quick", "--tables", "4.3,4.19", "--out", str(tmp_path / "a"))
    assert proc.returncode == 2 and "cannot be identified" in proc.stderr
    bogus = tmp_path / "bogus.json"
    bogus.write_text('{"not": "a search"}')
    proc = _cli("thesis", "--quick", "--setup", str(bogus), "--out", str(tmp_path / "b"))
    assert (
        proc.returncode == 2 and "not written by `flightstack experiments identify`" in proc.stderr
    )
    proc = _cli("identify", "--setup", str(bogus), "--out", str(tmp_path / "c"))
    assert proc.returncode == 2 and "--setup belongs to `experiments thesis`" in proc.stderr


def test_ctrl_c_keeps_every_finished_trial(tmp_path):
    out = tmp_path / "identify"
    proc = Proc("experiments", "identify", "--budget", "200", "--out", str(out))
    trials = out / "trials.csv"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        if trials.is_file() and len(trials.read_text().splitlines()) >= 4:  # header + 3
            break
        time.sleep(0.2)
    else:
        proc.popen.kill()
        pytest.fail(f"no trial finished; stderr: {''.join(proc.err)[-2000:]}")
    proc.popen.send_signal(signal.SIGINT)
    assert proc.popen.wait(timeout=120) == 130, "".join(proc.err)[-2000:]
    data = json.loads((out / "identified.json").read_text())
    assert data["interrupted"] and data["trials"] >= 3
    rows = list(csv.DictReader(trials.open()))
    assert len(rows) == data["trials"]
    assert "interrupted" in (out / "identify.md").read_text()
