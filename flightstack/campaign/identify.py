"""Which setup explains the thesis' numbers: a search over the unknowns of its Simulink runs.

The thesis states its controllers, gains and tasks, but not how its Simulink model was run:
solver and step, controller rate, how reference derivatives were formed, actuator model, delays,
when the steps happen.  Each such unknown is an :class:`Unknown` of :data:`UNKNOWNS`, with its
range and the sentence (or the silence) of the thesis that leaves it open.  A *setup* gives each
active unknown a value; :func:`setup_changes` turns it into :class:`RunConfig` changes.

The objective (:func:`score`) is the distance, in decades, between our KPIs and the thesis'
printed cells: a cell printed with ``d`` decimals stands for the interval ``T ± 0.5·10⁻ᵈ``, its
residual is the log10 distance of our value to that interval (0 inside it), capped at
:data:`CAP_DECADES` (a diverged or failed flight scores the cap in every cell it stands behind).
The score is the root mean square of the residuals with every table weighted equally and every
cell equally within its table.

The search (:func:`search`) asks Optuna for setups (TPE over the mixed discrete/continuous space,
or every setup when the space holds no more than the budget), flies each setup's runs on the
local pool or a Dask cluster, and writes every finished trial as it arrives; the flights go to
the results store, so a repeated search flies nothing it has flown before.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.campaign.plan import (
    ACTUATOR_GROUP,
    GAZEBO_GROUP,
    KPI_COLS,
    RMSE_COLS,
    CampaignRun,
    Group,
    run_key,
    thesis_groups,
    thesis_values,
)
from flightstack.runtime.runner import RunConfig, RunError

# the tables of Test 01 and the HC comparison (ideal NT01): the default target
DEFAULT_TABLES = ("4.3", "4.4", "4.10", "4.11")
CAP_DECADES = 3.0
THESIS_DECIMALS = 4  # every cell of chapter 4 is printed with four decimals
QUICK_DURATION_S = 14.0  # NT01 up to just past its first yaw step (12 s)
QUICK_BUDGET = 18


class IdentifyError(ValueError):
    """A search that cannot be set up (unknown table, bad budget, bad setup file)."""


@dataclass(frozen=True)
class Unknown:
    """One unknown of the thesis' setup.

    ``kind``: ``choice`` (``values``), ``int`` (``low``..``high``), ``float`` (uniform on
    ``[low, high]``) or ``log`` (log-uniform).  ``when``: the unknown only exists when another
    unknown has one of the given values (the prefilter frequency only under ``smooth``)."""

    name: str
    label: str
    kind: str
    default: Any
    thesis: str
    values: tuple[Any, ...] = ()
    low: float = 0.0
    high: float = 0.0
    when: tuple[str, tuple[Any, ...]] | None = None
    unit: str = ""
    # False: left out of the search (too dear to fly thousands of times) but scanned at the
    # best setup like every other unknown
    searched: bool = True

    def grid(self, n: int = 5) -> tuple[Any, ...]:
        """Values for a one-at-a-time sensitivity scan."""
        if self.kind == "choice":
            return self.values
        if self.kind == "int":
            vals = np.unique(np.round(np.geomspace(1, self.high + 1, n) - 1 + self.low))
            return tuple(int(v) for v in vals)
        if self.kind == "log":
            return tuple(float(v) for v in np.geomspace(self.low, self.high, n))
        return tuple(float(v) for v in np.linspace(self.low, self.high, n))

    def check(self, value: Any) -> None:
        ok = (
            value in self.values
            if self.kind == "choice"
            else isinstance(value, (int, float)) and self.low <= value <= self.high
        )
        if not ok:
            allowed = (
                ", ".join(map(str, self.values))
                if self.kind == "choice"
                else f"{self.low:g}..{self.high:g}"
            )
            raise IdentifyError(f"{self.name} = {value!r} is outside its range ({allowed})")


SILENT_SIMULINK = (
    'silence: the thesis says only that "numerical simulations in MATLAB/Simulink were '
    'carried out" (ch. 4 intro)'
)

UNKNOWNS: tuple[Unknown, ...] = (
    Unknown(
        "solver",
        "solver",
        "choice",
        "ode4",
        SILENT_SIMULINK + "; no solver is named. ode4: classical RK4; ode1-like: one "
        "semi-implicit Euler step (dynamics.integrate)",
        values=("ode4", "ode1"),
    ),
    Unknown(
        "control_hz",
        "controller rate (zero-order hold)",
        "choice",
        1000.0,
        "silence on the Simulink controller's sample time; the only rate given is the Gazebo "
        'link\'s: "a communication frequency set to 100 Hz" (§4.4)',
        values=(100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0),
        unit="Hz",
    ),
    Unknown(
        "solver_substeps",
        "solver steps per control period",
        "choice",
        1,
        "silence on the fixed step; 1: the controller is evaluated at every solver step, as a "
        "continuous-time block would be (no hold); the solver step is kept in 1e-4..1e-2 s",
        values=(1, 2, 5, 10),
    ),
    Unknown(
        "reference_derivatives",
        "reference derivatives",
        "choice",
        "exact",
        '"φ_r follows the sequence [−7°, 0°, 7°] ... ψ_r ... with increasing steps of 45°" '
        "(§4.3.1): step references whose derivatives the controllers need, formed in a way the "
        "thesis never states (SPEC §4)",
        values=("exact", "numeric", "smooth"),
    ),
    Unknown(
        "smooth_wn_rad_s",
        "prefilter natural frequency",
        "log",
        10.0,
        "the thesis names no prefilter; if the steps were smoothed, its bandwidth is unknown",
        low=2.0,
        high=100.0,
        when=("reference_derivatives", ("smooth",)),
        unit="rad/s",
    ),
    Unknown(
        "derivative_filter",
        "Derivative block filter",
        "choice",
        "none",
        "a Simulink Derivative block differences raw; a filtered derivative c·s/(s + c) is the "
        "common alternative; the thesis says neither",
        values=("none", "low-pass"),
        when=("reference_derivatives", ("numeric",)),
    ),
    Unknown(
        "derivative_filter_hz",
        "Derivative filter corner",
        "log",
        20.0,
        "the corner of that filter, if there was one",
        low=2.0,
        high=200.0,
        when=("derivative_filter", ("low-pass",)),
        unit="Hz",
    ),
    Unknown(
        "step_shift_s",
        "step timing shift",
        "float",
        0.0,
        "the step times are read off the figures (SPEC §7: yaw every 12 s, roll and pitch at "
        "20 s and 40 s); the text gives only the step sequences",
        low=-1.0,
        high=1.0,
        unit="s",
    ),
    Unknown(
        "saturate",
        "rotor speed saturation",
        "choice",
        False,
        "silence: the thesis never mentions saturation in the numerical validation (SPEC §9)",
        values=(False, True),
    ),
    Unknown(
        "motor_lag",
        "first-order motor lag",
        "choice",
        False,
        "silence in Simulink; only the Gazebo model has motor time constants (§4.4)",
        values=(False, True),
    ),
    Unknown(
        "delay_periods",
        "measurement delay",
        "int",
        0,
        "silence in Simulink; the Gazebo loop closes over ROS 2 at 100 Hz (§4.4). In control "
        "periods",
        low=0,
        high=10,
        unit="periods",
    ),
    Unknown(
        "w_d_dot",
        "HC's ω̇_d",
        "choice",
        "filtered",
        "τ_r needs J·ω̇_d (eq. 3.40), which the thesis never defines (SPEC §4 erratum 6)",
        values=("filtered", "analytic", "zero"),
    ),
    Unknown(
        "fc_schedule",
        "FC gain scheduling",
        "choice",
        False,
        "the FC's LQR gain is computed once from the linearisation at δ = 0; recomputing it "
        "at T(δ_r) is the option SPEC §5 allows. Not searched, only scanned at the best setup: "
        "under smooth or filtered references δ_r changes every sample and each one is a "
        "Riccati solve (about a minute per flight)",
        values=(False, True),
        searched=False,
    ),
    Unknown(
        "from_s",
        "KPI window start",
        "choice",
        0.0,
        '"The analysis was conducted starting from 5 seconds onwards" (§4.3, of the angular '
        "errors of Test 02): whether the tables drop the first 5 s is not said",
        values=(0.0, 5.0),
        unit="s",
    ),
)
BY_NAME = {u.name: u for u in UNKNOWNS}

# --quick searches a corner every flight of which is short: the three policies, three delays,
# two controller rates (18 setups, enumerated)
QUICK_SPACE = ("reference_derivatives", "delay_periods", "control_hz")
QUICK_VALUES: dict[str, tuple[Any, ...]] = {
    "reference_derivatives": ("exact", "numeric", "smooth"),
    "delay_periods": (0, 1, 2),
    "control_hz": (500.0, 1000.0),
}

Setup = dict[str, Any]


def active(setup: Setup, unknown: Unknown) -> bool:
    """Whether ``unknown`` exists under ``setup`` (its ``when`` condition holds)."""
    if unknown.when is None:
        return True
    parent, values = unknown.when
    return full_setup(setup).get(parent) in values


def full_setup(setup: Setup) -> Setup:
    """``setup`` with every missing active unknown at its default (inactive ones dropped)."""
    out: Setup = {}
    for u in UNKNOWNS:  # parents come before their children in UNKNOWNS
        if u.when is not None and out.get(u.when[0]) not in u.when[1]:
            continue
        out[u.name] = setup.get(u.name, u.default)
    return out


def default_setup() -> Setup:
    """Our campaign's ``exact`` column: every unknown at its default."""
    return full_setup({})


