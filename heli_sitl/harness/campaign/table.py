"""The results of a campaign: one row per run, recorded as each run finishes, each run once.

Two files in the campaign directory hold the same rows:

- ``results.jsonl``, the journal: one JSON line appended (and flushed to disk) per finished run.
  It survives a kill at any moment (a torn last line is ignored) and is what ``--resume`` reads.
- ``results.parquet`` (``results.csv`` where pyarrow is absent), the table: rewritten from the rows
  as runs finish (at most every :data:`FLUSH_INTERVAL_S`, less often when a rewrite takes longer
  than 1/:data:`FLUSH_SHARE` of that, and at the end), always by an atomic rename, so a reader never
  sees a half-written file.

A row is flat: the run's id and labels (its parameters), ``status``, ``passed``, ``reason``,
``failures`` (JSON list), the metrics as ``m_<name>``, then facts about the execution (wall time,
worker, CPU costs). Adding a run id that is already recorded does nothing: a run retried on another
worker, or finished twice, appears once.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from pathlib import Path
from typing import Any

FLUSH_INTERVAL_S = 2.0
# a large table is rewritten less often: the rewrites take at most 1 / FLUSH_SHARE of the time
FLUSH_SHARE = 50.0
JOURNAL = "results.jsonl"
FIRST = [
    "run_id",
    "kind",
    "group",
    "mission",
    "seed",
    "wind_speed_m_s",
    "wind_from_deg",
    "turbulence_sigma_m_s",
    "sensors",
    "vehicle",
    "effects",
    "magnitude",
    "status",
    "passed",
    "reason",
    "failures",
]
FACTS_FIRST = ["wall_s", "worker", "cpus", "started_unix_s"]


def have_pyarrow() -> bool:
    try:
        import pyarrow
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def make_row(kind: str, labels: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    """The table row of a run from its labels and the result :func:`runner.execute` returned."""
    row: dict[str, Any] = {"run_id": result["run_id"], "kind": kind, **labels}
    row["status"] = result["status"]
    row["passed"] = result["status"] == "pass"
    row["reason"] = result.get("reason", "")
    row["failures"] = json.dumps(result.get("failures", []))
    for k, v in sorted(result.get("metrics", {}).items()):
        row[f"m_{k}"] = float(v)
    for k in FACTS_FIRST:
        row[k] = result.get(k)
    for k, v in sorted(result.get("facts", {}).items()):
        row.setdefault(k, v)
    return row


def _order(seen: Any) -> list[str]:
    """The table's column order: run id and parameters, outcome, metrics, facts."""
    metrics = sorted(k for k in seen if k.startswith("m_"))
    facts = [k for k in FACTS_FIRST if k in seen]
    rest = sorted(k for k in seen if k not in FIRST and k not in metrics and k not in facts)
    return [k for k in FIRST if k in seen] + metrics + facts + rest


class ResultTable:
    """The rows of one campaign directory: loaded from its journal, extended as runs finish."""

    def __init__(self, directory: Path, parquet: bool | None = None) -> None:
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        self.parquet = have_pyarrow() if parquet is None else parquet
        self.rows: dict[str, dict[str, Any]] = {}
        self._cols: dict[str, list[Any]] = {}  # the same rows by column, for the table's rewrites
        self._last_flush = 0.0
        self._flush_cost = 0.0
        self._dirty = False
        self.torn = 0  # journal lines that could not be read (a write cut short by a kill)
        jpath = self.dir / JOURNAL
        if jpath.is_file():
            for line in jpath.read_text(encoding="utf-8").splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    self.torn += 1
                    continue
                if row["run_id"] not in self.rows:
                    self._keep(row)
        self._journal = open(jpath, "a", encoding="utf-8")

    @property
    def path(self) -> Path:
        return self.dir / ("results.parquet" if self.parquet else "results.csv")

    def __contains__(self, run_id: str) -> bool:
        return run_id in self.rows

    def __len__(self) -> int:
        return len(self.rows)

    def add(self, row: dict[str, Any]) -> bool:
        """Record a finished run (journal first); False if its id is already recorded."""
        if row["run_id"] in self.rows:
            return False
        self._journal.write(json.dumps(row, allow_nan=True) + "\n")
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self._keep(row)
        self._dirty = True
        self.flush(force=False)
        return True

    def _keep(self, row: dict[str, Any]) -> None:
        n = len(self.rows)
        self.rows[row["run_id"]] = row
        for k, v in row.items():
            col = self._cols.get(k)
            if col is None:
                col = self._cols[k] = [None] * n
            col.append(v)
        for col in self._cols.values():
            if len(col) == n:
                col.append(None)

    def flush(self, force: bool = True) -> None:
        """Rewrite the table file (atomically) if rows were added since the last write."""
        now = time.monotonic()
        wait = max(FLUSH_INTERVAL_S, FLUSH_SHARE * self._flush_cost)
        if not self._dirty or (not force and now - self._last_flush < wait):
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        if self.parquet:
            _write_parquet(self._cols, tmp)
        else:
            _write_csv(self._cols, tmp)
        os.replace(tmp, self.path)
        self._last_flush = time.monotonic()
        self._flush_cost = self._last_flush - now
        self._dirty = False

    def close(self) -> None:
        self.flush(force=True)
        self._journal.close()


def _arrow_column(values: list[Any]):
    """A column typed by pyarrow's own inference (bool, int64, float64 for numbers with a float among
    them, string); a column of mixed kinds as strings (JSON for what is not one)."""
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array(
            [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in values],
            type=pa.string(),
        )


def _write_parquet(cols: dict[str, list[Any]], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({c: _arrow_column(cols[c]) for c in _order(cols)}), path)


def _write_csv(cols: dict[str, list[Any]], path: Path) -> None:
    names = _order(cols)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(cols[c] for c in names), strict=True):
            w.writerow(["" if v is None else _cell(v) for v in row])


def _cell(v: Any) -> Any:
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    return v


def read_table(path: Path) -> list[dict[str, Any]]:
    """The rows of a written table file (Parquet or CSV), as dicts (CSV cells stay strings)."""
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
