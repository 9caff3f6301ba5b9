"""Rerun visualisation of nutmon traffic, live or from a recording (a thin adapter over rerun-sdk).

Everything is on the `message_time` timeline (seconds of the simulator's clock). Every spacecraft has its
own entity tree under spacecraft/<id>/ (R below), and the fleet one row per spacecraft:
  R/telemetry/rates/{w_x,w_y} (rad/s: the nutation), R/telemetry/spin_rate (w_z), R/telemetry/beta_deg
  R/nutation/{estimate,truth,envelope_exact,envelope_eq30}_deg  the estimate and the predicted envelopes
  R/tau/{estimate,lo95,hi95,predicted_exact,predicted_eq30,slow_estimate,predicted_slow} (s)
  R/wobble/rates/{w_x,w_y} (rad/s), R/wobble/angles/{beta,angle}_deg
  R/margin/{predicted,measured,identified}    Eq. 39; measured from the wobble (Eq. 46), with the identified K
  R/damper/{K,K_lo95,K_hi95,b,b_lo95,b_hi95}  the hinge identified from the nutation, over its design values
                                              (the bands clipped to [0, 3])
  R/events                                                       text log with severity
  R/world/body (attitude), R/world/body/{bus,boom} (boom deflected by beta x exaggeration), R/world/H,
  R/world/spin_axis, R/world/cone_trace                          the 3D view, from truth messages
  fleet/summary   a table, one row per spacecraft: nutation, tau against prediction, margin, worst
                  active event (every FLEET_PERIOD s of message time)
  fleet/events    every spacecraft's events, named
Recordings are converted with send_columns (columns, not rows); live logging is rate-limited per entity.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from nutmon.schemas import codec
from nutmon.schemas.errors import MessageError
from nutmon.schemas.messages import Config, Estimate, EventMessage, Telemetry, Truth
from nutmon.schemas.types import EventState, IdentificationState, Severity
from nutmon.service.monitor.settings import MonitorSettings
from nutmon.sim.model.spacecraft import Spacecraft

__all__ = [
    "DEG",
    "EXAGGERATION",
    "FAST_MODE_SHARE",
    "FLEET_PERIOD",
    "SHOWN",
    "TIMELINE",
    "TRACE_SECONDS",
    "CraftView",
    "LiveLogger",
    "ViewState",
    "blueprint",
    "convert_recording",
    "fleet_table",
    "log_3d",
    "root",
    "write_columns",
]

TIMELINE = "message_time"
EXAGGERATION = 50.0  # beta exaggeration in the 3D view
FAST_MODE_SHARE = MonitorSettings().fast_mode_share  # the monitor's rule for a real mode it waits out
TRACE_SECONDS = 300.0  # the 3D view shows the spin-axis tip of the last 5 min: the nutation cone
TRACE_POINTS = 100  # at most this many points in that trace (it is logged whole with each frame)
FLEET_PERIOD = 10.0  # s of message time between rows of the fleet summary
_LEVEL = {
    "FATAL": rr.TextLogLevel.CRITICAL,
    "WARNING_HI": rr.TextLogLevel.WARN,
    "WARNING_LO": rr.TextLogLevel.WARN,
    "ACTIVITY_HI": rr.TextLogLevel.INFO,
    "ACTIVITY_LO": rr.TextLogLevel.INFO,
    "DIAGNOSTIC": rr.TextLogLevel.DEBUG,
}
_RANK = {s: i for i, s in enumerate(Severity)}  # DIAGNOSTIC lowest ... FATAL highest
DEG = 180.0 / math.pi


def root(craft: str) -> str:
    """The entity tree of one spacecraft."""
    return f"spacecraft/{craft}"


def _series(origin: str, name: str) -> rrb.TimeSeriesView:
    """A time-series panel whose time axis shows the whole run (up to the cursor), not the last seconds;
    no legend: its title names the series' colours (a legend covered the data it named, top right the
    newest, top left the oldest, and on a laptop's screen it filled the panel)."""
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
    return rrb.TimeSeriesView(
        origin=origin,
        name=name,
        axis_x=rrb.TimeAxis(view_range=whole),
        plot_legend=rrb.PlotLegend(visible=False),
    )


