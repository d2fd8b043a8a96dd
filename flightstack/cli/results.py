"""``flightstack results``: list, filter and export the runs of a results store."""

from __future__ import annotations

import argparse
import csv
import operator
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flightstack.cli.common import UsageError

NAME = "results"

_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "!=": operator.ne,
    "<=": operator.le,
    ">=": operator.ge,
    "=": operator.eq,
    "<": operator.lt,
    ">": operator.gt,
}
SHOWN = ("controller", "task", "policy", "seed", "mavlink", "ep_norm_m", "ea_deg", "u_norm_hz")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(NAME, help="list, filter and export the runs of a results store")
    p.add_argument("store", type=Path, help="a results store (experiments' results.sqlite)")
    p.add_argument(
        "--where",
        action="append",
        default=[],
        metavar="FIELD<OP>VALUE",
        help="keep rows where e.g. controller=hc, ep_norm_m<0.01, error!= (repeatable: all must hold)",
    )
    out = p.add_mutually_exclusive_group()
    out.add_argument("--csv", type=Path, default=None, help="write the rows as CSV")
    out.add_argument("--parquet", type=Path, default=None, help="write the rows as Parquet")
    return p


def _value(text: str) -> Any:
    if text.lower() in ("true", "false"):  # a flag: the store keeps some as 0/1 (mavlink)
        return text.lower() == "true"
    try:
        return float(text)
    except ValueError:
        return text


def parse_where(expr: str, fields: set[str]) -> Callable[[dict[str, Any]], bool]:
    """``FIELD<OP>VALUE`` as a row predicate; an empty VALUE means null (``error=``)."""
    for sym in _OPS:  # two-character operators are tried first
        name, found, text = expr.partition(sym)
        if found and name:
            break
    else:
        raise UsageError(
            f"--where {expr!r}: expected FIELD<OP>VALUE with OP one of {' '.join(_OPS)}"
        )
    name = name.strip()
    if name not in fields:
        raise UsageError(
            f"--where {expr!r}: no field {name!r}; fields: {', '.join(sorted(fields))}"
        )
    op, want = _OPS[sym], (None if text == "" else _value(text.strip()))

    def keep(row: dict[str, Any]) -> bool:
        have = row.get(name)
        if want is None or have is None:
            return op(have is None, want is None) if sym in ("=", "!=") else False
        if isinstance(want, bool) and isinstance(have, (bool, int)):
            return op(bool(have), want)
        if isinstance(want, float) and isinstance(have, (int, float)):
            return op(float(have), want)
        return op(str(have), str(want))

    return keep


def run(args: argparse.Namespace) -> int:
    from flightstack.campaign.store import ResultStore, StoreError

    try:
        with ResultStore(args.store).open(create=False) as store:
            rows = list(store.rows())
    except StoreError as exc:
        raise UsageError(str(exc)) from exc
    fields = {k for row in rows for k in row} | {"hash", "key", "controller", "error"}
    keeps = [parse_where(w, fields) for w in args.where]
    rows = [r for r in rows if all(k(r) for k in keeps)]
    columns = sorted({k for r in rows for k in r}, key=lambda c: (c not in SHOWN, c))
    if args.csv:
        with args.csv.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
        print(f"results: wrote {len(rows)} rows to {args.csv}", file=sys.stderr)
    elif args.parquet:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])
        pq.write_table(table, args.parquet)
        print(f"results: wrote {len(rows)} rows to {args.parquet}", file=sys.stderr)
    else:
        print(_table(rows))
    return 0


def _table(rows: list[dict[str, Any]]) -> str:
    head = ("hash", *SHOWN, "error")
    lines = ["  ".join(f"{h:>10}" if i else f"{h:<12}" for i, h in enumerate(head))]
    for r in rows:
        cells = [str(r["hash"])[:12]]
        for c in head[1:]:
            v = r.get(c)
            cells.append(
                f"{v:>10.4g}" if isinstance(v, float) else f"{'' if v is None else v!s:>10}"
            )
        lines.append("  ".join(cells))
    lines.append(f"{len(rows)} runs")
    return "\n".join(lines)
