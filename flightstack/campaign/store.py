"""The results store: one SQLite file, one row per run, keyed by the hash of its configuration.

A run's key (:func:`config_hash`) is the SHA-256 of its whole configuration in canonical JSON,
with the URDF's path replaced by the SHA-256 of the file's content: the same configuration on
the same vehicle is the same row wherever the files live, and any change (a gain, a seed, one
number in the URDF) is a new row, never an overwrite.  Each result is written in its own
transaction as it arrives, by the one process that collects results, so a campaign killed at
any moment (SIGKILL included) keeps every run that finished.  A file that is not a store of
this format (corrupt, or another program's database) is refused, never replaced.

SQLite through the standard library: no server, one file a user can copy, readable from any
language; the campaigns here are thousands of rows, far from where DuckDB's column store pays.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dynamics.vehicle import default_urdf_path

APPLICATION_ID = 0x48523031  # "HR01", in the SQLite header: this file is ours
SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE runs (
    hash TEXT PRIMARY KEY,
    key TEXT NOT NULL,
    campaign TEXT NOT NULL,
    controller TEXT,
    task TEXT,
    policy TEXT,
    seed INTEGER,
    mavlink INTEGER NOT NULL,
    config TEXT NOT NULL,
    kpi TEXT,
    error TEXT,
    traceback TEXT,
    series BLOB,
    version TEXT NOT NULL,
    wall_s REAL,
    finished_at TEXT NOT NULL
);
CREATE INDEX runs_key ON runs (key);
"""

COLUMNS = (
    "hash",
    "key",
    "campaign",
    "controller",
    "task",
    "policy",
    "seed",
    "mavlink",
    "config",
    "kpi",
    "error",
    "version",
    "wall_s",
    "finished_at",
)


class StoreError(RuntimeError):
    """A store file that cannot be used; the message names the file and what to do."""


def software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("hr01-flightstack")
    except PackageNotFoundError:
        return "unknown"


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# configuration fields added after stores were first written: left out at their default, so
# that a stored run keeps its key
LATER_FIELDS: dict[str, Any] = {
    "derivative_filter_hz": 0.0,
    "step_shift_s": 0.0,
    "nudge": 0,
    "rotor_failures": (),
}


def canonical_config(config: Any, **extra: Any) -> dict[str, Any]:
    """The configuration as plain JSON data, the URDF by content (``urdf_sha256``)."""
    data = dataclasses.asdict(config)
    for name, default in LATER_FIELDS.items():
        if name in data and data[name] == default:
            del data[name]
    urdf = data.pop("urdf", None)
    data["urdf_sha256"] = _file_sha256(Path(urdf) if urdf else default_urdf_path())
    data.update(extra)
    return data


