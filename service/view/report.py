"""`nutmon report RUN.mcap`: a post-pass report for an engineer, one self-contained HTML file.

Per spacecraft: the nutation decay with the fitted envelope, the time constant's convergence with its
95 % interval against the predictions, the wobble, the events on a timeline and the summary numbers.
The gathering (`gather`) is pure: message structs in, a `RunSummary` out; the figures (matplotlib, Agg)
and the HTML are the thin shell around it. A recording without monitor outputs gets them from the
monitor run offline, as `nutmon view` does.
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nutmon.schemas.codec import to_builtins
from nutmon.schemas.messages import Estimate, EventMessage, Identified, Truth
from nutmon.schemas.types import EventState, Severity

if TYPE_CHECKING:
    from nutmon.service.recording.mcap import ReadReport

__all__ = ["DEG", "TAU_LOG_RATIO", "CraftRun", "draw_figure", "gather", "render_html", "report_recording"]

DEG = 180.0 / math.pi
_SEVERITY_ORDER = list(Severity)  # DIAGNOSTIC ... FATAL
TAU_LOG_RATIO = 20.0  # tau's panel goes logarithmic when what it shows spans more than this ratio


@dataclass
class CraftRun:
    """What a run showed of one spacecraft, in message time (s)."""

    craft: str
    estimates: list[Estimate] = field(default_factory=list)
    events: list[EventMessage] = field(default_factory=list)
    truth_t: list[float] = field(default_factory=list)
    truth_nutation: list[float] = field(default_factory=list)  # rad

    @property
    def last(self) -> Estimate | None:
        return self.estimates[-1] if self.estimates else None

    @property
    def converged(self) -> Estimate | None:
        """The last converged estimate, if any."""
        return next((e for e in reversed(self.estimates) if e.state == "converged"), None)

    def summary(self) -> list[tuple[str, str]]:
        """The numbers an engineer looks for first, as (name, value) rows."""
        last, conv = self.last, self.converged
        rows = [("estimates", str(len(self.estimates)))]
        if last is None:
            return rows
        p = last.predicted
        rows += [
            ("message time", f"{self.estimates[0].t:.1f} .. {last.t:.1f} s"),
            ("final state", last.state),
            ("regime (exact, Eqs. 7-9)", p.regime),
            ("predicted tau, exact", _fmt(p.tau_exact, "s")),
            ("predicted tau, Eq. 30 (lambda0)", _fmt(p.tau_eq30_lambda0, "s")),
            ("stability margin, Eq. 39", _fmt(p.stability_margin, "")),
            ("wobble amplification A_w11, Eq. 38", _fmt(p.wobble_amplification, "")),
        ]
        if conv is not None:
            lo, hi = conv.tau_95
            error = conv.tau / p.tau_exact - 1 if conv.tau and p.tau_exact and p.tau_exact > 0 else None
            rows += [
                ("last converged tau", f"{_fmt(conv.tau, 's')} at t = {conv.t:.1f} s"),
                ("its 95 % interval", f"[{_fmt(lo, '')}, {_fmt(hi, '')}] s"),
                ("against the exact prediction", "-" if error is None else f"{100 * error:+.2f} %"),
                ("prediction inside the interval", _inside(p.tau_exact, lo, hi)),
            ]
        growing = next((e for e in reversed(self.estimates) if e.growth_time is not None), None)
        if growing is not None:  # past the boundary: what grows, refined to its last estimate
            glo, ghi = growing.growth_time_95
            what = "divergence" if growing.state == "diverging" else "nutation growth"
            rows += [
                (f"last {what} e-folding time", f"{_fmt(growing.growth_time, 's')} at t = {growing.t:.1f} s"),
                ("its 95 % interval", f"[{_fmt(glo, '')}, {_fmt(ghi, '')}] s"),
            ]
        ident = self.identified
        if ident is not None:  # the damper's health, as last identified
            rows += [
                (f"hinge K identified ({ident.state})", _with_interval(ident.k, ident.k_95, "N m/rad")),
                ("hinge b identified", _with_interval(ident.b, ident.b_95, "N m s/rad")),
                ("measured stability margin (Eq. 39)", _with_interval(ident.margin, ident.margin_95, "")),
            ]
        if last.nutation_angle is not None:
            rows.append(("final nutation angle", f"{last.nutation_angle * DEG:.4g} deg"))
        raised: dict[str, int] = {}
        for e in self.events:
            if e.state != EventState.CLEARED:
                raised[e.name] = raised.get(e.name, 0) + 1
        rows.append(("events", ", ".join(f"{k} x{v}" for k, v in sorted(raised.items())) or "none"))
        return rows

    def summary_document(self) -> dict[str, Any]:
        """The same numbers as `summary`, as values (SI units, None for none): `report --json`."""
        last, conv = self.last, self.converged
        doc: dict[str, Any] = {"estimates": len(self.estimates)}
        if last is None:
            return doc
        p = last.predicted
        doc |= {
            "message_time": [self.estimates[0].t, last.t],
            "final_state": str(last.state),
            "regime": None if p.regime is None else str(p.regime),
            "predicted": {
                "tau_exact": p.tau_exact,
                "tau_eq30_lambda0": p.tau_eq30_lambda0,
                "stability_margin": p.stability_margin,
                "wobble_amplification": p.wobble_amplification,
            },
            "last_converged": None,
            "growth": None,
            "final_nutation_angle": last.nutation_angle,
        }
        if conv is not None:
            error = conv.tau / p.tau_exact - 1 if conv.tau and p.tau_exact and p.tau_exact > 0 else None
            doc["last_converged"] = {
                "t": conv.t,
                "tau": conv.tau,
                "tau_95": list(conv.tau_95),
                "error": error,
            }
        growing = next((e for e in reversed(self.estimates) if e.growth_time is not None), None)
        if growing is not None:
            kind = "divergence" if growing.state == "diverging" else "nutation growth"
            doc["growth"] = {
                "kind": kind,
                "t": growing.t,
                "growth_time": growing.growth_time,
                "growth_time_95": list(growing.growth_time_95),
            }
        raised: dict[str, int] = {}
        for e in self.events:
            if e.state != EventState.CLEARED:
                raised[e.name] = raised.get(e.name, 0) + 1
        doc["events"] = dict(sorted(raised.items()))
        doc["identified"] = None if self.identified is None else to_builtins(self.identified)
        return doc

    @property
    def identified(self) -> Identified | None:
        """The last estimate's damper-health block that has a K (identified or converging), if any."""
        return next(
            (e.identified for e in reversed(self.estimates) if e.identified is not None and e.identified.k),
            None,
        )


