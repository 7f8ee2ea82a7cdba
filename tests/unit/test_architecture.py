"""The programs stay apart: each module's imports, read with ``ast``, obey the layering.

- ``simulator`` and ``gcs_tools`` import nothing from ``autopilot``, but for ``gcs_tools/lockstep.py``
  (the in-process lockstep flight composes both programs in one process, as ``tandem fly`` composes
  them as processes, for the closed-loop tests and the benchmarks) and ``gcs_tools/plan.py``
  (``tandem plan`` runs the vehicle's own planner without flying); the rest of ``gcs_tools`` stays
  a ground station that knows the vehicle through MAVLink only;
- ``autopilot`` imports nothing from ``simulator`` or ``gcs_tools``;
- ``simulator`` imports nothing from ``gcs_tools``;
- ``tandem_common`` imports nothing from the three programs;
- pymavlink is imported only by ``tandem_common/mavlink.py`` (the simulator's and the
  autopilot's MAVLink) and ``gcs_tools/client.py`` (the ground station's connections); of the
  simulator and the autopilot, one module each takes MAVLink from ``tandem_common.mavlink``.

Every import counts: at module level or inside a function, absolute or relative, and
``importlib.import_module``/``__import__`` of a literal name. (A program may start another as a
process, ``python -m autopilot.app``: that is not an import.)
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
PACKAGES = ("simulator", "autopilot", "gcs_tools", "tandem_common")

FORBIDDEN = {
    "simulator": {"autopilot", "gcs_tools"},
    "autopilot": {"simulator", "gcs_tools"},
    "gcs_tools": {"autopilot"},
    "tandem_common": {"simulator", "autopilot", "gcs_tools"},
}
# the one gcs_tools module that may import the autopilot (see the module docstring)
COMPOSERS = {"gcs_tools/lockstep.py": {"autopilot"},
             "gcs_tools/plan.py": {"autopilot"}}   # tandem plan: the vehicle's own planner, without flying
PYMAVLINK_ALLOWED = {"tandem_common/mavlink.py", "gcs_tools/client.py"}
SHARED_MAVLINK = "tandem_common.mavlink"
SHARED_MAVLINK_USERS = {"simulator": {"simulator/link.py"}, "autopilot": {"autopilot/link/mav.py"},
                        "gcs_tools": set(), "tandem_common": set()}


def _package_of(path: str) -> list[str]:
    """The package a module belongs to, as name parts ('autopilot/link/mav.py' -> autopilot.link)."""
    parts = path[:-3].split("/")
    return parts[:-1] if parts[-1] != "__init__" else parts[:-1]


def imported_names(path: str, source: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in a module's source; for ``from X import a``
    both ``X`` and ``X.a`` (``a`` may be a submodule)."""
    tree = ast.parse(source, filename=path)
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = _package_of(path)
                base = pkg[:len(pkg) - (node.level - 1)] if node.level > 1 else pkg
                if node.level - 1 > len(pkg) or not base:
                    out.append((node.lineno, "<beyond the top-level package>"))
                    continue
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if a.name != "*"]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            if name in ("import_module", "__import__"):
                out.append((node.lineno, node.args[0].value))
    return out


def violations(modules: dict[str, str]) -> list[str]:
    """Every broken rule in ``{path relative to the root: source}``, as 'path:line: why'."""
    bad = []
    for path, source in sorted(modules.items()):
        top = path.split("/")[0]
        for line, name in imported_names(path, source):
            first = name.split(".")[0]
            if name.startswith("<"):
                bad.append(f"{path}:{line}: relative import {name}")
            if first in FORBIDDEN.get(top, ()) and first not in COMPOSERS.get(path, ()):
                bad.append(f"{path}:{line}: {top} imports {name}")
            if first == "pymavlink" and path not in PYMAVLINK_ALLOWED:
                bad.append(f"{path}:{line}: imports {name} (only {', '.join(sorted(PYMAVLINK_ALLOWED))} may)")
            if (name == SHARED_MAVLINK or name.startswith(SHARED_MAVLINK + ".")) and top in SHARED_MAVLINK_USERS \
                    and path not in SHARED_MAVLINK_USERS[top]:
                allowed = ", ".join(sorted(SHARED_MAVLINK_USERS[top])) or "none of its modules"
                bad.append(f"{path}:{line}: imports {name} (in {top}: {allowed})")
    return sorted(set(bad))


