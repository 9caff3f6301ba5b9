"""Rerun visualisation of nutmon traffic, live or from a recording (a thin adapter over rerun-sdk).

Everything is on the `message_time` timeline (seconds of the simulator's clock). Entities:
  telemetry/rates/{w_x,w_y,w_z} (rad/s), telemetry/beta_deg
  nutation/{estimate,truth,envelope_exact,envelope_eq30}_deg   the estimate and the predicted envelopes
  tau/{estimate,lo95,hi95,predicted_exact,predicted_eq30} (s)
  wobble/{w_x,w_y} (rad/s), wobble/{beta,angle}_deg
  margin/{predicted,measured}                                   Eq. 39; measured from the wobble (Eq. 46)
  events                                                        text log with severity
  world/body (attitude), world/body/{bus,boom} (boom deflected by beta x exaggeration), world/H,
  world/spin_axis, world/cone_trace                             the 3D view, from truth messages
Recordings are converted with send_columns (columns, not rows); live logging is rate-limited per entity.
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from nutmon.schemas import codec
from nutmon.schemas.errors import MessageError
from nutmon.schemas.messages import Config, Estimate, EventMessage, Telemetry, Truth
from nutmon.sim.spacecraft import Spacecraft

TIMELINE = "message_time"
EXAGGERATION = 50.0  # beta exaggeration in the 3D view
TRACE_SECONDS = 300.0  # the 3D view shows the spin-axis tip of the last 5 min: the nutation cone
_LEVEL = {
    "FATAL": rr.TextLogLevel.CRITICAL,
    "WARNING_HI": rr.TextLogLevel.WARN,
    "WARNING_LO": rr.TextLogLevel.WARN,
    "ACTIVITY_HI": rr.TextLogLevel.INFO,
    "ACTIVITY_LO": rr.TextLogLevel.INFO,
    "DIAGNOSTIC": rr.TextLogLevel.DEBUG,
}
DEG = 180.0 / math.pi


def _series(origin: str, name: str) -> rrb.TimeSeriesView:
    """A time-series panel whose time axis shows the whole run (up to the cursor), not the last seconds."""
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
    return rrb.TimeSeriesView(origin=origin, name=name, axis_x=rrb.TimeAxis(view_range=whole))


def blueprint() -> rrb.Blueprint:
    """The operator's layout: time series on the left, the 3D view, wobble, margin and events on the right."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                _series("/telemetry/rates", "body rates (rad/s)"),
                _series("/nutation", "nutation angle (deg): estimate, truth, predicted"),
                _series("/tau", "time constant tau (s): estimate, 95 %, predicted"),
                _series("/telemetry/beta_deg", "hinge angle beta (deg)"),
            ),
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="/world",
                    name="spacecraft, H, spin axis, nutation cone",
                    time_ranges=[
                        rrb.VisibleTimeRange(
                            TIMELINE,
                            start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TRACE_SECONDS),
                            end=rrb.TimeRangeBoundary.cursor_relative(),
                        )
                    ],
                ),
                _series("/wobble", "wobble"),
                _series("/margin", "stability margin"),
                rrb.TextLogView(origin="/events", name="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _styles(rec: rr.RecordingStream) -> None:
    names = {
        "telemetry/rates/w_x": "w_x",
        "telemetry/rates/w_y": "w_y",
        "telemetry/rates/w_z": "w_z",
        "nutation/estimate_deg": "estimate",
        "nutation/truth_deg": "truth (Z to H, with wobble)",
        "nutation/envelope_exact_deg": "envelope, exact tau",
        "nutation/envelope_eq30_deg": "envelope, Eq. 30 tau",
        "tau/estimate": "estimate",
        "tau/lo95": "95 % low",
        "tau/hi95": "95 % high",
        "tau/predicted_exact": "predicted (exact)",
        "tau/predicted_eq30": "predicted (Eq. 30, lambda0)",
        "tau/slow_estimate": "slow real mode, estimate",
        "tau/predicted_slow": "slow real mode, predicted (exact)",
        "margin/predicted": "predicted (Eq. 39)",
        "margin/measured": "from the wobble (Eq. 46)",
    }
    for path, name in names.items():
        rec.log(path, rr.SeriesLines(names=name), static=True)


SHOWN = ("telemetry", "truth", "config", "estimate", "event")  # the message types the view draws


class ViewState:
    """Turns messages into entity rows: columns for a recording, or rows for live logging."""

    def __init__(self) -> None:
        self.columns: dict[str, tuple[list[float], list[float]]] = defaultdict(lambda: ([], []))
        self.events: list[tuple[float, str, Any]] = []
        self.truth: list[Truth] = []
        self.spacecraft: Spacecraft | None = None
        self._envelope: tuple[float, float, float, float] | None = None  # t0, theta0, tau_exact, tau_eq30
        self._window_start: float | None = None
        self._j0_ratio: float | None = None
        self.bus_logged = False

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
        if isinstance(msg, Telemetry):
            for axis, v in zip(("w_x", "w_y", "w_z"), msg.rates, strict=True):
                self._add(f"telemetry/rates/{axis}", msg.t, v)
            self._add("telemetry/beta_deg", msg.t, msg.beta * DEG)
        elif isinstance(msg, Truth):
            self._add("nutation/truth_deg", msg.t, msg.nutation_angle * DEG)
            if msg.quaternion is not None and msg.h_inertial is not None:
                self.truth.append(msg)
        elif isinstance(msg, Config):
            from nutmon.sim.spacecraft_file import spacecraft_from_dict

            self.spacecraft = craft = spacecraft_from_dict(msg.spacecraft)
            mp = craft.mass_properties
            self._j0_ratio = craft.j0 / (mp.C - mp.B)
        elif isinstance(msg, Estimate):
            self._estimate(msg.t, msg)
        elif isinstance(msg, EventMessage):
            self.events.append((msg.t, f"{msg.name} {msg.state}: {msg.text}", _LEVEL.get(msg.severity)))
        return [p for p, c in self.columns.items() if len(c[0]) != before.get(p, 0)]

    def _estimate(self, t: float, e: Estimate) -> None:
        p = e.predicted
        nut = e.nutation_angle
        self._add("nutation/estimate_deg", t, None if nut is None else nut * DEG)
        if e.window.start != self._window_start:
            self._window_start, self._envelope = e.window.start, None
        if self._envelope is None and nut is not None and p.tau_exact:
            self._envelope = (t, nut, p.tau_exact, p.tau_eq30_lambda0 or math.nan)
        if self._envelope is not None:
            t0, th0, tau_x, tau_30 = self._envelope
            self._add("nutation/envelope_exact_deg", t, th0 * math.exp(-(t - t0) / tau_x) * DEG)
            if math.isfinite(tau_30) and tau_30 > 0:
                self._add("nutation/envelope_eq30_deg", t, th0 * math.exp(-(t - t0) / tau_30) * DEG)
        lo, hi = e.tau_95
        self._add("tau/estimate", t, e.tau)
        self._add("tau/lo95", t, lo)
        self._add("tau/hi95", t, hi)
        self._add("tau/predicted_exact", t, p.tau_exact)
        self._add("tau/predicted_eq30", t, p.tau_eq30_lambda0)
        self._add("tau/slow_estimate", t, e.slow_tau)
        self._add("tau/predicted_slow", t, p.slow_real_tau)
        w = e.wobble
        self._add("wobble/w_x", t, w.w_x)
        self._add("wobble/w_y", t, w.w_y)
        self._add("wobble/beta_deg", t, None if w.beta is None else w.beta * DEG)
        self._add("wobble/angle_deg", t, None if w.angle is None else w.angle * DEG)
        self._add("margin/predicted", t, p.stability_margin)
        zeta = e.zeta_from_wobble
        if zeta is not None and self._j0_ratio is not None:
            self._add("margin/measured", t, 1.0 - zeta - self._j0_ratio)


def _geometry(craft: Spacecraft | None) -> tuple[np.ndarray, np.ndarray, float]:
    """Hinge point (m, body 1 axes), boom vector at beta = 0 (m), bus half-size (m) of the spacecraft."""
    if craft is None:
        return np.array([0.0, 1.5, 0.0]), np.array([0.0, 10.0, 0.0]), 1.2
    hinge = np.asarray(craft.body1.hinge_position, dtype=float)
    boom = 2.0 * np.asarray(craft.body2.cm_from_hinge, dtype=float)  # a uniform boom: tip at 2 R2
    return hinge, boom, max(float(np.linalg.norm(hinge)), 0.5)


def log_3d(rec: rr.RecordingStream, state: ViewState, truth: list[Truth]) -> None:
    """The 3D scene for truth messages, as columns: attitude, the boom deflected by beta x EXAGGERATION,
    H, the spin axis, and the spin axis tip as one point per frame (the 3D view shows the last
    TRACE_SECONDS of them: the nutation cone's trace, without re-logging it every frame)."""
    from nutmon.sim.dynamics import quaternion_to_matrix

    hinge, boom, half = _geometry(state.spacecraft)
    if not state.bus_logged:  # static: once per stream (every static write is kept)
        state.bus_logged = True
        rec.log(
            "world/body/bus",
            rr.Boxes3D(half_sizes=[[half, half, 0.8 * half]], colors=[[150, 150, 170]]),
            static=True,
        )
        for path, color, label in (
            ("world/H", [80, 200, 120], "H"),
            ("world/spin_axis", [220, 60, 60], "body Z"),
            ("world/body/boom", [230, 160, 40], "boom"),
        ):
            rec.log(path, rr.Arrows3D.from_fields(colors=[color], labels=[label]), static=True)
        rec.log(
            "world/cone_trace", rr.Points3D.from_fields(colors=[[220, 60, 60]], radii=[0.05]), static=True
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
        "world/body", indexes=index, columns=rr.Transform3D.columns(quaternion=q[:, [1, 2, 3, 0]])
    )
    rec.send_columns(
        "world/body/boom",
        indexes=index,
        columns=rr.Arrows3D.columns(origins=np.tile(hinge, (len(t), 1)), vectors=boom_vec),
    )
    rec.send_columns("world/H", indexes=index, columns=rr.Arrows3D.columns(vectors=h_vec))
    rec.send_columns(
        "world/spin_axis", indexes=index, columns=rr.Arrows3D.columns(vectors=0.9 * scale * spin)
    )
    rec.send_columns(
        "world/cone_trace", indexes=index, columns=rr.Points3D.columns(positions=0.9 * scale * spin)
    )


def write_columns(rec: rr.RecordingStream, state: ViewState) -> None:
    """Everything gathered so far, as columns (fast: one call per entity)."""
    _styles(rec)
    for path, (ts, vs) in state.columns.items():
        if ts:
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(ts))],
                columns=rr.Scalars.columns(scalars=np.asarray(vs)),
            )
    for t, text, level in state.events:
        rec.set_time(TIMELINE, duration=t)
        rec.log("events", rr.TextLog(text, level=level))
    log_3d(rec, state, state.truth)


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
    file's index all keep a fixed overhead per chunk (web viewer, 20 scalar entities: ~1.2 KB per row in
    5-row chunks, 0.6 KB in 20-row chunks, 0.4 KB in 200-row chunks)."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        rate_hz: float = 10.0,
        rate_3d_hz: float = 1.0,
        batch_s: float = 2.0,
        min_send_interval: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rec = rec
        self.state = ViewState()
        # 0.1 % short of the period: 10-Hz stamps (0.1 * i) fall a rounding error short of 0.1 s apart
        self.min_dt = (1.0 - 1e-3) / rate_hz
        self.min_dt_3d = (1.0 - 1e-3) / rate_3d_hz
        self.batch_s = batch_s
        self.min_send_interval = min_send_interval
        self.clock = clock
        self._last: dict[str, float] = {}
        self._last_3d = -math.inf
        self._pending: dict[str, tuple[list[float], list[float]]] = defaultdict(lambda: ([], []))
        self._last_send = -math.inf
        self._last_send_wall = -math.inf
        self._truth_pending: list[Truth] = []
        self.rows = 0
        _styles(rec)

    def add(self, key: str, msg: Any) -> None:
        """One message struct; rows are chosen on its message time t."""
        touched = self.state.add(key, msg)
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
        if self.state.events:
            for te, text, level in self.state.events:
                self.rec.set_time(TIMELINE, duration=te)
                self.rec.log("events", rr.TextLog(text, level=level))
                self.rows += 1
            self.state.events.clear()
        if self.state.truth and t - self._last_3d >= self.min_dt_3d:
            self._last_3d = t
            self._truth_pending.append(self.state.truth[-1])
        self.state.truth.clear()
        due = t - self._last_send >= self.batch_s
        if due and self.clock() - self._last_send_wall >= self.min_send_interval:
            self._last_send = t
            self.flush()

    def idle(self, after: float = 1.0) -> None:
        """The bus is quiet: send what is pending once `after` s of wall time have passed since a send."""
        if self.clock() - self._last_send_wall >= after:
            self.flush()

    def flush(self) -> None:
        """Send the pending rows, one column batch per entity."""
        self._last_send_wall = self.clock()
        if self._truth_pending:
            log_3d(self.rec, self.state, self._truth_pending)
            self.rows += len(self._truth_pending)
            self._truth_pending = []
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