def check_setup(setup: Setup) -> Setup:
    """The full setup, refused with a clear message when a value or name is wrong or the
    combination cannot be flown (solver step outside 1e-4..1e-2 s)."""
    unknown = sorted(set(setup) - set(BY_NAME))
    if unknown:
        raise IdentifyError(
            f"unknown setup entries {unknown}; the unknowns are {', '.join(BY_NAME)}"
        )
    full = full_setup(setup)
    for name, value in full.items():
        BY_NAME[name].check(value)
    step = solver_step_s(full)
    if not 1e-4 - 1e-12 <= step <= 1e-2 + 1e-12:
        raise IdentifyError(
            f"control_hz {full['control_hz']:g} with {full['solver_substeps']} solver steps "
            f"per period makes a solver step of {step:g} s, outside 1e-4..1e-2 s"
        )
    return full


def solver_step_s(setup: Setup) -> float:
    return 1.0 / (float(setup["control_hz"]) * int(setup["solver_substeps"]))


def setup_changes(setup: Setup) -> dict[str, Any]:
    """The :class:`RunConfig` changes a (full) setup makes to a row of the campaign."""
    s = check_setup(setup)
    hz = float(s["control_hz"])
    changes: dict[str, Any] = {
        "integrator": "rk4" if s["solver"] == "ode4" else "semi_implicit",
        "control_hz": hz,
        "physics_hz": hz * int(s["solver_substeps"]),
        "reference_derivatives": s["reference_derivatives"],
        "step_shift_s": float(s["step_shift_s"]),
        "saturate": bool(s["saturate"]),
        "motor_lag": bool(s["motor_lag"]),
        "delay_ms": 1000.0 * int(s["delay_periods"]) / hz,
        "w_d_dot": s["w_d_dot"],
        "fc_schedule": bool(s["fc_schedule"]),
        "from_s": float(s["from_s"]),
        # the thesis' laws as it wrote them: none of our actuator protection (left to the rule,
        # which is off, when the rotors are ideal: the campaign's runs keep their store keys)
        "actuator_protection": False if (s["saturate"] or s["motor_lag"]) else None,
    }
    if s["reference_derivatives"] == "smooth":
        changes["smooth_wn_rad_s"] = float(s["smooth_wn_rad_s"])
    if s.get("derivative_filter") == "low-pass":
        changes["derivative_filter_hz"] = float(s["derivative_filter_hz"])
    return changes


