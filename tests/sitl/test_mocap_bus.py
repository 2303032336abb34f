"""The SITL publishes the world's mocap poses on Zenoh (default, non --mocap-direct mode)."""

from __future__ import annotations

import os
import threading
import time

import numpy as np

from groundstation.bus import codec as c
from groundstation.bus import keys
from groundstation.bus.session import hub_config, member_config, open_session
from groundstation.sitl.build import build_sim
from groundstation.sitl.publish import MocapPublisher, decode_truth, truth_key
from tests.sitl.conftest import SitlThread

MISSION = "mission_files/paper_exp1_dynamic_formation.yaml"
BUS_PORT = 23000 + (os.getpid() % 500) * 2


def test_mocap_poses_on_the_bus_at_mocap_rate_and_within_noise():
    sim = build_sim(MISSION, mocap_direct=False)
    hub = open_session(hub_config(BUS_PORT))
    got: dict[str, list[tuple[int, c.Header, c.Pose]]] = {}
    truth: list = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        h, body = c.decode(sample.payload.to_bytes())
        with lock:
            got.setdefault(str(sample.key_expr), []).append((time.time_ns(), h, body))

    subs = [
        hub.declare_subscriber("gs/t1/drone/*/pose", on_sample),
        hub.declare_subscriber("gs/t1/payload/*/pose", on_sample),
        hub.declare_subscriber(
            truth_key("t1"), lambda s: truth.append(decode_truth(s.payload.to_bytes()))
        ),
    ]
    pub = MocapPublisher(sim, member_config(BUS_PORT), team="t1", truth_hz=20.0)
    sitl = SitlThread(sim).start()
    try:
        t_end = time.monotonic() + 15.0  # Zenoh connects (retries until the hub is up)
        while time.monotonic() < t_end:
            with lock:
                if len(got) == 4:
                    break
            time.sleep(0.05)
        time.sleep(0.2)
        with lock:
            got.clear()
        t0, s0 = time.monotonic(), sitl.call(lambda: sim.t)
        time.sleep(2.0)
        with lock:
            window = {k: list(v) for k, v in got.items()}
        dt, dt_sim = time.monotonic() - t0, sitl.call(lambda: sim.t) - s0
        true_pos = np.asarray(sitl.call(lambda: sim.model.pos()))
        sitl.call(lambda: sim.model.mocap_dropout.__setitem__(1, True))
        time.sleep(0.5)
        with lock:
            got.clear()
        time.sleep(1.0)
        with lock:
            after = {k: len(v) for k, v in got.items()}
    finally:
        sitl.stop()
        pub.close()
        for s in subs:
            s.undeclare()
        hub.close()

    rate_hz = sim.model.sensors.mocap.config.rate_hz
    latency = sim.model.sensors.mocap.config.latency
    # the mocap's rate in the simulation's time (a SITL starved of CPU runs slower than the wall
    # clock, and says so in its overrun count; at 4 busy processes on 2 cores it ran at 0.77x)
    assert dt_sim > 0.4 * dt, (dt_sim, dt)
    for i in (1, 2, 3):
        rx = window.get(keys.pose_key("t1", i), [])
        rate = len(rx) / dt_sim
        assert 0.85 * rate_hz < rate < 1.1 * rate_hz, (i, rate, dt_sim, dt)
        seqs = [h.seq for _, h, _ in rx]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        assert all(h.src == i for _, h, _ in rx)
        pos = np.array([p.pos for _, _, p in rx])
        err = np.abs(pos - true_pos[i - 1])  # drones rest on the floor: truth is constant
        assert err.max() < 6 * 0.0005 + 1e-4, (i, err.max())  # σ = 0.5 mm, float32
        q = np.array([p.quat for _, _, p in rx])
        assert np.all(np.abs(np.linalg.norm(q, axis=1) - 1) < 1e-3)
        assert np.all(q[:, 0] > 0.99)  # level, yaw 0
        # stamps are the measurement instants: delivery minus the sensor latency (and bus delay)
        age = np.array([(t_rx - h.stamp_ns) * 1e-9 for t_rx, h, _ in rx])
        assert latency - 0.002 < np.median(age) < latency + 0.03, np.median(age)
    pay = window.get(keys.payload_pose_key("t1", 1), [])
    assert len(pay) / dt_sim > 0.85 * rate_hz
    assert truth and len(truth[-1].rows) == 3
    row = truth[-1].rows[0]
    assert np.allclose(row.pos, true_pos[0], atol=1e-3)
    # resting on the floor: gravity balanced by the floor's reaction, disturbance ~ 0 or −m g e3
    assert np.isfinite(row.dforce).all()
    # mocap loses drone 2: its poses stop, the others continue
    assert after.get(keys.pose_key("t1", 2), 0) == 0
    assert after.get(keys.pose_key("t1", 1), 0) > 0.3 * rate_hz  # the others go on (wall clock)