def _events(origin: str, name: str, entity_column: bool) -> rrb.TextLogView:
    """An event log; a spacecraft's own hides the entity column, which would only repeat its path and
    take the width the text needs."""
    import rerun.blueprint.archetypes as rba
    import rerun.blueprint.encodings as rbe

    kinds = rbe.TextLogColumnKind
    columns = rba.TextLogColumns(
        text_log_columns=[
            rbe.TextLogColumn(kinds.EntityPath, visible=entity_column),
            rbe.TextLogColumn(kinds.LogLevel),
            rbe.TextLogColumn(kinds.Body),
        ]
    )
    return rrb.TextLogView(origin=origin, name=name, columns=columns)


def _craft_tab(craft: str) -> rrb.Container:
    """One spacecraft: the time series on the left, the 3D view and the wobble and damper on the right,
    its events across the bottom (full width: the text is not cut). The secondary panels share space
    as tabs (on a laptop's 1280x720 five short panels a side were 40 px high, their legends cut off);
    the panels name their series' colours in their titles instead of a legend (at 720 px tau's legend
    covered its data and hid three of its five series)."""
    r = "/" + root(craft)
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.Vertical(
                _series(f"{r}/telemetry/rates", "nutation rates (rad/s): w_x blue, w_y orange"),
                _series(
                    f"{r}/nutation",
                    "nutation angle (deg): estimate blue, truth green, envelope exact black, Eq. 30 grey",
                ),
                _series(
                    f"{r}/tau",
                    "tau (s): estimate blue, 95 % light, exact black, Eq. 30 grey, slow mode orange",
                ),
                rrb.Tabs(
                    _series(f"{r}/telemetry/beta_deg", "hinge angle beta (deg)"),
                    _series(f"{r}/telemetry/spin_rate", "spin rate w_z (rad/s)"),
                ),
                row_shares=[2, 2, 3, 1.5],  # tau's panel tallest: what the operator reads first
            ),
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin=f"{r}/world",
                    # the scene is in units of the boom's reach (`_geometry`): this eye frames it whole,
                    # from above the boom's side, with the spin axis up
                    eye_controls=rrb.EyeControls3D(
                        position=[1.6, -0.6, 1.05], look_target=[0.0, 0.35, 0.6], eye_up=[0.0, 0.0, 1.0]
                    ),
                    name="spacecraft, boom, H (green), spin axis (red) and its nutation cone",
                ),
                rrb.Tabs(
                    _series(f"{r}/damper", "damper / design: K blue, b orange, 95 % light"),
                    _series(f"{r}/margin", "margin (Eq. 39): identified orange, wobble blue, design black"),
                ),
                rrb.Tabs(
                    _series(f"{r}/wobble/rates", "wobble rates (rad/s): w_x blue, w_y orange"),
                    _series(f"{r}/wobble/angles", "wobble angles (deg): Z to H red, beta purple"),
                ),
                row_shares=[3, 2.5, 1.5],
            ),
            column_shares=[1, 1],
        ),
        _events(f"{r}/events", f"{craft}: events", entity_column=False),
        row_shares=[3, 1],  # a laptop's screen still shows the newest events
        name=craft,
    )


