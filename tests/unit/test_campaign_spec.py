"""Campaign specs: what a spec expands into (grid with exclusions, seeded Monte Carlo draws,
plant-change times), stable run ids, and the one-line errors (file, key, value; exit code 2) of
bad specs, before anything flies."""
import json

import pytest

from gcs_tools import cli
from gcs_tools.campaign import CampaignError, expand, load
from gcs_tools.campaign.runs import draw_values
from gcs_tools.campaign.spec import Distribution


def _spec(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


GRID = """
[campaign]
scenarios = ["hover", {name = "paper-main", skip_s = 5.0}]
controllers = ["full", "pid"]
seeds = "0-1"
duration_s = 10
set = ["plant_change=[]"]
[grid]
plant.m_p_kg = [0.0, 1.0]
"plant.l_p_m" = [0.3, 0.6]
exclude = [{"plant.m_p_kg" = 0.0, "plant.l_p_m" = 0.6}]
"""


def test_a_grid_expands_in_order_with_its_exclusions(tmp_path):
    runs = expand(load(_spec(tmp_path, GRID)))
    assert len(runs) == 2 * 3 * 2 * 2                  # scenarios x points (4 less 1 excluded) x seeds x controllers
    r = runs[0]
    assert (r.label, r.controller, r.seed, r.skip_s) == ("hover", "full", 0, 0.0)
    assert r.sets == ("plant_change=[]", "plant.m_p_kg=0.0", "plant.l_p_m=0.3", "scenario.duration_s=10.0")
    assert [(x.controller, x.seed) for x in runs[:4]] == [("full", 0), ("pid", 0), ("full", 1), ("pid", 1)]
    assert {x.condition_text for x in runs} == {"plant.m_p_kg=0.0, plant.l_p_m=0.3", "plant.m_p_kg=1.0, plant.l_p_m=0.3",
                                                "plant.m_p_kg=1.0, plant.l_p_m=0.6"}
    assert {x.skip_s for x in runs if x.label == "paper-main"} == {5.0}
    assert len({x.run_id for x in runs}) == len(runs)
    # the same flight, the same id, whatever the file; another value, another id
    again = expand(load(_spec(tmp_path, GRID, "other.toml")))
    assert [x.run_id for x in again] == [x.run_id for x in runs]
    more = expand(load(_spec(tmp_path, GRID.replace("[0.0, 1.0]", "[0.0, 1.0, 2.0]"), "more.toml")))
    assert {x.run_id for x in runs} < {x.run_id for x in more}


MC = """
[campaign]
scenarios = ["paper-main"]
seeds = [3]
[monte_carlo]
draws = DRAWS
seed = 7
[monte_carlo.vary]
"wind.intensity" = {uniform = [0.0, 2.0]}
"plant.c_t" = {normal = [1.0, 0.5], clip = [0.8, 1.2]}
"plant.tau_s" = {choice = [0.05, 0.1]}
"plant_change[0].t_s" = {uniform = [10.0, 20.0]}
"""


def test_monte_carlo_draws_are_seeded_and_do_not_depend_on_their_number(tmp_path):
    five = expand(load(_spec(tmp_path, MC.replace("DRAWS", "5"))))
    three = expand(load(_spec(tmp_path, MC.replace("DRAWS", "3"), "b.toml")))
    assert [r.sets for r in five[:3]] == [r.sets for r in three]
    assert [r.controller for r in five] == [None] * 5 and [r.draw for r in five] == list(range(5))
    for r in five:
        v = dict(r.values)
        assert 0.0 <= v["wind.intensity"] <= 2.0 and 0.8 <= v["plant.c_t"] <= 1.2 and v["plant.tau_s"] in (0.05, 0.1)
        assert 10.0 <= v["plant_change[0].t_s"] <= 20.0
        change = [s for s in r.sets if s.startswith("plant_change=")]
        # the scenario's own change (m_p 1 kg, l_p 0.3 m, c_t 0.92), at the drawn time
        assert change == [f"plant_change=[{{t_s = {v['plant_change[0].t_s']!r}, m_p_kg = 1.0, l_p_m = 0.3, c_t = 0.92}}]"]
        assert r.condition == ()
    assert len({r.sets for r in five}) == 5
    d = {"x": Distribution("normal", (0.0, 1.0))}
    assert draw_values(d, 1, 4) == draw_values(d, 1, 4) != draw_values(d, 2, 4)


@pytest.mark.parametrize("text, words", [
    ("[campaign]\nscenarios = ['hover']\nfeedback = ['truth', 'gps']\n",
     "key 'campaign.feedback[1]' = 'gps': unknown feedback (known: estimate, truth)"),
    ("[campaign]\nscenarios = [{name = 'hover', controllers = ['full', 'mpc']}]\n",
     "key 'campaign.scenarios[0].controllers[1]' = 'mpc': unknown controller"),
    ("[campaign]\nscenarios = ['hover']\nseed = 1\n", "key 'campaign.seed' = 1: unknown key"),
    ("[campaign]\nseeds = [0]\n", "key 'campaign.scenarios' is missing"),
    ("[campaign]\nscenarios = ['nowhere']\n", "key 'campaign.scenarios' = 'nowhere': nowhere: no such scenario"),
    ("[campaign]\nscenarios = ['hover']\ncontrollers = ['full', 'mpc']\n",
     "key 'campaign.controllers[1]' = 'mpc': unknown controller"),
    ("[campaign]\nscenarios = ['hover']\nseeds = 'two'\n", "key 'campaign.seeds' = 'two'"),
    ("[campaign]\nscenarios = ['hover']\nduration_s = -5\n", "key 'campaign.duration_s' = -5: out of range"),
    ("[campaign]\nscenarios = ['hover']\n[grid]\n'plant.m_p_kg' = [1.0, -2.0]\n",
     "key 'grid.plant.m_p_kg' = -2.0: out of range [0, inf) kg (in hover)"),
    ("[campaign]\nscenarios = ['hover']\n[grid]\n'plant.mass' = [1.0]\n", "key 'grid.plant.mass' = 1.0:"),
    ("[campaign]\nscenarios = ['hover']\n[grid]\n'plant.c_t' = 1.0\n", "key 'grid.plant.c_t' = 1.0: expected a list"),
    ("[campaign]\nscenarios = ['hover']\n[grid]\n'plant_change[0].t_s' = [5.0]\n",
     "key 'grid.plant_change[0].t_s' = 5.0: hover has 0 plant change(s)"),
    ("[campaign]\nscenarios = ['hover']\n[monte_carlo]\ndraws = 0\n[monte_carlo.vary]\n'plant.c_t' = {uniform = [1, 2]}\n",
     "key 'monte_carlo.draws' = 0: out of range"),
    ("[campaign]\nscenarios = ['hover']\n[monte_carlo]\ndraws = 2\n[monte_carlo.vary]\n'plant.c_t' = {uniform = [2, 1]}\n",
     "key 'monte_carlo.vary.plant.c_t.uniform' = [2, 1]: lo must not be above hi"),
    ("[campaign]\nscenarios = ['hover']\n[monte_carlo]\ndraws = 2\n[monte_carlo.vary]\n'plant.c_t' = {uniform = [15, 19]}\n",
     "out of range (0, 10] (in hover)"),
    ("[campaign]\nscenarios = ['hover']\n[oops]\n", "key 'oops' = {}: unknown section"),
    ("[campaign\n", "not valid TOML"),
])
def test_a_bad_spec_is_one_line_naming_file_key_and_value(tmp_path, text, words):
    path = _spec(tmp_path, text)
    with pytest.raises(CampaignError) as e:
        expand(load(path))
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and words in msg and "\n" not in msg


def test_tandem_campaign_exits_2_on_a_bad_spec_and_flies_nothing(tmp_path, capsys):
    path = _spec(tmp_path, "[campaign]\nscenarios = ['hover']\n[grid]\n'wind.intensity' = [1.0, 'strong']\n")
    assert cli.main(["campaign", path, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"tandem campaign: {path}: key 'grid.wind.intensity' = 'strong'") and "\n" not in err
    assert not (tmp_path / "out").exists()
    assert cli.main(["campaign", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml: cannot read" in capsys.readouterr().err
    assert cli.main(["campaign", path, "--workers", "0"]) == 2
    assert cli.main(["campaign", path, "--scheduler", "localhost:8786"]) == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err


def test_feedback_and_a_scenarios_own_controllers(tmp_path):
    text = ("[campaign]\nscenarios = [{name = 'hover', controllers = ['pid']}, 'paper-main']\n"
            "controllers = ['full', 'lqr']\nfeedback = ['estimate', 'truth']\nseeds = [0]\n")
    runs = expand(load(_spec(tmp_path, text)))
    assert [(r.label, r.controller, r.feedback) for r in runs] == [
        ("hover", "pid", "estimate"), ("hover", "pid", "truth"), ("paper-main", "full", "estimate"),
        ("paper-main", "full", "truth"), ("paper-main", "lqr", "estimate"), ("paper-main", "lqr", "truth")]
    assert len({r.run_id for r in runs}) == 6
    # the default feedback leaves the ids of existing campaigns as they were
    plain = expand(load(_spec(tmp_path, text.replace("feedback = ['estimate', 'truth']", ""), "plain.toml")))
    assert [r.run_id for r in plain] == [r.run_id for r in runs if r.feedback == "estimate"]


def test_the_payload_sweep_spec_is_its_grid():
    """bench/payload_sweep.toml: 30 plants (m_p = 0 flown once), 2 scenarios, 3 controllers, 3 seeds."""
    runs = expand(load("bench/payload_sweep.toml"))
    assert len(runs) == 2 * 30 * 3 * 3
    assert json.dumps(sorted({r.skip_s for r in runs})) == "[0.0, 20.0]"
