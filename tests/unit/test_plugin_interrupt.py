"""The plugin's Ctrl-C: a KeyboardInterrupt that Python drops (raised while a finaliser runs) is
raised again by the next wait, so an interrupted test never goes on flying (a CI run once saw a
Ctrl-C'd user test still flying 120 s later)."""
import gc
import signal

import pytest

from gcs_tools import pytest_plugin as P


class _DropsIt:
    def __del__(self):
        P._interrupt(signal.SIGINT, None)       # the signal arrives while a finaliser runs


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_dropped_in_a_finaliser_is_raised_by_the_next_wait():
    P._SIGNALLED.clear()
    d = _DropsIt()
    del d                                        # Python prints "Exception ignored" and goes on
    gc.collect()
    with pytest.raises(KeyboardInterrupt, match="signal 2"):
        P._raise_signalled()
    P._raise_signalled()                         # raised once: nothing left


class _Config:
    def addinivalue_line(self, name, line):
        pass


def test_the_handlers_go_in_where_pythons_own_are_and_an_ignored_ctrl_c_stays_ignored():
    old = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        P.pytest_configure(_Config())
        assert signal.getsignal(signal.SIGINT) is P._interrupt and signal.getsignal(signal.SIGTERM) is P._interrupt
        signal.signal(signal.SIGINT, signal.SIG_IGN)        # nohup, a background job, an xdist worker
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        P.pytest_configure(_Config())
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is P._interrupt
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
    P._SIGNALLED.clear()
    with pytest.raises(KeyboardInterrupt):
        P._interrupt(signal.SIGTERM, None)
    assert P._SIGNALLED == [signal.SIGTERM]
    P.pytest_keyboard_interrupt(None)            # pytest caught it: the session ends, nothing left
    P._raise_signalled()