def _fmt(x: float | None, unit: str) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.4g}{' ' + unit if unit else ''}"


def _with_interval(x: float | None, interval: tuple[float | None, float | None], unit: str) -> str:
    return f"{_fmt(x, unit)} [{_fmt(interval[0], '')}, {_fmt(interval[1], '')}]"


def _inside(x: float | None, lo: float | None, hi: float | None) -> str:
    if x is None or not math.isfinite(x) or lo is None:
        return "-"
    return "yes" if lo <= x <= (math.inf if hi is None else hi) else "NO"


def gather(messages: Iterable[Any]) -> dict[str, CraftRun]:
    """Estimates, events and truth per spacecraft, in message order."""
    runs: dict[str, CraftRun] = {}
    for msg in messages:
        craft = getattr(msg, "craft", None)
        if not isinstance(craft, str):
            continue
        run = runs.setdefault(craft, CraftRun(craft))
        if isinstance(msg, Estimate):
            run.estimates.append(msg)
        elif isinstance(msg, EventMessage):
            run.events.append(msg)
        elif isinstance(msg, Truth):
            run.truth_t.append(msg.t)
            run.truth_nutation.append(msg.nutation_angle)
    return runs


def _restarts(run: CraftRun) -> list[float]:
    """Message times (s) at which the estimators started again (a configuration change, a step, a new
    run): a line is not drawn across them, as what is on either side is a different fit."""
    return sorted(e.t for e in run.events if e.name == "ESTIMATOR_RESTARTED")


