"""bench/payload_sweep.py on its smallest grid (two plants, one seed, 12 s flights with the first
5 s left out, two workers): the rows it returns and the aggregate it prints; the aggregate's
counting on hand-made rows."""
import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

from autopilot import app as autopilot_app

ROOT = Path(__file__).resolve().parent.parent.parent
_spec = importlib.util.spec_from_file_location("payload_sweep", ROOT / "bench" / "payload_sweep.py")
ps = importlib.util.module_from_spec(_spec)
sys.modules["payload_sweep"] = ps          # the pool's workers find run_one and RunSpec by this name
_spec.loader.exec_module(ps)

GRID = {"m_p": (0.0, 3.0), "l_p": (0.3,), "c_t": (1.0,)}
DURATION_S = 12.0


@pytest.fixture(scope="module")
def rows():
    plan = ps.specs(list(ps.SCENARIOS), ["full", "pid", "lqr"], GRID, [0], DURATION_S, skip_s=5.0)
    return plan, ps.run_all(plan, workers=2)


def test_the_grid_and_its_specs():
    assert ps.plants({"m_p": (0.0, 1.0), "l_p": (0.0, 0.6), "c_t": (0.8, 1.2)}) == [
        (0.0, 0.0, 0.8), (0.0, 0.0, 1.2), (1.0, 0.0, 0.8), (1.0, 0.0, 1.2), (1.0, 0.6, 0.8), (1.0, 0.6, 1.2)]
    assert len(ps.plants(ps.GRID)) == 30            # m_p = 0: l_p is no parameter of that plant
    sp = ps.specs(["paper-main"], ["full"], GRID, [0, 1])
    assert [(s.m_p_kg, s.seed) for s in sp] == [(0.0, 0), (0.0, 1), (3.0, 0), (3.0, 1)]
    assert sp[0].sets() == ("plant.m_p_kg=0.0", "plant.l_p_m=0.3", "plant.c_t=1.0", "plant_change=[]")
    keep = ps.specs(["paper-main"], ["full"], GRID, [0], plant_change="keep")[0]
    assert "plant_change=[]" not in keep.sets()
    assert [s.skip_s for s in ps.specs(list(ps.SCENARIOS), ["full"], GRID, [0])][::2] == [20.0, 0.0]


def test_the_plant_is_unknown_to_the_autopilot():
    """--set plant.* reaches the simulator only: the autopilot's parameters (its nominal model) stay."""
    def store(*sets):
        argv = ["--scenario", "paper-main", "--gcs", "none"] + [a for s in sets for a in ("--set", s)]
        return autopilot_app._configure(autopilot_app.build_parser().parse_args(argv))[0].store.as_dict()
    assert store() == store("plant.m_p_kg=3.0", "plant.l_p_m=0.6", "plant.c_t=0.8", "plant_change=[]")


def test_the_rows_of_the_smallest_grid(rows):
    plan, got = rows
    assert len(got) == len(plan) == 12
    for sp, r in zip(plan, got):                     # in the order of the specs, whatever the pool did
        assert (r["scenario"], r["controller"], r["seed"], r["m_p_kg"]) == (sp.scenario, sp.controller, sp.seed,
                                                                           sp.m_p_kg)
        assert set(r) == set(ps.ROW_FIELDS) and r["error"] is None and r["crashed"] is False
        assert r["sim_time_s"] == pytest.approx(DURATION_S)
        assert 0.0 < r["rms_m"] <= r["peak_m"] < 20.0 and math.isfinite(r["rms_flight_m"])
        assert r["skip_s"] == 5.0 and r["rms_m"] != r["rms_flight_m"]    # the first 5 s left out
    main = [r for r in got if r["scenario"] == "paper-main"]
    assert all(r["mission_items"] == 5 and r["items_reached"] >= 1 for r in main)   # took off, under way
    # the plant changes the flight: the same controller flies the two plants differently
    by = {(r["scenario"], r["controller"], r["m_p_kg"]): r["rms_m"] for r in got}
    assert all(by[(s, c, 0.0)] != by[(s, c, 3.0)] for s, c, _ in by)


def test_the_aggregate_of_the_smallest_grid(rows):
    _, got = rows
    agg = {(a["scenario"], a["controller"]): a for a in ps.aggregate(got)}
    assert set(agg) == {(s, c) for s in ps.SCENARIOS for c in ("full", "pid", "lqr")}
    for (s, c), a in agg.items():
        mine = [r["rms_m"] for r in got if (r["scenario"], r["controller"]) == (s, c)]
        assert a["flights"] == a["plants"] == 2 and a["crashes"] == 0
        assert a["mean_rms_m"] == pytest.approx(sum(mine) / 2) and a["worst_rms_m"] == max(mine)
        assert min(mine) <= a["p95_rms_m"] <= max(mine)
        if c == "full":
            assert a["compared_plants"] is None
        else:
            assert a["compared_plants"] == 2 and 0 <= a["reference_beats"] <= 2
    text = ps.table(ps.aggregate(got))
    assert len(text.splitlines()) == 2 + 6 and "| paper-main | pid | 2 (2) |" in text


