"""The house's shape, held by a test: what may import what, `__all__` everywhere, and no room too big.

Every import of a nutmon module (at the top or inside a function: a lazy import is an arrow too) must
point to a layer its own layer may use (`MAY_IMPORT`); a layer may use itself. The layers and their
arrows are those the packages' docstrings state.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"sim": "nutmon.sim", "service": "nutmon.service", "schemas": "nutmon.schemas"}

# layer -> the layers it may import (besides itself); a module belongs to the longest layer prefix
CONTRACT = "nutmon.schemas"
BUS = "nutmon.schemas.bus"
SIM = ("nutmon.sim.model", "nutmon.sim.analysis", "nutmon.sim.files", "nutmon.sim.dynamics")
MAY_IMPORT: dict[str, set[str]] = {
    CONTRACT: set(),
    BUS: {CONTRACT},
    "nutmon.sim.model": {CONTRACT},
    "nutmon.sim.analysis": {"nutmon.sim.model", CONTRACT},
    "nutmon.sim.files": {"nutmon.sim.analysis", "nutmon.sim.model", CONTRACT},
    "nutmon.sim.dynamics": {"nutmon.sim.files", "nutmon.sim.analysis", "nutmon.sim.model", CONTRACT},
    "nutmon.sim.node": {*SIM, CONTRACT, BUS},
    "nutmon.sim.presets": set(),
    "nutmon.sim.scenarios": set(),
    "nutmon.sim": set(),  # the package's own __init__
    "nutmon.service.estimators": set(),
    "nutmon.service.monitor": {"nutmon.service.estimators", *SIM[:3], CONTRACT},
    "nutmon.service.recording": {"nutmon.service.monitor", *SIM, CONTRACT},
    "nutmon.service.evaluate": {"nutmon.service.monitor", *SIM, CONTRACT},
    "nutmon.service.campaign": {"nutmon.service.monitor", "nutmon.service.estimators", *SIM, CONTRACT},
    "nutmon.service.ingest": {"nutmon.service.recording", "nutmon.service.monitor", *SIM, CONTRACT},
    "nutmon.service.notebook": {
        "nutmon.service.ingest",
        "nutmon.service.recording",
        "nutmon.service.monitor",
        *SIM,
        CONTRACT,
    },
    "nutmon.service.view": {"nutmon.service.recording", "nutmon.service.monitor", *SIM, CONTRACT, BUS},
    "nutmon.service.deploy": {CONTRACT},
    "nutmon.service.nodes": {
        "nutmon.service.monitor",
        "nutmon.service.recording",
        "nutmon.service.estimators",
        *SIM,
        CONTRACT,
        BUS,
    },
    "nutmon.service.cli": {
        "nutmon.service.nodes",
        "nutmon.service.ingest",
        "nutmon.service.view",
        "nutmon.service.evaluate",
        "nutmon.service.campaign",
        "nutmon.service.deploy",
        "nutmon.service.recording",
        "nutmon.service.monitor",
        "nutmon.service.estimators",
        "nutmon.sim.node",
        *SIM,
        CONTRACT,
        BUS,
    },
    "nutmon.service": set(),
}
LIMITS = {"module_lines": 800, "class_lines": 300, "function_lines": 100, "folder_modules": 15}


def _modules() -> dict[str, Path]:
    out = {}
    for folder, package in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([package, *parts])] = path
    return out


def layer_of(module: str) -> str:
    best = max((layer for layer in MAY_IMPORT if module == layer or module.startswith(layer + ".")), key=len)
    return best


def _imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, imported nutmon module) for every import in the file, relative ones resolved."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("nutmon")]
        elif (isinstance(node, ast.ImportFrom) and node.module is not None) or (
            isinstance(node, ast.ImportFrom) and node.level
        ):
            base = node.module or ""
            if node.level:
                pkg = module.split(".")
                pkg = pkg[: len(pkg) - node.level + (1 if path.name == "__init__.py" else 0)]
                base = ".".join([*pkg, base]) if base else ".".join(pkg)
            if base.startswith("nutmon"):
                # `from nutmon.sim.analysis import theory` imports the module nutmon.sim.analysis.theory
                found += [(node.lineno, f"{base}.{a.name}") for a in node.names]
    return found


def forbidden_arrows() -> list[str]:
    modules = _modules()
    bad = []
    for module, path in modules.items():
        mine = layer_of(module)
        for line, target in _imports(path, module):
            # the longest known module the import names (`from a.b import c` may name a module or a name)
            name = target
            while name not in modules and "." in name:
                name = name.rsplit(".", 1)[0]
            theirs = layer_of(name if name in modules else target)
            target = name if name in modules else target
            if theirs != mine and theirs not in MAY_IMPORT[mine]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: {mine} may not import {target} ({theirs})")
    return bad


def test_every_import_points_down_the_layers() -> None:
    assert forbidden_arrows() == []


def test_a_forbidden_arrow_is_found(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The check can fail: the monitor core importing the bus, or the simulator the service, is caught."""
    assert "nutmon.schemas.bus" not in MAY_IMPORT["nutmon.service.monitor"]
    assert layer_of("nutmon.service.monitor.core") == "nutmon.service.monitor"
    assert layer_of("nutmon.schemas.bus.pubsub") == BUS and layer_of("nutmon.schemas.codec") == CONTRACT
    fake = tmp_path / "sim" / "model" / "bad.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("def f():\n    from nutmon.service.monitor import Monitor\n")
    (tmp_path / "service").mkdir()
    (tmp_path / "schemas").mkdir()
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert forbidden_arrows() == [
        "sim/model/bad.py:2: nutmon.sim.model may not import nutmon.service.monitor.Monitor "
        "(nutmon.service.monitor)"
    ]


def test_every_module_says_what_it_exports_and_no_room_is_too_big() -> None:
    too_big, without_all = [], []
    for module, path in _modules().items():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        lines = len(text.splitlines())
        if lines > LIMITS["module_lines"]:
            too_big.append(f"{module}: {lines} lines")
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
                kind = "class" if isinstance(node, ast.ClassDef) else "function"
                n = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                if n > LIMITS[f"{kind}_lines"]:
                    too_big.append(f"{module}.{node.name}: a {kind} of {n} lines")
        names = {
            t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)
        }
        if "__all__" not in names and path.name != "__main__.py":
            without_all.append(module)
    for folder in PACKAGES:
        for d in [ROOT / folder, *(p for p in (ROOT / folder).rglob("*") if p.is_dir())]:
            n = len([p for p in d.glob("*.py") if p.name not in ("__init__.py", "__main__.py")])
            if n > LIMITS["folder_modules"]:
                too_big.append(f"{d.relative_to(ROOT)}: {n} modules")
    assert too_big == [] and without_all == []