def _tree() -> dict[str, str]:
    mods = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            mods[f.relative_to(ROOT).as_posix()] = f.read_text()
    return mods


def test_the_programs_import_only_what_the_layering_allows():
    mods = _tree()
    assert len(mods) > 40 and all(any(p.startswith(pkg + "/") for p in mods) for pkg in PACKAGES)
    assert violations(mods) == []


def test_the_allowed_pymavlink_importers_exist_and_do_import_it():
    mods = _tree()
    for path in PYMAVLINK_ALLOWED:
        assert any(name.startswith("pymavlink") for _, name in imported_names(path, mods[path])), path
    for users in SHARED_MAVLINK_USERS.values():
        for path in users:
            assert any(name.startswith(SHARED_MAVLINK) for _, name in imported_names(path, mods[path])), path


@pytest.mark.parametrize("path, source, why", [
    ("gcs_tools/fly.py", "from autopilot.params import CONTROLLERS\n", "gcs_tools imports autopilot.params"),
    ("simulator/app.py", "import autopilot.link.mav as m\n", "simulator imports autopilot.link.mav"),
    ("autopilot/app.py", "def f():\n    from simulator import scenario\n", "autopilot imports simulator"),
    ("autopilot/commander/commander.py", "class A:\n    def f(self):\n        import simulator.scenario as s\n",
     "autopilot imports simulator.scenario"),
    ("autopilot/app.py", "import gcs_tools.client\n", "autopilot imports gcs_tools.client"),
    ("simulator/session.py", "from gcs_tools import scenario_plan\n", "simulator imports gcs_tools"),
    ("tandem_common/geo.py", "from simulator.sensors import Home\n", "tandem_common imports simulator.sensors"),
    ("tandem_common/modes.py", "import importlib\nimportlib.import_module('autopilot.params')\n",
     "tandem_common imports autopilot.params"),
    ("simulator/app.py", "from pymavlink import mavutil\n", "imports pymavlink"),
    ("autopilot/link/gcs.py", "from pymavlink.dialects.v20 import common\n", "imports pymavlink.dialects.v20"),
    ("autopilot/link/gcs.py", "from tandem_common.mavlink import mavlink\n", "imports tandem_common.mavlink"),
    ("simulator/app.py", "from tandem_common import mavlink\n", "imports tandem_common.mavlink"),
    ("gcs_tools/cli.py", "from .. import x\n", "relative import"),
])
def test_a_violation_is_found_and_named(path, source, why):
    found = violations({path: source})
    assert found and all(f.startswith(f"{path}:") for f in found) and any(why in f for f in found), found


@pytest.mark.parametrize("path, source", [
    ("gcs_tools/fly.py", "from simulator import scenario\nfrom tandem_common.controllers import CONTROLLERS\n"),
    ("autopilot/link/hil.py", "from .mav import mavlink, new_parser\n"),
    ("autopilot/app.py", "from . import params as P\nfrom .commander.sequencer import parse_start\n"),
    ("simulator/link.py", "from tandem_common.mavlink import mavlink, pack\n"),
    ("gcs_tools/client.py", "from pymavlink import mavutil\n"),
    ("gcs_tools/fly.py", "import subprocess\nsubprocess.run(['python', '-m', 'autopilot.app'])\n"),
])
def test_allowed_imports_pass(path, source):
    assert violations({path: source}) == []


def test_the_lockstep_composer_is_the_only_exception_and_does_use_it():
    mods = _tree()
    for path, allowed in COMPOSERS.items():
        names = [n.split(".")[0] for _, n in imported_names(path, mods[path])]
        assert allowed <= set(names), path
    assert violations({"gcs_tools/lockstep.py": "from autopilot import app\nfrom simulator import session\n"}) == []
    assert violations({"gcs_tools/fly.py": "from autopilot import app\n"})
    assert violations({"gcs_tools/lockstep.py": "import pymavlink\n"})      # only the autopilot is allowed


def test_relative_imports_resolve_to_absolute_names():
    names = [n for _, n in imported_names("autopilot/link/gcs.py", "from ..commander import mission\nfrom . import mav\n")]
    assert names == ["autopilot.commander", "autopilot.commander.mission", "autopilot.link", "autopilot.link.mav"]
    assert [n for _, n in imported_names("simulator/__init__.py", "from .link import HilServer\n")] == [
        "simulator.link", "simulator.link.HilServer"]
