"""The cost of MAVLink 2 signing on the companion's flight-controller link, per frame.

    .venv/bin/python bench/bench_signing.py [--n 20000] [--repeat 7]

Times, in µs per frame (the best of ``--repeat`` runs of ``--n`` calls each, so a loaded
machine's preemptions count less; CPU time of this thread):

- the companion's 400 Hz SET_ATTITUDE_TARGET as ``_control_step`` builds it: the fast packer
  unsigned, and signed (with the timestamp brought to the clock, as the companion does each
  frame); pymavlink's ``pack`` unsigned and signed (the fallback without fastcrc);
- the receiving side of one such frame: the SITL's decoder without and with the vehicle's
  verifier;
- the companion's input, one LOCAL_POSITION_NED: the hot decoder unsigned, and signed plus the
  verifier's check.

Prints a readable table and one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import time
from collections.abc import Callable

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from groundstation.companion._mavfast import decode_hot, pack_set_attitude_target
from groundstation.secure.signing import Verifier, advance, setup_signing, timestamp_now
from groundstation.sitl.codec import Decoder

KEY = random.Random(1).randbytes(32)
Q = (0.99, 0.05, -0.03, 0.1)
ZERO3 = (0.0, 0.0, 0.0)


def per_call_us(fn: Callable[[int], object], n: int, repeat: int) -> float:
    """Best of ``repeat`` runs: CPU µs per call of ``fn(i)``, i = 0..n-1."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.thread_time()
        for i in range(n):
            fn(i)
        best = min(best, (time.thread_time() - t0) / n)
    return best * 1e6


def companion(signed: bool, fast: bool) -> Callable[[int], object]:
    mav = mavlink.MAVLink(None, 1, 191)
    if signed:
        setup_signing(mav, KEY, 1)

    def step(i: int) -> object:
        if signed:
            advance(mav)
        if fast:
            data = pack_set_attitude_target(mav, i, 1, 1, 0b111, Q, ZERO3, 0.45)
        else:
            data = mav.set_attitude_target_encode(i, 1, 1, 0b111, Q, 0.0, 0.0, 0.0, 0.45).pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return data

    return step


def frames(signed: bool, n: int, make: Callable[[mavlink.MAVLink, int], object]) -> list[bytes]:
    """``n`` distinct frames (increasing timestamps when signed) from the flight controller."""
    mav = mavlink.MAVLink(None, 1, 1)
    if signed:
        setup_signing(mav, KEY, 1)
    out = []
    for i in range(n):
        out.append(make(mav, i).pack(mav))  # type: ignore[attr-defined]
        mav.seq = (mav.seq + 1) % 256
    return out


def sitl_input(signed: bool, n: int) -> Callable[[int], object]:
    data = frames(
        signed,
        n,
        lambda mav, i: mav.set_attitude_target_encode(i, 1, 1, 0b111, Q, 0, 0, 0, 0.45),
    )
    box: list[Decoder] = []

    def feed(i: int) -> object:
        if i == 0:  # a fresh verifier per run: the same frames are no replay
            box[:] = [Decoder(Verifier(KEY, timestamp_now()) if signed else None)]
        return box[0].feed(data[i])

    return feed


def companion_input(signed: bool, n: int) -> Callable[[int], object]:
    data = frames(
        signed, n, lambda mav, i: mav.local_position_ned_encode(i, 0.1, 0.2, -1.0, 0.0, 0.0, 0.0)
    )
    box: list[Verifier] = []

    def take(i: int) -> object:
        d = data[i]
        hot = decode_hot(d, signed)
        if signed:
            if i == 0:
                box[:] = [Verifier(KEY, timestamp_now())]
            if box[0].check(d) is not None:
                raise AssertionError("refused")
        assert hot is not None
        return hot

    return take


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    n, r = a.n, a.repeat
    res = {
        "sat_fast_unsigned": per_call_us(companion(False, True), n, r),
        "sat_fast_signed": per_call_us(companion(True, True), n, r),
        "sat_pymavlink_unsigned": per_call_us(companion(False, False), n, r),
        "sat_pymavlink_signed": per_call_us(companion(True, False), n, r),
        "sitl_decode_unsigned": per_call_us(sitl_input(False, n), n, r),
        "sitl_decode_verified": per_call_us(sitl_input(True, n), n, r),
        "companion_hot_unsigned": per_call_us(companion_input(False, n), n, r),
        "companion_hot_verified": per_call_us(companion_input(True, n), n, r),
    }
    rows = [
        ("SET_ATTITUDE_TARGET, fast packer", "sat_fast_unsigned", "sat_fast_signed"),
        ("SET_ATTITUDE_TARGET, pymavlink pack", "sat_pymavlink_unsigned", "sat_pymavlink_signed"),
        ("SITL: decode one SET_ATTITUDE_TARGET", "sitl_decode_unsigned", "sitl_decode_verified"),
        (
            "companion: one LOCAL_POSITION_NED in",
            "companion_hot_unsigned",
            "companion_hot_verified",
        ),
    ]
    print(f"{'µs per frame (best of ' + str(r) + ' x ' + str(n) + ', CPU)':44} unsigned  signed  +")
    for name, u, s in rows:
        print(f"{name:44} {res[u]:8.2f} {res[s]:7.2f} {res[s] - res[u]:+6.2f}")
    print(json.dumps({k: round(v, 3) for k, v in res.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
