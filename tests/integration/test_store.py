"""The results store: keys, atomic rows, refusal of foreign files, campaigns that survive
SIGKILL and a dying Dask worker, and ``flightstack results``."""

from __future__ import annotations

import dataclasses
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from dynamics.vehicle import default_urdf_path
from flightstack.campaign import sensitivity
from flightstack.campaign.execute import execute, run_hash
from flightstack.campaign.plan import plan
from flightstack.campaign.store import ResultStore, StoreError, config_hash
from flightstack.cli import main
from flightstack.runtime.runner import RunConfig

ROOT = Path(__file__).resolve().parents[2]


def test_the_key_follows_the_configuration_and_the_urdf_content(tmp_path):
    cfg = RunConfig(controller="hc", task="nt01")
    assert config_hash(cfg) == config_hash(RunConfig(controller="hc", task="nt01"))
    assert config_hash(cfg) != config_hash(dataclasses.replace(cfg, seed=1))
    assert config_hash(cfg) != config_hash(cfg, mavlink=True)
    # the same file elsewhere is the same run; one changed number is another
    copy = tmp_path / "copy.urdf"
    copy.write_text(default_urdf_path().read_text())
    assert config_hash(dataclasses.replace(cfg, urdf=str(copy))) == config_hash(cfg)
    copy.write_text(default_urdf_path().read_text().replace('mass value="3.5"', 'mass value="3.6"'))
    assert config_hash(dataclasses.replace(cfg, urdf=str(copy))) != config_hash(cfg)


def test_rows_round_trip_and_successes_are_never_overwritten(tmp_path):
    series = {"t_s": np.linspace(0, 1, 5), "p_W": np.arange(15.0).reshape(5, 3)}
    kpi = {"ep_norm_m": 0.001, "rmse": {"x_m": 0.5}}
    with ResultStore(tmp_path / "s.sqlite") as store:
        store.put("h1", "k1", {"controller": "hc"}, {"kpi": kpi, "series": series}, "test")
        store.put(
            "h1",
            "k1",
            {"controller": "hc"},
            {"kpi": {"ep_norm_m": 9.0}},
            "test",
            replace_failed=True,
        )
        store.put("h2", "k2", {"controller": "fc"}, {"kpi": None, "error": "boom"}, "test")
    with ResultStore(tmp_path / "s.sqlite").open(create=False) as store:
        got = store.get("h1")
        assert got["kpi"] == kpi and got["error"] is None
        np.testing.assert_array_equal(got["series"]["p_W"], series["p_W"])
        assert store.get("h2")["error"] == "boom" and store.get("missing") is None
        store.put("h2", "k2", {"controller": "fc"}, {"kpi": kpi}, "test")  # no replace asked
        assert store.get("h2")["error"] == "boom"
        store.put("h2", "k2", {"controller": "fc"}, {"kpi": kpi}, "test", replace_failed=True)
        assert store.get("h2")["error"] is None
        rows = {r["hash"]: r for r in store.rows()}
        assert rows["h1"]["rmse_x_m"] == 0.5 and rows["h1"]["version"]
        assert len(store) == 2


@pytest.mark.parametrize("kind", ["garbage", "truncated", "foreign"])
def test_corrupt_or_foreign_files_are_refused_and_left_untouched(tmp_path, kind):
    path = tmp_path / "x.sqlite"
    if kind == "garbage":
        path.write_bytes(b"these are not the runs you are looking for\n" * 10)
    elif kind == "truncated":
        with ResultStore(path) as store:
            store.put("h", "k", {}, {"kpi": {"ep_norm_m": 1.0}}, "t")
        path.write_bytes(path.read_bytes()[:1500])
    else:
        db = sqlite3.connect(path)
        db.execute("CREATE TABLE photos (id INTEGER)")
        db.commit()
        db.close()
    before = path.read_bytes()
    with pytest.raises(StoreError, match="untouched|damaged"):
        ResultStore(path).open()
    assert path.read_bytes() == before
    code = main(["results", str(path)])
    assert code == 2


def _experiments(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "flightstack", "experiments", "thesis", "--quick"]
        + ["--policies", "exact", "--workers", "2", "--out", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        start_new_session=True,  # its own process group: SIGKILL reaches the pool workers too
    )


def _rows(path: Path) -> dict[str, tuple]:
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return {
            h: (kpi, err, fin)
            for h, kpi, err, fin in db.execute("SELECT hash, kpi, error, finished_at FROM runs")
        }
    except sqlite3.OperationalError:
        return {}
    finally:
        db.close()


