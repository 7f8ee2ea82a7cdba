"""Running a campaign's runs on Dask distributed: a ``LocalCluster`` on this machine (processes, one
thread each) or, given an address, an existing cluster (``dask scheduler`` and ``dask worker``
processes anywhere that can import this package and write the output folder). The rows come back
to this process, which appends each to ``rows.jsonl`` as it ends (what ``--resume`` reads back)."""
from __future__ import annotations

import json
import logging
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..progress import Progress
from .execute import base_row, execute
from .runs import Run
from .spec import CampaignError

ROWS_FILE = "rows.jsonl"
# The local cluster's workers run without Dask's statistical profiler: it samples every thread's
# stack every 10 ms, and with a flight's deep Python stack that costs CPU time in the worker (a
# 30 s in-process flight: 2.0-2.2 s of the worker's CPU with it, 1.7-1.9 s without, three
# flights each). A cluster of one's own is configured by whoever starts it
# (DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False).
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False}
DONE = ("ok", "crashed")          # a resumed campaign flies the failed and timed-out runs again


class SchedulerError(RuntimeError):
    """The cluster at ``--scheduler`` could not be reached."""


@dataclass
class Outcome:
    rows: list[dict]                         # one per run, in the order of the runs
    flown: int = 0                           # by this call (the rest: resumed)
    resumed: int = 0
    wall_s: float = 0.0
    memory: list[dict] = field(default_factory=list)   # {done, scheduler_mb, workers_mb}
    workers: int = 0
    interrupted: bool = False
    startup_s: float = 0.0                   # of the cluster (or the connection to it), in wall_s


def _rss_mb() -> float:
    import psutil
    return psutil.Process().memory_info().rss / 1e6


def memory(client) -> dict:
    """Resident memory of the scheduler and of each worker, MB."""
    return {"scheduler_mb": client.run_on_scheduler(_rss_mb), "workers_mb": sorted(client.run(_rss_mb).values())}


def read_rows(path: Path) -> list[dict]:
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:        # a line cut short by an interruption
                continue
    return rows


class _Bar:
    """Runs done, failed and crashed, and the time left, on standard error: a bar on a terminal,
    else a line every twentieth of the runs (and for every failure)."""

    def __init__(self, total: int, stream=None):
        self.total, self.done, self.failed, self.crashed = total, 0, 0, 0
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.bar = Progress("campaign", max(total, 1), " runs", stream=self.stream)
        self.every = max(1, total // 20)

    def eta(self) -> str:
        if not self.done:
            return "?"
        left = (time.perf_counter() - self.t0) / self.done * (self.total - self.done)
        return f"{left:.0f} s" if left < 120 else f"{left / 60:.0f} min"

    def note(self) -> str:
        return f"{self.failed} failed, {self.crashed} crashed, ETA {self.eta()}"

    def update(self, row: dict) -> None:
        self.done += 1
        self.failed += row["status"] in ("failed", "timeout")
        self.crashed += row["status"] == "crashed"
        if self.bar.enabled:
            self.bar.update(self.done, self.note())
        if row["status"] in ("failed", "timeout"):
            self._line(f"run {row['run_id']} {row['status']}: {row['reason']} (logs: {row['log_dir']})")
        elif not self.bar.enabled and (self.done % self.every == 0 or self.done == self.total):
            self._line(f"campaign: {self.done}/{self.total} runs, {self.note()}")

    def _line(self, text: str) -> None:
        if self.bar.enabled:
            self.stream.write("\r" + " " * 100 + "\r")
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        self.bar.close()


def _client(workers: int, scheduler: str | None):
    import dask
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout="15s"), None
        except (OSError, TimeoutError, ValueError) as e:
            raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None
    # the workers start with Ctrl-C ignored (inherited): it interrupts this process, which closes them
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if threading.current_thread() is threading.main_thread() else None
    try:
        with dask.config.set(LOCAL_CLUSTER_CONFIG):      # the worker processes take the config they start with
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
    return Client(cluster), cluster


def run(runs: list[Run], out_dir: str, workers: int = 2, scheduler: str | None = None, in_process: bool = False,
        keep_logs: str = "failed", resume: bool = False, serial: bool = False, stream=None,
        memory_samples: int = 0, on_row=None) -> Outcome:
    """Fly ``runs`` (``serial``: one after another in this process, no Dask); rows in ``out_dir``'s
    ``rows.jsonl`` as they end. ``resume``: runs already done there (ok or crashed) are not flown
    again. ``memory_samples``: measure scheduler and worker memory about that many times."""
    out = Path(out_dir).resolve()
    rows_path = out / ROWS_FILE
    if rows_path.exists() and not resume:
        raise CampaignError(f"{out_dir}: already holds a campaign's results ({ROWS_FILE}): --resume to continue "
                            f"it, or another --out")
    out.mkdir(parents=True, exist_ok=True)
    ids = {r.run_id: i for i, r in enumerate(runs)}
    if len(ids) != len(runs):
        raise ValueError("two runs fly the same flight (the same run id)")
    by_index: dict[int, dict] = {}
    if resume:
        for row in read_rows(rows_path):
            i = ids.get(row.get("run_id"))
            if i is not None and row.get("status") in DONE:
                row["index"] = i
                by_index[i] = row
    todo = [(i, r) for i, r in enumerate(runs) if i not in by_index]
    result = Outcome(rows=[], resumed=len(by_index))
    bar = _Bar(len(todo), stream)
    t0 = time.perf_counter()
    log = open(rows_path, "a")

    def done(row: dict) -> None:
        by_index[row["index"]] = row
        log.write(json.dumps(row) + "\n")
        log.flush()
        result.flown += 1
        bar.update(row)
        if on_row is not None:
            on_row(row)

    try:
        if serial:
            result.workers = 1
            for i, r in todo:
                done(execute(r, i, str(out), in_process, keep_logs))
        elif todo:
            _on_dask(todo, out, workers, scheduler, in_process, keep_logs, done, result, memory_samples)
    except KeyboardInterrupt:
        result.interrupted = True
    finally:
        log.close()
        bar.close()
    result.wall_s = time.perf_counter() - t0
    result.rows = [by_index[i] for i in sorted(by_index)]
    return result


def _on_dask(todo, out: Path, workers, scheduler, in_process, keep_logs, done, result: Outcome, samples: int) -> None:
    from distributed import as_completed
    t0 = time.perf_counter()
    client, cluster = _client(workers, scheduler)
    result.startup_s = time.perf_counter() - t0
    futures = []
    try:
        result.workers = len(client.scheduler_info()["workers"])
        every = max(1, math.ceil(len(todo) / samples)) if samples else 0
        if samples:
            result.memory.append({"done": 0, **memory(client)})
        futures = client.map(execute, [r for _, r in todo], [i for i, _ in todo], out_dir=str(out),
                             in_process=in_process, keep_logs=keep_logs, key=[f"run-{r.run_id}" for _, r in todo],
                             pure=False)
        runs = {f.key: (i, r) for f, (i, r) in zip(futures, todo)}
        n = 0
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as e:      # noqa: BLE001 - the worker died under it (KilledWorker) or the like
                i, r = runs[fut.key]
                row = base_row(r, i)
                row.update(status="failed", reason=f"{type(e).__name__}: {e}",
                           log_dir=str(out / "runs" / r.run_id), executor="in-process" if in_process else "sitl")
            fut.release()
            done(row)
            n += 1
            if every and (n % every == 0 or n == len(todo)):
                result.memory.append({"done": n, **memory(client)})
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()
