"""Running independent flights: serially, on a local process pool, or on a Dask cluster.

Every run is a pure function of its configuration (noise is seeded per run), so the three
executors give identical results.  A run that raises is returned with its error and the
campaign goes on; Ctrl-C stops submitting, keeps what finished and returns it.
"""

from __future__ import annotations

import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from flightstack.campaign.plan import CampaignRun
from flightstack.campaign.store import ResultStore, canonical_config, config_hash

SERIES_HZ = 100.0
# how a MAVLink run starts its two processes (flightstack.runtime.two_process): "exec", or
# "fork" in the local pool's workers, which are single-purpose processes
_START = {"how": "exec", "prepared": False}


def _pool_worker() -> None:
    """The local pool's initializer: MAVLink runs fork their two processes from the worker
    (imports and kernels paid once per worker instead of twice per flight) where they can."""
    _START["how"] = "fork"


def _series(
    t: np.ndarray,
    p: np.ndarray,
    q: np.ndarray,
    p_r: np.ndarray,
    q_r: np.ndarray,
    rate_hz: float,
    u: np.ndarray | None = None,
) -> dict:
    step = max(1, int(round(rate_hz / SERIES_HZ)))
    out = {
        "t_s": t[::step],
        "p_W": p[::step],
        "q_WB": q[::step],
        "p_r": p_r[::step],
        "q_r": q_r[::step],
    }
    if u is not None:  # rotor commands: the physics flights' 3-D replays draw them
        out["u_hz2"] = u[::step]
    return out


def loss_columns(r: dict[str, Any]) -> dict[str, Any]:
    """A run's rotor-loss outcome as flat KPI columns (``loss_*``, kept with its KPIs)."""
    det = r.get("detected") or {}
    return {
        "loss_found": det.get("rotor"),
        "loss_delay_s": r.get("delay_s"),
        "loss_hold_error_max_m": r.get("hold_error_max_m"),
        "loss_touchdown_speed_m_s": r.get("touchdown_speed_m_s"),
        "loss_fell": r.get("fell"),
        "loss_tilt_deg": r.get("hover_tilt_deg"),
    }


def run_one(run: CampaignRun) -> dict[str, Any]:
    """Fly one campaign run; never raises (errors are part of the result)."""
    t0 = time.perf_counter()
    out: dict[str, Any] = {"key": run.key, "kpi": None, "error": None, "series": None}
    try:
        if run.mavlink:
            out.update(_run_mavlink(run))
        else:
            from flightstack.runtime.runner import run_closed_loop

            r = run_closed_loop(run.config)
            out["kpi"] = None if r.kpi is None else r.kpi.as_dict()
            if out["kpi"] is not None:
                out["kpi"]["saturated_share"] = r.saturated_share
                if r.rotor_loss is not None:
                    out["kpi"].update(loss_columns(r.rotor_loss))
            if r.diverged:
                out["error"] = f"diverged: {r.diverged}"
            if run.keep_series:
                out["series"] = _series(r.t_s, r.p_W, r.q_WB, r.p_r, r.q_r, run.config.control_hz)
    except Exception as exc:  # noqa: BLE001 - a failed run is reported, the campaign goes on
        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=5)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _run_mavlink(run: CampaignRun) -> dict[str, Any]:
    from flightstack.runtime.two_process import mavlink_flight, prepare_fork, read_run_csv

    cfg = run.config
    if _START["how"] == "fork" and not _START["prepared"]:
        _START["how"] = "fork" if prepare_fork() else "exec"
        _START["prepared"] = True
    with tempfile.TemporaryDirectory(prefix="hr01-mavlink-") as d:
        result, _, _ = mavlink_flight(
            Path(d),
            cfg.controller,
            cfg.task,
            cfg.gains,
            cfg.control_hz,
            cfg.duration_s,
            cfg.reference_derivatives,
            setpoint=cfg.setpoint,
            actuator_protection=cfg.protected,
            start=str(_START["how"]),
            odometry=run.odometry,
        )
        series = None
        if run.keep_series:
            s = read_run_csv(Path(d) / "offboard.csv")
            series = _series(s.t_s, s.p_W, s.q_WB, s.p_r, s.q_r, cfg.control_hz, s.u_hz2)
    return {"kpi": result["kpi"], "series": series}


def run_hash(run: CampaignRun) -> str:
    """The store key of a campaign run: its configuration, the URDF's content, how it flies."""
    extra = {"odometry": run.odometry} if run.odometry != "truth" else {}
    return config_hash(run.config, mavlink=run.mavlink, keep_series=run.keep_series, **extra)


def execute(
    runs: list[CampaignRun],
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    submit: Callable[[CampaignRun], dict[str, Any]] = run_one,
    store: ResultStore | None = None,
    rerun_failed: bool = False,
    campaign: str = "thesis",
) -> dict[str, dict[str, Any]]:
    """Results keyed by run key.  ``scheduler`` is a Dask scheduler address.

    With a ``store``, runs it already holds are taken from it (failed ones are flown again
    with ``rerun_failed``) and every new result is written to it as it arrives.
    """
    results: dict[str, dict[str, Any]] = {}
    todo = runs
    hashes = {run.key: run_hash(run) for run in runs} if store is not None else {}
    if store is not None:
        todo = []
        for run in runs:
            got = store.get(hashes[run.key])
            if got is None or (rerun_failed and got["error"]):
                todo.append(run)
            else:
                results[run.key] = got
        print(
            f"experiments: {len(results)} of {len(runs)} runs from {store.path}, "
            f"{len(todo)} to fly",
            file=sys.stderr,
        )
    by_key = {run.key: run for run in todo}
    if todo and scheduler is None:
        # compiled (or loaded from the cache) once here, before any worker starts: with a cold
        # cache every worker would otherwise compile the same kernels at the same time
        from flightstack.runtime.runner import warm_up

        warm_up()
    bar = tqdm(
        total=len(todo), unit="run", disable=not progress or None, file=sys.stderr, smoothing=0.1
    )
    try:
        for res in _results(todo, workers, scheduler, submit):
            results[res["key"]] = res
            if store is not None:
                run = by_key[res["key"]]
                store.put(
                    hashes[run.key],
                    run.key,
                    canonical_config(run.config, mavlink=run.mavlink, keep_series=run.keep_series),
                    res,
                    campaign,
                    run.mavlink,
                    replace_failed=rerun_failed,
                )
            bar.update(1)
            if res["error"]:
                bar.write(f"run failed: {res['key']}: {res['error']}")
    except KeyboardInterrupt:
        bar.write(f"interrupted: keeping {len(results)} of {len(runs)} finished runs")
    finally:
        bar.close()
    return results


def _results(
    runs: list[CampaignRun], workers: int, scheduler: str | None, submit
) -> Iterable[dict[str, Any]]:
    if scheduler:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed

        with Client(scheduler) as client:
            futures = client.map(submit, runs, pure=False)
            try:
                for fut in dask_completed(futures):
                    yield fut.result()
            finally:
                client.cancel(futures)
        return
    if workers <= 1:
        for run in runs:
            yield submit(run)
        return
    with ProcessPoolExecutor(max_workers=workers, initializer=_pool_worker) as pool:
        futures = [pool.submit(submit, run) for run in runs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        except KeyboardInterrupt:
            for fut in futures:
                fut.cancel()
            raise
