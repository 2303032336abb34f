"""Command parameters the companion refuses to relay to its flight controller (issue 13).

The bus's access control decides who may command a drone; this decides what a command may ask,
so that a forged or corrupted one (a take-off to 1e30 m, a mode that turns the autopilot's
protections off) never reaches the autopilot. Pure: the command and the mission's limits in.
"""

from __future__ import annotations

import math

from groundstation.bus import codec as c
from groundstation.companion.supervisor import Limits

ALLOWED_MODES = {4: "GUIDED", 5: "LOITER", 9: "LAND", 17: "BRAKE"}
"""ArduPilot Copter modes a station may ask for: the companion's own (GUIDED) and ways down or to
a stop. Not STABILIZE, ACRO, ALT_HOLD or any mode without position hold."""
MAX_TAKEOFF_ALT = 10.0
"""m above home when no mission limits are known."""


def refusal(cmd: c.Command, limits: Limits | None) -> str | None:
    """Why ``cmd`` must not be relayed (a short reason, counted), or None."""
    code = cmd.code
    if code is c.CommandCode.TAKEOFF:
        alt = cmd.p1
        ceiling = limits.hi[2] if limits is not None else MAX_TAKEOFF_ALT
        if not math.isfinite(alt) or not 0.0 < alt <= ceiling:
            return "takeoff_altitude"
    elif code is c.CommandCode.SET_MODE:
        if not math.isfinite(cmd.p1) or cmd.p1 != int(cmd.p1) or int(cmd.p1) not in ALLOWED_MODES:
            return "mode"
    elif code is c.CommandCode.DISARM and cmd.p2 not in (0.0, c.FORCE_DISARM):
        return "disarm_param"
    return None
