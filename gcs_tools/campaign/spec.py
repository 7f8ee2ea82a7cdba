"""Campaign spec files (TOML): reading and checking them, with one-line errors that name the file,
the key and the value (``CampaignError``; ``tandem campaign`` exits 2 on one).

    [campaign]
    name = "payload"                        # default: the file's stem
    scenarios = ["paper-main", {name = "paper-appendix-robust", skip_s = 20.0}]
    controllers = ["full", "pid"]           # default: each scenario's own
    seeds = "0-2"                           # or [0, 1, 2]
    feedback = ["estimate", "truth"]        # what the controller flies on (default: estimate)
    duration_s = 60.0                       # optional: scenario.duration_s of every run
    skip_s = 0.0                            # RMS after the first skip_s of each flight
    timeout_s = 900.0                       # wall time a run may take
    logs = "failed"                         # keep the logs of: "failed" runs (and crashed), or "all"
    set = ["plant_change=[]"]               # --set overrides of every run
    params = ["CTL_INT=1"]                  # autopilot parameters of every run

    [grid]                                  # every combination of these values
    "plant.m_p_kg" = [0.0, 1.0, 2.0]
    "plant_change[0].t_s" = [30.0, 60.0]    # a plant change's time (or any of its keys)
    exclude = [{"plant.m_p_kg" = 0.0, "plant.l_p_m" = [0.3, 0.6]}]   # points matching every key

    [monte_carlo]                           # seeded draws, draw i the same whatever the count
    draws = 100
    seed = 7
    [monte_carlo.vary]
    "wind.intensity" = {uniform = [0.0, 2.0]}
    "plant.c_t" = {normal = [1.0, 0.1], clip = [0.5, 1.5]}
    "plant.tau_s" = {choice = [0.05, 0.1]}

The perturbation keys are the ``--set SECTION.KEY`` keys ``tandem fly`` accepts; every value (grid
values and each draw) is checked against the scenario's schema before anything flies.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tandem_common.controllers import CONTROLLERS
from tandem_common.validate import read_toml

CAMPAIGN_KEYS = ("name", "scenarios", "controllers", "seeds", "feedback", "duration_s", "skip_s", "timeout_s", "logs",
                 "set", "params")
FEEDBACKS = ("estimate", "truth")
SECTIONS = ("campaign", "grid", "monte_carlo")
DISTRIBUTIONS = ("uniform", "normal", "choice")
LOGS = ("failed", "all")
CHANGE_KEY = re.compile(r"^plant_change\[(\d+)\]\.(\w+)$")
MAX_RUNS = 1_000_000


class CampaignError(ValueError):
    """A spec that cannot be run; the message is one line naming file, key and value."""


@dataclass(frozen=True)
class ScenarioEntry:
    name: str                # a built-in name or a file (made absolute when relative to the spec)
    skip_s: float
    label: str               # as the spec wrote it (the rows' scenario column)
    controllers: tuple | None = None     # this scenario's own list (else the campaign's)


@dataclass(frozen=True)
class Distribution:
    kind: str                # uniform, normal, choice
    args: tuple
    clip: tuple[float, float] | None = None


@dataclass
class Spec:
    path: str
    name: str
    scenarios: list[ScenarioEntry]
    controllers: list[str | None]
    seeds: list[int]
    duration_s: float | None = None
    timeout_s: float = 900.0
    feedback: tuple[str, ...] = ("estimate",)
    logs: str = "failed"
    sets: tuple[str, ...] = ()
    params: tuple[str, ...] = ()
    grid: dict[str, tuple] = field(default_factory=dict)
    exclude: list[dict[str, tuple]] = field(default_factory=list)
    draws: int = 0
    draw_seed: int = 0
    vary: dict[str, Distribution] = field(default_factory=dict)


def _err(path, key, value, why) -> CampaignError:
    return CampaignError(f"{path}: key '{key}' = {value!r}: {why}")


def _number(path, key, value, lo=None, lo_open=False, whole=False) -> float:
    from tandem_common.validate import number
    try:
        return number(value, f"{path}: key '{key}'", lo, lo_open=lo_open, whole=whole, error=CampaignError)
    except CampaignError:
        raise


def seeds_of(path, key, value) -> list[int]:
    """``[0, 1, 2]``, ``"0-2"`` or ``"0,3,5-7"``."""
    out: list[int] = []
    if isinstance(value, list):
        for v in value:
            out.append(int(_number(path, key, v, 0, whole=True)))
    elif isinstance(value, int) and not isinstance(value, bool):
        out = [int(_number(path, key, value, 0, whole=True))]
    elif isinstance(value, str):
        from tandem_common.validate import seed_list
        try:
            return seed_list(value)
        except ValueError as e:
            raise _err(path, key, value, str(e)) from None
    else:
        raise _err(path, key, value, "expected seeds like \"0-2\", \"0,3,5\" or [0, 1]")
    if not out:
        raise _err(path, key, value, "no seed")
    if len(set(out)) != len(out):
        raise _err(path, key, value, "a seed is listed twice")
    if any(s < 0 for s in out):
        raise _err(path, key, value, "seeds are 0 or more")
    return out


def _strings(path, key, value) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _err(path, key, value, "expected a list of strings")
    return tuple(value)


def _flatten(table: dict, prefix: str = "", leaf=lambda v: not isinstance(v, dict)) -> dict[str, Any]:
    """``{plant: {m_p_kg: [...]}}`` and ``{"plant.m_p_kg": [...]}`` alike: dotted keys."""
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if leaf(v):
            out[name] = v
        else:
            out.update(_flatten(v, name + ".", leaf))
    return out


def _is_distribution(v) -> bool:
    return not isinstance(v, dict) or any(k in v for k in DISTRIBUTIONS + ("clip",))


def _check_key(path, where, key, value):
    if CHANGE_KEY.match(key):
        return
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise _err(path, f"{where}.{key}", value,
                   "expected a scenario key SECTION.KEY (as tandem fly --set) or plant_change[N].KEY")


def _distribution(path, key, v) -> Distribution:
    if not isinstance(v, dict):
        raise _err(path, key, v, "expected {uniform = [lo, hi]}, {normal = [mean, sigma]} or {choice = [...]}")
    kinds = [k for k in DISTRIBUTIONS if k in v]
    unknown = [k for k in v if k not in DISTRIBUTIONS + ("clip",)]
    if len(kinds) != 1 or unknown:
        raise _err(path, key, v, "expected exactly one of uniform, normal, choice (and optionally clip)")
    kind = kinds[0]
    args = v[kind]
    if not isinstance(args, list) or not args:
        raise _err(path, f"{key}.{kind}", args, "expected a list")
    clip = None
    if kind in ("uniform", "normal"):
        if len(args) != 2:
            raise _err(path, f"{key}.{kind}", args, "expected two numbers" +
                       (" [lo, hi]" if kind == "uniform" else " [mean, sigma]"))
        a, b = (_number(path, f"{key}.{kind}", x) for x in args)
        if kind == "uniform" and not a <= b:
            raise _err(path, f"{key}.{kind}", args, "lo must not be above hi")
        if kind == "normal" and b < 0:
            raise _err(path, f"{key}.{kind}", args, "sigma must not be negative")
        args = (a, b)
    else:
        args = tuple(args)
    if "clip" in v:
        c = v["clip"]
        if kind == "choice" or not isinstance(c, list) or len(c) != 2:
            raise _err(path, f"{key}.clip", c, "expected [lo, hi] with uniform or normal")
        lo, hi = (_number(path, f"{key}.clip", x) for x in c)
        if not lo <= hi:
            raise _err(path, f"{key}.clip", c, "lo must not be above hi")
        clip = (lo, hi)
    return Distribution(kind, args, clip)


def _controllers(path, key, ctl) -> list:
    if isinstance(ctl, str):
        ctl = [ctl]
    if not isinstance(ctl, list):
        raise _err(path, key, ctl, f"expected a list of {', '.join(CONTROLLERS)}")
    for i, k in enumerate(ctl):
        if k not in CONTROLLERS:
            raise _err(path, f"{key}[{i}]", k, f"unknown controller (known: {', '.join(CONTROLLERS)})")
    if len(set(ctl)) != len(ctl):
        raise _err(path, key, ctl, "a controller is listed twice")
    return list(ctl)


def parse(raw: dict, path: str) -> Spec:
    """A parsed TOML document as a ``Spec`` (the values are checked against the scenarios later,
    by ``expand``)."""
    for k, v in raw.items():
        if k not in SECTIONS:
            raise _err(path, k, v, f"unknown section (known: {', '.join(SECTIONS)})")
        if not isinstance(v, dict):
            raise _err(path, k, v, "must be a table")
    c = raw.get("campaign")
    if c is None:
        raise CampaignError(f"{path}: key 'campaign' is missing: a spec needs a [campaign] table with scenarios")
    for k, v in c.items():
        if k not in CAMPAIGN_KEYS:
            raise _err(path, f"campaign.{k}", v, f"unknown key (known: {', '.join(CAMPAIGN_KEYS)})")
    name = c.get("name", Path(path).stem)
    if not isinstance(name, str) or not name:
        raise _err(path, "campaign.name", name, "expected a name")
    base_skip = _number(path, "campaign.skip_s", c.get("skip_s", 0.0), 0.0)
    if "scenarios" not in c:
        raise CampaignError(f"{path}: key 'campaign.scenarios' is missing: the scenarios to fly")
    scs = c["scenarios"]
    if isinstance(scs, str):
        scs = [scs]
    if not isinstance(scs, list) or not scs:
        raise _err(path, "campaign.scenarios", scs, "expected a list of scenario names or files")
    entries = []
    for i, s in enumerate(scs):
        key = f"campaign.scenarios[{i}]"
        skip, own = base_skip, None
        if isinstance(s, dict):
            bad = [k for k in s if k not in ("name", "skip_s", "controllers")]
            if bad or not isinstance(s.get("name"), str):
                raise _err(path, key, s, "expected a name or {name = \"...\", skip_s = ..., controllers = [...]}")
            skip = _number(path, f"{key}.skip_s", s.get("skip_s", base_skip), 0.0)
            if "controllers" in s:
                own = tuple(_controllers(path, f"{key}.controllers", s["controllers"])) or None
            s = s["name"]
        if not isinstance(s, str) or not s:
            raise _err(path, key, s, "expected a scenario name or file")
        local = Path(path).parent / s
        name_or_file = str(local.resolve()) if (s.endswith(".toml") and local.is_file()) else s
        entries.append(ScenarioEntry(name_or_file, skip, s, own))
    if len({e.label for e in entries}) != len(entries):
        raise _err(path, "campaign.scenarios", scs, "a scenario is listed twice")
    ctl = _controllers(path, "campaign.controllers", c.get("controllers", []))
    fb = c.get("feedback", ["estimate"])
    if isinstance(fb, str):
        fb = [fb]
    if not isinstance(fb, list) or not fb:
        raise _err(path, "campaign.feedback", fb, f"expected a list of {', '.join(FEEDBACKS)}")
    for i, k in enumerate(fb):
        if k not in FEEDBACKS:
            raise _err(path, f"campaign.feedback[{i}]", k, f"unknown feedback (known: {', '.join(FEEDBACKS)})")
    if len(set(fb)) != len(fb):
        raise _err(path, "campaign.feedback", fb, "a feedback is listed twice")
    seeds = seeds_of(path, "campaign.seeds", c.get("seeds", [0]))
    duration = c.get("duration_s")
    if duration is not None:
        duration = _number(path, "campaign.duration_s", duration, 0.0, lo_open=True)
    timeout = _number(path, "campaign.timeout_s", c.get("timeout_s", 900.0), 0.0, lo_open=True)
    logs = c.get("logs", "failed")
    if logs not in LOGS:
        raise _err(path, "campaign.logs", logs, f"expected one of {', '.join(LOGS)}")
    spec = Spec(path, name, entries, list(ctl) or [None], seeds, duration, timeout, tuple(fb), logs,
                _strings(path, "campaign.set", c.get("set", [])), _strings(path, "campaign.params", c.get("params", [])))
    for i, p in enumerate(spec.params):
        n, eq, v = p.partition("=")
        if not eq or not n.strip():
            raise _err(path, f"campaign.params[{i}]", p, "expected NAME=VALUE")
    grid = dict(raw.get("grid", {}))
    exclude = grid.pop("exclude", [])
    for key, vals in _flatten(grid).items():
        _check_key(path, "grid", key, vals)
        if not isinstance(vals, list) or not vals:
            raise _err(path, f"grid.{key}", vals, "expected a list of values")
        if len(set(map(repr, vals))) != len(vals):
            raise _err(path, f"grid.{key}", vals, "a value is listed twice")
        spec.grid[key] = tuple(vals)
    if not isinstance(exclude, list) or not all(isinstance(e, dict) for e in exclude):
        raise _err(path, "grid.exclude", exclude, "expected a list of tables {KEY = value or [values]}")
    for i, e in enumerate(exclude):
        rule = {}
        for key, v in _flatten(e).items():
            if key not in spec.grid:
                raise _err(path, f"grid.exclude[{i}].{key}", v, "not a key of the grid")
            rule[key] = tuple(v) if isinstance(v, list) else (v,)
        spec.exclude.append(rule)
    mc = raw.get("monte_carlo")
    if mc is not None:
        for k, v in mc.items():
            if k not in ("draws", "seed", "vary"):
                raise _err(path, f"monte_carlo.{k}", v, "unknown key (known: draws, seed, vary)")
        spec.draws = int(_number(path, "monte_carlo.draws", mc.get("draws"), 1, whole=True))
        spec.draw_seed = int(_number(path, "monte_carlo.seed", mc.get("seed", 0), 0, whole=True))
        vary = mc.get("vary")
        if not isinstance(vary, dict) or not vary:
            raise _err(path, "monte_carlo.vary", vary, "expected a table of KEY = {uniform|normal|choice = ...}")
        for key, d in _flatten(vary, leaf=_is_distribution).items():
            _check_key(path, "monte_carlo.vary", key, d)
            if key in spec.grid:
                raise _err(path, f"monte_carlo.vary.{key}", d, "also a key of the grid")
            spec.vary[key] = _distribution(path, f"monte_carlo.vary.{key}", d)
    return spec


def load(path: str) -> Spec:
    """Read and check a spec file; ``CampaignError`` on a problem."""
    return parse(read_toml(path, CampaignError), path)