def convert_recording(path: Path, out: Path) -> dict[str, Any]:
    """A recording to an .rrd file (monitor outputs computed offline if the recording has none)."""
    from nutmon.service.monitor import MonitorSettings
    from nutmon.service.offline import monitor_recording
    from nutmon.service.recording import read_messages

    t0 = time.perf_counter()
    state = ViewState()
    has_monitor = False
    rejected = 0
    for m in read_messages(path):
        if m.schema is None:
            continue
        has_monitor |= m.schema in ("estimate", "event")
        if m.schema in SHOWN:
            try:
                state.add(m.key, codec.decode_for_key(m.key, m.data))
            except MessageError:
                rejected += 1  # the view shows what it can; `nutmon recording info` names bad payloads
    if not has_monitor:
        for key, msg in monitor_recording(path, MonitorSettings()):
            state.add(key, msg)
    rec = rr.RecordingStream("nutmon", recording_id=path.stem)
    rec.save(str(out), default_blueprint=blueprint())
    write_columns(rec, state)
    rec.flush()
    rec.disconnect()
    rows = sum(len(c[0]) for c in state.columns.values())
    return {
        "seconds": time.perf_counter() - t0,
        "scalar_rows": rows,
        "events": len(state.events),
        "truth": len(state.truth),
        "monitor_offline": not has_monitor,
        "rejected": rejected,
    }
