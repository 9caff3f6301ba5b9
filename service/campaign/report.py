"""A campaign's HTML report: one self-contained file with the requirements' probabilities and their
intervals, the outputs' quantiles, the sensitivity ranking, a histogram of each output with its limit
and scatter plots of each output against its most influential input (matplotlib, Agg, as
`nutmon report` makes its figures)."""

from __future__ import annotations

import base64
import html
import io
from typing import Any

import numpy as np

__all__ = ["campaign_html"]

_LIMIT_OF = {
    "sim.tau": "max_time_constant",
    "exact.tau": "max_time_constant",
    "exact.wobble_amplification": "max_wobble_amplification",
    "sim.residual_nutation_deg": "max_residual_nutation_deg",
    "exact.margin": "min_stability_margin",
}


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode()


def _figures(table: Any, summary: dict[str, Any], requirements: dict[str, float]) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    for col, ranking in summary["sensitivity"].items():
        x = table[col].to_numpy(dtype=float)
        x = x[np.isfinite(x)]
        if not len(x):
            continue
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
        axes[0].hist(x, bins=min(40, max(5, len(x) // 10)), color="#1f77b4")
        limit = requirements.get(_LIMIT_OF.get(col, ""))
        if limit is not None:
            axes[0].axvline(limit, color="#d62728", label=f"limit {limit:g}")
            axes[0].legend(fontsize=8)
        axes[0].set_xlabel(col)
        axes[0].set_ylabel("runs")
        if ranking:
            top = ranking[0]["input"]
            axes[1].scatter(table[f"in.{top}"], table[col], s=6, color="#ff7f0e")
            axes[1].set_xlabel(f"{top} (rho {ranking[0]['rho']:+.2f})")
            axes[1].set_ylabel(col)
        else:
            axes[1].set_axis_off()
        fig.tight_layout()
        out.append((col, _png(fig)))
    return out


def campaign_html(title: str, table: Any, summary: dict[str, Any], requirements: dict[str, float]) -> str:
    """The report's HTML text."""
    e = html.escape
    rows = "".join(
        f"<tr><td>{e(r['requirement'])}</td><td>{r['limit']:g}</td><td>{e(r['measured_by'])} "
        f"({e(r['column'])})</td><td>{r['met']}/{r['runs']}</td><td>{r['probability']:.4f}</td>"
        f"<td>[{r['ci95'][0]:.4f}, {r['ci95'][1]:.4f}]</td></tr>"
        for r in summary["requirements"]
    )
    quant = "".join(
        f"<tr><td>{e(c)}</td><td>{q['p05']:.5g}</td><td>{q['p50']:.5g}</td><td>{q['p95']:.5g}</td>"
        f"<td>{q['runs']}</td></tr>"
        for c, q in summary["quantiles"].items()
    )

    def ranked(rk: list[dict[str, Any]]) -> str:
        return ", ".join(
            f"{e(str(r['input']))} {float(r['rho']):+.2f}" + ("" if float(r["p"]) < 0.01 else " (noise)")
            for r in rk[:4]
        )

    sens = "".join(
        f"<tr><td>{e(c)}</td><td>{ranked(rk)}</td></tr>" for c, rk in summary["sensitivity"].items()
    )
    figs = "".join(
        f"<h3>{e(c)}</h3><p><img alt='{e(c)}' src='data:image/png;base64,{png}'></p>"
        for c, png in _figures(table, summary, requirements)
    )
    unphysical = (
        f"<p>{summary['unphysical']} of {summary['runs']} draws made no physical spacecraft (see the table's "
        "error column) and are left out.</p>"
        if summary["unphysical"]
        else ""
    )
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{e(title)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}
td,th{{padding:2px 10px;text-align:left}}table{{border-collapse:collapse}}
tr:nth-child(even){{background:#f4f4f4}}</style></head><body>
<h1>{e(title)}</h1><p>{summary["runs"]} runs.</p>{unphysical}
<h2>Requirements</h2><table><tr><th>requirement</th><th>limit</th><th>measured by</th><th>met</th>
<th>probability</th><th>95 % (Wilson)</th></tr>{rows}</table>
<h2>Quantiles</h2><table><tr><th>output</th><th>5 %</th><th>50 %</th><th>95 %</th><th>runs</th></tr>
{quant}</table>
<h2>Sensitivity (Spearman rank correlation, largest first)</h2><table>{sens}</table>
<h2>Figures</h2>{figs}</body></html>
"""