def blueprint(crafts: list[str] | tuple[str, ...] = ()) -> rrb.Blueprint:
    """The operator's layout: a fleet tab (one row per spacecraft, every event) and one tab per
    spacecraft; with a single spacecraft its tab is the one shown."""
    fleet = rrb.Vertical(
        rrb.TextDocumentView(origin="/fleet/summary", name="fleet: one row per spacecraft"),
        _events(
            "/fleet/events",
            "events of every spacecraft (each line names its spacecraft)",
            entity_column=False,
        ),
        row_shares=[1, 2],
        name="fleet",
    )
    tabs = [fleet, *(_craft_tab(c) for c in crafts)]
    # the message-time timeline from the start (the view opened on log_time, its axes at 1970, and
    # switched once data came)
    return rrb.Blueprint(
        rrb.Tabs(*tabs, active_tab=1 if len(crafts) == 1 else 0),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


BLUE, LIGHT_BLUE, GREEN, ORANGE, LIGHT_ORANGE = (
    [31, 119, 180],
    [158, 202, 225],
    [44, 160, 44],
    [255, 127, 14],
    [253, 190, 133],
)
DARK, GREY, RED, PURPLE = [40, 40, 40], [150, 150, 150], [214, 39, 40], [148, 103, 189]
_STYLES = {  # path under a spacecraft's root: (legend name, colour, width)
    "telemetry/rates/w_x": ("w_x", BLUE, 1.0),
    "telemetry/rates/w_y": ("w_y", ORANGE, 1.0),
    "telemetry/spin_rate": ("w_z", DARK, 1.0),
    "telemetry/beta_deg": ("beta", PURPLE, 1.0),
    "nutation/estimate_deg": ("estimate", BLUE, 2.0),
    "nutation/truth_deg": ("truth (Z to H, with wobble)", GREEN, 1.0),
    "nutation/envelope_exact_deg": ("envelope, exact tau", DARK, 1.0),
    "nutation/envelope_eq30_deg": ("envelope, Eq. 30 tau", GREY, 1.0),
    "tau/estimate": ("estimate", BLUE, 2.0),
    "tau/lo95": ("95 % low", LIGHT_BLUE, 1.0),
    "tau/hi95": ("95 % high", LIGHT_BLUE, 1.0),
    "tau/predicted_exact": ("predicted (exact)", DARK, 1.5),
    "tau/predicted_eq30": ("predicted (Eq. 30, lambda0)", GREY, 1.0),
    "tau/slow_estimate": ("slow real mode, estimate", ORANGE, 1.5),
    "tau/predicted_slow": ("slow real mode, predicted (exact)", LIGHT_ORANGE, 1.0),
    "wobble/rates/w_x": ("w_x", BLUE, 1.0),
    "wobble/rates/w_y": ("w_y", ORANGE, 1.0),
    "wobble/angles/beta_deg": ("beta", PURPLE, 1.0),
    "wobble/angles/angle_deg": ("Z to H", RED, 1.0),
    "margin/predicted": ("predicted (Eq. 39)", DARK, 1.5),
    "margin/measured": ("from the wobble (Eq. 46)", BLUE, 1.5),
    "margin/identified": ("with the identified K", ORANGE, 1.5),
    "damper/K": ("K", BLUE, 2.0),
    "damper/K_lo95": ("K 95 % low", LIGHT_BLUE, 1.0),
    "damper/K_hi95": ("K 95 % high", LIGHT_BLUE, 1.0),
    "damper/b": ("b", ORANGE, 2.0),
    "damper/b_lo95": ("b 95 % low", LIGHT_ORANGE, 1.0),
    "damper/b_hi95": ("b 95 % high", LIGHT_ORANGE, 1.0),
}


def _styles(rec: rr.RecordingStream, craft: str) -> None:
    for path, (name, color, width) in _STYLES.items():
        rec.log(
            f"{root(craft)}/{path}", rr.SeriesLines(names=name, colors=[color], widths=[width]), static=True
        )


SHOWN = ("telemetry", "truth", "config", "estimate", "event")  # the message types the view draws


# message time going back by more than this (s) on one craft and message type is a new run, not reordering
RESTART_S = 1.0


@dataclass
class CraftView:
    """What the view keeps of one spacecraft besides its columns."""

    spacecraft: Spacecraft | None = None
    envelope: tuple[float, float, float, float] | None = None  # t0, theta0, tau_exact, tau_eq30
    window_start: float | None = None
    j0_ratio: float | None = None
    bus_logged: bool = False
    truth: list[Truth] = field(default_factory=list)
    latest: Estimate | None = None
    active: dict[str, tuple[Severity, str]] = field(default_factory=dict)  # raised events: name -> ...
    clock: dict[str, float] = field(default_factory=dict)  # message type -> its latest t, s
    restarts: int = 0  # times its clock went back (a restarted simulator or monitor: a new run)
    trail: deque[tuple[float, np.ndarray]] = field(
        default_factory=deque
    )  # spin-axis tips, last TRACE_SECONDS


def _num(x: float | None, fmt: str = ".4g") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, fmt)


def _damper_cell(e: Estimate) -> str:
    """The damper's health in a few characters: K and b over their design values, the measured margin,
    the identification's state (`-` where nothing is identified)."""
    i, p = e.identified, e.predicted
    if i is None or i.k is None or i.b is None:
        return "-" if i is None else str(i.state)
    k = f"K {i.k / p.K:.2f}x" if p.K else f"K {i.k:.4g}"
    b = f"b {i.b / p.b:.2f}x" if p.b else f"b {i.b:.4g}"
    return f"{k} {b}, margin {_num(i.margin, '.3f')} ({i.state})"


