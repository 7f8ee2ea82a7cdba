"""A committed golden flight: 5 s of paper-appendix-robust, seed 0, flown by the in-process harness,
truth, the estimate flown on and the rotor commands at 10 Hz (tests/golden/). Any change in
behaviour, wanted or not, fails here and shows in review as a diff of that file.

After a change meant to alter the flight, write the file anew and commit it with the change:

    .venv/bin/python tests/closed_loop/test_golden.py --write
"""
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import harness  # noqa: E402

GOLDEN = Path(__file__).resolve().parent.parent / "golden" / "paper-appendix-robust-seed0-5s.json"
SCENARIO, SEED, DURATION_S = "paper-appendix-robust", 0, 5.0


def flight_records() -> list[dict]:
    f = harness.fly(SCENARIO, SEED, DURATION_S, record_every=25)
    return [{"t_s": r["t_s"], "mode": r["mode"], "armed": r["armed"], "truth": r["truth"], "flown": r["flown"],
             "u": r["u"]} for r in f.records]


def _close(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def test_the_golden_flight_is_flown_again():
    want = json.loads(GOLDEN.read_text())
    got = flight_records()
    assert len(got) == len(want["records"])
    for g, w in zip(got, want["records"]):
        for k in w:
            assert _close(g[k], w[k]), (f"t = {w['t_s']} s, {k}: now {g[k]}, golden {w[k]} "
                                        f"(if the change is meant: python tests/closed_loop/test_golden.py --write)")


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    GOLDEN.parent.mkdir(exist_ok=True)
    doc = {"scenario": SCENARIO, "seed": SEED, "duration_s": DURATION_S,
           "fields": {"truth": "x_m, z_m, th_rad, xd_mps, zd_mps, thd_radps (simulator)",
                      "flown": "the same, as the controller flew on them (EKF estimate)",
                      "u": "rotor commands L, R as fractions of T_max"},
           "records": flight_records()}
    GOLDEN.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {GOLDEN} ({len(doc['records'])} records)")