def describe(setup: Setup) -> str:
    """A one-line summary of the unknowns that differ from our campaign's defaults."""
    full = full_setup(setup)
    parts = []
    for name, value in full.items():
        u = BY_NAME[name]
        if value == u.default and u.when is None:
            continue
        v = f"{value:.3g}" if isinstance(value, float) and u.kind in ("log", "float") else value
        parts.append(f"{name}={v}{(' ' + u.unit) if u.unit and u.kind != 'choice' else ''}")
    return ", ".join(parts) or "our defaults (exact, ode4 at 1 kHz, ideal rotors, no delay)"


# --- the target: tables, rows and the runs behind them ----------------------------------------


def identifiable_groups() -> dict[str, Group]:
    """Table number -> the campaign group behind it, for the tables flown in process with the
    numerical validation's setup (the physics, Gazebo and actuator groups have setups of their
    own)."""
    out: dict[str, Group] = {}
    for g in thesis_groups():
        if g.name in (GAZEBO_GROUP, ACTUATOR_GROUP) or any(r.mavlink for r in g.rows):
            continue
        for t in (g.kpi_table, g.rmse_table):
            if t:
                out[t] = g
    return out


def parse_tables(text: str) -> tuple[str, ...]:
    groups = identifiable_groups()
    tables = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [t for t in tables if t not in groups]
    if bad or not tables:
        raise IdentifyError(
            f"--tables: {bad or 'empty list'} cannot be identified; choose from "
            f"{', '.join(sorted(groups, key=lambda t: float(t)))} (the in-process numerical tables)"
        )
    return tables


@dataclass(frozen=True)
class Target:
    """What a setup is scored against: thesis-like cells per table and row."""

    tables: tuple[str, ...]
    values: dict[str, dict[str, Any]]  # as thesis_values(): table -> {kind, title, row: [...]}
    decimals: int = THESIS_DECIMALS
    duration_s: float | None = None  # None: the tasks' full durations

    def rows(self) -> list[tuple[str, str, RunConfig]]:
        """(table, thesis row key, the row's configuration) for every scored row."""
        groups = identifiable_groups()
        out = []
        for t in self.tables:
            for row in groups[t].rows:
                if row.thesis_key in self.values[t]:
                    out.append((t, row.thesis_key, row.config))
        return out