def fleet_table(crafts: dict[str, CraftView]) -> str:
    """The fleet summary as a markdown table, one row per spacecraft, the worst active event first."""
    rows = []
    for craft, v in crafts.items():
        e = v.latest
        worst = max(v.active.items(), key=lambda kv: _RANK[kv[1][0]], default=None)
        event = f"{worst[1][0].value} {worst[0]}" if worst else "none"
        if e is None:
            rows.append((-1, f"| {craft} | - | - | - | - | - | - | {event} |"))
            continue
        lo, hi = e.tau_95
        p = e.predicted
        nutation = None if e.nutation_angle is None else e.nutation_angle * DEG
        rows.append(
            (
                _RANK[worst[1][0]] if worst else -1,
                f"| {craft} | {e.state} | {_num(nutation, '.3g')} | {_num(e.tau)} [{_num(lo)}, {_num(hi)}]"
                f" | {_num(p.tau_exact)} | {_num(p.stability_margin, '.3f')} | {_damper_cell(e)} | {event} |",
            )
        )
    rows.sort(key=lambda r: -r[0])
    head = (
        "| spacecraft | state | nutation (deg) | tau (s) [95 %] | predicted tau (s) | margin | damper "
        "(identified / design) | worst active event |\n|---|---|---|---|---|---|---|---|\n"
    )
    return head + "\n".join(r for _, r in rows)