def _series(run: CraftRun, get, *more) -> tuple[list[float], ...]:
    """(t, value, more values...) of estimate fields where the first is present, with a NaN row (a break
    in the lines) where it is missing, at an estimator restart, and where the message time goes back
    (a second run of the craft); a missing `more` value is NaN."""
    restarts = _restarts(run)
    cols: list[list[float]] = [[] for _ in range(2 + len(more))]

    def add(t: float, values: list[float]) -> None:
        for col, x in zip(cols, [t, *values], strict=True):
            col.append(x)

    prev: float | None = None
    for e in run.estimates:
        v = get(e)
        ok = v is not None and math.isfinite(v)
        gap = prev is not None and (e.t < prev or any(prev < r <= e.t for r in restarts))
        if (not ok or gap) and cols[1] and math.isfinite(cols[1][-1]):
            add(e.t, [math.nan] * (1 + len(more)))
        if ok:
            extra = [g(e) for g in more]
            add(e.t, [v, *(x if x is not None and math.isfinite(x) else math.nan for x in extra)])
        prev = e.t
    return tuple(cols)


def _broken_at_rewinds(t: list[float], v: list[float]) -> tuple[list[float], list[float]]:
    """A NaN where time goes back (a second run): its line starts afresh instead of joining the end of
    the first run to its own start."""
    ts: list[float] = []
    vs: list[float] = []
    for i, (x, y) in enumerate(zip(t, v, strict=True)):
        if i and x < t[i - 1]:
            ts.append(x)
            vs.append(math.nan)
        ts.append(x)
        vs.append(y)
    return ts, vs


def _figure(run: CraftRun) -> bytes:
    """The figure of `draw_figure` as PNG bytes."""
    import matplotlib.pyplot as plt

    fig = draw_figure(run)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return buffer.getvalue()


def _fitted_envelope(run: CraftRun) -> tuple[list[float], list[float], float] | None:
    """(t, deg, tau) of the fitted envelope of the last converged estimate, over the window it was fitted
    on (to the end of its run: before a restart another motion was fitted, or none), at the level that
    fits the estimates over the window best (in log) with tau's slope: the last converged estimate alone
    can sit on a stiction floor's bias. None without a converged decay."""
    conv = run.converged
    if conv is None or not conv.tau or conv.tau <= 0 or not conv.nutation_angle:
        return None
    at = run.estimates.index(conv)
    later = [e.t for e in run.estimates[at:]]
    end = next((a for a, b in itertools.pairwise(later) if b < a), later[-1])  # its run's end
    end = min([end, *(r for r in _restarts(run) if r > conv.t)])
    start = conv.window.start if conv.window.start is not None else conv.t
    span = [start + (end - start) * k / 200 for k in range(201)]
    first = at
    while first > 0 and start <= run.estimates[first - 1].t < conv.t:
        first -= 1
    logs = [
        math.log(e.nutation_angle) + (e.t - conv.t) / conv.tau
        for e in run.estimates[first : at + 1]
        if e.nutation_angle and e.nutation_angle > 0
    ]
    level = math.exp(sum(logs) / len(logs)) if logs else conv.nutation_angle
    return span, [level * DEG * math.exp(-(x - conv.t) / conv.tau) for x in span], conv.tau


def _identified(e: Estimate, get) -> float | None:
    """A field of the estimate's identified block where the hinge is identified or converging."""
    i = e.identified
    return get(i) if i is not None and i.state in ("identified", "converging", "inconsistent") else None


