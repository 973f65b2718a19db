"""The summary HTML report of a campaign, with matplotlib figures (PNG files beside ``index.html``).

What it shows: the counts by status and by worker; the pass rate per cell (a cell is one combination
of the varied axes, the seeds being its samples), as a table and a map; the distribution of every
metric per value of each varied axis; the worst runs, each with the exact command that replays it
alone (``heli-sitl campaign SPEC --run ID``, and for flights the ``heli-sitl fly`` command with the
run's scenario file, written under ``replay/``).
"""

from __future__ import annotations

import html
import math
import os
import shlex
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from heli_sitl.harness.campaign.runner import fly_command
from heli_sitl.harness.campaign.spec import Campaign

SEVERITY = {"error": 0, "timeout": 1, "crash": 2, "fail": 3, "pass": 4}
WORST = 10
MAX_METRICS = 24  # metrics per distribution figure (the most often measured)
# bookkeeping counts of the lockstep link: in the table, not in the figures
FIGURE_SKIP = {
    "m_lockstep_steps",
    "m_resends",
    "m_stale_answers",
    "m_touchdowns",
    "m_hard_landings",
    "m_sim_s",
}
CELL_AXES_SKIP = ("seed",)


def _h(x: Any) -> str:
    return html.escape(str(x))


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def badness(row: dict[str, Any]) -> float:
    """How bad a run is within its status (larger is worse): the fly limit ratio, the diagnosis's
    main-parameter error, the identification's largest error."""
    if _finite(row.get("m_limit_ratio_max")):
        return float(row["m_limit_ratio_max"])
    if row.get("kind") == "diagnose":
        e = row.get("m_main_error_pct")
        return abs(e) if _finite(e) else math.inf
    errs = [abs(v) for k, v in row.items() if k.startswith("m_") and k.endswith("_error_pct") and _finite(v)]
    return max(errs, default=0.0)


def worst_runs(rows: list[dict[str, Any]], n: int = WORST) -> list[dict[str, Any]]:
    return sorted(rows, key=lambda r: (SEVERITY.get(r.get("status"), 0), -badness(r), r["run_id"]))[:n]


def _cell_key(row: dict[str, Any], axes: list[str]) -> tuple:
    return tuple(row.get(a) for a in axes)


def _cell_label(key: tuple, axes: list[str]) -> str:
    return ", ".join(f"{a}={_fmt(v)}" for a, v in zip(axes, key, strict=True)) or "all runs"


def _value_label(v: Any) -> str:
    return _fmt(v)