def config_hash(config: Any, **extra: Any) -> str:
    """SHA-256 of the canonical configuration (``extra``: how the run is flown, e.g. mavlink)."""
    text = json.dumps(canonical_config(config, **extra), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def encode_series(series: dict[str, np.ndarray] | None) -> bytes | None:
    if series is None:
        return None
    buf = io.BytesIO()
    np.savez_compressed(buf, **series)  # type: ignore[arg-type]  # numpy stubs: **kwds as arrays
    return buf.getvalue()


def decode_series(blob: bytes | None) -> dict[str, np.ndarray] | None:
    if blob is None:
        return None
    with np.load(io.BytesIO(blob)) as z:
        return {k: z[k] for k in z.files}


class ResultStore:
    """A results file.  The constructor does no I/O; :meth:`open` creates or checks it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._db: sqlite3.Connection | None = None

    def __enter__(self) -> ResultStore:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self, create: bool = True) -> ResultStore:
        exists = self.path.exists() and self.path.stat().st_size > 0
        if not exists and not create:
            raise StoreError(f"{self.path}: no such results store")
        if exists:
            self._check_header()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        db = sqlite3.connect(self.path, isolation_level=None)
        try:
            if exists:
                self._check_schema(db)
            else:
                with db:
                    db.execute("BEGIN")
                    db.executescript(_SCHEMA)
                    db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        except BaseException:
            db.close()
            raise
        self._db = db
        return self

    def _check_header(self) -> None:
        with self.path.open("rb") as f:
            head = f.read(100)
        if not head.startswith(b"SQLite format 3\x00"):
            raise StoreError(
                f"{self.path}: not a results store (not an SQLite file; corrupt or another "
                "program's file); it was left untouched: pass another --store path"
            )
        app = int.from_bytes(head[68:72], "big")
        if app != APPLICATION_ID:
            raise StoreError(
                f"{self.path}: an SQLite database of another program (application_id "
                f"{app:#x}, ours is {APPLICATION_ID:#x}); it was left untouched: pass another "
                "--store path"
            )

    def _check_schema(self, db: sqlite3.Connection) -> None:
        try:
            (version,) = db.execute("PRAGMA user_version").fetchone()
            db.execute("SELECT hash, kpi, series FROM runs LIMIT 1").fetchall()
        except sqlite3.DatabaseError as exc:
            raise StoreError(
                f"{self.path}: the results store is damaged ({exc}); it was left untouched"
            ) from exc
        if version != SCHEMA_VERSION:
            raise StoreError(
                f"{self.path}: results store format {version}, this flightstack reads "
                f"{SCHEMA_VERSION}; pass another --store path"
            )

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None

    @property
    def db(self) -> sqlite3.Connection:
        assert self._db is not None, "open() first"
        return self._db

    # --- rows -------------------------------------------------------------------------------

    def get(self, run_hash: str) -> dict[str, Any] | None:
        """The stored result of one run (``kpi``, ``error``, ``series`` decoded), or None."""
        cur = self.db.execute(
            "SELECT key, kpi, error, traceback, series, wall_s, finished_at FROM runs WHERE hash = ?",
            (run_hash,),
        )
        row = cur.fetchone()
        if row is None:
            return None
        key, kpi, error, tb, series, wall_s, finished = row
        out: dict[str, Any] = {
            "key": key,
            "kpi": json.loads(kpi) if kpi else None,
            "error": error,
            "series": decode_series(series),
            "wall_s": wall_s,
            "finished_at": finished,
        }
        if tb:
            out["traceback"] = tb
        return out

    def put(
        self,
        run_hash: str,
        key: str,
        config: dict[str, Any],
        result: dict[str, Any],
        campaign: str,
        mavlink: bool = False,
        replace_failed: bool = False,
    ) -> None:
        """Write one result atomically.  A stored success is never replaced; a stored failure
        only with ``replace_failed``."""
        old = self.db.execute("SELECT error FROM runs WHERE hash = ?", (run_hash,)).fetchone()
        if old is not None and not (replace_failed and old[0]):
            return
        values = (
            run_hash,
            key,
            campaign,
            config.get("controller"),
            config.get("task"),
            config.get("reference_derivatives"),
            config.get("seed"),
            int(mavlink),
            json.dumps(config, sort_keys=True),
            json.dumps(result["kpi"]) if result.get("kpi") is not None else None,
            result.get("error"),
            result.get("traceback"),
            encode_series(result.get("series")),
            software_version(),
            result.get("wall_s"),
            time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        )
        with self.db:
            self.db.execute("BEGIN IMMEDIATE")
            self.db.execute(f"INSERT OR REPLACE INTO runs VALUES ({','.join('?' * 16)})", values)

    def rows(self) -> Iterator[dict[str, Any]]:
        """Every row, without the series, KPIs flattened into the row (``kpi.ep_norm_m``...)."""
        cur = self.db.execute(f"SELECT {', '.join(COLUMNS)} FROM runs ORDER BY key, hash")
        for values in cur:
            row = dict(zip(COLUMNS, values))
            kpi = json.loads(row.pop("kpi")) if row["kpi"] else {}
            for name, value in kpi.items():
                if isinstance(value, dict):
                    for sub, v in value.items():
                        row[f"{name}_{sub}"] = v
                else:
                    row[name] = value
            yield row

    def __len__(self) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM runs").fetchone()[0])
