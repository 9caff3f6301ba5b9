"""`nutmon sim SCENARIO`: the simulator node on Zenoh (or `--list` the shipped scenarios)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import msgspec

from nutmon.schemas.bus import add_bus_arguments, config_from_args
from nutmon.schemas.errors import InputFileError
from nutmon.sim.files.scenario import MODELS, load_scenario, shipped_scenarios

__all__ = ["PARSERS", "add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="simulator node: spacecraft + hinged boom, publishes telemetry on Zenoh",
        description="Run a scenario (a TOML file or a shipped scenario name) and publish telemetry, truth "
        "and configuration on nutmon/<craft>/...; takes spring and lockout commands on nutmon/<craft>/cmd/*.",
    )
    p.add_argument("scenario", nargs="?", help="scenario TOML file or shipped name (see --list)")
    p.add_argument(
        "--list", action="store_true", help="list the shipped scenarios (and their craft ids) and exit"
    )
    p.add_argument("--json", action="store_true", help="with --list: the list as JSON")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed", type=float, default=1.0, help="simulated seconds per wall second (default 1)"
    )
    pace.add_argument("--as-fast-as-possible", action="store_true", help="no pacing")
    p.add_argument("--rate", type=float, metavar="HZ", help="telemetry rate, overrides the scenario's")
    p.add_argument("--model", choices=MODELS, help="dynamics model, overrides the scenario's")
    p.add_argument("--duration", type=float, metavar="S", help="run length, overrides the scenario's")
    add_bus_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.list:
        rows = []
        for name in shipped_scenarios():
            sc = load_scenario(name)
            rows.append(
                {"name": name, "craft": sc.craft_id, "duration_s": sc.duration, "description": sc.description}
            )
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            for row in rows:
                print(f"{row['name']} (craft {row['craft']}, {row['duration_s']:g} s): {row['description']}")
        return 0
    if not args.scenario:
        raise InputFileError(
            ["SCENARIO: give a scenario file or a shipped name (nutmon sim --list)"], "nutmon sim"
        )
    scenario = load_scenario(args.scenario)
    if args.rate is not None:
        if not args.rate > 0:
            raise InputFileError([f"--rate: must be positive, got {args.rate}"], args.scenario)
        truth = min(scenario.sensors.truth_rate_hz, args.rate)
        scenario = dataclasses.replace(
            scenario,
            sensors=msgspec.structs.replace(scenario.sensors, rate_hz=args.rate, truth_rate_hz=truth),
        )
    if args.model:
        scenario = dataclasses.replace(scenario, model=args.model)
    if args.duration is not None:
        if not args.duration > 0:
            raise InputFileError([f"--duration: must be positive, got {args.duration}"], args.scenario)
        scenario = dataclasses.replace(scenario, duration=args.duration)
    if not (args.as_fast_as_possible or args.speed > 0):
        raise InputFileError([f"--speed: must be positive, got {args.speed}"], args.scenario)
    from nutmon.service.nodes.kernel_cache import prepare_kernels
    from nutmon.sim.node import NodeError, run_node  # zenoh only when a node runs

    speed = None if args.as_fast_as_possible else args.speed
    print(
        f"nutmon sim: {scenario.name} ({scenario.craft_id}), {scenario.duration:g} s at "
        f"{scenario.sensors.rate_hz:g} Hz, {scenario.model}, "
        f"{'as fast as possible' if speed is None else f'speed x{speed:g}'}",
        file=sys.stderr,
    )
    if (
        scenario.model == "nonlinear"
    ):  # the dynamics compiled apart (the compiler's memory stays there), loaded
        prepare_kernels("sim", "nutmon sim")
    try:
        stats = run_node(config_from_args(args), scenario, speed, log=lambda m: print(m, file=sys.stderr))
    except NodeError as exc:
        print(f"nutmon sim: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"nutmon sim: done at t = {stats.sim_time:g} s: {stats.telemetry} telemetry, {stats.truth} truth, "
        f"{stats.configs} config, {stats.acks} acks in {stats.wall_time:.2f} s wall",
        file=sys.stderr,
    )
    return 0


PARSERS = {"sim": add_parser}  # verb -> its parser's maker
