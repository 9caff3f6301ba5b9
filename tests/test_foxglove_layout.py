"""The shipped Foxglove layout: current with its generator, a well-formed mosaic, and every message path
it reads resolving to values in a real recording (sim traffic + the monitor's outputs + derived frames).

Foxglove itself cannot run here; what it would do with a path is reproduced from its path grammar
(quoted topic, `.name` parts, `[i]` indexes) and evaluated on the recorded JSON."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from nutmon.schemas import codec
from nutmon.service.monitor import MonitorSettings
from nutmon.service.recording.mcap import frame_topic, read_messages
from nutmon.service.recording.offline import monitor_recording
from nutmon.service.view.foxglove_layout import foxglove_layout, layout_json, message_paths

pytestmark = pytest.mark.bus  # Zenoh sessions or child processes

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "recordings" / "foxglove" / "galileo-like.layout.json"
PANEL_KINDS = {"Plot", "StateTransitions", "3D", "RawMessages", "Tab"}

_QUOTED = re.compile(r'"((?:[^"\\]|\\.)*)"')
_PART = re.compile(r"\.([A-Za-z0-9_-]+)|\[(\d+)\]")


def parse_path(path: str) -> tuple[str, list[str | int]]:
    """(topic, parts) of a message path in the quoted-topic form the layout writes; raises on anything
    else, as Foxglove's grammar would mark the path invalid."""
    m = _QUOTED.match(path)
    assert m, f"topic not quoted: {path}"
    topic = re.sub(r"\\(.)", r"\1", m.group(1))
    parts: list[str | int] = []
    pos = m.end()
    while pos < len(path):
        p = _PART.match(path, pos)
        assert p, f"cannot parse {path!r} at {pos}"
        parts.append(p.group(1) if p.group(1) is not None else int(p.group(2)))
        pos = p.end()
    return topic, parts


def evaluate(doc: Any, parts: list[str | int]) -> Any:
    for part in parts:
        if isinstance(part, int):
            if not isinstance(doc, list) or part >= len(doc):
                return None
        elif not isinstance(doc, dict) or part not in doc:
            return None
        doc = doc[part]
    return doc


def mosaic_leaves(node: Any, config: dict[str, Any]) -> list[str]:
    if isinstance(node, str):
        leaves = [node]
        if node.startswith("Tab!"):
            for tab in config[node]["tabs"]:
                leaves += mosaic_leaves(tab["layout"], config)
        return leaves
    assert set(node) == {"first", "second", "direction", "splitPercentage"}, node
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return mosaic_leaves(node["first"], config) + mosaic_leaves(node["second"], config)


def test_the_shipped_layout_is_the_generators_output() -> None:
    assert SHIPPED.read_text(encoding="utf-8") == layout_json(["galileo-like"]), (
        "regenerate: nutmon recording foxglove-layout --spacecraft galileo-like -o " + str(SHIPPED)
    )


@pytest.mark.parametrize("crafts", [["galileo-like"], ["galileo-like", "big-boom", "odd.id-3"]])
def test_every_panel_is_in_the_mosaic_once(crafts: list[str]) -> None:
    lay = foxglove_layout(crafts)
    leaves = mosaic_leaves(lay["layout"], lay["configById"])
    assert sorted(leaves) == sorted(lay["configById"]) and len(set(leaves)) == len(leaves)
    assert {pid.split("!")[0] for pid in leaves} <= PANEL_KINDS
    if len(crafts) > 1:
        assert [t["title"] for t in lay["configById"]["Tab!spacecraft"]["tabs"]] == crafts
    for _, path in message_paths(lay):
        topic, _ = parse_path(path)
        assert topic.split("/")[1] in crafts or topic.split("/")[2] in crafts


@pytest.fixture(scope="module")
def monitored_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """galileo_low_spin with the monitor's outputs in it, as a user makes one for Foxglove
    (`nutmon monitor --input RUN.mcap -o OUT.mcap`): the reference recordings hold none, and 7 of the
    layout's 14 paths read the monitor's."""
    from nutmon.service.cli import main

    src = ROOT / "recordings" / "galileo_low_spin.mcap"
    path = tmp_path_factory.mktemp("fox") / "monitored.mcap"
    assert main(["monitor", "--input", str(src), "-o", str(path)]) == 0
    outputs = [m for m in read_messages(path) if m.schema in ("estimate", "event", "housekeeping")]
    expected = list(monitor_recording(src, MonitorSettings()))
    assert [codec.decode(m.data) for m in outputs] == [codec.to_builtins(msg) for _, msg in expected]
    # each at the log time of the telemetry that gave it: 2026-01-01 + message time in a reference file
    epoch = 1_767_225_600 * 10**9
    assert all(m.log_time == epoch + round(codec.decode(m.data)["t"] * 1e9) for m in outputs[:50])
    return path


def test_every_path_reads_values_from_a_monitored_recording(monitored_recording: Path) -> None:
    craft = "galileo-like"
    lay = foxglove_layout([craft])
    by_topic: dict[str, list[Any]] = {}
    for m in read_messages(monitored_recording, include_derived=True):
        by_topic.setdefault(m.key, []).append(json.loads(m.data))
    for pid, path in message_paths(lay):
        topic, parts = parse_path(path)
        assert topic in by_topic, f"{pid}: no topic {topic} in the recording"
        values = [evaluate(doc, parts) for doc in by_topic[topic]]
        if pid.startswith("RawMessages!"):
            assert not parts and by_topic[topic]
        elif pid.startswith("StateTransitions!"):
            assert {v for v in values if isinstance(v, str)} >= {"converged"}, f"{pid}: {path}"
        else:
            numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
            assert len(numbers) >= 0.5 * len(values) > 0, f"{pid}: {path} gives {values[:5]}"
    (view,) = [c for pid, c in lay["configById"].items() if pid.startswith("3D!")]
    frames = by_topic[frame_topic(craft)]
    children = {f["child_frame_id"] for f in frames}
    assert (
        {k.removeprefix("frame:") for k in view["transforms"]}
        == children
        == {f"{craft}/body", f"{craft}/boom"}
    )
    assert view["followTf"] in {f["parent_frame_id"] for f in frames}
    assert set(view["topics"]) == {frame_topic(craft)}


def test_the_cli_writes_a_layout_for_a_recordings_spacecraft(tmp_path: Path) -> None:
    out = tmp_path / "layout.json"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "nutmon.service.cli",
            "recording",
            "foxglove-layout",
            str(ROOT / "recordings" / "unstable_appendage.mcap"),
            "--spacecraft",
            "other",
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    lay = json.loads(out.read_text())
    assert [t["title"] for t in lay["configById"]["Tab!spacecraft"]["tabs"]] == ["other", "big-boom"]
    bare = subprocess.run(
        [sys.executable, "-m", "nutmon.service.cli", "recording", "foxglove-layout"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bare.returncode == 2 and "--spacecraft" in bare.stderr
