"""``tandem campaign``: many flights over scenarios, controllers, seeds and plant perturbations,
on Dask distributed (a ``LocalCluster`` here, or an existing cluster), with a results table and a
report.

- ``spec``: the TOML spec and its checks (``CampaignError``: one line naming file, key and value);
- ``runs``: the spec expanded into ``Run``s (grid and seeded Monte Carlo draws), each with a stable id;
- ``execute``: one run, one flight (two-process SITL or in-process lockstep), one row;
- ``driver``: the runs on Dask (or one after another), rows appended as they end, ``--resume``;
- ``report``: Parquet and CSV table, Markdown aggregate and figure.
"""
from __future__ import annotations

from .runs import Run, expand
from .spec import CampaignError, Spec, load

__all__ = ["CampaignError", "Run", "Spec", "expand", "load", "campaign"]


def campaign(spec_path: str, out: str | None = None, workers: int = 2, scheduler: str | None = None,
             resume: bool = False, in_process: bool = False, stream=None, memory_samples: int = 0):
    """Load, expand and fly a spec; write the results. Returns (Outcome, files)."""
    import shutil
    from pathlib import Path

    from . import driver, report
    spec = load(spec_path)
    runs = expand(spec)
    d = Path(out or Path("runs") / f"campaign-{spec.name}")
    outcome = driver.run(runs, str(d), workers, scheduler, in_process, spec.logs, resume, stream=stream,
                         memory_samples=memory_samples)
    if not (d / "spec.toml").exists():
        shutil.copyfile(spec_path, d / "spec.toml")
    how = (f"Spec `{Path(spec_path).name}`; {'in-process' if in_process else 'two-process SITL'} flights on "
           f"{outcome.workers} Dask worker(s){' at ' + scheduler if scheduler else ''}; {outcome.flown} flown in "
           f"{outcome.wall_s:.0f} s" + (f", {outcome.resumed} resumed" if outcome.resumed else "") + ".")
    files = report.write(spec.name, outcome.rows, d, how) if outcome.rows else {}
    return outcome, files, runs, d
