"""Bad input at the command line and in scenario files (issue 14): a one-line error naming the
file, key or flag and the value, exit code 2, never a traceback; and a hypothesis fuzz of the
scenario loader and of the three programs' argument parsing."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from autopilot import app as autopilot_app
from gcs_tools import cli
from simulator import app as sim_app
from simulator import scenario as scn

BUILDERS = {"tandem-autopilot": autopilot_app.build_parser, "tandem-sim": sim_app.build_parser,
            "tandem": cli.build_parser}
PARSERS = {name: build() for name, build in BUILDERS.items()}     # argparse parsers can be reused


@pytest.mark.parametrize("prog, argv, flag, value", [
    ("tandem-sim", ["--port", "70000"], "--port", "70000"),
    ("tandem-sim", ["--wait-s", "nan"], "--wait-s", "nan"),
    ("tandem-sim", ["--speed", "-1"], "--speed", "-1"),
    ("tandem-sim", ["--seed", "-3"], "--seed", "-3"),
    ("tandem-autopilot", ["--system-id", "300"], "--system-id", "300"),
    ("tandem-autopilot", ["--log-rate-hz", "nan"], "--log-rate-hz", "nan"),
    ("tandem-autopilot", ["--wait-s", "nan"], "--wait-s", "nan"),
    ("tandem-autopilot", ["--spin-us", "inf"], "--spin-us", "inf"),
    ("tandem", ["sitl", "--sim-port", "70000"], "--sim-port", "70000"),
    ("tandem", ["sitl", "--vehicle-port", "-1"], "--vehicle-port", "-1"),
    ("tandem", ["fly", "hover", "--log-rate-hz", "nan"], "--log-rate-hz", "nan"),
    ("tandem", ["arm", "--sysid", "300"], "--sysid", "300"),
    ("tandem", ["takeoff", "nan"], "alt", "nan"),
    ("tandem", ["param", "set", "CTL_K_X", "inf"], "value", "inf"),
])
def test_bad_flags_get_one_line_naming_the_flag_and_value_and_exit_2(prog, argv, flag, value, capsys):
    with pytest.raises(SystemExit) as e:
        PARSERS[prog].parse_args(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1, err
    assert err.startswith(prog) and f": error: argument {flag}: " in err and repr(value) in err, err


def _write(tmp_path, name, text: str | bytes) -> str:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(p)


def test_an_extends_cycle_through_another_spelling_is_named(tmp_path):
    (tmp_path / "d").mkdir()
    a = _write(tmp_path, "d/a.toml", '[scenario]\nextends = "../d/b.toml"\nname = "a"\n')
    _write(tmp_path, "d/b.toml", '[scenario]\nextends = "./a.toml"\nname = "b"\n')
    with pytest.raises(scn.ScenarioError, match="extends itself"):
        scn.load(a)
    self_ref = _write(tmp_path, "d/c.toml", '[scenario]\nextends = "../d/c.toml"\nname = "c"\n')
    with pytest.raises(scn.ScenarioError, match="extends itself"):
        scn.load(self_ref)


def test_a_file_that_is_not_utf8_is_named(tmp_path):
    p = _write(tmp_path, "bad.toml", b"\xff\xfe[scenario]\n")
    with pytest.raises(scn.ScenarioError, match="not UTF-8") as e:
        scn.load(p)
    assert p in str(e.value)


@pytest.mark.sitl                       # starts tandem fly: the full suite's tier
@pytest.mark.parametrize("text, why", [
    ('[scenario]\nextends = "../bad/a.toml"\nname = "a"\n', "extends"),
    (b"\xff[scenario]\n", "not UTF-8"),
    ("scenario = 5\n", "key 'scenario' = 5"),
])
def test_tandem_fly_on_a_bad_scenario_says_so_in_one_line_and_exits_2(tmp_path, text, why):
    (tmp_path / "bad").mkdir()
    path = _write(tmp_path, "bad/a.toml", text)
    p = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "fly", path, "--no-plots", "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = [l for l in p.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and why in lines[0] and "a.toml" in lines[0], p.stderr


# -- fuzz ---------------------------------------------------------------------------------------
_SECTIONS = list(scn.SCHEMA) + ["autopilot", "start", "reference", "mission", "fence", "nosuch"]
_VALUES = st.one_of(st.integers(-10 ** 12, 10 ** 12).map(str), st.floats(allow_nan=True).map(repr),
                    st.sampled_from(["nan", "inf", "-inf", "1e9", "1e309", "true", '"x"', "[1, 2]", "{a = 1}",
                                     "[[1,2,3]]", "''", "[]", "0x10"]),
                    st.text(max_size=12))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_SECTIONS), st.text(min_size=0, max_size=10), _VALUES), max_size=4))
def test_fuzz_scenario_overrides_either_load_or_raise_a_scenario_error(sets):
    """Any ``--set SECTION.KEY=VALUE`` on a built-in scenario: loaded, or a ScenarioError."""
    overrides = [f"{s}.{k}={v}" for s, k, v in sets]
    try:
        scn.load("hover", overrides)
    except scn.ScenarioError:
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode),
                 st.lists(st.tuples(st.sampled_from(_SECTIONS), st.sampled_from(
                     ["duration_s", "extends", "name", "m_kg", "x_m", "z_m", "intensity", "params", "points",
                      "kind", "arm_at_s", "lat_deg", "seed"]), _VALUES), max_size=6).map(
                     lambda kv: "".join(f"[{s}]\n{k} = {v}\n" for s, k, v in kv).encode())))
def test_fuzz_scenario_files_either_load_or_raise_a_scenario_error(tmp_path, data):
    p = tmp_path / "fuzz.toml"
    p.write_bytes(data)
    try:
        scn.load(str(p))
    except scn.ScenarioError:
        pass


_FLAGS = ["--port", "--seed", "--speed", "--wait-s", "--duration-s", "--log-rate-hz", "--spin-us", "--system-id",
          "--resend-s", "--timeout-s", "--sim", "--gcs", "--instance", "--sim-port", "--vehicle-port", "--sysid",
          "--timeout", "--skip-s", "--budget", "--scenario", "--set", "--param"]
_ARGS = st.lists(st.one_of(st.sampled_from(_FLAGS), _VALUES, st.sampled_from(
    ["fly", "sitl", "arm", "takeoff", "param", "set", "hover", "analyze", "plan", "watch", "--json"])), max_size=6)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(sorted(PARSERS)), _ARGS)
def test_fuzz_command_lines_either_parse_to_finite_numbers_or_exit_2(prog, argv):
    import contextlib
    import io
    buf = io.StringIO()
    try:
        with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(io.StringIO()):
            ns = PARSERS[prog].parse_args(argv)
    except SystemExit as e:
        assert e.code in (0, 2)            # 0: --help
        return
    for v in vars(ns).values():
        if isinstance(v, float):
            assert math.isfinite(v)


def test_a_scenario_waypoint_a_million_km_away_is_named(tmp_path):
    """``x_m = 1e9`` in a scenario's mission stopped tandem fly in struct.pack (MISSION_ITEM_INT)."""
    from gcs_tools.scenario_plan import ScenarioPlanError, from_scenario
    p = _write(tmp_path, "w.toml", '[scenario]\nname = "w"\n[mission]\nitems = [ { command = "takeoff", z_m = 3.0 },'
                                   ' { command = "waypoint", x_m = 1e9, z_m = 4.0 } ]\n')
    with pytest.raises(ScenarioPlanError) as e:
        from_scenario(scn.load(p))
    assert "mission.items[1].x_m' = 1000000000.0: out of range [-10000, 10000] m" in str(e.value)
