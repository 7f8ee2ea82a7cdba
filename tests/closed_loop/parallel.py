"""Independent flights of one test flown side by side, one process each (the suite itself runs
one test at a time, so a second core would otherwise sit idle while a test flies). A flight is
deterministic, so where it is flown changes nothing; the function given must be importable by name
(a module-level function of a test module or of the project), its arguments and result picklable."""
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor


def workers() -> int:
    """As many as the cores this process may use, at most two (the flights of one test)."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:                 # not Linux
        n = os.cpu_count() or 1
    return max(1, min(2, n))


def pool(n: int | None = None) -> ProcessPoolExecutor:
    """A pool of ``n`` (default ``workers()``) fresh processes ("spawn": nothing of the test's
    process, its sockets or threads, is inherited)."""
    return ProcessPoolExecutor(max_workers=n or workers(), mp_context=multiprocessing.get_context("spawn"))