def thesis_target(tables: tuple[str, ...] = DEFAULT_TABLES) -> Target:
    return Target(tables, thesis_values())


def configure(config: RunConfig, setup: Setup, duration_s: float | None) -> RunConfig:
    changes = setup_changes(setup)
    changes["seed"] = 1 if config.noise else 0
    if duration_s is not None:
        changes["duration_s"] = duration_s
    try:
        return dataclasses.replace(config, **changes)
    except RunError as exc:
        raise IdentifyError(f"setup {describe(setup)}: {exc}") from exc


def trial_runs(
    target: Target, setup: Setup
) -> tuple[list[CampaignRun], dict[tuple[str, str], str]]:
    """The unique runs a setup needs, and (table, row) -> run key."""
    runs: dict[str, CampaignRun] = {}
    where: dict[tuple[str, str], str] = {}
    for table, row, config in target.rows():
        cfg = configure(config, setup, target.duration_s)
        key = run_key(cfg, False)
        runs.setdefault(key, CampaignRun(key, cfg))
        where[(table, row)] = key
    return list(runs.values()), where


# --- the objective ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cell:
    table: str
    row: str
    column: str
    thesis: float
    ours: float  # nan when the run failed
    residual: float  # decades, >= 0


def cell_residual(ours: float, thesis: float, decimals: int) -> float:
    """log10 distance of ``ours`` to the printed interval ``thesis ± 0.5·10^-decimals``."""
    if not math.isfinite(ours):
        return CAP_DECADES
    half = 0.5 * 10.0**-decimals
    lo, hi = max(thesis - half, 0.0), thesis + half
    if ours <= 0.0:
        return 0.0 if lo == 0.0 else CAP_DECADES
    if ours > hi:
        r = math.log10(ours / hi)
    elif ours < lo:
        r = math.log10(lo / ours)
    else:
        r = 0.0
    return min(r, CAP_DECADES)


def cells(target: Target, kpis: dict[tuple[str, str], dict[str, Any] | None]) -> list[Cell]:
    """Every scored cell: ``kpis`` maps (table, row) to the run's KPI dict (None: failed)."""
    out = []
    for table, row, _ in target.rows():
        tv = target.values[table]
        cols = KPI_COLS if tv["kind"] == "kpi" else RMSE_COLS
        k = kpis.get((table, row))
        for col, t in zip(cols, tv[row]):
            v = math.nan
            if k is not None:
                v = float(k["rmse"][col] if col in RMSE_COLS else k[col])
            out.append(
                Cell(table, row, col, float(t), v, cell_residual(v, float(t), target.decimals))
            )
    return out


def score(cell_list: list[Cell]) -> float:
    """RMS residual in decades, every table weighted equally, every cell equally within it."""
    by_table: dict[str, list[float]] = {}
    for c in cell_list:
        by_table.setdefault(c.table, []).append(c.residual)
    if not by_table:
        return math.nan
    return math.sqrt(sum(float(np.mean(np.square(r))) for r in by_table.values()) / len(by_table))


def kpis_of(
    where: dict[tuple[str, str], str], results: dict[str, dict[str, Any]]
) -> dict[tuple[str, str], dict[str, Any] | None]:
    """(table, row) -> KPIs, None where the run failed, diverged or is missing."""
    out: dict[tuple[str, str], dict[str, Any] | None] = {}
    for cell, key in where.items():
        res = results.get(key)
        out[cell] = (
            None if res is None or res.get("error") or res.get("kpi") is None else res["kpi"]
        )
    return out


def planted_target(
    setup: Setup,
    tables: tuple[str, ...],
    duration_s: float | None,
    decimals: int = 10,
    fly: Callable[[CampaignRun], dict[str, Any]] | None = None,
) -> Target:
    """A target whose "thesis" numbers are our own KPIs under ``setup``, printed with
    ``decimals`` decimals: a search must find ``setup`` again."""
    from flightstack.campaign.execute import run_one

    fly = fly or run_one
    base = Target(tables, thesis_values(), decimals, duration_s)
    runs, where = trial_runs(base, setup)
    results = {r.key: fly(r) for r in runs}
    values: dict[str, dict[str, Any]] = {}
    for (table, row), key in where.items():
        res = results[key]
        if res.get("error") or res.get("kpi") is None:
            raise IdentifyError(f"the planted setup fails on {table}/{row}: {res.get('error')}")
        tv = base.values[table]
        k = res["kpi"]
        cols = KPI_COLS if tv["kind"] == "kpi" else RMSE_COLS
        nums = [float(k["rmse"][c] if c in RMSE_COLS else k[c]) for c in cols]
        values.setdefault(table, {"kind": tv["kind"], "title": f"planted: {describe(setup)}"})
        values[table][row] = [round(x, decimals) for x in nums]
    return Target(tables, values, decimals, duration_s)