class ViewState:
    """Turns messages into entity rows: columns for a recording, or rows for live logging."""

    def __init__(self) -> None:
        self.columns: dict[str, tuple[list[float], list[float]]] = defaultdict(lambda: ([], []))
        self.events: list[tuple[float, str, str, Any]] = []  # t, entity, text, level
        self.crafts: dict[str, CraftView] = {}
        self.summaries: list[tuple[float, str]] = []  # t, markdown
        self._last_summary = -math.inf

    def craft(self, craft: str) -> CraftView:
        view = self.crafts.get(craft)
        if view is None:
            view = self.crafts[craft] = CraftView()
        return view

    @property
    def truth(self) -> list[Truth]:
        return [t for v in self.crafts.values() for t in v.truth]

    def _add(self, path: str, t: float, value: float | None) -> None:
        if value is not None and math.isfinite(value):
            ts, vs = self.columns[path]
            ts.append(t)
            vs.append(value)

    def add(self, key: str, msg: Any) -> list[str]:
        """One message struct (types the view does not draw are ignored); returns the entity paths it
        touched."""
        if not isinstance(msg, msgspec.Struct):
            raise TypeError(
                f"ViewState takes message structs (nutmon.schemas.messages), not {type(msg).__name__}"
            )
        before = {p: len(c[0]) for p, c in self.columns.items()}
        craft = getattr(msg, "craft", None)
        if not isinstance(craft, str):
            return []
        r, view = root(craft), self.craft(craft)
        self._clock(view, msg)
        if isinstance(msg, Telemetry):
            self._add(f"{r}/telemetry/rates/w_x", msg.t, msg.rates[0])
            self._add(f"{r}/telemetry/rates/w_y", msg.t, msg.rates[1])
            self._add(f"{r}/telemetry/spin_rate", msg.t, msg.rates[2])
            self._add(f"{r}/telemetry/beta_deg", msg.t, None if msg.beta is None else msg.beta * DEG)
        elif isinstance(msg, Truth):
            self._add(f"{r}/nutation/truth_deg", msg.t, msg.nutation_angle * DEG)
            if msg.quaternion is not None and msg.h_inertial is not None:
                view.truth.append(msg)
        elif isinstance(msg, Config):
            from nutmon.sim.files.spacecraft_file import spacecraft_from_document

            view.spacecraft = description = spacecraft_from_document(msg.spacecraft)
            mp = description.mass_properties
            view.j0_ratio = description.j0 / (mp.C - mp.B)
        elif isinstance(msg, Estimate):
            self._estimate(r, view, msg.t, msg)
        elif isinstance(msg, EventMessage):
            level = _LEVEL.get(msg.severity)
            text = f"{msg.name} {msg.state}: {msg.text}"
            self.events.append((msg.t, f"{r}/events", text, level))
            self.events.append((msg.t, "fleet/events", f"{craft}: {text}", level))
            if msg.state == EventState.RAISED:
                view.active[msg.name] = (msg.severity, msg.text)
            elif msg.state == EventState.CLEARED:
                view.active.pop(msg.name, None)
        if isinstance(msg, Estimate) and msg.t - self._last_summary >= FLEET_PERIOD:
            self._last_summary = msg.t  # the monitor's outputs come in message-time order
            self.summaries.append((msg.t, fleet_table(self.crafts)))
        return [p for p, c in self.columns.items() if len(c[0]) != before.get(p, 0)]

    def _clock(self, view: CraftView, msg: msgspec.Struct) -> None:
        """A craft's message time that goes back by more than RESTART_S on one message type is a new run
        (the simulator or the monitor restarted): the rate limits and the fleet summary start again."""
        t = getattr(msg, "t", None)
        if not isinstance(t, float):
            return
        kind = type(msg).__name__
        last = view.clock.get(kind)
        if last is not None and t < last - RESTART_S:
            view.restarts += 1
            self._last_summary = -math.inf
        view.clock[kind] = t

    def _estimate(self, r: str, view: CraftView, t: float, e: Estimate) -> None:
        view.latest = e
        p = e.predicted
        nut = e.nutation_angle
        self._add(f"{r}/nutation/estimate_deg", t, None if nut is None else nut * DEG)
        if e.window.start != view.window_start:
            view.window_start, view.envelope = e.window.start, None
        if view.envelope is None and nut is not None and p.tau_exact:
            view.envelope = (t, nut, p.tau_exact, p.tau_eq30_lambda0 or math.nan)
        if view.envelope is not None:
            t0, th0, tau_x, tau_30 = view.envelope
            self._add(f"{r}/nutation/envelope_exact_deg", t, th0 * math.exp(-(t - t0) / tau_x) * DEG)
            if math.isfinite(tau_30) and tau_30 > 0:
                self._add(f"{r}/nutation/envelope_eq30_deg", t, th0 * math.exp(-(t - t0) / tau_30) * DEG)
        lo, hi = e.tau_95
        self._add(f"{r}/tau/estimate", t, e.tau)
        self._add(f"{r}/tau/lo95", t, lo)
        self._add(f"{r}/tau/hi95", t, hi)
        self._add(f"{r}/tau/predicted_exact", t, p.tau_exact)
        self._add(f"{r}/tau/predicted_eq30", t, p.tau_eq30_lambda0)
        self._add(f"{r}/tau/slow_estimate", t, e.slow_tau)
        # a real mode faster than fast_mode_share of the nutation's tau is waited out, never fitted:
        # drawn, it only squashes the panel's axis to zero
        slow = p.slow_real_tau
        fitted = slow is not None and p.tau_exact is not None and slow >= FAST_MODE_SHARE * abs(p.tau_exact)
        self._add(f"{r}/tau/predicted_slow", t, slow if fitted or e.slow_tau is not None else None)
        w = e.wobble
        self._add(f"{r}/wobble/rates/w_x", t, w.w_x)
        self._add(f"{r}/wobble/rates/w_y", t, w.w_y)
        self._add(f"{r}/wobble/angles/beta_deg", t, None if w.beta is None else w.beta * DEG)
        self._add(f"{r}/wobble/angles/angle_deg", t, None if w.angle is None else w.angle * DEG)
        self._add(f"{r}/margin/predicted", t, p.stability_margin)
        zeta = e.zeta_from_wobble
        if zeta is not None and view.j0_ratio is not None:
            self._add(f"{r}/margin/measured", t, 1.0 - zeta - view.j0_ratio)
        i = e.identified
        if i is not None and i.k is not None and i.b is not None:  # identified or converging
            self._add(f"{r}/margin/identified", t, i.margin)
            for name, value, (lo, hi), design in (("K", i.k, i.k_95, p.K), ("b", i.b, i.b_95, p.b)):
                if design:
                    # the value only once identified: a converging one (friction-dominated near a stall,
                    # b's shape not yet resolved) drew a b at half its design on a sound damper
                    shown = i.state == IdentificationState.IDENTIFIED
                    self._add(f"{r}/damper/{name}", t, value / design if shown else None)
                    # the bands clipped to [0, 3] x design: wider ones (a stall's, an unseparable b)
                    # say nothing more and squashed the panel to one tick
                    self._add(f"{r}/damper/{name}_lo95", t, None if lo is None else max(lo / design, 0.0))
                    self._add(f"{r}/damper/{name}_hi95", t, None if hi is None else min(hi / design, 3.0))


