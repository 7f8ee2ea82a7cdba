"""The autopilot's rule over simulator frame times (autopilot/link/frameclock.py)."""
from autopilot.link.frameclock import JUMP, RESENT, RESYNC, RUN, STALE, FrameClock

STEP = 4000   # 250 Hz


def _run(clock, times):
    return [clock.classify(t) for t in times]


def test_the_next_frame_runs_a_resent_one_is_answered_again_an_older_one_is_stale():
    c = FrameClock()
    assert _run(c, [0, STEP, STEP, 0, 2 * STEP]) == [RUN, RUN, RESENT, STALE, RUN]
    assert c.last_us == 2 * STEP


def test_one_frame_far_ahead_is_rejected_and_the_clock_stays():
    c = FrameClock()
    t = [k * STEP for k in range(10)]
    kinds = _run(c, t[:5] + [10**9] + t[5:])
    assert kinds == [RUN] * 5 + [JUMP] + [RUN] * 5
    assert c.last_us == t[-1]


def test_a_bad_frame_resent_does_not_count_towards_following_it():
    c = FrameClock()
    _run(c, [0, STEP])
    assert _run(c, [10**9] * 10) == [JUMP] * 10
    assert c.last_us == STEP


def test_five_frames_in_a_row_past_a_gap_are_followed():
    c = FrameClock()
    _run(c, [0, STEP])
    gap = 1_500_000
    kinds = _run(c, [STEP + gap + k * STEP for k in range(7)])
    assert kinds == [JUMP] * 4 + [RESYNC, RUN, RUN]
    assert c.gap_us == gap + 4 * STEP
    assert c.last_us == STEP + gap + 6 * STEP


def test_frames_far_ahead_that_do_not_follow_each_other_never_resync():
    c = FrameClock()
    _run(c, [0, STEP])
    far = [10**9, 2 * 10**9, 3 * 10**9, 4 * 10**9, 5 * 10**9, 6 * 10**9]   # each > 1 s after the one before
    assert _run(c, far) == [JUMP] * 6
    assert _run(c, [2 * STEP]) == [RUN]           # the simulator's real next frame still runs


def test_a_run_broken_by_a_normal_frame_starts_again():
    c = FrameClock()
    _run(c, [0])
    gap = 2_000_000
    assert _run(c, [gap, gap + STEP, gap + 2 * STEP]) == [JUMP] * 3
    assert _run(c, [STEP]) == [RUN]
    assert _run(c, [STEP + gap + k * STEP for k in range(5)]) == [JUMP] * 4 + [RESYNC]
