"""A campaign's runs: the spec expanded into one ``Run`` per flight (scenario x grid point x draw x
seed x controller x feedback, in that order), each with a stable id, every perturbation checked against the
scenario before anything flies."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from itertools import product

import numpy as np

from .spec import CHANGE_KEY, CampaignError, Distribution, Spec


@dataclass(frozen=True)
class Run:
    """One flight: ``sets`` are ``tandem fly --set`` overrides (the duration's last), ``params``
    autopilot parameters; ``values`` the perturbation (key, value) pairs, ``condition`` the ones
    the report groups by (the grid's; a Monte Carlo draw is a sample of its condition); ``feedback``
    what the controller flies on (``estimate``: the EKF's, ``truth``: the simulator's state)."""
    scenario: str
    label: str
    controller: str | None
    seed: int
    sets: tuple[str, ...] = ()
    params: tuple[str, ...] = ()
    skip_s: float = 0.0
    timeout_s: float = 900.0
    values: tuple[tuple[str, object], ...] = ()
    condition: tuple[tuple[str, object], ...] = ()
    draw: int | None = None
    feedback: str = "estimate"

    @property
    def run_id(self) -> str:
        """The same flight, the same id (what ``--resume`` keys on): a hash of what is flown (the
        feedback only when it is not the default ``estimate``: the ids of such runs are unchanged)."""
        what = [self.label, self.controller, self.seed, list(self.sets), list(self.params), self.skip_s, self.draw]
        what = json.dumps(what + ([self.feedback] if self.feedback != "estimate" else []))
        return hashlib.sha1(what.encode()).hexdigest()[:12]

    @property
    def condition_text(self) -> str:
        return ", ".join(f"{k}={v!r}" for k, v in self.condition) or "-"


def draw_values(vary: dict[str, Distribution], seed: int, i: int) -> dict[str, object]:
    """Draw ``i`` of a Monte Carlo campaign: its own generator (seeded by ``seed`` and ``i``), so
    draw ``i`` is the same whatever the number of draws."""
    rng = np.random.default_rng([seed, i])
    out = {}
    for key, d in vary.items():
        if d.kind == "uniform":
            v = float(rng.uniform(*d.args))
        elif d.kind == "normal":
            v = float(rng.normal(*d.args))
        else:
            v = d.args[int(rng.integers(len(d.args)))]
        if d.clip is not None:
            v = float(min(max(v, d.clip[0]), d.clip[1]))
        out[key] = v
    return out


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def overrides(values: dict[str, object], changes: list) -> list[str]:
    """``--set`` texts of a perturbation; ``plant_change[N].KEY`` keys rewrite the scenario's list
    of plant changes (``changes``) into one ``plant_change=[...]`` override."""
    out, new = [], None
    for key, v in values.items():
        m = CHANGE_KEY.match(key)
        if m is None:
            out.append(f"{key}={_toml(v)}")
            continue
        if new is None:
            new = [dict(c) for c in changes]
        i = int(m.group(1))
        if i >= len(new):
            raise IndexError(i)
        new[i][m.group(2)] = v
    if new is not None:
        out.append(f"plant_change={_toml(new)}")
    return out


class _Checker:
    """Loads each scenario with the spec's overrides once, and checks perturbations against it."""

    def __init__(self, spec: Spec):
        self.spec = spec
        self.changes: dict[str, list] = {}
        self.seen: set = set()

    def base(self, entry) -> list:
        from simulator import scenario as scn
        from tandem_common import scenario as fmt
        if entry.name not in self.changes:
            where = f"{self.spec.path}: key 'campaign.scenarios' = {entry.label!r}"
            try:
                sc = scn.load(entry.name, list(self.spec.sets))
                from ..scenario_plan import from_scenario
                from_scenario(sc, list(self.spec.params))
            except ValueError as e:
                raise CampaignError(f"{where}: {e}") from None
            _, raw = fmt.read(entry.name, list(self.spec.sets))
            self.changes[entry.name] = list(raw.get("plant_change", []))
        return self.changes[entry.name]

    def check(self, entry, where: str, values: dict) -> list[str]:
        from simulator import scenario as scn
        changes = self.base(entry)
        for key, v in values.items():
            m = CHANGE_KEY.match(key)
            if m and int(m.group(1)) >= len(changes):
                raise CampaignError(f"{self.spec.path}: key '{where}.{key}' = {v!r}: {entry.label} has "
                                    f"{len(changes)} plant change(s)")
        sets = overrides(values, changes)
        for key, v in values.items():          # each value alone, so that the error names it
            one = overrides({key: v}, changes)
            memo = (entry.name, tuple(one))
            if memo in self.seen:
                continue
            try:
                scn.load(entry.name, list(self.spec.sets) + one)
            except ValueError as e:
                text = str(e)          # "FILE: key 'KEY' = VALUE: why" or "--set '...': why"
                for lead in (f"key '{one[-1].split('=', 1)[0]}' = ", f"--set {one[-1]!r}: "):
                    if lead in text:
                        text = text.split(lead, 1)[1]
                        text = text.split(": ", 1)[1] if lead.startswith("key") and ": " in text else text
                        break
                why = getattr(e, "why", None) or text
                raise CampaignError(f"{self.spec.path}: key '{where}.{key}' = {v!r}: {why} (in {entry.label})") from None
            self.seen.add(memo)
        return sets


def expand(spec: Spec) -> list[Run]:
    """Every run of the spec, checked (``CampaignError`` naming the spec's key and value)."""
    keys = list(spec.grid)
    points = [dict(zip(keys, p)) for p in product(*(spec.grid[k] for k in keys))] if keys else [{}]
    points = [p for p in points if not any(all(p[k] in vs for k, vs in rule.items()) for rule in spec.exclude)]
    if not points:
        raise CampaignError(f"{spec.path}: key 'grid.exclude' = ...: excludes every grid point")
    draws = [(i, draw_values(spec.vary, spec.draw_seed, i)) for i in range(spec.draws)] if spec.draws else [(None, {})]
    n = (sum(len(e.controllers or spec.controllers) for e in spec.scenarios) * len(points) * len(draws)
         * len(spec.seeds) * len(spec.feedback))
    from .spec import MAX_RUNS
    if n > MAX_RUNS:
        raise CampaignError(f"{spec.path}: {n} runs, more than {MAX_RUNS}: a smaller grid or fewer draws")
    checker = _Checker(spec)
    tail = (f"scenario.duration_s={spec.duration_s!r}",) if spec.duration_s is not None else ()
    runs = []
    for entry in spec.scenarios:
        checker.base(entry)
        for point in points:
            checker.check(entry, "grid", point)
            for i, d in draws:
                if d:
                    checker.check(entry, "monte_carlo.vary", d)
                vals = {**point, **d}
                sets = tuple(overrides(vals, checker.changes[entry.name]))
                for seed in spec.seeds:
                    for c in entry.controllers or spec.controllers:
                        for fb in spec.feedback:
                            runs.append(Run(entry.name, entry.label, c, seed, spec.sets + sets + tail, spec.params,
                                            entry.skip_s, spec.timeout_s, tuple(vals.items()), tuple(point.items()),
                                            i, fb))
    assert len({r.run_id for r in runs}) == len(runs)
    return runs
