"""Running a campaign's runs, on a local process pool (the default, no set-up) or on a Dask cluster
(`distributed`: `dask scheduler` and `dask worker` on a lab's machines, or dask-jobqueue's SLURM/PBS
clusters), in batches of runs; each batch's rows are written to a Parquet part of their own as soon as it
completes (through a temporary name, renamed when whole).

So a campaign stopped anywhere (Ctrl-C, a lost worker, a killed scheduler) resumes from what it has:
the runs already in a part are never run again, a batch cut off is run again whole (none of its rows
was kept), and the table is the parts' rows in run order: the same as an uninterrupted campaign's, each
run once. A worker that dies mid-batch has its batch run elsewhere (Dask reschedules it; the local pool
is made again and the batches it lost resubmitted).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from nutmon.service.campaign.dispersions import Campaign
from nutmon.service.campaign.runs import run_one
from nutmon.sim.files.scenario import Scenario

__all__ = [
    "CampaignStoppedError",
    "campaign_table",
    "done_runs",
    "fingerprint",
    "map_ordered",
    "run_batch",
    "run_campaign",
]

PARTS = "parts"
POOL_RESTARTS = 3  # a local pool whose worker died is made again this many times
CONNECT_TIMEOUT = "20s"  # for a Dask scheduler to answer (a cluster's may be busy or far)


class CampaignStoppedError(RuntimeError):
    """The executor stopped before every run was done (what was done is kept)."""


def run_batch(
    nominal: Scenario, campaign: Campaign, runs: Sequence[int], monitor: bool
) -> list[dict[str, Any]]:
    """The rows of some runs (what a worker does)."""
    return [run_one(nominal, campaign, i, monitor) for i in runs]


def fingerprint(nominal: Scenario, campaign: Campaign, monitor: bool) -> str:
    """What a campaign's runs depend on, hashed: a directory holds one campaign's parts only."""
    what = pickle.dumps((nominal.name, nominal.spacecraft, nominal.initial, nominal.sensors, nominal.duration,
                         nominal.events, campaign.seed, campaign.dispersions, monitor))  # fmt: skip
    return hashlib.sha256(what).hexdigest()[:16]


def done_runs(out: Path) -> set[int]:
    """The runs already in the directory's parts."""
    import pyarrow.parquet as pq

    done: set[int] = set()
    for part in sorted((out / PARTS).glob("runs-*.parquet")):
        done.update(pq.read_table(part, columns=["run"]).column("run").to_pylist())
    return done


def _write_part(out: Path, rows: list[dict[str, Any]]) -> None:
    import pandas as pd

    runs = [r["run"] for r in rows]
    path = out / PARTS / f"runs-{min(runs):07d}-{max(runs):07d}.parquet"
    tmp = path.with_name(path.name + ".partial")
    pd.DataFrame(rows).to_parquet(tmp, index=False)
    os.replace(tmp, path)


def campaign_table(out: Path) -> Any:
    """Every part's rows in run order (pandas), each run once."""
    import pandas as pd

    parts = sorted((out / PARTS).glob("runs-*.parquet"))
    if not parts:
        return pd.DataFrame({"run": []})
    table = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)
    table = table.drop_duplicates("run").sort_values("run", kind="stable").reset_index(drop=True)
    return table


def _batches(missing: list[int], size: int) -> list[list[int]]:
    return [missing[i : i + size] for i in range(0, len(missing), size)]


