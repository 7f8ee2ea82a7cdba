"""Scenario files: the schema, its error messages, built-in scenarios, overrides."""
import pytest

from simulator import scenario as scn


def _write(tmp_path, text, name="s.toml"):
    f = tmp_path / name
    f.write_text(text)
    return str(f)


def test_builtin_scenarios_load_and_carry_what_the_paper_says():
    assert {"hover", "paper-appendix", "paper-main"} <= set(scn.builtin_names())
    h = scn.load("hover")
    assert h.values["initial"]["z_m"] == 0.0 and h.values["wind"]["intensity"] == 0.0 and not h.plant_changes
    a = scn.load("paper-appendix")
    assert a.values["scenario"]["duration_s"] == 300.0
    assert a.plant_changes == ((150.0, {"m_p_kg": 1.0, "l_p_m": 0.3, "c_t": 0.92}),)
    assert a.values["initial"]["z_m"] > 10.0                    # eq. 42 reaches 10 m below its centre
    assert a.foreign["autopilot"]["params"]["CTL_K_X"] == 6.0  # Table IV
    assert a.foreign["reference"]["T1_s"] == 20.0
    m = scn.load("paper-main")
    assert m.plant_changes[0][0] == 36.0 and m.foreign["autopilot"]["params"]["CTL_K_X"] == 3.0  # Table II
    assert len(m.foreign["fence"]["circles"]) >= 2 and m.foreign["mission"]["items"]


@pytest.mark.parametrize("text, key, value_text, why", [
    ("[wind]\nintensity = -1.0\n", "wind.intensity", "-1.0", "out of range [0, 10000] 1/Hz"),
    ("[scenario]\nduration_s = -5\n", "scenario.duration_s", "-5", "out of range [0, inf) s"),
    ("[plant]\nm_kg = \"heavy\"\n", "plant.m_kg", "'heavy'", "must be a finite number"),
    ("[plant]\nmass = 3.0\n", "plant.mass", "3.0", "unknown key"),
    ("[simulation]\nphysics_rate_hz = 1000\nframe_rate_hz = 300\n", "simulation.physics_rate_hz", "1000",
     "exact multiple"),
    ("[simulation]\nframe_rate_hz = 2.5\n", "simulation.frame_rate_hz", "2.5", "must be a whole number"),
    ("[windd]\nintensity = 1.0\n", "windd", "intensity", "unknown section"),
    ("[[plant_change]]\nt_s = 5.0\nmass = 1.0\n", "plant_change[0].mass", "1.0", "not a plant parameter"),
    ("[[plant_change]]\nm_p_kg = 1.0\n", "plant_change[0].t_s", "", "missing"),
    ("[[plant_change]]\nt_s = 5.0\nc_t = 0.0\n", "plant_change[0].c_t", "0.0", "out of range (0, 10]"),
    ("[wind]\nforce_filters = [[1.0, 2.0, -1.0]]\n", "wind.force_filters", "-1.0", "not stable"),
    ("[sensors]\nnoiseless = 1\n", "sensors.noiseless", "1", "true or false"),
    ("[initial]\nz_m = nan\n", "initial.z_m", "nan", "must be a finite number"),
])
def test_errors_name_file_key_and_value(tmp_path, text, key, value_text, why):
    path = _write(tmp_path, text)
    with pytest.raises(scn.ScenarioError) as e:
        scn.load(path)
    msg = str(e.value)
    assert "\n" not in msg and path in msg and f"'{key}'" in msg and value_text in msg and why in msg


def test_syntax_errors_and_missing_files(tmp_path):
    path = _write(tmp_path, "[wind\nintensity = 1\n")
    with pytest.raises(scn.ScenarioError, match="not valid TOML"):
        scn.load(path)
    with pytest.raises(scn.ScenarioError, match="no such scenario file"):
        scn.load(str(tmp_path / "nope.toml"))
    with pytest.raises(scn.ScenarioError, match="built-in: .*hover"):
        scn.load("no-such-name")


