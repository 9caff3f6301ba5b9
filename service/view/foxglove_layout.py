"""A Foxglove layout for nutmon recordings (the app's "Import from file" JSON: `configById` + `layout`).

Pure: craft ids in, a JSON-ready dict out. One tab per spacecraft, each with the same panels as the
Rerun view: the nutation rates (w_x, w_y) apart from the spin rate, the hinge angle, the nutation angle
measured against truth, tau with its 95 % interval against the exact prediction, the estimator state,
the 3D attitude and boom (the derived `foxglove.FrameTransform` topic), and the events.

Message paths quote the topic (`"nutmon/galileo-like/telemetry".rates[0]`): our keys have no leading
slash and may hold '-', and the quoted form is the one Foxglove's path grammar reads for any topic name.
Plots use the receive time (the MCAP log time, Unix-epoch ns), so one time axis serves every topic.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from nutmon.schemas import codec
from nutmon.service.recording.mcap import frame_topic

__all__ = ["foxglove_layout", "layout_json", "message_paths", "quoted_topic", "topic_path"]

# one colour per quantity, the same in every tab (Foxglove's own palette order otherwise)
_COLOURS = {"x": "#4e79a7", "y": "#f28e2b", "z": "#59a14f", "truth": "#9c9c9c", "limit": "#e15759"}


def quoted_topic(topic: str) -> str:
    """A topic in Foxglove's quoted form (backslash and double quote escaped)."""
    return '"' + topic.replace("\\", "\\\\").replace('"', '\\"') + '"'


def topic_path(topic: str, field: str) -> str:
    """A Foxglove message path: the quoted topic, then `.field` parts (`rates[0]` indexes an array)."""
    return f"{quoted_topic(topic)}.{field}"


def _series(topic: str, field: str, label: str, colour: str | None = None) -> dict[str, Any]:
    s: dict[str, Any] = {
        "value": topic_path(topic, field),
        "enabled": True,
        "timestampMethod": "receiveTime",
        "label": label,
    }
    if colour is not None:
        s["color"] = colour
    return s


def _plot(title: str, series: list[dict[str, Any]], x_labels: bool = False) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title,
        "paths": series,
        "showXAxisLabels": x_labels,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "top",  # above the plot: a floating legend covers the start of the curves
        "showPlotValuesInLegend": False,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }


def _split(direction: str, first: Any, second: Any, percent: float) -> dict[str, Any]:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": percent}


def _stack(ids: list[str]) -> Any:
    """A column of panels of equal height (a mosaic is a binary tree)."""
    if len(ids) == 1:
        return ids[0]
    return _split("column", ids[0], _stack(ids[1:]), round(100.0 / len(ids), 1))