def run_campaign(
    nominal: Scenario,
    campaign: Campaign,
    runs: int,
    out: Path,
    monitor: bool = False,
    jobs: int | None = None,
    scheduler: str | None = None,
    batch: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> Any:
    """Run runs 0..runs-1 of the campaign into `out` (resuming what is there), and return the table.
    scheduler: a Dask scheduler's address (tcp://host:port) to run on instead of the local pool."""
    out.mkdir(parents=True, exist_ok=True)
    (out / PARTS).mkdir(exist_ok=True)
    stamp = out / "campaign.json"
    fp = fingerprint(nominal, campaign, monitor)
    if stamp.exists():
        held = json.loads(stamp.read_text())
        if held.get("fingerprint") != fp:
            raise ValueError(
                f"{out} holds another campaign's runs (scenario {held.get('scenario')}, "
                f"seed {held.get('seed')}): give another directory"
            )
    else:
        stamp.write_text(json.dumps({"fingerprint": fp, "scenario": nominal.name, "seed": campaign.seed}))
    done = done_runs(out)
    missing = [i for i in range(runs) if i not in done]
    workers = max(1, jobs or os.cpu_count() or 1)
    size = batch or max(1, min(25, len(missing) // (8 * workers) or 1))
    batches = _batches(missing, size)
    count = runs - len(missing)
    if progress is not None:
        progress(count)

    def kept(rows: list[dict[str, Any]]) -> None:
        nonlocal count
        _write_part(out, rows)
        count += len(rows)
        if progress is not None:
            progress(count)

    if batches:
        if scheduler is None:
            _local(nominal, campaign, batches, monitor, workers, kept)
        else:
            _dask(nominal, campaign, batches, monitor, scheduler, kept)
    table = campaign_table(out)
    return table[table["run"] < runs].reset_index(drop=True)


def _local(
    nominal: Scenario, campaign: Campaign, batches: list[list[int]], monitor: bool, workers: int,
    kept: Callable[[list[dict[str, Any]]], None],
) -> None:  # fmt: skip
    left = {tuple(b) for b in batches}
    for attempt in range(POOL_RESTARTS + 1):
        try:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                futures = {pool.submit(run_batch, nominal, campaign, b, monitor): b for b in left}
                for fut in as_completed(futures):
                    kept(fut.result())
                    left.discard(futures[fut])
            return
        except BrokenProcessPool as exc:  # a worker died: the batches it had go to a new pool
            if attempt == POOL_RESTARTS:
                raise CampaignStoppedError(
                    f"the local pool lost a worker {attempt + 1} times: {exc}"
                ) from exc


def _result(fut: Any, attempts: int = 5) -> Any:
    """A Dask future's result; fetched again where the worker that held it died as it was fetched (the
    scheduler then runs its task again elsewhere)."""
    for attempt in range(attempts):
        try:
            return fut.result()
        except OSError:
            if attempt == attempts - 1 or fut.client.status != "running":
                raise
            time.sleep(0.5 * (attempt + 1))
    raise AssertionError("unreachable")


def map_ordered(
    fn: Callable[[Any], Any], items: Sequence[Any], jobs: int | None = None, scheduler: str | None = None
) -> Iterator[Any]:
    """fn over items on the local process pool or a Dask cluster (scheduler: its address), the results in
    the items' order: the executor `nutmon evaluate` shares with the campaigns. A stop (Ctrl-C) drops
    the queued items instead of running them first."""
    if scheduler is None:
        pool = ProcessPoolExecutor(max_workers=max(1, jobs or os.cpu_count() or 1))
        try:
            yield from pool.map(fn, items)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
        return
    client = _client(scheduler)
    try:
        for fut in client.map(fn, items, pure=False, retries=2):
            yield _result(fut)
    finally:
        client.close()


def _client(address: str) -> Any:
    from distributed import Client

    try:
        return Client(address, timeout=CONNECT_TIMEOUT)
    except OSError as exc:
        raise CampaignStoppedError(f"no Dask scheduler at {address}: {exc}") from exc


def _dask(
    nominal: Scenario, campaign: Campaign, batches: Iterable[list[int]], monitor: bool, address: str,
    kept: Callable[[list[dict[str, Any]]], None],
) -> None:  # fmt: skip
    from distributed import as_completed as dask_completed

    client = _client(address)
    try:
        # the scenario and the dispersions travel with each task (a few kB): data scattered to the workers
        # is lost with the worker that holds it
        futures = [
            client.submit(run_batch, nominal, campaign, b, monitor, pure=False, retries=2) for b in batches
        ]
        for fut in dask_completed(futures):
            kept(_result(fut))
    except Exception as exc:  # the scheduler lost, or a batch that failed everywhere
        raise CampaignStoppedError(f"the Dask cluster at {address} stopped the campaign: {exc}") from exc
    finally:
        client.close()
