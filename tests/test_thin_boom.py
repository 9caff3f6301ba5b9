"""The paper's long thin boom (a line mass, I2yy = 0) through every tool: the file, predict, design,
the simulator and the monitor. Only the composite inertia must be positive definite."""

from __future__ import annotations

import copy
import dataclasses
import json
import tomllib
from importlib import resources

import pytest

from nutmon.service.cli import main
from nutmon.sim.analysis.exact import exact_modes
from nutmon.sim.files.scenario import scenario_from_dict
from nutmon.sim.files.spacecraft_file import (
    SpacecraftFileError,
    load_spacecraft,
    preset_text,
    spacecraft_from_dict,
)
from support import monitor_offline, without_stiction

TAU_REL = 0.01  # the monitor's converged tau vs the exact nutation tau, noise-free, by 3 tau


def test_a_line_mass_boom_is_accepted_and_J_prime_equals_J() -> None:
    craft = load_spacecraft("thin-boom")
    assert craft.body2.inertia[1][1] == 0.0
    mp = craft.mass_properties
    assert mp.Jp == pytest.approx(mp.J, rel=1e-12)  # J' - J = I2xx - I2zz + I2yy = 0 for a line mass


def test_only_the_composite_inertia_must_be_positive_definite() -> None:
    doc = tomllib.loads(preset_text("thin-boom"))
    doc["body2"]["inertia"] = [250.0, -1.0, 250.0]
    with pytest.raises(SpacecraftFileError, match="positive semi-definite"):
        spacecraft_from_dict(doc)
    doc["body2"]["inertia"] = [250.0, 0.0, 250.0]
    doc["body1"]["inertia"] = [0.0, 0.0, 0.0]  # a point mass for body 1 and a line-mass boom: singular
    with pytest.raises(SpacecraftFileError, match="composite inertia must be positive definite"):
        spacecraft_from_dict(doc)


def test_predict_and_design_take_the_thin_boom(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["predict", "thin-boom", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    craft = load_spacecraft("thin-boom")
    assert [p["name"] for p in out["phases"]] == [p.name for p in craft.phases]
    for phase, doc in zip(craft.phases, out["phases"], strict=True):
        pred = doc["prediction"]
        h, mp = craft.hinge, craft.mass_properties
        exact = exact_modes(mp, h.spring(phase.spring), h.damping, phase.spin_rate)
        assert pred["regime"] == "NOMINAL" and pred["tau_exact"] == pytest.approx(float(exact.tau), rel=1e-12)
    assert main(["design", "thin-boom", "--json", "--no-plots", "--points", "60"]) == 0
    design = json.loads(capsys.readouterr().out)
    assert design["spacecraft"] == "thin-boom" and len(design["phases"]) == len(craft.phases)


def test_simulator_and_monitor_on_a_thin_boom() -> None:
    text = resources.files("nutmon.sim.scenarios").joinpath("galileo_low_spin.toml").read_text()
    doc = copy.deepcopy(tomllib.loads(text))
    doc["scenario"]["spacecraft"] = "thin-boom"
    sc = without_stiction(scenario_from_dict(doc))
    h, mp = sc.spacecraft.hinge, sc.spacecraft.mass_properties
    tau = float(exact_modes(mp, h.k_low, h.damping, sc.initial.spin_rate).tau)
    sc = dataclasses.replace(sc, duration=3.2 * tau)
    estimates, events = monitor_offline(sc)
    last = estimates[-1]
    assert last["state"] == "converged"
    assert last["tau"] == pytest.approx(tau, rel=TAU_REL)
    assert not {"TAU_INCONSISTENT", "NUTATION_GROWING", "WOBBLE_DIVERGING"} & {e["name"] for e in events}
