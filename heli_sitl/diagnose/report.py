"""The HTML report of a diagnosis, with matplotlib figures (PNG files beside ``index.html``)."""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from heli_sitl.diagnose.replay import REPLAY_CHANNELS
from heli_sitl.diagnose.run import Diagnosis

UNITS = {
    "u": "m/s",
    "v": "m/s",
    "w": "m/s",
    "p": "rad/s",
    "q": "rad/s",
    "r": "rad/s",
    "phi": "rad",
    "theta": "rad",
    "psi": "rad",
}


def _replay_figure(diag: Diagnosis, path: Path) -> None:
    b, a = diag.before, diag.after
    B = b.recorded.shape[0]
    picks = sorted({0, B // 2, B - 1}) if B else []
    chans = ["u", "v", "w", "p", "q", "r"]
    fig, axes = plt.subplots(
        len(chans),
        max(len(picks), 1),
        figsize=(4 * max(len(picks), 1), 2.0 * len(chans)),
        squeeze=False,
        sharex="col",
    )
    for j, k in enumerate(picks):
        for i, c in enumerate(chans):
            ci = REPLAY_CHANNELS.index(c)
            ax = axes[i, j]
            ax.plot(b.t[k], b.recorded[k, :, ci], "k", lw=1.2, label="recorded")
            ax.plot(b.t[k], b.model[k, :, ci], "C3--", lw=1, label="base model")
            ax.plot(a.t[k], a.model[k, :, ci], "C0", lw=1, label="fitted model")
            if j == 0:
                ax.set_ylabel(f"{c} [{UNITS[c]}]")
            if i == len(chans) - 1:
                ax.set_xlabel("time [s]")
    if picks:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle("Short-horizon replays on held-out windows")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _regime_figure(diag: Diagnosis, path: Path) -> bool:
    axes_m = diag.location.axes
    if not axes_m:
        return False
    keys = list(axes_m[0].regime_table)
    fig, axs = plt.subplots(len(axes_m), len(keys), figsize=(3 * len(keys), 2.4 * len(axes_m)), squeeze=False)
    for i, am in enumerate(axes_m):
        for j, key in enumerate(keys):
            rows = am.regime_table[key]
            ax = axs[i, j]
            labels = [f"{lo:.2g}..{hi:.2g}" for lo, hi, _ in rows]
            ax.bar(range(len(rows)), [r for _, _, r in rows], color="C1")
            ax.axhline(1.0, color="k", lw=0.8)
            ax.set_xticks(range(len(rows)), labels, fontsize=6, rotation=20)
            if i == 0:
                ax.set_title(key, fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{am.axis}\nmismatch / mean")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def _freq_figure(diag: Diagnosis, path: Path) -> bool:
    items = [am for am in diag.location.axes if am.freq]
    if not items:
        return False
    fig, axs = plt.subplots(3, len(items), figsize=(4 * len(items), 7), squeeze=False, sharex="col")
    for j, am in enumerate(items):
        f = am.freq
        w = f["omega"]
        axs[0, j].semilogx(w, 20 * np.log10(np.abs(f["H_rec"]) + 1e-12), "k", label="recording")
        axs[0, j].semilogx(w, 20 * np.log10(np.abs(f["H_model"]) + 1e-12), "C3--", label="base model")
        axs[0, j].set_title(f"{am.axis}: {f['output']} / {f['input']}", fontsize=9)
        axs[0, j].set_ylabel("magnitude [dB]")
        dph = np.degrees(np.unwrap(np.angle(f["H_rec"] / f["H_model"])))
        axs[1, j].semilogx(w, dph, "C0")
        axs[1, j].set_ylabel("phase rec - model [deg]")
        axs[2, j].semilogx(w, f["coherence"], "C2")
        axs[2, j].set_ylim(0, 1.05)
        axs[2, j].set_ylabel("coherence")
        axs[2, j].set_xlabel("frequency [rad/s]")
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def _residual_figure(diag: Diagnosis, path: Path) -> None:
    ok = diag.prep.mask(False)
    r0 = np.sqrt(np.mean(diag.res_base[ok] ** 2, axis=0))
    r1 = np.sqrt(np.mean(diag.res_final[ok] ** 2, axis=0))
    x = np.arange(len(diag.prep.channels))
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.bar(x - 0.2, r0, 0.4, label="base model", color="C3")
    ax.bar(x + 0.2, r1, 0.4, label="fitted model", color="C0")
    ax.set_xticks(x, [f"d{c}" if not c.startswith("a_") or c in ("a_s",) else c for c in diag.prep.channels])
    ax.set_ylabel("held-out equation error\n[noise-scale units]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _fmt(v: float) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4g}"


def write_report(diag: Diagnosis, directory: str | Path, recording_name: str) -> Path:
    """Write ``index.html`` and its figures into ``directory``; returns the HTML path."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    _replay_figure(diag, out / "replays.png")
    _residual_figure(diag, out / "equation_error.png")
    has_regime = _regime_figure(diag, out / "regimes.png")
    has_freq = _freq_figure(diag, out / "frequency.png")
    res = diag.as_json()
    h = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>Mismatch diagnosis</title>",
        "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #aaa;padding:2px 6px;font-size:12px}.pass{background:#dfd}",
        "</style></head><body>",
        f"<h1>Mismatch diagnosis: {h(recording_name)}</h1>",
        f"<p>Vehicle: {h(diag.base.vehicle.name)}; effects already in the model: "
        f"{h(', '.join(diag.base.effects.names) or 'none')}; {diag.prep.n} samples, "
        f"{len(diag.prep.windows)} windows (alternately training and held-out).</p>",
        f"<h2>Verdict: {h(res['verdict'])}</h2>",
    ]
    if res["effects"]:
        parts.append(
            "<table><tr><th>selected</th><th>parameters (SI)</th><th>1-sigma Cramer-Rao bound</th>"
            "<th>held-out improvement</th></tr>"
        )
        for e in res["effects"]:
            pars = ", ".join(f"{k} = {_fmt(v)}" for k, v in e["parameters"].items())
            unc = ", ".join(f"{k}: {_fmt(v)}" for k, v in e["uncertainty"].items())
            parts.append(
                f"<tr><td>{h(e['name'])}</td><td>{h(pars)}</td><td>{h(unc)}</td>"
                f"<td>{100 * e['held_out_improvement']:.0f}%</td></tr>"
            )
        parts.append("</table>")
    rec = res["recorded"]
    if rec["missing"] or rec["partial"] or res["not_judged"]:
        parts.append("<h2>What the recording cannot judge</h2><ul>")
        if rec["missing"]:
            parts.append(f"<li>not recorded: {h(', '.join(rec['missing']))}</li>")
        for c, frac in rec["partial"].items():
            parts.append(f"<li>recorded in part: {h(c)} ({100 * frac:.0f}% of the rows)</li>")
        for nj in res["not_judged"]:
            parts.append(f"<li>{h(nj['candidate'])}: {h(nj['reason'])}</li>")
        parts.append("</ul>")
    parts.append("<h2>Where the mismatch lives</h2>")
    if diag.location.axes:
        parts.append(
            "<table><tr><th>axis</th><th>channels</th><th>regime</th><th>windows [s]</th>"
            "<th>band [rad/s]</th><th>phase slope delay [s]</th></tr>"
        )
        for am in diag.location.axes:
            band = "-" if am.band_rad_s is None else f"{am.band_rad_s[0]:.2f}-{am.band_rad_s[1]:.2f}"
            wins = "; ".join(f"{a:.1f}-{b:.1f}" for a, b in am.windows_s) or "-"
            parts.append(
                f"<tr><td>{am.axis}</td><td>{', '.join(am.channels)}</td><td>{h(am.regime)}</td>"
                f"<td>{wins}</td><td>{band}</td><td>{_fmt(am.phase_delay_s or math.nan)}</td></tr>"
            )
        parts.append("</table>")
    else:
        parts.append("<p>No channel's residual is predictable beyond noise.</p>")
    parts.append(
        "<p>Held-out R<sup>2</sup> of the black-box regression of each channel's residual: "
        + ", ".join(f"{c}: {v:.2f}" for c, v in diag.location.r2.items())
        + "</p>"
    )
    parts.append("<img src='equation_error.png'>")
    if has_regime:
        parts.append("<h3>By regime</h3><img src='regimes.png'>")
    if has_freq:
        parts.append(
            "<h3>By frequency (conditioned frequency responses with coherence)</h3><img src='frequency.png'>"
        )
    parts.append("<h2>Recorded vs base vs fitted model (held-out windows)</h2><img src='replays.png'>")
    parts.append("<table><tr><th>channel</th><th>rms before</th><th>rms after</th></tr>")
    for c in REPLAY_CHANNELS:
        parts.append(
            f"<tr><td>{c} [{UNITS[c]}]</td><td>{_fmt(res['fit']['before']['rms'][c])}</td>"
            f"<td>{_fmt(res['fit']['after']['rms'][c])}</td></tr>"
        )
    parts.append("</table><h2>Candidates</h2>")
    for r, fits in enumerate(diag.rounds):
        parts.append(
            f"<h3>Round {r + 1}</h3><table><tr><th>candidate</th><th>parameters</th><th>CR bound %</th>"
            "<th>held-out gain (mismatch channels)</th><th>gain (all)</th><th>t</th><th>p</th>"
            "<th>verdict</th></tr>"
        )
        for f in sorted(fits, key=lambda f: f.heldout_sse):
            pars = ", ".join(f"{k} = {_fmt(v)}" for k, v in f.values.items())
            crs = ", ".join(f"{_fmt(v)}" for v in f.cr_pct.values())
            cls = " class='pass'" if f.passed else ""
            parts.append(
                f"<tr{cls}><td>{h(f.name)}</td><td>{h(pars)}</td><td>{crs}</td>"
                f"<td>{100 * f.gain_mismatch:.1f}%</td><td>{100 * f.gain:.1f}%</td><td>{f.t_stat:.2f}</td>"
                f"<td>{f.p_value:.2g}</td><td>{h(f.reason)}</td></tr>"
            )
        parts.append("</table>")
    parts.append(
        "<p>Method: equation error per channel, fit on training windows, one-sided paired t-test "
        "of the held-out window errors at 0.01 / (number of candidates), Cramer-Rao bound at most 20%."
        "</p></body></html>"
    )
    path = out / "index.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
