"""HTML report of an identification: Bode plots with coherence (measured against the identified model,
like the paper's Fig 8) and the Table 5 style table, plus Table 4 and every parameter for a full run."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

from heli_sitl import freqresp as fr
from heli_sitl.identify import flight
from heli_sitl.model import hover_model as hm


def bode_figure(fit: flight.HoverFit, data: flight.ResponseData, path: Path) -> None:
    """Magnitude, phase and coherence of one response: measured, fit points and identified model."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = data.response
    w = r.omega
    Hm = hm.frequency_response(fit.hover, w)
    _, _, o, i = flight.PAIRS[data.pair]
    Hc = Hm[:, o, i] * np.exp(-1j * w * fit.delay_s)
    mag, ph = fr.bode(r.H)
    magc, phc = fr.bode(Hc)
    # put the model phase on the measured branch
    phc += 360.0 * np.round((np.median(ph - phc)) / 360.0)
    fmag, fph = fr.bode(data.fit.H)
    fph += 360.0 * np.round(np.median(np.interp(data.fit.omega, w, ph) - fph) / 360.0)
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(6.5, 7.5), gridspec_kw={"height_ratios": [3, 3, 1.6]})
    ax[0].semilogx(w, mag, color="0.6", label="flight data")
    ax[0].semilogx(w, magc, "b-", label="identified model (Eq 51)")
    ax[0].semilogx(data.fit.omega, fmag, "ko", ms=3.5, label="fit points")
    ax[0].set_ylabel("magnitude [dB]")
    ax[0].legend(fontsize=8)
    ax[1].semilogx(w, ph, color="0.6")
    ax[1].semilogx(w, phc, "b-")
    ax[1].semilogx(data.fit.omega, fph, "ko", ms=3.5)
    ax[1].set_ylabel("phase [deg]")
    ax[2].semilogx(w, r.coherence, color="0.3")
    ax[2].axhline(0.6, color="r", lw=0.8, ls="--")
    ax[2].set_ylim(0, 1.05)
    ax[2].set_ylabel("coherence")
    ax[2].set_xlabel("frequency [rad/s]")
    fig.suptitle(f"{data.name} (J = {fit.J[data.name]:.1f})")
    for a in ax:
        a.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _table(rows: list[list[Any]], head: list[str]) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def write_report(
    out_dir: Path, fit: flight.HoverFit, result: Any = None, title: str = "Identification"
) -> Path:
    """Write ``index.html`` and one PNG per response into ``out_dir``; returns the HTML path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    imgs = []
    for d in fit.responses:
        name = d.name.replace("/", "_over_") + ".png"
        bode_figure(fit, d, out_dir / name)
        imgs.append(name)
    rows = [
        [
            k,
            f"{fit.values[k]:.4g} {flight.PARAM_UNITS[k]}",
            f"{fit.cr_percent[k]:.2f}",
            f"{fit.insensitivity_percent[k]:.2f}",
            flight.PARAM_MEANING[k],
        ]
        for k in flight.PARAM_NAMES
    ]
    if result is not None:
        kb = result.checks["K_beta"]
        rows.append(["K_beta", f"{kb['K_beta']:.2f} N*m", "NA", "NA", "main rotor spring constant (Eq 53)"])
    parts = [
        f"<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:60em}"
        "td,th{padding:2px 8px;border-bottom:1px solid #ccc}"
        "table{border-collapse:collapse;margin:1em 0}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        "<h2>Frequency-domain identification (Table 5)</h2>",
        _table(rows, ["parameter", "value", "CR bound (%)", "insensitivity (%)", "meaning"]),
        f"<p>J_ave = {fit.J_ave:.1f} (guideline: below 100); "
        + ", ".join(f"J({k}) = {v:.1f}" for k, v in fit.J.items())
        + "</p>",
        _table(
            [
                [
                    f"{m['re']:.3f} {'+' if m['im'] >= 0 else '-'} {abs(m['im']):.3f}i",
                    f"{m['zeta']:.3f}",
                    f"{m['wn']:.2f}",
                ]
                for m in fit.modes
            ],
            ["eigenvalue", "damping ratio", "natural frequency (rad/s)"],
        ),
    ]
    if fit.warnings:
        parts.append(
            "<h3>Warnings</h3><ul>" + "".join(f"<li>{html.escape(w)}</li>" for w in fit.warnings) + "</ul>"
        )
    parts.append("<h2>Responses (measured against the identified model)</h2>")
    parts += [f"<p><img src='{i}' alt='{html.escape(i)}'></p>" for i in imgs]
    if result is not None:
        t4 = [
            [
                k,
                a.shape if hasattr(a, "shape") else "",
                f"{a.reynolds:.3g}",
                f"{a.aspect_ratio:.2f}",
                f"{a.C_la:.3f}",
                a.dataset,
            ]
            for k, a in result.table4.items()
        ]
        parts += [
            "<h2>Airfoils (Table 4) and wind-tunnel estimates</h2>",
            _table(t4, ["airfoil", "shape", "Reynolds number", "aspect ratio", "C_la (1/rad)", "data set"]),
        ]
        prow = [[k, f"{d.value:.6g}", d.step, d.method] for k, d in result.params.items()]
        parts += ["<h2>All parameters</h2>", _table(prow, ["parameter", "value (SI)", "step", "method"])]
        c = result.checks["eq56"]
        parts.append(
            f"<p>Eq 56: L_bs/M_as = {c['L_bs_over_M_as']:.3f}, J_yy/J_xx = {c['J_yy_over_J_xx']:.3f} "
            f"({c['difference_percent']:+.2f} %).</p>"
        )
    parts.append("</body></html>")
    path = out_dir / "index.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