@pytest.mark.heavy(seconds=40)
def test_a_campaign_killed_half_way_resumes_to_the_same_store_and_report(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    runs = plan(quick=True, seeds=1, policies=("exact",))[0]
    total, twins = len(runs), len(sensitivity.twins(runs))
    proc = _experiments(a)
    store = a / "results.sqlite"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(_rows(store) if store.exists() else {}) < 8:
            time.sleep(0.05)
    finally:  # its own session: kill the whole group, whatever happens to this test
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(30)
    before = _rows(store)
    assert 8 <= len(before) < total, len(before)
    resumed = _experiments(a)
    _, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    assert f"{len(before)} of {total} runs from" in err and f"{total - len(before)} to fly" in err
    after = _rows(store)
    # the campaign's runs, the nudged twins of those near a margin, and the ensembles of the
    # sensitive ones (flightstack.campaign.sensitivity)
    ensembles = len(after) - total - twins
    assert ensembles >= 0 and ensembles % (sensitivity.ENSEMBLE - 2) == 0, (len(after), total)
    assert all(after[h] == before[h] for h in before)  # finished runs were not flown again
    full = _experiments(b)
    _, err = full.communicate(timeout=300)
    assert full.returncode == 0, err
    straight = _rows(b / "results.sqlite")
    assert {h: v[:2] for h, v in straight.items()} == {h: v[:2] for h, v in after.items()}
    assert (a / "report.md").read_text() == (b / "report.md").read_text()


def _quick_runs(n: int):
    runs, _ = plan(quick=True, seeds=1, policies=("exact",))
    return [r for r in runs if not r.mavlink][:n]


def test_a_dask_worker_killed_mid_campaign_loses_nothing(tmp_path):
    from dask.distributed import Client, LocalCluster

    runs = _quick_runs(10)
    serial = execute(runs, workers=1, progress=False)
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1"
        ) as cluster,
        Client(cluster) as client,
        ResultStore(tmp_path / "d.sqlite") as store,
    ):
        pids = list(client.run(os.getpid).values())
        path = store.path

        def kill_one_worker() -> None:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and len(_rows(path)) < 2:
                time.sleep(0.02)
            os.kill(pids[0], signal.SIGKILL)

        killer = threading.Thread(target=kill_one_worker)
        killer.start()
        results = execute(runs, scheduler=cluster.scheduler_address, progress=False, store=store)
        killer.join()
        assert len(store) == len(runs)
        assert pids[0] not in client.run(os.getpid).values()  # that worker did die
    assert {k: r["kpi"] for k, r in results.items()} == {k: r["kpi"] for k, r in serial.items()}
    with ResultStore(tmp_path / "d.sqlite") as store:
        assert all(store.get(run_hash(r))["kpi"] == serial[r.key]["kpi"] for r in runs)


def test_results_lists_filters_and_exports(tmp_path, capsys):
    runs = _quick_runs(4)
    with ResultStore(tmp_path / "r.sqlite") as store:
        execute(runs, workers=1, progress=False, store=store)
    assert main(["results", str(tmp_path / "r.sqlite")]) == 0
    assert "4 runs" in capsys.readouterr().out
    assert main(["results", str(tmp_path / "r.sqlite"), "--where", "controller=fc"]) == 0
    out = capsys.readouterr().out
    n_fc = sum(r.config.controller == "fc" for r in runs)
    assert f"{n_fc} runs" in out
    csv_path, pq_path = tmp_path / "r.csv", tmp_path / "r.parquet"
    assert (
        main(
            [
                "results",
                str(tmp_path / "r.sqlite"),
                "--where",
                "ep_norm_m>=0",
                "--csv",
                str(csv_path),
            ]
        )
        == 0
    )
    assert main(["results", str(tmp_path / "r.sqlite"), "--parquet", str(pq_path)]) == 0
    import pyarrow.parquet as pq

    table = pq.read_table(pq_path)
    assert table.num_rows == 4 and "ep_norm_m" in table.column_names
    assert len(csv_path.read_text().splitlines()) == 5
    assert main(["results", str(tmp_path / "r.sqlite"), "--where", "nosuchfield=1"]) == 2
    assert "no field 'nosuchfield'" in capsys.readouterr().err
    assert main(["results", str(tmp_path / "missing.sqlite")]) == 2