def _geometry(craft: Spacecraft | None) -> tuple[np.ndarray, np.ndarray, float]:
    """Hinge point, boom vector at beta = 0 and bus half-size, in body 1 axes and in units of the boom's
    reach |hinge + boom tip| (a sketch, beta exaggerated: one scale for every spacecraft lets the
    blueprint's fixed camera frame any of them whole)."""
    if craft is None:
        hinge, boom, half = np.array([0.0, 1.5, 0.0]), np.array([0.0, 10.0, 0.0]), 1.2
    else:
        hinge = np.asarray(craft.body1.hinge_position, dtype=float)
        boom = 2.0 * np.asarray(craft.body2.cm_from_hinge, dtype=float)  # a uniform boom: tip at 2 R2
        half = max(float(np.linalg.norm(hinge)), 0.5)
    reach = max(float(np.linalg.norm(hinge + boom)), 1e-9)
    return hinge / reach, boom / reach, min(half / reach, 0.3)


def log_3d(rec: rr.RecordingStream, craft: str, view: CraftView, truth: list[Truth]) -> None:
    """One spacecraft's 3D scene for truth messages, as columns: attitude, the boom deflected by beta x
    EXAGGERATION, H, the spin axis, and the spin axis tip as one point per frame (the 3D view shows the
    last TRACE_SECONDS of them: the nutation cone's trace, without re-logging it every frame). Labels on
    the boom and H only: the spin axis lies next to H, and two labels there overlap."""
    from nutmon.sim.dynamics.nonlinear import quaternion_to_matrix

    w = f"{root(craft)}/world"
    hinge, boom, half = _geometry(view.spacecraft)
    if not view.bus_logged:  # static: once per stream (every static write is kept)
        view.bus_logged = True
        rec.log(
            f"{w}/body/bus",
            rr.Boxes3D(half_sizes=[[half, half, 0.8 * half]], colors=[[150, 150, 170]]),
            static=True,
        )
        for path, color, labels in (
            (f"{w}/H", [80, 200, 120], ["H"]),
            (f"{w}/spin_axis", [220, 60, 60], None),
            (f"{w}/body/boom", [230, 160, 40], ["boom"]),
        ):
            rec.log(path, rr.Arrows3D.from_fields(colors=[color], labels=labels), static=True)
        rec.log(
            f"{w}/cone_trace", rr.LineStrips3D.from_fields(colors=[[220, 60, 60]], radii=[0.004]), static=True
        )
    if not truth:
        return
    t = np.array([d.t for d in truth])
    q = np.array([d.quaternion for d in truth], dtype=float)
    beta = np.array([d.beta for d in truth], dtype=float) * EXAGGERATION
    c, s = np.cos(beta), np.sin(beta)
    boom_vec = np.column_stack(
        [np.full(len(t), boom[0]), c * boom[1] - s * boom[2], s * boom[1] + c * boom[2]]
    )
    spin = np.einsum("nij,j->ni", quaternion_to_matrix(q), np.array([0.0, 0.0, 1.0]))
    h = np.array([d.h_inertial for d in truth], dtype=float)
    scale = 1.3 * float(np.linalg.norm(hinge + boom))  # arrows a little longer than the boom
    h_vec = h / np.linalg.norm(h, axis=1, keepdims=True) * scale
    index = [rr.TimeColumn(TIMELINE, duration=t)]
    rec.send_columns(
        f"{w}/body", indexes=index, columns=rr.Transform3D.columns(quaternion=q[:, [1, 2, 3, 0]])
    )
    rec.send_columns(
        f"{w}/body/boom",
        indexes=index,
        columns=rr.Arrows3D.columns(origins=np.tile(hinge, (len(t), 1)), vectors=boom_vec),
    )
    rec.send_columns(f"{w}/H", indexes=index, columns=rr.Arrows3D.columns(vectors=h_vec))
    rec.send_columns(f"{w}/spin_axis", indexes=index, columns=rr.Arrows3D.columns(vectors=0.9 * scale * spin))
    rec.send_columns(
        f"{w}/cone_trace",
        indexes=index,
        columns=rr.LineStrips3D.columns(strips=_trails(view, t, 0.9 * scale * spin)),
    )


def _trails(view: CraftView, t: np.ndarray, tips: np.ndarray) -> list[np.ndarray]:
    """For each frame the spin-axis tip's path over the TRACE_SECONDS before it (at most TRACE_POINTS
    points): the nutation cone's trace, logged whole with the frame, so the 3D view needs no time range
    (which drew every arrow of those seconds too: a fan, for a diverging craft)."""
    strips = []
    for tk, tip in zip(t, tips, strict=True):
        if view.trail and tk < view.trail[-1][0]:
            view.trail.clear()  # a new run
        view.trail.append((float(tk), tip))
        while view.trail and view.trail[0][0] < tk - TRACE_SECONDS:
            view.trail.popleft()
        points = np.array([p for _, p in view.trail])
        step = max(1, math.ceil(len(points) / TRACE_POINTS))
        strips.append(np.vstack([points[:-1:step], points[-1:]]) if len(points) > 1 else points)
    return strips


