"""The companion's command parameter checks (companion.guard, issue 13): the attack's take-off
to 1e30 m, modes without position hold and odd disarm parameters are never relayed."""

from __future__ import annotations

import math

import pytest

from groundstation.bus import codec as c
from groundstation.companion.guard import ALLOWED_MODES, MAX_TAKEOFF_ALT, refusal
from groundstation.companion.supervisor import Limits

FENCE = Limits(lo=(-4.0, -4.5, -0.1), hi=(3.0, 4.5, 3.5), max_speed=1.5)
T, M, D = c.CommandCode.TAKEOFF, c.CommandCode.SET_MODE, c.CommandCode.DISARM


@pytest.mark.parametrize(
    ("cmd", "limits", "why"),
    [
        (c.Command(T, 0.5), FENCE, None),  # the station's handover height
        (c.Command(T, 3.5), FENCE, None),  # the fence's ceiling itself
        (c.Command(T, 3.6), FENCE, "takeoff_altitude"),
        (c.Command(T, 1e30), FENCE, "takeoff_altitude"),  # the attack
        (c.Command(T, math.nan), FENCE, "takeoff_altitude"),
        (c.Command(T, 0.0), FENCE, "takeoff_altitude"),
        (c.Command(T, -1.0), None, "takeoff_altitude"),
        (c.Command(T, MAX_TAKEOFF_ALT), None, None),
        (c.Command(T, MAX_TAKEOFF_ALT + 0.1), None, "takeoff_altitude"),
        (c.Command(M, 4.0), None, None),
        (c.Command(M, 9.0), None, None),
        (c.Command(M, 0.0), None, "mode"),  # STABILIZE: no position hold
        (c.Command(M, 1.0), None, "mode"),  # ACRO
        (c.Command(M, 4.5), None, "mode"),
        (c.Command(M, math.inf), None, "mode"),
        (c.Command(D), None, None),
        (c.Command(D, 0.0, c.FORCE_DISARM), None, None),  # the emergency stop
        (c.Command(D, 0.0, 1234.0), None, "disarm_param"),
        (c.Command(c.CommandCode.ARM), None, None),
        (c.Command(c.CommandCode.LAND), None, None),
    ],
)
def test_refusal(cmd: c.Command, limits: Limits | None, why: str | None) -> None:
    assert refusal(cmd, limits) == why


def test_every_allowed_mode_holds_position_or_lands() -> None:
    assert set(ALLOWED_MODES.values()) == {"GUIDED", "LOITER", "LAND", "BRAKE"}
