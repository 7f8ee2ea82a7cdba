"""``tandem_common.children.stop``, the one teardown of child processes: a child that ignores
SIGTERM is killed after ``wait_s`` (in all, not per process), pipes are read to the end, a child
told to stop through its input gets its grace, a process group goes with its leader."""
import os
import signal
import subprocess
import sys
import time

import pytest

from tandem_common.children import stop

STUBBORN = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"


def test_sigterm_then_sigkill_within_wait_s_in_all_and_every_child_reaped():
    a = subprocess.Popen([sys.executable, "-c", STUBBORN], stdout=subprocess.PIPE, text=True)
    b = subprocess.Popen([sys.executable, "-c", STUBBORN], stdout=subprocess.PIPE, text=True)
    c = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    assert a.stdout.readline() == "up\n" and b.stdout.readline() == "up\n"
    t0 = time.monotonic()
    got = stop(a, None, b, c, wait_s=1.0, collect=True)
    took = time.monotonic() - t0
    assert 1.0 <= took < 3.0                          # one wait_s for all, not one each
    assert (a.returncode, b.returncode, c.returncode) == (-signal.SIGKILL, -signal.SIGKILL, -signal.SIGTERM)
    assert got == [("", None), (None, None), ("", None), (None, None)]
    assert stop(a, b, c) == [(None, None)] * 3       # already stopped: nothing to do, no error


def test_grace_lets_a_child_end_on_its_own_and_its_output_is_collected():
    p = subprocess.Popen(["cat"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    p.stdin.write("bye\n")
    p.stdin.close()                                   # end of input: cat ends by itself
    assert stop(p, grace_s=10, collect=True) == [("bye\n", None)] and p.returncode == 0


@pytest.mark.skipif(not hasattr(os, "killpg"), reason="process groups (POSIX)")
def test_a_process_group_goes_with_its_leader():
    p = subprocess.Popen(["sh", "-c", "sleep 60 & echo $!; wait"], stdout=subprocess.PIPE, text=True,
                         start_new_session=True)
    kid = int(p.stdout.readline())
    stop(p, wait_s=5, group=True)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        try:
            os.kill(kid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"the group's sleep {kid} outlived its leader")