def _log_text(rec: rr.RecordingStream, state: ViewState) -> int:
    """The pending events and fleet summaries as rows; returns how many."""
    n = len(state.events) + len(state.summaries)
    for t, path, text, level in state.events:
        rec.set_time(TIMELINE, duration=t)
        rec.log(path, rr.TextLog(text, level=level))
    for t, table in state.summaries:
        rec.set_time(TIMELINE, duration=t)
        rec.log("fleet/summary", rr.TextDocument(table, media_type=rr.MediaType.MARKDOWN))
    state.events.clear()
    state.summaries.clear()
    return n


def write_columns(rec: rr.RecordingStream, state: ViewState) -> None:
    """Everything gathered so far, as columns (fast: one call per entity)."""
    for craft in state.crafts:
        _styles(rec, craft)
    for path, (ts, vs) in state.columns.items():
        if ts:
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(ts))],
                columns=rr.Scalars.columns(scalars=np.asarray(vs)),
            )
    ends = [v.latest.t for v in state.crafts.values() if v.latest is not None]
    if ends:  # the end of the run, too (in place of a row at the same time)
        if state.summaries and state.summaries[-1][0] >= max(ends):
            state.summaries.pop()
        state.summaries.append((max(ends), fleet_table(state.crafts)))
    _log_text(rec, state)
    for craft, view in state.crafts.items():
        log_3d(rec, craft, view, view.truth)


class LiveLogger:
    """Live logging, rate-limited per entity: at most `rate_hz` rows per entity per second of message time
    (the 3D view at `rate_3d_hz`), so which rows are logged depends on message time only.

    Rows are sent as column batches, one chunk per entity, when `batch_s` of message time has passed and
    at least `min_send_interval` of wall time since the last send (`clock`, s). The wall-clock gate only
    decides when rows go out: at real time a send every 2 s of message time, in an accelerated run one a
    second, so chunks grow with the speed instead of multiplying. Chunks, not rows, are what a viewer pays
    for: Rerun's web viewer (headless Chromium, software rendering) took in about 57 chunks per wall second
    here (inferred from how far it lagged at x20 and x100) and fell behind at 4 sends a second (25
    entities each), and it, the web server and an .rrd
    file's index all keep a fixed overhead per chunk (bench_view_memory.py measures it), so fewer,
    larger chunks cost less memory for the same rows.

    A spacecraft seen for the first time gets its styles and a tab: the blueprint is sent again."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        rate_hz: float = 10.0,
        rate_3d_hz: float = 1.0,
        batch_s: float = 2.0,
        min_send_interval: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        send_blueprint: bool = True,
    ) -> None:
        self.rec = rec
        self.state = ViewState()
        # 0.1 % short of the period: 10-Hz stamps (0.1 * i) fall a rounding error short of 0.1 s apart
        self.min_dt = (1.0 - 1e-3) / rate_hz
        self.min_dt_3d = (1.0 - 1e-3) / rate_3d_hz
        self.batch_s = batch_s
        self.min_send_interval = min_send_interval
        self.clock = clock
        self.send_blueprint = send_blueprint
        self._last: dict[str, float] = {}
        self._last_3d: dict[str, float] = {}
        self._pending: dict[str, tuple[list[float], list[float]]] = defaultdict(lambda: ([], []))
        self._last_send: dict[str, float] = {}  # craft -> message time of the send it made due
        self._restarts: dict[str, int] = {}
        self._last_send_wall = -math.inf
        self._truth_pending: dict[str, list[Truth]] = defaultdict(list)
        self.rows = 0

    def add(self, key: str, msg: Any) -> None:
        """One message struct; rows are chosen on its message time t."""
        known = len(self.state.crafts)
        touched = self.state.add(key, msg)
        if len(self.state.crafts) != known:
            for craft in list(self.state.crafts)[known:]:
                _styles(self.rec, craft)
            if self.send_blueprint:
                self.rec.send_blueprint(blueprint(list(self.state.crafts)))
        craft = getattr(msg, "craft", "")
        view = self.state.crafts.get(craft)
        if view is not None and view.restarts != self._restarts.get(craft, 0):
            self._new_run(craft, view.restarts)
        t = float(getattr(msg, "t", 0.0))
        for path in touched:
            if t - self._last.get(path, -math.inf) >= self.min_dt:
                self._last[path] = t
                ts, vs = self._pending[path]
                ts.append(t)
                vs.append(self.state.columns[path][1][-1])
        # keep memory flat: the live state holds only what the next rows need
        for ts, vs in self.state.columns.values():
            if len(ts) > 2:
                del ts[:-1], vs[:-1]
        self.rows += _log_text(self.rec, self.state)
        for craft, view in self.state.crafts.items():
            if view.truth and t - self._last_3d.get(craft, -math.inf) >= self.min_dt_3d:
                self._last_3d[craft] = t
                self._truth_pending[craft].append(view.truth[-1])
            view.truth.clear()
        # due on each craft's own clock: crafts on one bus need not share one (a restarted run starts at 0)
        due = t - self._last_send.get(craft, -math.inf) >= self.batch_s
        if due and self.clock() - self._last_send_wall >= self.min_send_interval:
            self._last_send[craft] = t
            self.flush()

    def _new_run(self, craft: str, restarts: int) -> None:
        """A craft's clock went back: its rate limits start again, or the new run's rows would wait
        until its clock passed the old run's end."""
        self._restarts[craft] = restarts
        prefix = root(craft) + "/"
        for path in [p for p in self._last if p.startswith(prefix)]:
            del self._last[path]
        self._last_3d.pop(craft, None)
        self._last_send.pop(craft, None)

    def idle(self, after: float = 1.0) -> None:
        """The bus is quiet: send what is pending once `after` s of wall time have passed since a send."""
        if self.clock() - self._last_send_wall >= after:
            self.flush()

    def flush(self) -> None:
        """Send the pending rows, one column batch per entity."""
        self._last_send_wall = self.clock()
        for craft, truth in self._truth_pending.items():
            if truth:
                log_3d(self.rec, craft, self.state.crafts[craft], truth)
                self.rows += len(truth)
                truth.clear()
        for path, (ts, vs) in self._pending.items():
            if ts:
                self.rec.send_columns(
                    path,
                    indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(ts))],
                    columns=rr.Scalars.columns(scalars=np.asarray(vs)),
                )
                self.rows += len(ts)
                ts.clear()
                vs.clear()