# --- the search -----------------------------------------------------------------------------------


@dataclass
class Trial:
    number: int
    setup: Setup
    score: float
    cells: list[Cell]
    flights: int  # flown for this trial (not taken from the store)
    wall_s: float
    origin: str = "search"  # "search", "start" (a known column) or "sensitivity"


def _space(quick: bool) -> list[Unknown]:
    if not quick:
        return [u for u in UNKNOWNS if u.searched]
    return [
        dataclasses.replace(BY_NAME[n], values=QUICK_VALUES[n], kind="choice") for n in QUICK_SPACE
    ]


def space_size(space: list[Unknown]) -> float:
    """The number of distinct setups (inf with a continuous unknown)."""
    if any(u.kind in ("float", "log") for u in space):
        return math.inf
    return float(sum(1 for _ in _enumerate(space)))


def _enumerate(space: list[Unknown]) -> Iterator[Setup]:
    """Every setup of a discrete space (conditional unknowns only where they exist)."""
    names = [u.name for u in space]
    choices = [
        u.values if u.kind == "choice" else tuple(range(int(u.low), int(u.high) + 1)) for u in space
    ]
    seen = set()
    for combo in itertools.product(*choices):
        setup = dict(zip(names, combo))
        full = full_setup(setup)
        key = json.dumps({k: v for k, v in setup.items() if k in full}, sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        try:
            check_setup(setup)
        except IdentifyError:
            continue
        yield {k: v for k, v in setup.items() if k in full}


def _suggest(trial: Any, space: list[Unknown]) -> Setup:
    setup: Setup = {}
    for u in space:
        if u.when is not None and full_setup(setup).get(u.when[0]) not in u.when[1]:
            continue
        if u.kind == "choice":
            setup[u.name] = trial.suggest_categorical(u.name, list(u.values))
        elif u.kind == "int":
            setup[u.name] = trial.suggest_int(u.name, int(u.low), int(u.high))
        else:
            setup[u.name] = trial.suggest_float(u.name, u.low, u.high, log=u.kind == "log")
    return setup


def fly_runs(runs: list[CampaignRun]) -> list[dict[str, Any]]:
    """One job of the pool: a trial's runs, flown one after the other.  The controllers'
    warnings (the HC's f_c floor, say) are held back: thousands of flights would bury the
    progress bar under them, and a flight's score already shows what went wrong."""
    import logging

    from flightstack.campaign.execute import run_one

    quiet = logging.getLogger("flightstack.control")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        return [run_one(r) for r in runs]
    finally:
        quiet.setLevel(level)


class _Jobs:
    """Jobs in flight on a local process pool, a Dask cluster, or this process."""

    def __init__(self, workers: int, scheduler: str | None) -> None:
        self.workers, self.scheduler = workers, scheduler
        self.pool: Any = None
        self.client: Any = None

    def __enter__(self) -> _Jobs:
        if self.scheduler:
            from dask.distributed import Client

            self.client = Client(self.scheduler)
            self.workers = max(1, sum(self.client.nthreads().values()))
        elif self.workers > 1:
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(self.workers)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.client is not None:
            self.client.close()
        if self.pool is not None:
            self.pool.shutdown(wait=False, cancel_futures=True)

    def submit(self, runs: list[CampaignRun]) -> Any:
        if self.client is not None:
            return self.client.submit(fly_runs, runs, pure=False)
        if self.pool is not None:
            return self.pool.submit(fly_runs, runs)
        from concurrent.futures import Future

        fut: Future = Future()
        fut.set_result(fly_runs(runs))
        return fut

    def wait_one(self, futures: set[Any]) -> set[Any]:
        if self.client is not None:
            from dask.distributed import wait

            return set(wait(list(futures), return_when="FIRST_COMPLETED").done)
        from concurrent.futures import FIRST_COMPLETED
        from concurrent.futures import wait as cf_wait

        return set(cf_wait(futures, return_when=FIRST_COMPLETED).done)


TRIAL_FIELDS = ("number", "origin", "score", "flights", "wall_s", "setup")


class TrialLog:
    """``trials.csv`` (one row per finished trial: its score and setup) and ``cells.csv`` (one
    row per trial and table cell: the thesis' value, ours, the residual), both written as each
    trial finishes (nothing is lost on Ctrl-C)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = path.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow([*TRIAL_FIELDS[:-1], *(u.name for u in UNKNOWNS)])
        self._fh.flush()
        self._cells_fh = (path.parent / "cells.csv").open("w", newline="")
        self._c = csv.writer(self._cells_fh)
        self._c.writerow(["number", "table", "row", "column", "thesis", "ours", "residual"])

    def write(self, t: Trial) -> None:
        full = full_setup(t.setup)
        self._w.writerow(
            [t.number, t.origin, f"{t.score:.6g}", t.flights, f"{t.wall_s:.3f}"]
            + [full.get(u.name, "") for u in UNKNOWNS]
        )
        self._fh.flush()
        for c in t.cells:
            self._c.writerow(
                [t.number, c.table, c.row, c.column, c.thesis, f"{c.ours:.9g}", f"{c.residual:.6g}"]
            )
        self._cells_fh.flush()

    def close(self) -> None:
        self._fh.close()
        self._cells_fh.close()


class Evaluator:
    """Flies setups against a target: the store first, the pool for the rest."""

    def __init__(self, target: Target, jobs: _Jobs, store: Any = None, campaign: str = "identify"):
        self.target, self.jobs, self.store, self.campaign = target, jobs, store, campaign

    def start(self, setup: Setup) -> tuple[Any, dict[tuple[str, str], str], dict[str, dict], int]:
        """Submit a setup's missing runs; returns (future or None, where, stored results, n)."""
        from flightstack.campaign.execute import run_hash

        runs, where = trial_runs(self.target, setup)
        have: dict[str, dict] = {}
        todo = []
        for r in runs:
            got = self.store.get(run_hash(r)) if self.store is not None else None
            if got is None:
                todo.append(r)
            else:
                have[r.key] = got
        fut = self.jobs.submit(todo) if todo else None
        return fut, where, have, len(todo)

    def finish(self, runs_results: list[dict[str, Any]], by_key: dict[str, CampaignRun]) -> None:
        if self.store is None:
            return
        from flightstack.campaign.execute import run_hash
        from flightstack.campaign.store import canonical_config

        for res in runs_results:
            run = by_key[res["key"]]
            self.store.put(
                run_hash(run), run.key, canonical_config(run.config, mavlink=False, keep_series=False),
                res, self.campaign, False,
            )  # fmt: skip


def _fly_setups(
    evaluator: Evaluator,
    propose: Callable[[], tuple[Any, Setup] | None],
    done: Callable[[Any, Setup, dict, dict, int, float], None],
) -> None:
    """Keep ``workers`` setups in flight: ``propose()`` gives the next ``(tag, setup)`` (None:
    no more), ``done(tag, setup, where, results, flights, t0)`` takes each as it finishes
    (at once when the store holds all its flights)."""
    pending: dict[Any, tuple[Any, Setup, dict, dict, int, float]] = {}
    exhausted = False
    while True:
        while not exhausted and len(pending) < evaluator.jobs.workers:
            nxt = propose()
            if nxt is None:
                exhausted = True
                break
            tag, setup = nxt
            t0 = time.perf_counter()
            fut, where, have, n = evaluator.start(setup)
            if fut is None:
                done(tag, setup, where, have, 0, t0)
            else:
                pending[fut] = (tag, setup, where, have, n, t0)
        if not pending:
            if exhausted:
                return
            continue
        for fut in evaluator.jobs.wait_one(set(pending)):
            tag, setup, where, have, n, t0 = pending.pop(fut)
            res_list = fut.result()
            runs, _ = trial_runs(evaluator.target, setup)
            evaluator.finish(res_list, {r.key: r for r in runs})
            done(tag, setup, where, {**have, **{r["key"]: r for r in res_list}}, n, t0)


def evaluate_many(
    setups: list[tuple[Setup, str]],
    evaluator: Evaluator,
    log: TrialLog | None,
    first_number: int,
    on_done: Callable[[Trial], None] | None = None,
) -> list[Trial]:
    """Fly a fixed list of setups (the enumerated space, the sensitivity scan), keeping the
    pool full; returns the finished trials in the order given."""
    out: dict[int, Trial] = {}
    queue = list(enumerate(setups))

    def propose() -> tuple[Any, Setup] | None:
        if not queue:
            return None
        i, (setup, origin) = queue.pop(0)
        return (i, origin), setup

    def done(tag: Any, setup: Setup, where: dict, results: dict, n: int, t0: float) -> None:
        i, origin = tag
        c = cells(evaluator.target, kpis_of(where, results))
        t = Trial(first_number + i, setup, score(c), c, n, time.perf_counter() - t0, origin)
        out[i] = t
        if log is not None:
            log.write(t)
        if on_done is not None:
            on_done(t)

    _fly_setups(evaluator, propose, done)
    return [out[i] for i in sorted(out)]


@dataclass
class SearchResult:
    target: Target
    trials: list[Trial]
    sensitivity: list[dict[str, Any]]
    sampler: str
    budget: int
    interrupted: bool
    wall_s: float
    space: list[Unknown]
    space_size: float = math.inf  # distinct setups of the searched space (inf: continuous)

    def best(self, n: int = 3) -> list[Trial]:
        """The ``n`` best distinct setups (by score, ties by trial number)."""
        seen, out = set(), []
        for t in sorted(self.trials, key=lambda t: (t.score, t.number)):
            key = json.dumps(full_setup(t.setup), sort_keys=True, default=str)
            if key in seen or not math.isfinite(t.score):
                continue
            seen.add(key)
            out.append(t)
            if len(out) == n:
                break
        return out


def known_columns() -> list[tuple[Setup, str]]:
    """Our campaign's three columns as setups: the search starts from them."""
    return [({"reference_derivatives": p}, "start") for p in ("exact", "numeric", "smooth")]


def search(
    target: Target,
    budget: int,
    workers: int = 2,
    scheduler: str | None = None,
    store: Any = None,
    quick: bool = False,
    seed: int = 0,
    out: Path | None = None,
    progress: bool = True,
    sensitivity: bool = True,
    sampler: str = "auto",
) -> SearchResult:
    """Search the setup space for ``budget`` trials; every finished trial goes to
    ``out/trials.csv`` as it arrives.  ``sampler``: ``auto`` (every setup when the space
    holds no more than the budget, else TPE), ``tpe`` or ``exhaustive``.  Ctrl-C stops
    asking for setups and keeps what finished."""
    import optuna
    from tqdm import tqdm

    if budget < 1:
        raise IdentifyError(f"--budget must be >= 1, got {budget}")
    if sampler not in ("auto", "tpe", "exhaustive"):
        raise IdentifyError(f"sampler must be auto, tpe or exhaustive, got {sampler!r}")
    space = _space(quick)
    size = space_size(space)
    exhaustive = sampler == "exhaustive" or (sampler == "auto" and size <= budget)
    if exhaustive and not math.isfinite(size):
        raise IdentifyError("an exhaustive search needs a discrete space (use --quick or tpe)")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        direction="minimize",
        sampler=optuna.samplers.TPESampler(
            seed=seed, multivariate=True, constant_liar=True, n_startup_trials=min(10, budget)
        ),
    )
    log = TrialLog(out / "trials.csv") if out is not None else None
    trials: list[Trial] = []
    interrupted = False
    t_start = time.perf_counter()
    bar = tqdm(total=budget, unit="setup", disable=not progress or None, file=sys.stderr)

    def seen(t: Trial) -> None:
        trials.append(t)
        bar.update(1)
        best = min(x.score for x in trials)
        bar.set_postfix_str(f"best {best:.3f} dec")

    if scheduler is None:
        # compiled (or loaded from the cache) here once, not by every worker at once
        from flightstack.runtime.runner import warm_up

        warm_up()
    try:
        with _Jobs(workers, scheduler) as jobs:
            evaluator = Evaluator(target, jobs, store)
            if exhaustive:
                setups = [(s, "search") for s in _enumerate(space)][:budget]
                evaluate_many(setups, evaluator, log, 0, seen)
            else:
                starts = known_columns()[: max(1, min(3, budget))]
                for s, _ in starts:
                    study.enqueue_trial(full_setup(s))
                _ask_tell(study, space, budget, evaluator, log, seen, len(starts))
            if sensitivity and trials:
                bar.set_description("sensitivity")
                best = min(trials, key=lambda t: (t.score, t.number))
                scan = sensitivity_setups(best.setup, space if quick else list(UNKNOWNS))
                bar.total = bar.n + len(scan)
                bar.refresh()
                more = evaluate_many(scan, evaluator, log, len(trials), seen)
                sens = sensitivity_table(best, more)
            else:
                sens = []
    except KeyboardInterrupt:
        interrupted = True
        bar.write(f"interrupted: keeping {len(trials)} finished trials")
        sens = []
    finally:
        bar.close()
        if log is not None:
            log.close()
    return SearchResult(
        target,
        trials,
        sens,
        "exhaustive" if exhaustive else "tpe",
        budget,
        interrupted,
        time.perf_counter() - t_start,
        space if quick else list(UNKNOWNS),
        size,
    )


