"""``tandem campaign`` end to end on short flights (8 s of ``hover``; a 10 kg payload tips the
vehicle over: the deliberately crashing run): a LocalCluster campaign through the two-process SITL,
its table and report; the same campaign in-process giving the same figures and the same logs
record for record; resume; an external Dask scheduler and worker started as processes of their own
on loopback; a run that overruns its time as a row with its reason."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader

from gcs_tools import cli
from gcs_tools.campaign import Run
from gcs_tools.campaign.execute import execute
from gcs_tools.campaign.report import JSON_FIELDS
from tandem_common.children import stop as stop_children

SPEC = """
[campaign]
name = "crash-test"
scenarios = ["hover"]
controllers = ["full"]
seeds = [0]
duration_s = 8.0
logs = "all"
[grid]
"plant.m_p_kg" = [0.5, 10.0]
"""
FIGURES = ("run_id", "status", "crashed", "rms_m", "peak_m", "rms_flight_m", "peak_flight_m", "sim_time_s",
           "items_reached", "mission_items", "plant.m_p_kg", "condition", "feedback", "phases", "estimates")


def _records(path, topics) -> list:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages(topics=topics)]


@pytest.fixture(scope="module")
def two_process(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    spec = d / "crash.toml"
    spec.write_text(SPEC)
    code = cli.main(["campaign", str(spec), "--workers", "2", "--out", str(d / "sitl")])
    return spec, d / "sitl", code


def test_a_local_cluster_campaign_reports_every_run_and_the_crash(two_process, capsys):
    spec, out, code = two_process
    assert code == 0                               # a crash is a result, not a failure
    rows = pq.read_table(out / "results.parquet").to_pylist()
    with open(out / "results.csv") as fh:
        assert [r["run_id"] for r in csv.DictReader(fh)] == [r["run_id"] for r in rows]
    assert [(r["plant.m_p_kg"], r["status"], r["executor"]) for r in rows] == [(0.5, "ok", "sitl"),
                                                                              (10.0, "crashed", "sitl")]
    ok, crash = rows
    assert crash["crashed"] and crash["reason"] == "the vehicle crashed"
    assert Path(crash["log_dir"], "sim.mcap").stat().st_size > 10_000
    assert 0.0 < ok["rms_m"] < 1.0 and ok["sim_time_s"] == pytest.approx(8.0) and ok["cpu_time_s"] > 0
    report = (out / "report.md").read_text()
    assert "| hover | plant.m_p_kg=10.0 | full | 1 |" in report and "| 1 | 0 |" in report    # 1 crash, 0 failed
    assert f"| {crash['run_id']} | hover | full | 0 | plant.m_p_kg=10.0 | crashed | the vehicle crashed |" in report
    assert (out / "report.png").stat().st_size > 5_000 and (out / "spec.toml").read_text() == SPEC
    assert len((out / "rows.jsonl").read_text().splitlines()) == 2


def test_in_process_runs_are_the_two_process_runs_bit_for_bit(two_process, tmp_path):
    spec, out, _ = two_process
    assert cli.main(["campaign", str(spec), "--in-process", "--workers", "1", "--out", str(tmp_path)]) == 0
    a = pq.read_table(out / "results.parquet").to_pylist()
    b = pq.read_table(tmp_path / "results.parquet").to_pylist()
    assert [{k: r[k] for k in FIGURES} for r in a] == [{k: r[k] for k in FIGURES} for r in b]
    assert {r["executor"] for r in b} == {"in-process"}
    for ra, rb in zip(a, b):
        for name, topics in (("sim.mcap", ["/sim/truth", "/sim/events"]),
                             ("autopilot.mcap", ["/autopilot/truth", "/autopilot/control"])):
            x, y = _records(Path(ra["log_dir"], name), topics), _records(Path(rb["log_dir"], name), topics)
            assert len(x) > 300 and x == y, name


def test_resume_flies_only_the_runs_not_done(tmp_path, capsys):
    spec = tmp_path / "r.toml"
    spec.write_text(SPEC.replace('logs = "all"', 'logs = "failed"').replace("[0.5, 10.0]", "[0.5, 1.0]"))
    out = tmp_path / "out"
    assert cli.main(["campaign", str(spec), "--in-process", "--workers", "1", "--out", str(out)]) == 0
    first = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert [r["status"] for r in first] == ["ok", "ok"] and all(r["log_dir"] is None for r in first)
    capsys.readouterr()
    assert cli.main(["campaign", str(spec), "--in-process", "--out", str(out)]) == 2     # would overwrite
    assert "--resume" in capsys.readouterr().err
    # cut short: the second run's row lost; one more grid value
    (out / "rows.jsonl").write_text(json.dumps(first[0]) + "\n")
    spec.write_text(spec.read_text().replace("[0.5, 1.0]", "[0.5, 1.0, 2.0]"))
    assert cli.main(["campaign", str(spec), "--in-process", "--workers", "1", "--out", str(out), "--resume"]) == 0
    said = capsys.readouterr().out
    assert "3/3 runs (2 flown" in said and "1 resumed" in said
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["plant.m_p_kg"] for r in rows] == [0.5, 1.0, 2.0]
    assert rows[0]["wall_time_s"] == first[0]["wall_time_s"]            # not flown again
    table_row = {k: json.loads(v) if k in JSON_FIELDS and v is not None else v for k, v in rows[1].items()}
    assert {k: table_row[k] for k in FIGURES} == {k: first[1][k] for k in FIGURES}    # flown again: the same


def test_an_external_dask_scheduler_and_worker(tmp_path):
    """A ``dask scheduler`` and a ``dask worker`` as processes of their own on 127.0.0.1; the campaign
    is sent to the scheduler's address and its runs are flown by that worker."""
    bin_dir = Path(sys.executable).parent
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    sched = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                              "--no-dashboard", "--scheduler-file", str(sched_file)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    worker = None
    try:
        end = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert time.monotonic() < end and sched.poll() is None, "the scheduler did not start"
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                   "--host", "127.0.0.1", "--no-dashboard", "--name", "outside"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                                  start_new_session=True)
        from distributed import Client
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(1, timeout=60)
            worker_pid = next(iter(c.run(os.getpid).values()))
        spec = tmp_path / "x.toml"
        spec.write_text(SPEC.replace("[0.5, 10.0]", "[0.5]"))
        assert cli.main(["campaign", str(spec), "--scheduler", address, "--in-process", "--out",
                         str(tmp_path / "out")]) == 0
        (row,) = pq.read_table(tmp_path / "out" / "results.parquet").to_pylist()
        assert row["status"] == "ok" and row["worker"].endswith(f":{worker_pid}")
        assert "1 Dask worker(s) at tcp://127.0.0.1:" in (tmp_path / "out" / "report.md").read_text()
        assert worker.poll() is None and sched.poll() is None      # the cluster outlives the campaign
    finally:
        stop_children(worker, sched, wait_s=20, group=True)