def _pass_map(rows: list[dict[str, Any]], axes: list[str], path: Path) -> bool:
    """Pass rate map: first varied axis down, the others across."""
    if not axes:
        return False
    first, rest = axes[0], axes[1:]
    ys = sorted({r.get(first) for r in rows}, key=_sort_key)
    xs = sorted({_cell_key(r, rest) for r in rows}, key=lambda k: tuple(_sort_key(v) for v in k))
    grid = np.full((len(ys), len(xs)), np.nan)
    counts = defaultdict(lambda: [0, 0])
    for r in rows:
        c = counts[(r.get(first), _cell_key(r, rest))]
        c[0] += bool(r.get("passed"))
        c[1] += 1
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            p, n = counts.get((y, x), [0, 0])
            if n:
                grid[i, j] = p / n
    fig, ax = plt.subplots(figsize=(min(2.0 + 0.6 * len(xs), 16), 1.5 + 0.4 * len(ys)))
    im = ax.imshow(grid, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
    ax.set_yticks(range(len(ys)), [_value_label(y) for y in ys])
    ax.set_xticks(range(len(xs)), [", ".join(_value_label(v) for v in x) or "all" for x in xs],
                  rotation=60, ha="right", fontsize=7)  # fmt: skip
    ax.set_ylabel(first)
    ax.set_xlabel(", ".join(rest) or "")
    for i in range(len(ys)):
        for j in range(len(xs)):
            if math.isfinite(grid[i, j]):
                ax.text(j, i, f"{100 * grid[i, j]:.0f}", ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax, label="pass rate")
    ax.set_title("pass rate per cell (%)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def _sort_key(v: Any) -> tuple:
    if isinstance(v, int | float) and not isinstance(v, bool):
        return (0, float(v) if math.isfinite(v) else math.inf, "")
    return (1, 0.0, str(v))


def _metrics(rows: list[dict[str, Any]]) -> list[str]:
    counts: dict[str, int] = defaultdict(int)
    for r in rows:
        for k, v in r.items():
            if k.startswith("m_") and k not in FIGURE_SKIP and _finite(v):
                counts[k] += 1
    return sorted(counts, key=lambda k: (-counts[k], k))[:MAX_METRICS]


def _distribution_figure(
    rows: list[dict[str, Any]], axis: str | None, metrics: list[str], path: Path
) -> None:
    """Small multiples: each metric's values per value of ``axis`` (box and points), or a histogram."""
    n = len(metrics)
    cols = min(4, n)
    nrows = math.ceil(n / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.0 * cols, 2.8 * nrows), squeeze=False)
    groups = sorted({r.get(axis) for r in rows}, key=_sort_key) if axis else [None]
    for ax, m in zip(axes.flat, metrics, strict=False):
        data = []
        for g in groups:
            vals = [float(r[m]) for r in rows if (axis is None or r.get(axis) == g) and _finite(r.get(m))]
            data.append(vals)
        if axis is None:
            ax.hist(data[0], bins=min(30, max(5, len(data[0]) // 3)), color="tab:blue")
        else:
            keep = [i for i, d in enumerate(data) if d]
            if keep:
                ax.boxplot([data[i] for i in keep], positions=range(len(keep)), widths=0.6, showfliers=False)
                for pos, i in enumerate(keep):
                    jitter = np.linspace(-0.15, 0.15, len(data[i])) if len(data[i]) > 1 else [0.0]
                    ax.plot(pos + np.asarray(jitter), data[i], ".", ms=3, alpha=0.6, color="tab:blue")
                ax.set_xticks(range(len(keep)), [_value_label(groups[i]) for i in keep], rotation=45,
                              ha="right", fontsize=7)  # fmt: skip
        ax.set_title(m.removeprefix("m_"), fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.suptitle(f"metrics per {axis}" if axis else "metrics over all runs")
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def _display_path(p: Path) -> str:
    try:
        rel = os.path.relpath(p)
    except ValueError:
        return str(p)
    return rel if not rel.startswith("..") else str(p.resolve())


def replay_commands(campaign: Campaign, out: Path, row: dict[str, Any], write: bool = True) -> list[str]:
    """The commands that replay one run alone (and, for a flight, its scenario files under replay/)."""
    spec = _display_path(campaign.path)
    cmds = [shlex.join(["heli-sitl", "campaign", spec, "--out", _display_path(out), "--run", row["run_id"]])]
    run = campaign.by_id().get(row["run_id"])
    if run is not None and campaign.kind == "fly":
        d = out / "replay" / row["run_id"]
        if write:
            d.mkdir(parents=True, exist_ok=True)
            (d / "scenario.toml").write_text(run.payload["scenario_toml"], encoding="utf-8")
            if run.payload.get("vehicle_toml"):
                (d / "vehicle.toml").write_text(run.payload["vehicle_toml"], encoding="utf-8")
        plan = _display_path(campaign.mission_paths[run.payload["mission"]])
        vehicle = _display_path(d / "vehicle.toml") if run.payload.get("vehicle_toml") else None
        scenario = _display_path(d / "scenario.toml")
        args = fly_command(
            plan.removesuffix(".plan"), run.payload["seed"], scenario, vehicle, run.payload["baseline"]
        )
        cmds.append(shlex.join(["heli-sitl", *args]))
    return cmds


def write_report(
    campaign: Campaign, out: Path, rows_all: dict[str, dict[str, Any]], table_path: Path
) -> Path:
    """Write ``index.html`` and its figures into ``out``/report; returns the HTML path."""
    rdir = out / "report"
    rdir.mkdir(parents=True, exist_ok=True)
    for old in rdir.glob("*.png"):
        old.unlink()
    ids = {r.run_id for r in campaign.runs}
    rows = [rows_all[r.run_id] for r in campaign.runs if r.run_id in rows_all]
    stale = sum(1 for k in rows_all if k not in ids)
    axes = [a for a in campaign.axes_varied if a not in CELL_AXES_SKIP]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>Campaign {_h(campaign.name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1300px;margin:auto}table{border-collapse:collapse;"
        "margin:6px 0}td,th{border:1px solid #aaa;padding:2px 6px;font-size:12px;text-align:left}"
        ".pass{background:#dfd}.bad{background:#fdd}code{font-size:11px}img{max-width:100%}</style>",
        "</head><body>",
        f"<h1>Campaign {_h(campaign.name)} ({_h(campaign.kind)})</h1>",
    ]
    if campaign.description:
        parts.append(f"<p>{_h(campaign.description)}</p>")
    by_status: dict[str, int] = defaultdict(int)
    for r in rows:
        by_status[r["status"]] += 1
    wall = sum(float(r.get("wall_s") or 0.0) for r in rows)
    parts.append(
        f"<p>{len(rows)} of {len(campaign.runs)} runs recorded"
        + (
            f" ({len(campaign.runs) - len(rows)} not yet: <code>--resume</code> runs them)"
            if len(rows) < len(campaign.runs)
            else ""
        )
        + f"; {wall:.0f} s of run wall time. Table: <code>{_h(table_path.name)}</code> "
        f"(and the journal <code>results.jsonl</code>)"
        + (f"; {stale} rows of runs no longer in the campaign file are left out" if stale else "")
        + ".</p>"
    )
    parts.append("<h2>Runs by status</h2><table><tr><th>status</th><th>runs</th><th>share</th></tr>")
    for s in sorted(by_status, key=lambda s: SEVERITY.get(s, 0)):
        cls = " class='pass'" if s == "pass" else " class='bad'"
        share = 100 * by_status[s] / len(rows)
        parts.append(f"<tr{cls}><td>{_h(s)}</td><td>{by_status[s]}</td><td>{share:.1f}%</td></tr>")
    parts.append("</table>")
    workers: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        workers[str(r.get("worker"))].append(float(r.get("wall_s") or 0.0))
    parts.append("<h3>Workers</h3><table><tr><th>worker</th><th>runs</th><th>mean wall time [s]</th></tr>")
    for w in sorted(workers):
        parts.append(f"<tr><td>{_h(w)}</td><td>{len(workers[w])}</td><td>{np.mean(workers[w]):.1f}</td></tr>")
    parts.append("</table>")

    # pass rate per cell
    parts.append("<h2>Pass rate per cell</h2>")
    parts.append(f"<p>A cell is one combination of the varied axes ({_h(', '.join(axes) or 'none')}); "
                 "its runs differ by seed.</p>")  # fmt: skip
    if rows and _pass_map(rows, axes, rdir / "pass_rate.png"):
        parts.append("<img src='pass_rate.png' alt='pass rate per cell'>")
    cells: dict[tuple, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        cells[_cell_key(r, axes)].append(r)
    parts.append(
        "<table><tr><th>cell</th><th>runs</th><th>passed</th><th>pass rate</th><th>statuses</th></tr>"
    )
    for key, rs in sorted(
        cells.items(), key=lambda kv: (sum(r["passed"] for r in kv[1]) / len(kv[1]), str(kv[0]))
    ):
        n_pass = sum(bool(r["passed"]) for r in rs)
        st = defaultdict(int)
        for r in rs:
            st[r["status"]] += 1
        cls = " class='pass'" if n_pass == len(rs) else " class='bad'"
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(st.items()))
        parts.append(
            f"<tr{cls}><td>{_h(_cell_label(key, axes))}</td><td>{len(rs)}</td><td>{n_pass}</td>"
            f"<td>{100 * n_pass / len(rs):.0f}%</td><td>{_h(statuses)}</td></tr>"
        )
    parts.append("</table>")

    # distributions
    metrics = _metrics(rows)
    parts.append("<h2>Metric distributions</h2>")
    if metrics:
        for axis in axes or [None]:
            fname = f"metrics_{axis or 'all'}.png"
            _distribution_figure(rows, axis, metrics, rdir / fname)
            parts.append(f"<h3>{_h(f'per {axis}' if axis else 'over all runs')}</h3>"
                         f"<img src='{fname}' alt='metrics per {_h(axis or 'run')}'>")  # fmt: skip
        parts.append("<table><tr><th>metric</th><th>runs</th><th>median</th><th>90th percentile</th>"
                     "<th>max</th></tr>")  # fmt: skip
        for m in metrics:
            vals = np.array([float(r[m]) for r in rows if _finite(r.get(m))])
            parts.append(
                f"<tr><td>{_h(m.removeprefix('m_'))}</td><td>{vals.size}</td><td>{np.median(vals):.4g}</td>"
                f"<td>{np.quantile(vals, 0.9):.4g}</td><td>{vals.max():.4g}</td></tr>"
            )
        parts.append("</table>")
    else:
        parts.append("<p>No run measured a metric.</p>")

    # worst runs
    parts.append(
        "<h2>Worst runs</h2><p>Ordered by status (error, timeout, crash, fail, pass), then by how far past "
        "its limits a run is. Each command replays the run alone.</p>"
    )
    parts.append(
        "<table><tr><th>run</th><th>status</th><th>parameters</th><th>reason</th><th>replay</th></tr>"
    )
    from heli_sitl.harness.campaign.engine import describe_labels

    for r in worst_runs(rows):
        cmds = "<br>".join(f"<code>{_h(c)}</code>" for c in replay_commands(campaign, out, r))
        cls = " class='pass'" if r["passed"] else " class='bad'"
        parts.append(
            f"<tr{cls}><td><code>{_h(r['run_id'])}</code></td><td>{_h(r['status'])}</td>"
            f"<td>{_h(describe_labels(r))}</td><td>{_h(r.get('reason') or '')}</td><td>{cmds}</td></tr>"
        )
    parts.append("</table></body></html>")
    path = rdir / "index.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