def _damper_panel(ax: Any, run: CraftRun) -> None:
    """The damper's health: identified K and b over their design values (the setting in effect), each
    with its 95 % band, beside 1 (as designed)."""
    shown: list[float] = []
    for name, get, get95, design, color in (
        ("K", lambda i: i.k, lambda i: i.k_95, lambda e: e.predicted.K, "C0"),
        ("b", lambda i: i.b, lambda i: i.b_95, lambda e: e.predicted.b, "C1"),
    ):

        def ratio(e: Estimate, g, _design=design) -> float | None:
            d = _design(e)
            v = _identified(e, g)
            return v / d if v is not None and d else None

        t, v, lo, hi = _series(
            run,
            lambda e, _g=get: ratio(e, _g),
            lambda e, _g=get95: ratio(e, lambda i: _g(i)[0]),
            lambda e, _g=get95: ratio(e, lambda i: _g(i)[1]),
        )
        if v:
            ax.fill_between(t, lo, hi, color=color, alpha=0.15)
            ax.plot(t, v, color=color, lw=1.5, label=f"{name} identified / design (95 % band)")
            shown += [x for x in v if math.isfinite(x)]
    ax.axhline(1.0, color="k", lw=1.0, label="as designed")
    # 0 to 2.5 x design; further where the hinge is (a stuck stiff spring reads as 100x the soft one)
    ax.set_ylim(0.0, max(2.5, 1.2 * max(shown, default=0.0)))
    ax.set_ylabel("identified / design")
    ax.set_title("damper health: the hinge identified from the nutation")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)


