"""bench/paper_appendix.py on the campaign runner: its spec is the benchmark's 100 runs, and a small
variant (``full`` with truth feedback and with the EKF, 32 s flights with the plant change at 26 s,
two-process SITL; the truth-feedback run in-process, which flies it bit for bit the same) gives
the table the benchmark printed before it moved onto the campaign, figure for figure: the
reference below is the benchmark's former flight, ``tandem fly`` and the summary after 20 s, run
on the same flight (the EKF one)."""
import importlib.util
import math
import sys
from pathlib import Path

import pytest

from gcs_tools import analysis
from gcs_tools.campaign import driver
from gcs_tools.campaign.execute import execute
from gcs_tools.fly import fly
from gcs_tools.logs import Log

ROOT = Path(__file__).resolve().parent.parent.parent
_spec = importlib.util.spec_from_file_location("paper_appendix", ROOT / "bench" / "paper_appendix.py")
pa = importlib.util.module_from_spec(_spec)
sys.modules["paper_appendix"] = pa
_spec.loader.exec_module(pa)

SMALL = """
[campaign]
name = "paper-appendix-small"
scenarios = [{name = "paper-appendix-robust", controllers = ["full"]}]
seeds = [0]
feedback = ["truth", "estimate"]
skip_s = 20.0
duration_s = 32.0
[grid]
"wind.intensity" = [1.0]
"plant_change[0].t_s" = [26.0]
"""


def test_the_spec_is_the_benchmarks_100_runs_in_its_order():
    runs = pa.runs(list(pa.CONFIGS), ["truth", "estimate"], [1.0, 0.0], range(5))
    old = [(c, fb, w, s) for c in pa.CONFIGS for fb in ("truth", "estimate") for w in (1.0, 0.0) for s in range(5)]
    assert len(runs) == len(old) == 100
    for r, (c, fb, w, s) in zip(runs, old):
        assert (r.scenario, r.controller) == pa.CONFIGS[c] and (r.feedback, r.seed, r.skip_s) == (fb, s, 20.0)
        assert r.sets == (f"wind.intensity={w}",) and r.params == ()     # what the benchmark's tandem fly was given
    assert len({r.run_id for r in runs}) == 100
    assert [r.seed for r in pa.runs(["pid"], ["estimate"], [1.0], range(8))] == list(range(8))


def _old_one(run, out: Path) -> dict:
    """The benchmark's flight before the move (its ``one``), on a campaign run's scenario and sets."""
    config = pa.config_of(run.label, run.controller)
    wind = dict(run.values)[pa.WIND_KEY]
    s = fly(run.scenario, controller=run.controller, seed=run.seed, feedback=run.feedback,
            out=str(out / f"{config}-{run.feedback}-w{wind:g}-s{run.seed}"), sets=list(run.sets), plots=False)
    ap, sim = Log(s["logs"]["autopilot"]), Log(s["logs"]["simulator"])
    skip = analysis.summarize(ap, sim, skip_s=20.0)
    return {"config": config, "feedback": run.feedback, "wind": wind, "seed": run.seed,
            "wall_time_s": s["wall_time_s"], "rtf": s["real_time_factor"], "crashed": s["crashed"],
            "problems": s["problems"],
            "rms": s["rms_position_error_m"], "peak": s["max_position_error_m"],
            "pre": s["phases"][0]["rms_position_error_m"], "pre_peak": s["phases"][0]["max_position_error_m"],
            "post": s["phases"][-1]["rms_position_error_m"], "post_peak": s["phases"][-1]["max_position_error_m"],
            "pre20": skip["phases"][0]["rms_position_error_m"], "post20": skip["phases"][-1]["rms_position_error_m"],
            "rms20": skip["rms_position_error_m"], "est": s["parameter_estimates"]}


def test_a_small_variant_prints_the_benchmarks_table_figure_for_figure(tmp_path):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL)
    plan = pa.runs(["full"], ["truth", "estimate"], [1.0], [0], spec_file=str(spec))
    assert [r.feedback for r in plan] == ["truth", "estimate"]
    out = driver.run(plan[1:], str(tmp_path / "campaign"), 1, serial=True, stream=open("/dev/null", "w"))
    truth = execute(plan[0], 0, str(tmp_path / "truth"), in_process=True)      # (the same flight as two-process)
    rows = [truth] + out.rows
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["reason"] for r in rows]
    assert [r["executor"] for r in rows] == ["in-process", "sitl"] and rows[0]["feedback"] == "truth"
    new = [pa.bench_row(r) for r in rows]
    old = [_old_one(plan[1], tmp_path / "old")]
    timing = ("wall_time_s", "rtf", "problems")
    a, b = old[0], new[1]
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert b["rtf"] > 0 and math.isclose(b["wall_time_s"] * b["rtf"], 32.0, rel_tol=0.01)
    assert a["pre20"] is not None and a["post20"] is not None and len(a["est"]["a_out_hat"]) == 2
    assert new[0]["pre20"] != new[1]["pre20"]                     # truth and EKF feedback are different flights
    assert pa.table(new[1:]) == pa.table(old)
    assert pa.targets(new[1:])[:-1] == pa.targets(old)[:-1]       # all but the SITL speed line
    table = pa.table(new)
    assert "| full | truth | 1 | 1 |" in table and "| full | estimate | 1 | 1 |" in table and "0/1" in table


@pytest.mark.parametrize("argv, words", [
    (["--controllers", "mpc"], "known configurations are full-literal"),
    (["--feedback", "gps"], "--feedback 'gps': one or more of estimate, truth"),
    (["--wind", "strong"], "--wind 'strong': wind intensities"),
    (["--seeds", "a-b"], "--seeds 'a-b': expected seeds like"),
    (["--wind", "-1"], "key 'grid.wind.intensity' = -1.0"),
])
def test_a_bad_selection_is_a_usage_error_and_flies_nothing(argv, words, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        pa.main(argv + ["--out", str(tmp_path / "out")])
    assert e.value.code == 2 and words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
