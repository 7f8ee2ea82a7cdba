"""A flight's objects are freed when the flight is dropped, by reference counting alone: no
reference cycle holds them for the cycle collector, which ``gcs_tools.lockstep.fly`` holds off
while a flight flies (``gc.freeze``). A campaign's worker flies hundreds of flights in one process:
the sensors' and the wind's blocks of frames in a cycle grew it 0.5 MB a flight."""
import gc
import weakref

from gcs_tools import lockstep


def test_a_dropped_flight_is_freed_without_the_cycle_collector():
    gc.disable()
    try:
        fl = lockstep.fly("paper-appendix-robust", 0, duration_s=1.0)
        sim, ap = fl.sim, fl.autopilot
        objects = {"simulation": sim, "wind": sim.wind, "sensors": sim.sensors, "autopilot": ap, "ekf": ap.ekf,
                   "flight": fl}
        refs = {k: weakref.ref(o) for k, o in objects.items()}
        del fl, sim, ap, objects
        assert [k for k, r in refs.items() if r() is not None] == []
    finally:
        gc.enable()


def test_a_process_flying_many_flights_collects_every_so_often(monkeypatch):
    # the garbage that is in cycles (argparse's parser, a flight at a time) is collected before
    # every COLLECT_EVERY_FLIGHTS-th flight (the collector's own passes off here: only fly's count)
    def full_collections(every: int, flights: int) -> int:
        monkeypatch.setattr(lockstep, "COLLECT_EVERY_FLIGHTS", every)
        monkeypatch.setattr(lockstep, "_flights_since_collect", 0)
        gc.disable()
        try:
            before = gc.get_stats()[2]["collections"]
            for _ in range(flights):
                lockstep.fly("hover", 0, duration_s=0.05)
            return gc.get_stats()[2]["collections"] - before
        finally:
            gc.enable()

    assert full_collections(3, 7) == 2
    assert full_collections(10 ** 6, 3) == 0