def _ask_tell(
    study: Any,
    space: list[Unknown],
    budget: int,
    evaluator: Evaluator,
    log: TrialLog | None,
    seen: Callable[[Trial], None],
    n_starts: int,
) -> None:
    """Ask, fly, tell, with ``workers`` setups in flight, until ``budget`` setups finished
    (the first ``n_starts`` were enqueued: our campaign's columns)."""
    from optuna.trial import TrialState

    asked = refused = 0

    def propose() -> tuple[Any, Setup] | None:
        nonlocal asked, refused
        while asked < budget:
            trial = study.ask()
            setup = _suggest(trial, space)
            try:
                check_setup(setup)
            except IdentifyError:
                # an impossible combination (solver step out of range): not a trial of the budget
                study.tell(trial, state=TrialState.FAIL)
                refused += 1
                if refused > 50 * budget:
                    raise IdentifyError("the sampler keeps proposing impossible setups") from None
                continue
            number, asked = asked, asked + 1
            return (trial, number), setup
        return None

    def done(tag: Any, setup: Setup, where: dict, results: dict, n: int, t0: float) -> None:
        trial, number = tag
        c = cells(evaluator.target, kpis_of(where, results))
        s = score(c)
        study.tell(trial, s)
        origin = "start" if number < n_starts else "search"
        t = Trial(number, setup, s, c, n, time.perf_counter() - t0, origin)
        if log is not None:
            log.write(t)
        seen(t)

    _fly_setups(evaluator, propose, done)


