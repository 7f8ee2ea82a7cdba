"""Which of the simulator's frames the autopilot runs: a pure rule over frame times, no socket.

- the next frame (later than the last one run, by at most ``MAX_FRAME_STEP_US``): run it;
- the same time again (the simulator resent it, no reply reached it): answer it again, not re-run;
- an older one: stale, ignored;
- one more than ``MAX_FRAME_STEP_US`` ahead: rejected, not adopted (adopting one frame stamped
  1,000 s ahead made every later frame stale, and control stopped);
- but ``RESYNC_FRAMES`` such frames in a row, each the next of the one before, are the
  simulator's own time that moved on while the autopilot was not reading (a real-time simulator
  goes on while a starved autopilot's socket buffer overflows): the clock follows them, and says
  so, rather than refusing every later frame for ever.
"""
from __future__ import annotations

MAX_FRAME_STEP_US = 1_000_000   # a frame further ahead of the last one than this is not the simulator's next
RESYNC_FRAMES = 5               # this many consecutive frames past such a gap: the simulator's time moved on

RUN, RESENT, STALE, JUMP, RESYNC = "run", "resent", "stale", "jump", "resync"


class FrameClock:
    def __init__(self, max_step_us: int = MAX_FRAME_STEP_US, resync_frames: int = RESYNC_FRAMES):
        self.max_step_us = max_step_us
        self.resync_frames = resync_frames
        self.last_us = -1          # the last frame run
        self._run = 0              # consecutive frames past a gap, each the next of the one before
        self._run_last_us = -1
        self.gap_us = 0            # for RESYNC: how far the clock moved on from the last frame run

    def classify(self, t_us: int) -> str:
        """What to do with a frame stamped ``t_us``; RUN and RESYNC make it the last frame run."""
        last = self.last_us
        if t_us == last:
            return RESENT
        if t_us < last:
            return STALE
        if last >= 0 and t_us - last > self.max_step_us:
            if t_us == self._run_last_us:              # a rejected frame resent: neither counts
                return JUMP
            if self._run and 0 < t_us - self._run_last_us <= self.max_step_us:
                self._run += 1
            else:
                self._run = 1
            self._run_last_us = t_us
            if self._run < self.resync_frames:
                return JUMP
            self.gap_us = t_us - last
            self._adopt(t_us)
            return RESYNC
        self._adopt(t_us)
        return RUN

    def _adopt(self, t_us: int) -> None:
        self.last_us = t_us
        self._run = 0
        self._run_last_us = -1