def test_a_run_that_overruns_its_time_is_a_row_with_its_reason(tmp_path):
    run = Run("hover", "hover", "full", 0, ("scenario.duration_s=30.0",), timeout_s=0.2)
    row = execute(run, 7, str(tmp_path), in_process=True)
    assert (row["status"], row["index"], row["rms_m"]) == ("timeout", 7, None)
    assert row["reason"].startswith("the flight did not end within 0.2 s (at ")
    assert Path(row["log_dir"], "FAILED").read_text().startswith("the flight did not end")
    bad = execute(Run("hover", "hover", "full", 0, ("plant.c_t=99.0",)), 0, str(tmp_path), in_process=True)
    assert bad["status"] == "failed" and "key 'plant.c_t' = 99.0: out of range" in bad["reason"]


def test_ctrl_c_keeps_the_rows_done_leaves_no_process_and_resume_goes_on(tmp_path):
    spec = tmp_path / "long.toml"
    spec.write_text(SPEC.replace("seeds = [0]", 'seeds = "0-29"').replace('logs = "all"', 'logs = "failed"')
                    .replace("[0.5, 10.0]", "[0.5]"))
    out = tmp_path / "out"
    p = subprocess.Popen([str(Path(sys.executable).parent / "tandem"), "campaign", str(spec), "--workers", "1",
                          "--in-process", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))   # as a terminal's Ctrl-C
    try:
        end = time.monotonic() + 120
        while not (out / "rows.jsonl").exists() or not (out / "rows.jsonl").read_text():
            assert time.monotonic() < end and p.poll() is None, p.stderr.read() if p.poll() is not None else "no run ended"
            time.sleep(0.2)
        os.killpg(p.pid, signal.SIGINT)                  # the whole process group, as a terminal does
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            stop_children(p, sig=signal.SIGKILL, group=True)
    assert p.returncode == 130 and "--resume` flies the rest" in err and "Traceback" not in err
    end = time.monotonic() + 15        # multiprocessing's resource tracker leaves once it sees the end
    while (left := subprocess.run(["pgrep", "-a", "-g", str(p.pid)], capture_output=True, text=True).stdout) \
            and time.monotonic() < end:
        time.sleep(0.3)
    assert left == "", f"processes left behind: {left}"
    done = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert 1 <= len(done) < 30 and {r["status"] for r in done} == {"ok"}
    spec.write_text(spec.read_text().replace('seeds = "0-29"', f'seeds = "0-{len(done)}"'))
    assert cli.main(["campaign", str(spec), "--workers", "1", "--in-process", "--out", str(out), "--resume"]) == 0
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["seed"] for r in rows] == list(range(len(done) + 1))
    assert [r["wall_time_s"] for r in rows[:len(done)]] == [r["wall_time_s"] for r in done]    # not flown again
