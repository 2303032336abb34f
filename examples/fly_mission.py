"""Fly a mission through the station and reshape the formation in flight, with the planner's checks.

Against the simulated stack (``groundstation sim MISSION``) or the lab: only ``--endpoint`` changes.

1. upload the mission (optional), run preflight until it passes;
2. take off (the team holds at the plan's hover once the payload is up);
3. ask for a **wider** formation: the station's planner predicts the payload rises; apply it and
   compare the payload's measured position (mocap) with the prediction;
4. ask for a **side swap** (the followers trade places): the planner refuses it (the drones would
   pass closer than the separation limit) and nothing flies;
5. land, and print (or write with ``--json``) what happened.

    python examples/fly_mission.py --endpoint tcp/127.0.0.1:7447 --team team1
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from groundstation.client import ApiError, connect_sync

WIDEN = {2: (1.65, 0.95, 0.0), 3: (1.65, -0.95, 0.0)}
SWAP = {2: (1.0, -0.6, 0.0), 3: (1.0, 0.6, 0.0)}


def say(msg: str) -> None:
    print(f"[fly_mission {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def payload_position(gs, seconds: float) -> np.ndarray | None:
    """Mean mocap position of the payload over ``seconds`` (None if it is not tracked)."""
    got = []
    end = time.monotonic() + seconds
    with gs.poses() as sub:
        while time.monotonic() < end:
            try:
                frame = sub.get(timeout=max(end - time.monotonic(), 0.05))
            except TimeoutError:
                break
            if frame.payload is not None and frame.payload.valid:
                got.append(frame.payload.pos)
    return np.mean(got, axis=0) if got else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the station's Zenoh endpoint")
    p.add_argument("--team", default="team1")
    p.add_argument("--mission", default=None, help="mission file to upload first")
    p.add_argument("--blend", type=float, default=5.0, help="s, formation blend")
    p.add_argument("--preflight-timeout", type=float, default=60.0)
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)
    out: dict = {}
    with connect_sync(args.endpoint, args.team, timeout=10.0) as gs:
        if args.mission:
            info = gs.upload_mission(args.mission)
            say(f"mission {info.name} uploaded (sha256 {info.sha256[:12]})")
        end = time.monotonic() + args.preflight_timeout
        while not (rep := gs.preflight()).ok:
            if time.monotonic() > end:
                say("preflight never passed:")
                for it in rep.failures():
                    say(f"  drone {it.drone} {it.name}: {it.detail}")
                return 1
            time.sleep(1.0)
        say(f"preflight passed, {len(rep.warnings())} warnings")
        gs.takeoff()
        st = gs.wait_for_state("PAUSED", timeout=120)
        say(f"{st.state.value}: {st.cause}")
        # waits in the station's time, not the wall clock's: a simulation may run slower
        gs.wait_until(lambda s: s.t >= st.t + 2.0, timeout=60, what="2 s of hover")
        before = payload_position(gs, 1.0)

        dec = gs.request_formation(WIDEN, blend=args.blend)
        say(
            f"widen: accepted={dec.accepted}, payload predicted at {dec.payload_pos}, "
            f"lift {dec.payload_lift:+.3f} m, min separation {dec.min_separation:.2f} m, "
            f"peak thrust {dec.peak_thrust_fraction:.0%}, checked in {dec.elapsed_ms:.1f} ms"
        )
        if not dec.accepted:
            say("refused: " + "; ".join(dec.reasons))
            gs.land()
            return 1
        applied = gs.apply_formation(dec)
        gs.wait_until(  # the blend, then 4 s for the payload to settle
            lambda s: s.t >= applied.t_end + 4.0, timeout=120, what="the widening flown"
        )
        after = payload_position(gs, 1.5)
        out["widen"] = {
            "accepted": dec.accepted,
            "applied": applied.applied,
            "predicted": list(applied.payload_pos or ()),
            "lift_predicted": applied.payload_lift,
            "before": None if before is None else before.tolist(),
            "after": None if after is None else after.tolist(),
        }
        if after is not None:
            err = np.asarray(after) - np.asarray(applied.payload_pos)
            out["widen"]["error"] = err.tolist()
            say(
                f"payload measured at {np.round(after, 3).tolist()}, "
                f"{100 * np.linalg.norm(err):.1f} cm from the prediction"
            )

        swap = gs.request_formation(SWAP, blend=args.blend, apply=True)
        out["swap"] = {"accepted": swap.accepted, "applied": swap.applied, "reasons": swap.reasons}
        say(f"side swap: accepted={swap.accepted}: {'; '.join(swap.reasons)}")
        try:
            gs.apply_formation(swap.id)
            say("side swap applied?! (it should have been refused)")
        except ApiError as e:
            say(f"applying the swap refused as it should: {e.info.message}")

        gs.land()
        st = gs.wait_for_state("LANDED", timeout=120)
        say(f"{st.state.value}: {st.cause}")
        drones = gs.drones().drones
        out["acks"] = {d.id: d.acks for d in drones}
        out["retries"] = {d.id: d.retries for d in drones}
        out["state"] = st.state.value
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
