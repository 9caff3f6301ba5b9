"""Monte-Carlo campaigns (service/campaign, `nutmon dispersion`): draws reproducible run by run, the
nonlinear runs' tau probabilities agreeing with the exact analysis at the same dispersed points, and the
executors: the local pool, Dask's LocalCluster in process, and a `dask scheduler` with two `dask worker`
processes on loopback, one worker killed mid-campaign and then the scheduler; every campaign ends with
each run once, identical to an uninterrupted one's table."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from nutmon.schemas.bus import free_port
from nutmon.schemas.errors import InputFileError
from nutmon.service.campaign import (
    CampaignStoppedError,
    campaign_table,
    load_dispersions,
    run_campaign,
    summarise,
    wilson,
)
from nutmon.service.campaign.dispersions import campaign_from_dict, draw
from nutmon.service.campaign.runs import nominal_values
from nutmon.service.cli import main
from nutmon.service.cli.campaign import nominal_scenario

# one xdist worker runs them one after the other: each starts pools and clusters of its own, and beside
# each other (and the rest of the suite) they oversubscribed the two cores
pytestmark = pytest.mark.xdist_group("campaign")

DISPERSIONS = """
[campaign]
seed = 7

[[dispersion]]
quantity = "hinge.damping"
distribution = "normal"
sigma = 0.3
truncate = 3.0

[[dispersion]]
quantity = "hinge.k_low"
distribution = "uniform"
low = -0.5
high = 0.5

[[dispersion]]
quantity = "body1.inertia.zz"
distribution = "normal"
sigma = 0.02

[[dispersion]]
quantity = "initial.nutation_angle"
distribution = "uniform"
low = -0.5
high = 1.0

[requirements]
max_time_constant = 185.0

[set]
"hinge.stiction_torque" = 0.0
"""


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The dispersion file; and one run here first, so that the kernels are in numba's cache (a fresh
    clone has none) before pools fork and clusters spawn: each of their processes compiled them itself
    (the clean-clone CI spent 22 s in one test)."""
    from nutmon.service.campaign import run_one

    path = tmp_path_factory.mktemp("campaign") / "disp.toml"
    path.write_text(DISPERSIONS)
    run_one(_nominal(100.0), load_dispersions(path), 0)
    return path