def draw_figure(run: CraftRun) -> Any:
    """Five panels (a matplotlib Figure): nutation with the fitted envelope, tau with its interval and the
    predictions, the wobble, the damper's identified K and b against design, the events on a timeline."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, figsize=(10, 15.5), sharex=True, height_ratios=[3, 3, 2, 2, 2])
    ax = axes[0]
    t, nut = _series(run, lambda e: None if e.nutation_angle is None else e.nutation_angle * DEG)
    if run.truth_t:
        tt, vt = _broken_at_rewinds(run.truth_t, [x * DEG for x in run.truth_nutation])
        ax.semilogy(tt, vt, color="C2", lw=0.8, label="truth")
    ax.semilogy(t, nut, color="C0", lw=1.5, label="nutation angle, estimate")
    envelope = _fitted_envelope(run)
    if envelope is not None:
        span, env, tau = envelope
        ax.semilogy(span, env, color="k", ls="--", lw=1, label=f"fitted envelope, tau {tau:.4g} s")
    ax.set_ylabel("deg")
    ax.set_title(f"{run.craft}: nutation decay")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)

    ax = axes[1]
    t_tau, tau, lo, hi = _series(run, lambda e: e.tau, lambda e: e.tau_95[0], lambda e: e.tau_95[1])
    # an interval open above (hi null) is drawn to the top of the panel
    top = [h if math.isfinite(h) or not math.isfinite(x) else 1e12 for h, x in zip(hi, tau, strict=True)]
    ax.fill_between(t_tau, lo, top, color="C0", alpha=0.15, label="95 % interval")
    ax.plot(t_tau, tau, color="C0", lw=1.5, label="tau, estimate")
    for get, style, label in (
        (lambda e: e.predicted.tau_exact, dict(color="k", lw=1.2), "predicted, exact"),
        (lambda e: e.predicted.tau_eq30_lambda0, dict(color="0.5", ls=":", lw=1.2), "predicted, Eq. 30"),
    ):
        tp, vp = _series(run, get)
        if vp:
            ax.plot(tp, vp, label=label, **style)
    # the scale of what matters: the estimates' interval and the predictions, not the early wild values
    scale = sorted(v for v in [*tau, *lo, *hi] if math.isfinite(v) and v > 0)
    predicted = [
        e.predicted.tau_exact for e in run.estimates if e.predicted.tau_exact and e.predicted.tau_exact > 0
    ]
    if scale:
        lower = min(scale[len(scale) // 10], *(predicted or [math.inf]))
        upper = max(scale[(9 * len(scale)) // 10], *(predicted or [0.0]))
        if upper > TAU_LOG_RATIO * lower:
            # phases whose time constants differ by orders (a locked or stiff spring, then the low one):
            # on a linear axis the short one lies flat on zero
            ax.set_yscale("log")
            ax.set_ylim(lower / 1.5, upper * 1.5)
        else:
            pad = 0.1 * (upper - lower) or 0.1 * upper
            ax.set_ylim(max(lower - pad, 0.0), upper + pad)
    ax.set_ylabel("s")
    ax.set_title("time constant tau: convergence against the predictions")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)

    ax = axes[2]
    for get, label, color in (
        (lambda e: e.wobble.w_x, "w_x wobble (rad/s)", "C0"),
        (lambda e: e.wobble.w_y, "w_y wobble (rad/s)", "C1"),
    ):
        tw, vw = _series(run, get)
        ax.plot(tw, vw, label=label, color=color)
    ax.set_ylabel("rad/s")
    twin = ax.twinx()
    tw, vw = _series(run, lambda e: None if e.wobble.angle is None else e.wobble.angle * DEG)
    twin.plot(tw, vw, color="C3", ls="--", label="wobble angle Z to H (deg)")
    twin.set_ylabel("deg")
    ax.set_title("wobble")
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)

    _damper_panel(axes[3], run)

    ax = axes[4]
    names = sorted({e.name for e in run.events}, key=lambda n: n)
    for e in run.events:
        y = names.index(e.name)
        rank = _SEVERITY_ORDER.index(e.severity)
        color = ("0.6", "0.6", "C0", "C1", "C3", "k")[rank]
        marker = {"raised": "^", "cleared": "v", "report": "o"}[str(e.state)]
        ax.scatter([e.t], [y], color=color, marker=marker, s=30)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_ylim(-0.5, max(len(names), 1) - 0.5)
    ax.set_xlabel("message time (s)")
    ax.set_title("events (^ raised, v cleared, o report; colour by severity)")
    ax.grid(True, axis="x", alpha=0.3)
    for a in axes:  # every panel's time axis labelled (shared axes hide all but the lowest's)
        a.tick_params(labelbottom=True)
    fig.tight_layout()
    return fig


def render_html(source: str, runs: dict[str, CraftRun], monitor_offline: bool, damage: str = "") -> str:
    """The report as one HTML document (figures inline as PNG data); `damage`: what reading the
    recording lost (`ReadReport.describe`), said at the top."""
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>nutmon report: {html.escape(source)}</title>",
        "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 8px;text-align:left}"
        "img{max-width:100%}</style></head><body>",
        f"<h1>nutmon report</h1><p>{html.escape(source)}"
        + (" (monitor outputs computed offline: the recording has none)" if monitor_offline else "")
        + "</p>",
    ]
    if damage:
        parts.append(
            "<p style='border:2px solid #c00;padding:6px'><b>The recording is damaged or cut: this report is "
            f"of its readable part only.</b> {html.escape(damage)}</p>"
        )
    for craft, run in runs.items():
        parts.append(f"<h2>{html.escape(craft)}</h2><table>")
        parts += [f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in run.summary()]
        parts.append("</table>")
        if run.estimates:
            png = base64.b64encode(_figure(run)).decode()
            parts.append(f"<p><img alt='{html.escape(craft)}' src='data:image/png;base64,{png}'></p>")
        if run.events:
            parts.append(
                "<h3>events</h3><table><tr><th>t (s)</th><th>event</th><th>severity</th>"
                "<th>state</th><th>text</th></tr>"
            )
            parts += [
                f"<tr><td>{e.t:.1f}</td><td>{e.name}</td><td>{e.severity}</td><td>{e.state}</td>"
                f"<td>{html.escape(e.text)}</td></tr>"
                for e in run.events
            ]
            parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def report_recording(path: Path, report: ReadReport | None = None) -> tuple[str, dict[str, CraftRun], bool]:
    """(HTML, the runs, whether the monitor was run offline) for a recording; `report` is told what the
    reading found (the HTML says what a damaged or cut file lost)."""
    from nutmon.schemas import codec
    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.mcap import ReadReport, read_messages
    from nutmon.service.recording.offline import monitor_recording

    report = report if report is not None else ReadReport()
    messages = []
    has_monitor = False
    for m in read_messages(path, report):
        if m.schema in ("estimate", "event", "truth"):
            has_monitor |= m.schema != "truth"
            try:
                messages.append(codec.decode_for_key(m.key, m.data))
            except codec.MessageError:
                continue  # `nutmon recording info` names bad payloads
    if not has_monitor:
        messages += [msg for _, msg in monitor_recording(path, MonitorSettings())]
    runs = gather(messages)
    return render_html(str(path), runs, not has_monitor, report.describe()), runs, not has_monitor
