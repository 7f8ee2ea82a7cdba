"""README.md stays true: its parameter tables are the declarations, its commands are CI's."""
from pathlib import Path

from autopilot import params
from simulator import scenario

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def test_parameter_tables_are_generated_from_the_declarations():
    assert scenario.markdown_table() in README     # python -m simulator.scenario --markdown
    assert params.markdown_table() in README       # python -m autopilot.params --markdown


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert ".venv/bin/python -m pytest -q" in README and ".venv/bin/python -m pytest -q" in ci
    assert "pip install -e '.[test]'" in README and "pip install -q -e '.[test]'" in ci


def test_every_builtin_scenario_is_named_in_the_readme():
    for name in scenario.builtin_names():
        assert f"`{name}`" in README
