"""``heli-sitl campaign SPEC.toml``: many flights, diagnoses or identifications on a Dask cluster.

Reads and validates the campaign file, runs every run not yet in the table of ``--out DIR`` on a
local Dask cluster (one worker per CPU) or on an existing one (``--scheduler``), records one row per
run as it finishes, prints a live progress line, and writes the summary report. ``--run ID`` replays
one run alone. Exit status: 0 every run recorded and passed, 1 every run recorded and some did not
pass, 2 bad input or runs the cluster could not run, 130 interrupted (the table is kept; ``--resume``
continues it). docs/campaigns.md describes the file, the table and the report.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from heli_sitl.cli import CliError

# the compiled parts (heli_sitl.warmup.PARTS) the runs of each kind use: built once before the runs
# on a cold cache, rather than by every run's processes at once
KIND_PARTS = {"fly": ("sitl", "autopilot"), "diagnose": ("model", "diagnosis"), "identify": ("model",)}


def add_parser(sub: Any, name: str) -> None:
    p = sub.add_parser(
        name,
        help="run a campaign (missions x seeds x winds x ...) on a Dask cluster; table and report",
        description="Expand a campaign file into runs (flights, diagnoses or identifications), run them "
        "on a local Dask cluster or an existing one, record one row per run, and write a report.",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="campaign file (docs/campaigns.md)")
    p.add_argument("--out", metavar="DIR", help="results directory (default: ./NAME.campaign)")
    p.add_argument("--workers", type=int, metavar="N", help="local cluster workers (default: one per CPU)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://HOST:8786 (its workers need heli-sitl installed)",
    )
    p.add_argument("--resume", action="store_true", help="continue the table in DIR: skip the runs in it")
    p.add_argument(
        "--run", metavar="ID", help="replay one run alone (no cluster); keep its files in DIR/replay/ID"
    )
    p.add_argument("--list", action="store_true", help="print the runs (id and parameters) and exit")
    p.set_defaults(func=cmd_campaign)


def cmd_campaign(args: Any) -> int:
    from heli_sitl.harness.campaign import spec as S

    try:
        campaign = S.load(args.spec)
    except S.SpecError as exc:
        raise CliError(str(exc)) from None
    out = Path(args.out) if args.out else Path(f"{campaign.name}.campaign")
    if args.workers is not None and (args.workers < 1 or args.scheduler):
        raise CliError("--workers must be at least 1, and applies to the local cluster (not --scheduler)")
    if args.list:
        for r in campaign.runs:
            print(json.dumps({"run_id": r.run_id, **r.labels}, default=str))
        return 0
    if not args.scheduler:  # an existing cluster's workers have their own caches
        from heli_sitl import warmup

        warmup.ensure(KIND_PARTS[campaign.kind], warmup.PROG)
    if args.run:
        return _replay(campaign, out, args.run)
    return _campaign(campaign, out, args)


def _replay(campaign, out: Path, run_id: str) -> int:
    from heli_sitl.harness.campaign import runner

    run = campaign.by_id().get(run_id)
    if run is None:
        raise CliError(
            f"{campaign.path}: no run {run_id!r} (heli-sitl campaign {campaign.path} --list shows them)"
        )
    keep = out / "replay" / run_id / "work"
    result = runner.execute(run.payload, keep=str(keep))
    print(json.dumps({"run_id": run_id, **run.labels, **result, "files": str(keep)}, indent=1, default=str))
    return 0 if result["status"] == "pass" else 1


def _campaign(campaign, out: Path, args: Any) -> int:
    from heli_sitl.harness.campaign import engine, report

    try:
        table = engine.prepare_dir(campaign, out, args.resume)
    except engine.EngineError as exc:
        raise CliError(str(exc)) from None
    try:
        outcome = engine.run_campaign(campaign, table, workers=args.workers, scheduler=args.scheduler)
    except engine.EngineError as exc:
        table.close()
        raise CliError(str(exc)) from None
    table.close()
    if outcome.interrupted:
        print(
            f"heli-sitl: interrupted: {len(table)} of {len(campaign.runs)} runs in {table.path} "
            f"(heli-sitl campaign {args.spec} --out {out} --resume continues)",
            file=sys.stderr,
        )
        return 130
    ids = [r.run_id for r in campaign.runs]
    rows = [table.rows[i] for i in ids if i in table.rows]
    html = report.write_report(campaign, out, table.rows, table.path)
    passed = sum(bool(r["passed"]) for r in rows)
    print(f"{len(rows)} of {len(campaign.runs)} runs recorded, {passed} passed")
    print(f"table {table.path}; report {html}")
    if outcome.lost:
        print(
            f"heli-sitl: error: {outcome.lost} runs lost with their workers (--resume retries them)",
            file=sys.stderr,
        )
        return 2
    return 0 if passed == len(campaign.runs) else 1