def test_overrides_are_validated_like_the_file():
    s = scn.load("hover", ["wind.intensity=2.5", "plant.m_p_kg=1", "scenario.name=custom"])
    assert s.values["wind"]["intensity"] == 2.5 and s.values["plant"]["m_p_kg"] == 1.0 and s.name == "custom"
    with pytest.raises(scn.ScenarioError, match="'wind.intensity' = -2"):
        scn.load("hover", ["wind.intensity=-2"])
    with pytest.raises(scn.ScenarioError, match="SECTION.KEY=VALUE"):
        scn.load("hover", ["intensity"])


def test_defaults_fill_in_and_foreign_sections_pass_through(tmp_path):
    s = scn.load(_write(tmp_path, "[mission]\nitems = []\n[autopilot]\ncontroller = 'pid'\n", "mine.toml"))
    assert s.name == "mine"
    assert s.values["plant"]["T_max_N"] == 80.0 and s.values["simulation"]["frame_rate_hz"] == 250
    assert s.foreign == {"mission": {"items": []}, "autopilot": {"controller": "pid"}}


def test_markdown_table_lists_every_key_once():
    table = scn.markdown_table()
    for section, fields in scn.SCHEMA.items():
        for key in fields:
            assert table.count(f"`{section}.{key}`") == 1


def test_every_program_words_a_bad_number_the_same(tmp_path):
    """One check (tandem_common.validate.number) behind the scenario's fields, the autopilot's
    parameters and [start], and the ground station's mission items."""
    from autopilot import params as P
    from autopilot.commander.commander import PlanError, parse_start
    from gcs_tools import scenario_plan as SP
    from tandem_common.validate import number

    with pytest.raises(ValueError, match=r"^x = nan: must be a finite number$"):
        number(float("nan"), "x")
    with pytest.raises(ValueError, match=r"^x = True: must be a finite number$"):
        number(True, "x")
    with pytest.raises(ValueError, match=r"^x = -1: out of range \[0, inf\) m$"):
        number(-1, "x", 0.0, unit="m")
    with pytest.raises(ValueError, match=r"^x = 0.0: out of range \(0, 10\]$"):
        number(0.0, "x", 0.0, 10.0, lo_open=True)
    assert number(3, "x", 0, 3) == 3.0 and isinstance(number(3, "x"), float)

    path = _write(tmp_path, "[initial]\nz_m = inf\n")
    with pytest.raises(scn.ScenarioError, match=r"key 'initial.z_m' = inf: must be a finite number$"):
        scn.load(path)
    with pytest.raises(P.ParamError, match=r"^CTL_K_X = inf: must be a finite number$"):
        P.check("CTL_K_X", float("inf"))
    with pytest.raises(PlanError, match=r"^key 'start.arm_at_s' = inf: must be a finite number$"):
        parse_start({"arm_at_s": float("inf")})
    path = _write(tmp_path, '[mission]\nitems = [{ command = "takeoff", z_m = inf }]\n')
    with pytest.raises(SP.ScenarioPlanError, match=r"key 'mission.items\[0\].z_m' = inf: must be a finite number$"):
        SP.from_scenario(scn.load(path))


@pytest.mark.parametrize("text, seeds", [("0-2", [0, 1, 2]), ("0,3,5", [0, 3, 5]), ("0, 3,5-7", [0, 3, 5, 6, 7]), ("4", [4])])
def test_seed_lists_read_one_way(text, seeds):
    """Campaign specs and the benchmarks' --seeds read seed lists with the one parser."""
    from tandem_common.validate import seed_list
    assert seed_list(text) == seeds


@pytest.mark.parametrize("text, why", [("two", "expected seeds like"), ("3-x", "expected seeds like"), ("-1", "expected seeds like"),
                                       ("1,1", "listed twice"), ("0-1,1", "listed twice"), ("5-3", "no seed"),
                                       ("4294967296", "0 to 2^32 - 1")])
def test_bad_seed_lists_say_why(text, why):
    from tandem_common.validate import seed_list
    with pytest.raises(ValueError, match=why.replace("^", r"\^")):
        seed_list(text)