# --- sensitivity ----------------------------------------------------------------------------------


def sensitivity_setups(best: Setup, space: list[Unknown]) -> list[tuple[Setup, str]]:
    """One-at-a-time changes of the best setup: every other value of each searched unknown
    (five points over a continuous range); a change that makes the setup impossible is left
    out."""
    base = full_setup(best)
    out = []
    for u in space:
        if u.name not in base:
            continue
        for v in u.grid():
            if v == base[u.name]:
                continue
            setup = {**base, u.name: v}
            setup = {k: val for k, val in setup.items() if k in full_setup(setup)}
            try:
                check_setup(setup)
            except IdentifyError:
                continue
            out.append((setup, f"sensitivity:{u.name}"))
    return out


def sensitivity_table(best: Trial, scan: list[Trial]) -> list[dict[str, Any]]:
    """Per unknown: the score at each value tried, and the largest and smallest rise over
    the setup the scan started from (``base_score``; a negative rise is a better setup the
    search itself had missed)."""
    rows: dict[str, dict[str, Any]] = {}
    base = full_setup(best.setup)
    for t in scan:
        name = t.origin.split(":", 1)[1]
        r = rows.setdefault(
            name,
            {"unknown": name, "best_value": base.get(name), "base_score": best.score, "tried": []},
        )
        r["tried"].append({"value": full_setup(t.setup)[name], "score": t.score})
    for r in rows.values():
        r["max_rise"] = max(x["score"] for x in r["tried"]) - best.score
        r["min_rise"] = min(x["score"] for x in r["tried"]) - best.score
    return sorted(rows.values(), key=lambda r: -r["max_rise"])