@pytest.fixture(scope="module")
def cluster():
    """A Dask LocalCluster in process (a worker process on loopback), shared by the module's tests."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      scheduler_port=0, dashboard_address=None) as c:  # fmt: skip
        yield c


def _nominal(duration: float = 400.0):
    return nominal_scenario("galileo_low_spin", duration)


def test_a_run_is_the_same_draw_whatever_ran_before_it(spec: Path) -> None:
    campaign = load_dispersions(spec)
    nominal = nominal_values(_nominal())
    first = [draw(campaign, i, nominal) for i in range(20)]
    assert [draw(campaign, i, nominal) for i in reversed(range(20))][::-1] == first
    # PCG64 under SeedSequence([seed, index]): these numbers on any machine
    _, seed = first[3]
    assert seed == draw(campaign, 3, nominal)[1]
    d = np.array([v["hinge.damping"] for v, _ in first]) / nominal["hinge.damping"] - 1
    assert np.all(np.abs(d) <= 3 * 0.3 + 1e-12)  # truncated at 3 sigma
    k = np.array([v["hinge.k_low"] for v, _ in first]) / nominal["hinge.k_low"] - 1
    assert np.all((k >= -0.5) & (k <= 0.5))
    other = campaign_from_dict({**_doc(), "campaign": {"seed": 8}})
    assert first != [draw(other, i, nominal) for i in range(20)]


def _doc() -> dict:
    import tomllib

    return tomllib.loads(DISPERSIONS)


@pytest.mark.parametrize(
    ("change", "says"),
    [
        (lambda d: d["dispersion"][0].update(quantity="hinge.dampnig"), "dispersion[0].quantity"),
        (lambda d: d["dispersion"][0].update(sigma=-1.0), "sigma > 0"),
        (lambda d: d["dispersion"][1].update(low=0.6), "low < high"),
        (lambda d: d["dispersion"][2].update(distribution="lognormal"), "distribution"),
        (lambda d: d["dispersion"].append(dict(d["dispersion"][0])), "dispersed twice"),
        (lambda d: d["requirements"].update(max_tau=3.0), "requirements.max_tau"),
        (lambda d: d.update(extra={}), "extra: unknown table"),
        (lambda d: d["set"].update({"hinge.damping": 1.0}), "also dispersed"),
    ],
)
def test_a_dispersion_file_that_does_not_fit_names_the_place(change, says) -> None:
    doc = _doc()
    change(doc)
    with pytest.raises(InputFileError, match="") as info:
        campaign_from_dict(doc)
    assert any(says in p for p in info.value.problems), info.value.problems


def test_the_nonlinear_runs_odds_agree_with_the_exact_analysis_at_the_same_points(
    spec: Path, tmp_path: Path
) -> None:
    """P(tau <= 185 s) from the nonlinear runs' measured decay and from the exact eigenvalues of the same
    dispersed spacecraft: each inside the other's 95 % interval (here equal, run by run within 0.5 %);
    and the table, the summary and the report written by the command."""
    out = tmp_path / "campaign"
    assert main(["dispersion", "galileo_low_spin", "--dispersions", str(spec), "--runs", "24", "-o", str(out),
                 "--duration", "200", "--jobs", "1", "--json"]) == 0  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    tau = {r["measured_by"]: r for r in summary["requirements"] if r["requirement"] == "max_time_constant"}
    sim, exact = tau["nonlinear"], tau["exact"]
    assert exact["ci95"][0] <= sim["probability"] <= exact["ci95"][1]
    assert sim["ci95"][0] <= exact["probability"] <= sim["ci95"][1]
    assert 0.1 < exact["probability"] < 0.9  # a requirement the dispersions straddle: the test can fail
    table = campaign_table(out)
    assert table["run"].tolist() == list(range(24))
    assert np.allclose(table["sim.tau"], table["exact.tau"], rtol=5e-3)
    margin = next(r for r in summary["requirements"] if r["requirement"] == "min_stability_margin")
    assert margin["probability"] == 1.0
    top = summary["sensitivity"]["exact.tau"][0]
    assert top["input"] == "hinge.k_low" and top["rho"] > 0.5  # a softer spring damps faster here
    html = (out / "report.html").read_text()
    assert "max_time_constant" in html and html.count("data:image/png;base64") >= 4


def test_wilson_holds_the_textbook_values() -> None:
    lo, hi = wilson(74, 200)
    assert lo == pytest.approx(0.3061, abs=5e-5) and hi == pytest.approx(0.4388, abs=5e-5)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0


def test_a_stopped_local_campaign_resumes_with_each_run_once(spec: Path, tmp_path) -> None:
    campaign, nominal = load_dispersions(spec), _nominal(200.0)
    whole = run_campaign(nominal, campaign, 24, tmp_path / "whole", jobs=1, batch=4)
    part = tmp_path / "part"
    first = run_campaign(nominal, campaign, 10, part, jobs=1, batch=4)
    assert first["run"].tolist() == list(range(10))
    stamps = {p.name: p.stat().st_mtime_ns for p in (part / "parts").glob("*.parquet")}
    resumed = run_campaign(nominal, campaign, 24, part, jobs=1, batch=4)
    assert all((part / "parts" / n).stat().st_mtime_ns == t for n, t in stamps.items())  # not run again
    assert resumed.equals(whole)
    with pytest.raises(ValueError, match="another campaign"):
        run_campaign(nominal, campaign_from_dict({**_doc(), "campaign": {"seed": 9}}), 24, part)


def test_dask_in_process_gives_the_local_pools_table(spec: Path, tmp_path, cluster) -> None:
    campaign, nominal = load_dispersions(spec), _nominal(200.0)
    local = run_campaign(nominal, campaign, 12, tmp_path / "local", jobs=1, batch=3)
    dask = run_campaign(
        nominal, campaign, 12, tmp_path / "dask", scheduler=cluster.scheduler_address, batch=3
    )
    assert dask.equals(local)


def _dask(*args: str, log: Path) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("dask")
    return subprocess.Popen([str(exe), *args], stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                            start_new_session=True)  # fmt: skip


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
    p.wait(30)


@pytest.mark.bus
@pytest.mark.long  # five dask processes spawned beside the suite: run with -m long (10 s alone)
def test_a_cluster_of_processes_loses_a_worker_then_its_scheduler_and_the_campaign_resumes(
    spec: Path, tmp_path
) -> None:
    """`dask scheduler` and two `dask worker` processes on loopback: one worker killed mid-campaign (its
    batch runs on the other), then the scheduler killed (the campaign stops, its parts kept); a new
    scheduler and worker, the same command again: exactly N runs, each once, the uninterrupted table."""
    campaign, nominal = load_dispersions(spec), _nominal(200.0)
    n = 40
    reference = run_campaign(nominal, campaign, n, tmp_path / "reference", jobs=1, batch=2)
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []

    def start_cluster(workers: int) -> None:
        procs.append(_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                           log=tmp_path / f"scheduler{len(procs)}.log"))  # fmt: skip
        for _ in range(workers):
            procs.append(_dask("worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                               "--host", "127.0.0.1", log=tmp_path / f"worker{len(procs)}.log"))  # fmt: skip

    out = tmp_path / "cluster"
    counts: list[int] = []
    try:
        start_cluster(2)
        killed: dict[str, float] = {}

        def saboteur() -> None:  # the first worker once some runs are in, then the scheduler
            while len(counts) == 0 or counts[-1] < 8:
                time.sleep(0.05)
            _stop(procs[1])
            killed["worker"] = counts[-1]
            while counts[-1] < 20:
                time.sleep(0.05)
            _stop(procs[0])
            killed["scheduler"] = counts[-1]

        threading.Thread(target=saboteur, daemon=True).start()
        with pytest.raises(CampaignStoppedError):
            run_campaign(nominal, campaign, n, out, scheduler=address, batch=2, progress=counts.append)
        assert killed["worker"] >= 8 and killed["scheduler"] >= 20
        kept = sorted(campaign_table(out)["run"])
        assert len(kept) == len(set(kept)) and 20 <= len(kept) < n
        for p in procs:
            _stop(p)
        procs.clear()
        start_cluster(1)
        table = run_campaign(nominal, campaign, n, out, scheduler=address, batch=2)
    finally:
        for p in procs:
            _stop(p)
    assert table["run"].tolist() == list(range(n))
    assert table.equals(reference)
    summary = summarise(table, {"max_time_constant": 185.0})
    assert summary["runs"] == n


def test_the_scorecard_runs_on_the_same_executor_and_a_cluster_gives_its_card(
    tmp_path: Path, capsys: pytest.CaptureFixture, cluster, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`nutmon evaluate --scheduler` on a LocalCluster: the card and the runs of the local pool's."""
    args = ["evaluate", "fast-decay", "--seeds", "1", "--noise", "0", "--start", "pure", "--jobs", "1"]
    assert main([*args, "--json", str(tmp_path / "local.json")]) == 0
    local = capsys.readouterr().out
    code = main([*args, "--json", str(tmp_path / "dask.json"), "--scheduler", cluster.scheduler_address])
    assert code == 0
    assert capsys.readouterr().out == local
    runs = [json.loads((tmp_path / f"{name}.json").read_text()) for name in ("dask", "local")]
    assert runs[0] == runs[1]
    monkeypatch.setattr("nutmon.service.campaign.executor.CONNECT_TIMEOUT", "2s")
    assert main([*args, "--scheduler", f"tcp://127.0.0.1:{free_port()}"]) == 2  # no scheduler there


def _children() -> list[int]:
    pids: list[int] = []
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        pids += [int(p) for p in (task / "children").read_text().split()]
    return pids


def test_a_local_pool_that_loses_a_worker_is_made_again_and_loses_no_run(spec: Path, tmp_path) -> None:
    campaign, nominal = load_dispersions(spec), _nominal(200.0)
    reference = run_campaign(nominal, campaign, 30, tmp_path / "reference", jobs=1, batch=3)
    counts: list[int] = []
    killed: list[int] = []

    def saboteur() -> None:
        while not counts or counts[-1] < 6:
            time.sleep(0.02)
        victims = _children()
        os.kill(victims[0], signal.SIGKILL)
        killed.append(counts[-1])

    threading.Thread(target=saboteur, daemon=True).start()
    table = run_campaign(nominal, campaign, 30, tmp_path / "killed", jobs=1, batch=3, progress=counts.append)
    assert killed and killed[0] < 30
    assert table.equals(reference)
