"""The companion's closing line: what it refused and why is there for a reader of its log."""

from __future__ import annotations

from groundstation.bus import codec as c
from groundstation.bus.session import member_config
from groundstation.companion.process import Companion, CompanionConfig


def test_summary_names_refused_inputs_by_reason() -> None:
    comp = Companion(CompanionConfig(drone_id=2, fc_port=1, team="t", bus=member_config(2)))
    comp._on_pose("gs/t/drone/2/pose", b"\x00garbage")
    old = c.encode(c.Setpoint((0.0, 0.0, 1.0), t=0.0), src=0, seq=1, stamp_ns=1)  # 1970: stale
    comp._on_setpoint("gs/t/drone/2/setpoint", old)
    line = comp.summary()
    assert line.startswith("companion 2 stopped: poses 0 in (1 malformed:"), line
    assert "setpoints 0 in (1 stale)" in line, line
    assert "0 attitude targets" in line, line


def test_a_pose_older_than_max_pose_age_is_not_forwarded() -> None:
    """In real time a pose that arrives older than ``max_pose_age`` (wall clock − its stamp) is
    dropped before the decimator: the flight controller would fuse it as VISO_DELAY_MS old."""
    import time

    comp = Companion(CompanionConfig(drone_id=2, fc_port=1, team="t", bus=member_config(2)))
    sent: list = []
    comp._send_mav = sent.append  # type: ignore[method-assign]
    q = (1.0, 0.0, 0.0, 0.0)
    old = c.encode_pose((0.0, 0.0, 1.0), q, src=0, seq=1, stamp_ns=time.time_ns() - 100_000_000)
    comp._on_pose("gs/t/drone/2/pose", old)
    assert comp.counters.poses_stale == 1 and not sent
    fresh = c.encode_pose((0.0, 0.0, 1.0), q, src=0, seq=2, stamp_ns=time.time_ns())
    comp._on_pose("gs/t/drone/2/pose", fresh)
    assert comp.counters.poses_stale == 1 and len(sent) == 1
    assert "1 too old" in comp.summary()