def _row(controller, m_p, rms, crashed=False, seed=0):
    return {"scenario": "s", "controller": controller, "seed": seed, "m_p_kg": m_p, "l_p_m": 0.3, "c_t": 1.0,
            "rms_m": rms, "crashed": crashed, "error": None}


def test_the_aggregate_counts_what_it_says():
    """full beats pid on plant 1 (0.1 < 0.2 on average over two seeds), loses on plant 2, and
    crashes on plant 3 where pid flies; lqr crashes on plant 1 (full beats a crash) and on 3."""
    rows = [_row("full", 1, 0.1), _row("full", 1, 0.1, seed=1), _row("pid", 1, 0.3), _row("pid", 1, 0.1, seed=1),
            _row("full", 2, 0.5), _row("pid", 2, 0.4), _row("full", 3, 2.0, crashed=True), _row("pid", 3, 0.2),
            _row("lqr", 1, 0.05, crashed=True), _row("lqr", 3, 0.9, crashed=True)]
    agg = {a["controller"]: a for a in ps.aggregate(rows)}
    assert agg["full"]["flights"] == 4 and agg["full"]["plants"] == 3 and agg["full"]["crashes"] == 1
    assert agg["full"]["worst_rms_m"] == 2.0 and agg["full"]["mean_rms_m"] == pytest.approx(0.675)
    assert (agg["pid"]["compared_plants"], agg["pid"]["reference_beats"],
            agg["pid"]["reference_crashed_where_it_flew"]) == (3, 1, 1)
    # against lqr: plant 1 won (lqr crashed), plant 3 both crashed (no win, and not "where it flew")
    assert (agg["lqr"]["compared_plants"], agg["lqr"]["reference_beats"],
            agg["lqr"]["reference_crashed_where_it_flew"]) == (2, 1, 0)
    assert ps._percentile([1.0, 2.0, 3.0, 4.0, 5.0], 95) == pytest.approx(4.8)


@pytest.mark.parametrize("argv, why", [
    (["--grid", "x_p=1"], "KEY one of m_p, l_p, c_t"),
    (["--grid", "m_p=a"], "must be numbers"),
    (["--grid", "c_t=0"], "outside"),
    (["--seeds", "two"], "--seeds 'two'"),
    (["--controllers", "full,mpc"], "known controllers"),
    (["--workers", "0"], "at least 1"),
])
def test_bad_arguments_are_named(argv, why, capsys):
    with pytest.raises(SystemExit) as e:
        ps.main(argv)
    assert e.value.code == 2 and why in capsys.readouterr().err


def test_the_command_line_prints_a_json_object_per_flight_and_writes_its_files(tmp_path, capsys):
    import csv
    import json
    code = ps.main(["--grid", "m_p=2", "l_p=0.4", "c_t=1", "--seeds", "0", "--controllers", "full,pid",
                    "--scenarios", "paper-main", "--duration-s", "5", "--workers", "1", "--json", "--out", str(tmp_path)])
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert code == 0 and [(r["controller"], r["m_p_kg"], r["l_p_m"], r["c_t"]) for r in out] == [
        ("full", 2.0, 0.4, 1.0), ("pid", 2.0, 0.4, 1.0)]
    assert all(r["cpu_time_s"] > 0 and r["sim_time_s"] == pytest.approx(5.0) for r in out)
    with open(tmp_path / "rows.csv") as fh:
        assert [r["controller"] for r in csv.DictReader(fh)] == ["full", "pid"]
    assert len((tmp_path / "rows.jsonl").read_text().splitlines()) == 2
    assert "| paper-main | pid | 1 (1) |" in (tmp_path / "summary.md").read_text()
    assert (tmp_path / "rms_per_plant.png").stat().st_size > 10_000


def test_resume_takes_only_the_rows_of_flights_of_the_same_length(tmp_path):
    """``--resume`` keys a row on its plant and its ``--duration-s``: rows of shortened flights are
    not taken for whole ones, nor the other way; rows written before rows had a length are whole."""
    whole = ps.specs(["paper-main"], ["full"], {"m_p": [1.0], "l_p": [0.3], "c_t": [1.0]}, [0])
    short = ps.specs(["paper-main"], ["full"], {"m_p": [1.0], "l_p": [0.3], "c_t": [1.0]}, [0], duration_s=20.0)
    row = {k: None for k in ps.ROW_FIELDS}
    row.update(scenario="paper-main", controller="full", seed=0, m_p_kg=1.0, l_p_m=0.3, c_t=1.0, plant_change="drop",
               rms_m=0.1)
    old = {k: v for k, v in row.items() if k != "duration_s"}
    path = tmp_path / "rows.jsonl"
    path.write_text(json.dumps({**row, "duration_s": 20.0}) + "\n")
    assert list(ps.resumed_rows(path, short)) == [ps.row_key(short[0])]
    assert ps.resumed_rows(path, whole) == {}
    path.write_text(json.dumps(old) + "\n")
    assert list(ps.resumed_rows(path, whole)) == [ps.row_key(whole[0])]
    assert ps.resumed_rows(path, short) == {}
