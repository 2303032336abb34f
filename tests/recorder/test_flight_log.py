"""A fast-time evaluation's flight log as a recording: write_flight_log and evaluate --mcap."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from groundstation.cli import main
from groundstation.core.frames import quat_to_euler
from groundstation.evaluate.log import FlightLog
from groundstation.recorder import ReadReport, read_messages, write_flight_log

MISSION = """version: 1
name: tiny
team:
  leader: 1
  drones: [{id: 1}, {id: 2}, {id: 3}]
  formation:
    2: [1.0, 0.6, 0.0]
    3: [1.0, -0.6, 0.0]
  start: [-0.75, -1.0]
payload: {mass: 0.3}
plan:
  - {type: takeoff, name: takeoff, altitude: 0.6, climb_speed: 1.0, lift_speed: 0.2}
  - {type: hold, name: hover, duration: 0.2}
  - {type: land, name: land, descent_speed: 1.0, lift_speed: 0.2}
"""


def _log(T: int = 50, n: int = 2, p: int = 1, seed: int = 3) -> FlightLog:
    rng = np.random.default_rng(seed)

    def a(*shape: int) -> np.ndarray:
        return rng.normal(size=(T, *shape))

    euler = rng.uniform(-0.5, 0.5, size=(T, n, 3))
    return FlightLog(
        t=np.arange(T) * 0.005,
        ref_pos=a(n, 3),
        ref_vel=a(n, 3),
        pos=a(n, 3),
        est_pos=a(n, 3),
        euler=euler,
        euler_cmd=a(n, 3),
        thrust_cmd=np.abs(a(n)),
        payload_pos=a(p, 3),
        tension=np.abs(a(n)),
        force_dist_est=a(n, 3),
        force_dist_true=a(n, 3),
        torque_dist_est=a(n, 3),
        wind_speed=np.abs(a(n)),
        drone_ids=[4, 7][:n],
    )


def test_every_array_of_the_log_is_recorded(tmp_path: Path) -> None:
    log = _log()
    path = tmp_path / "ev.mcap"
    n = write_flight_log(path, log, start_ns=5_000, mission_name="m.yaml", mission_text="x: 1\n")
    rep = ReadReport()
    by: dict[str, list] = {}
    for m in read_messages(path, rep):
        by.setdefault(m.topic, []).append(m)
    assert rep.complete and rep.messages == n == 1 + 50 * (2 * 5 + 1) + 3
    assert rep.metadata["groundstation"]["mission"] == "m.yaml"
    assert len(by["/scene"]) == 3  # 10 Hz over 0.245 s
    for j, i in enumerate(log.drone_ids):
        poses = [m.json()["pose"] for m in by[f"/drone/{i}/pose_in"]]
        assert [m.log_time_ns for m in by[f"/drone/{i}/pose_in"]] == [
            5_000 + round(t * 1e9) for t in log.t
        ]
        pos = np.array([[p["position"][k] for k in "xyz"] for p in poses])
        np.testing.assert_allclose(pos, log.pos[:, j], rtol=1e-8, atol=1e-12)
        q = np.array([[p["orientation"][k] for k in "wxyz"] for p in poses])
        np.testing.assert_allclose(quat_to_euler(q), log.euler[:, j], atol=1e-7)
        tel = [m.json() for m in by[f"/drone/{i}/telemetry"]]
        np.testing.assert_allclose([t["pos"] for t in tel], log.est_pos[:, j], rtol=1e-8)
        np.testing.assert_allclose([t["thrust"] for t in tel], log.thrust_cmd[:, j], rtol=1e-8)
        sp = [m.json() for m in by[f"/drone/{i}/setpoint"]]
        np.testing.assert_allclose([s["vel"] for s in sp], log.ref_vel[:, j], rtol=1e-8)
        obs = [m.json() for m in by[f"/drone/{i}/observer"]]
        np.testing.assert_allclose([o["torque"] for o in obs], log.torque_dist_est[:, j], rtol=1e-8)
        sim = [m.json() for m in by[f"/drone/{i}/sim"]]
        np.testing.assert_allclose([s["tension"] for s in sim], log.tension[:, j], rtol=1e-8)
        np.testing.assert_allclose(
            [s["force_dist_true"] for s in sim], log.force_dist_true[:, j], rtol=1e-8
        )
    pay = [m.json()["pose"]["position"] for m in by["/payload/pose_in"]]
    np.testing.assert_allclose([[p[k] for k in "xyz"] for p in pay], log.payload_pos[:, 0])
    assert by["/mission"][0].json()["sha256"] == hashlib.sha256(b"x: 1\n").hexdigest()


def test_the_same_log_gives_the_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_flight_log(a, _log(seed=1))
    write_flight_log(b, _log(seed=1))
    assert a.read_bytes() == b.read_bytes()
    write_flight_log(b, _log(seed=2))
    assert a.read_bytes() != b.read_bytes()


@pytest.mark.parametrize(("T", "p"), [(0, 1), (10, 0)])
def test_empty_logs_and_no_payload(tmp_path: Path, T: int, p: int) -> None:
    path = tmp_path / "e.mcap"
    n = write_flight_log(path, _log(T=T, p=p))
    topics = {m.topic for m in read_messages(path)}
    assert n == len(list(read_messages(path)))
    assert ("/payload/pose_in" in topics) is (T > 0 and p > 0)


def test_evaluate_writes_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    mission = tmp_path / "tiny.yaml"
    mission.write_text(MISSION)
    out = tmp_path / "runs" / "tiny.mcap"
    assert main(["evaluate", str(mission), "--no-progress", "--mcap", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"wrote {out}" in text
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    assert {f"/drone/{i}/{leaf}" for i in (1, 2, 3) for leaf in ("pose_in", "setpoint")} <= topics
    assert {"/payload/pose_in", "/scene", "/mission"} <= topics
    n_rows = summary.statistics.channel_message_counts[
        next(c.id for c in summary.channels.values() if c.topic == "/drone/2/pose_in")
    ]
    assert n_rows > 1000  # 200 Hz over the flight
    z = [
        m.json()["pose"]["position"]["z"]
        for m in read_messages(out)
        if m.topic == "/drone/1/pose_in"
    ]
    assert min(z) < 0.2 and max(z) > 0.5  # took off to 0.6 m and landed
    mission_msg = next(m for m in read_messages(out) if m.topic == "/mission").json()
    assert mission_msg["sha256"] == hashlib.sha256(MISSION.encode()).hexdigest()