def per_table_best(trials: list[Trial]) -> dict[str, dict[str, Any]]:
    """For each table, the trial that fits it best on its own (RMS of its cells): whether the
    tables could each be met by some setup, only not by the same one."""
    out: dict[str, dict[str, Any]] = {}
    for t in trials:
        by: dict[str, list[float]] = {}
        for c in t.cells:
            by.setdefault(c.table, []).append(c.residual)
        for table, r in by.items():
            rms = math.sqrt(float(np.mean(np.square(r))))
            if table not in out or rms < out[table]["rms"]:
                out[table] = {"rms": rms, "number": t.number, "described": describe(t.setup)}
    return out


# --- the identified setup as a column of the thesis campaign ------------------------------------

IDENTIFIED = "identified"


def add_identified(
    runs: list[CampaignRun],
    index: dict[tuple[str, str, str, int], str],
    setup: Setup,
    quick: bool,
    seeds: int,
) -> None:
    """Extend a campaign plan (:func:`flightstack.campaign.plan.plan`) with the policy
    ``identified``: every row of the numerical in-process tables under ``setup``."""
    from flightstack.campaign.plan import QUICK_DURATION_S

    have = {r.key for r in runs}
    groups = {g.name: g for g in identifiable_groups().values()}
    for group in groups.values():
        for row in group.rows:
            for seed in range(1, seeds + 1) if row.noisy else (0,):
                duration = QUICK_DURATION_S[row.config.task] if quick else None
                cfg = dataclasses.replace(configure(row.config, setup, duration), seed=seed)
                key = run_key(cfg, False)
                if key not in have:
                    runs.append(CampaignRun(key, cfg))
                    have.add(key)
                index[(group.name, row.thesis_key, IDENTIFIED, seed)] = key