def _craft_panels(craft: str, n: int) -> tuple[dict[str, dict[str, Any]], Any]:
    """configById entries and the mosaic of one spacecraft's tab; `n` keeps the panel ids unique."""
    tel = codec.telemetry_key(craft)
    truth = codec.truth_key(craft)
    est = codec.monitor_key(craft, "estimate")
    ev = codec.monitor_key(craft, "event")
    tf = frame_topic(craft)
    ids = {
        name: f"{kind}!{name}{n}"
        for name, kind in [
            ("nutation", "Plot"),
            ("spin", "Plot"),
            ("hinge", "Plot"),
            ("angle", "Plot"),
            ("tau", "Plot"),
            ("state", "StateTransitions"),
            ("attitude", "3D"),
            ("events", "RawMessages"),
        ]
    }
    c = _COLOURS
    cfg: dict[str, dict[str, Any]] = {
        ids["nutation"]: _plot(
            "Nutation rates w_x, w_y (rad/s)",
            [_series(tel, "rates[0]", "w_x", c["x"]), _series(tel, "rates[1]", "w_y", c["y"])],
        ),
        ids["spin"]: _plot("Spin rate w_z (rad/s)", [_series(tel, "rates[2]", "w_z", c["z"])]),
        ids["hinge"]: _plot("Hinge angle beta (rad)", [_series(tel, "beta", "beta", c["x"])]),
        ids["angle"]: _plot(
            "Nutation half-cone angle (rad)",
            [
                _series(est, "nutation_angle", "estimate", c["x"]),
                _series(truth, "nutation_angle", "truth", c["truth"]),
            ],
        ),
        ids["tau"]: _plot(
            "Decay time constant tau (s)",
            [
                _series(est, "tau", "tau", c["x"]),
                _series(est, "tau_95[0]", "95 % low", c["y"]),
                _series(est, "tau_95[1]", "95 % high", c["y"]),
                _series(est, "predicted.tau_exact", "exact prediction", c["truth"]),
                _series(est, "predicted.tau_eq30_improved", "Eq. 30 improved", c["limit"]),
            ],
            x_labels=True,
        ),
        ids["state"]: {
            "foxglovePanelTitle": "Estimator state",
            "paths": [
                {"value": topic_path(est, "state"), "timestampMethod": "receiveTime", "label": "state"}
            ],
            "isSynced": True,
        },
        ids["attitude"]: {
            "foxglovePanelTitle": f"{craft}: attitude and boom",
            "cameraState": {
                "perspective": True,
                "distance": 25,
                "phi": 60,
                "thetaOffset": 45,
                "targetOffset": [0, 0, 0],
                "target": [0, 0, 0],
                "targetOrientation": [0, 0, 0, 1],
                "fovy": 45,
                "near": 0.1,
                "far": 5000,
            },
            "followMode": "follow-position",  # the camera stays inertial: the body is seen to nutate
            "followTf": "world",
            "scene": {"transforms": {"showLabel": True, "axisScale": 4, "labelSize": 0.6}},
            "transforms": {
                f"frame:{craft}/body": {"visible": True},
                f"frame:{craft}/boom": {"visible": True},
            },
            "topics": {tf: {"visible": True}},
            "layers": {"grid": {"layerId": "foxglove.Grid", "visible": True, "size": 40, "divisions": 8}},
        },
        ids["events"]: {
            "foxglovePanelTitle": "Events",
            "topicPath": quoted_topic(ev),
            "diffEnabled": False,
            "expansion": "all",
        },
    }
    plots = _stack([ids["nutation"], ids["spin"], ids["hinge"], ids["angle"], ids["tau"]])
    right = _split("column", ids["attitude"], _split("column", ids["state"], ids["events"], 25.0), 55.0)
    return cfg, _split("row", plots, right, 62.0)


def foxglove_layout(crafts: Iterable[str]) -> dict[str, Any]:
    """The layout for these spacecraft ids: one tab each (a single craft gets its panels untabbed)."""
    crafts = list(dict.fromkeys(crafts))
    if not crafts:
        raise ValueError("a layout needs at least one spacecraft id")
    config: dict[str, dict[str, Any]] = {}
    tabs = []
    for n, craft in enumerate(crafts):
        cfg, mosaic = _craft_panels(craft, n)
        config.update(cfg)
        tabs.append({"title": craft, "layout": mosaic})
    if len(tabs) == 1:
        layout: Any = tabs[0]["layout"]
    else:
        config["Tab!spacecraft"] = {"activeTabIdx": 0, "tabs": tabs}
        layout = "Tab!spacecraft"
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0, "messageOrder": "receiveTime"},
        "layout": layout,
    }


def layout_json(crafts: Iterable[str]) -> str:
    """The layout as the text of a file (stable: sorted keys, two-space indent, a final newline)."""
    return json.dumps(foxglove_layout(crafts), indent=2, sort_keys=True) + "\n"


def message_paths(layout: dict[str, Any]) -> list[tuple[str, str]]:
    """(panel id, message path) for every path the layout's panels read (plots, state, raw messages)."""
    out = []
    for pid, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            out.append((pid, p["value"]))
        if "topicPath" in cfg:
            out.append((pid, cfg["topicPath"]))
    return out
