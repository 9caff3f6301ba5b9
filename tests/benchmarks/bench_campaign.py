"""How fast a Monte-Carlo campaign runs (issue 37): N runs of the Galileo-like spacecraft over a 600-s
nonlinear free nutation, on the local pool and on a 2-worker Dask cluster (LocalCluster, worker
processes), against the baseline of the same number of sequential `nutmon sim --as-fast-as-possible`
runs divided by the cores (a few timed, medians). Goals: both under the baseline, Dask's overhead
against the local pool under 10 %.

    python tests/benchmarks/bench_campaign.py [--runs 1000] [--sims 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nutmon.schemas.bus import free_port
from nutmon.service.campaign import load_dispersions, run_campaign, run_one
from nutmon.service.cli.campaign import nominal_scenario
from records import Record

DISPERSIONS = """
[campaign]
seed = 37

[[dispersion]]
quantity = "hinge.damping"
distribution = "normal"
sigma = 0.2
truncate = 3.0

[[dispersion]]
quantity = "hinge.k_low"
distribution = "normal"
sigma = 0.1

[[dispersion]]
quantity = "body1.inertia.zz"
distribution = "normal"
sigma = 0.02

[[dispersion]]
quantity = "body2.mass"
distribution = "normal"
sigma = 0.05

[[dispersion]]
quantity = "initial.nutation_angle"
distribution = "uniform"
low = -0.5
high = 0.5
"""


def sequential_sim(duration: float) -> float:
    """Wall s of one `nutmon sim --as-fast-as-possible` run (a process: its start-up counts, as it would
    for a user scripting a campaign around it)."""
    exe = Path(sys.executable).with_name("nutmon")
    t0 = time.perf_counter()
    subprocess.run(
        [str(exe), "sim", "galileo_low_spin", "--duration", str(duration), "--as-fast-as-possible",
         "--listen", f"tcp/127.0.0.1:{free_port()}"],
        check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--sims", type=int, default=5, help="sequential nutmon sim runs timed (median)")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--batch", type=int, help="runs per task (default: the campaign's own choice)")
    args = ap.parse_args()
    import dask
    from distributed import LocalCluster

    # workers as the README advises running them: without the statistical profiler, which samples every
    # thread's stack every 10 ms (in-worker runs 6-11 % slower with it)
    dask.config.set({"distributed.worker.profile.enabled": False})

    cores = os.cpu_count() or 1
    record = Record("campaign", {"runs": args.runs, "sims": args.sims, "duration": args.duration})
    sim = statistics.median(sequential_sim(args.duration) for _ in range(args.sims))
    bar = args.runs * sim / cores
    record.anchor("nutmon sim --as-fast-as-possible, one run", sim, "s", f"median of {args.sims}")
    record.anchor(f"{args.runs} such runs / {cores} cores", bar, "s", "the goal's bar")
    nominal = nominal_scenario("galileo-like", args.duration)
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "disp.toml"
        spec.write_text(DISPERSIONS)
        campaign = load_dispersions(spec)
        # both paths warm, as a lab's cluster is: the pool's forked workers inherit this process's loaded
        # kernels, the cluster's workers load theirs before the clock starts (a cold worker's imports and
        # numba cache loads, about 3 s, are a fixed cost: 34 % of a 10-s campaign)
        run_one(nominal, campaign, 0)
        t0 = time.perf_counter()
        run_campaign(nominal, campaign, args.runs, Path(tmp) / "local", jobs=cores, batch=args.batch)
        local = time.perf_counter() - t0
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                          scheduler_port=0, dashboard_address=None) as cluster:  # fmt: skip
            address = cluster.scheduler_address
            with cluster.get_client() as client:
                client.run(run_one, nominal, campaign, 0)
            t0 = time.perf_counter()
            out = Path(tmp) / "dask"
            run_campaign(nominal, campaign, args.runs, out, scheduler=address, batch=args.batch)
            dask = time.perf_counter() - t0
    record.add("local pool: the campaign", local, "s", f"goal < {bar:.0f} s")
    record.add("local pool: runs/s", args.runs / local, "runs/s")
    record.add("Dask, 2 workers: the campaign", dask, "s", f"goal < {bar:.0f} s")
    record.add("Dask, 2 workers: runs/s", args.runs / dask, "runs/s")
    record.add("Dask's overhead against the local pool", dask / local - 1, "", "goal < 0.10")
    print(f"nutmon sim, one run: {sim:.2f} s; the bar {bar:.0f} s for {args.runs} runs on {cores} cores")
    print(f"local pool {local:.1f} s ({args.runs / local:.1f} runs/s); Dask {dask:.1f} s "
          f"({args.runs / dask:.1f} runs/s): overhead {100 * (dask / local - 1):+.1f} %")  # fmt: skip
    print(f"record: {record.write()}")


if __name__ == "__main__":
    main()