def convert_recording(
    path: Path, out: Path, progress: Callable[[float, float], None] | None = None
) -> dict[str, Any]:
    """A recording to an .rrd file (monitor outputs computed offline if the recording has none);
    `progress(done, total)` is told, in messages, through the reading and the monitor's pass."""
    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.recording.mcap import ReadReport, read_messages
    from nutmon.service.recording.offline import monitor_recording

    t0 = time.perf_counter()
    state = ViewState()
    has_monitor = False
    rejected = 0
    tell = progress or (lambda done, total: None)
    total = sum(1 for _ in read_messages(path))
    report = ReadReport()
    for i, m in enumerate(read_messages(path, report)):
        if i % 1000 == 0:
            tell(i, 2 * total)
        if m.schema is None:
            continue
        has_monitor |= m.schema in ("estimate", "event")
        if m.schema in SHOWN:
            try:
                state.add(m.key, codec.decode_for_key(m.key, m.data))
            except MessageError:
                rejected += 1  # the view shows what it can; `nutmon recording info` names bad payloads
    if not has_monitor:
        for i, (key, msg) in enumerate(monitor_recording(path, MonitorSettings())):
            state.add(key, msg)
            if isinstance(msg, Estimate) and i % 200 == 0:  # the monitor's pass goes by message time
                end = max((ts[-1] for ts, _ in state.columns.values() if ts), default=1.0)
                tell(total * (1 + min(msg.t / max(end, 1e-9), 1.0)), 2 * total)
    tell(2 * total, 2 * total)
    events = sum(1 for _, p, _, _ in state.events if p != "fleet/events")
    truth = len(state.truth)
    rec = rr.RecordingStream("nutmon", recording_id=path.stem)
    rec.save(str(out), default_blueprint=blueprint(list(state.crafts)))
    write_columns(rec, state)
    rec.flush()
    rec.disconnect()
    rows = sum(len(c[0]) for c in state.columns.values())
    return {
        "seconds": time.perf_counter() - t0,
        "scalar_rows": rows,
        "events": events,
        "truth": truth,
        "read_report": report,
        "spacecraft": list(state.crafts),
        "monitor_offline": not has_monitor,
        "rejected": rejected,
    }
