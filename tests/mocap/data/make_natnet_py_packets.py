"""Regenerate the ``natnet_py_*`` packets with jeguzzi/natnet_py's own encoder (not ours).

Usage: ``python make_natnet_py_packets.py PATH_TO_NATNET_PY_CHECKOUT`` (MIT licence; the packets
committed here were made from commit 4a3536d). Not run by the tests: it documents how the
independent packets were made. natnet_py has no NatNet 4.1 section sizes, so it makes 3.0 and
4.0 packets (its 3.1 bytes are the same as its 3.0 ones).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, sys.argv[1])
from natnet_py import protocol as p

OUT = Path(__file__).resolve().parent


def frame() -> p.MoCapData:
    bodies = [
        p.RigidBodyData(1, (0.5, 1.25, -2.0), (0.0, 0.38268343, 0.0, 0.92387953), [], True, 0.0004),
        p.RigidBodyData(2, (-1.5, 0.75, 3.25), (0.1, 0.2, 0.3, 0.92736185), [], False, 0.0),
        p.RigidBodyData(101, (0.0, 0.1, 0.0), (0.0, 0.0, 0.0, 1.0), [], True, 0.001),
    ]
    skel = p.SkeletonData(
        7, [p.RigidBodyData(7 << 16 | 1, (1.0, 2.0, 3.0), (0, 0, 0, 1), [], True, 0.0)]
    )
    return p.MoCapData(
        frame_number=4242,
        marker_sets=[p.MarkerSetData("drone1", [(0.1, 0.2, 0.3), (0.4, 0.5, 0.6)])],
        unlabeled_markers_positions=[(9.0, 8.0, 7.0)],
        rigid_bodies=bodies,
        skeletons=[skel],
        labeled_markers=[p.LabeledMarkerData(1 << 16 | 3, (0.1, 0.2, 0.3), 0.014, 10, 0.0002)],
        force_plates=[
            p.ForcePlateData(5, [p.AnalogChannelData([1.0, 2.0]), p.AnalogChannelData([3.0])])
        ],
        devices=[p.DeviceData(6, [p.AnalogChannelData([4.0, 5.0, 6.0])])],
        suffix_data=p.FrameSuffixData(
            timecode=0x01020304,
            timecode_sub=5,
            timestamp=12.345678901234,
            stamp_camera_mid_exposure=1_000_000,
            stamp_data_received=1_000_500,
            stamp_transmit=1_001_000,
            tracked_models_changed=True,
        ),
    )


def modeldef() -> p.MoCapDescription:
    rb = p.RigidBodyDescription(
        "drone1",
        1,
        -1,
        (0.0, 0.0, 0.0),
        [p.RBMarker("m1", 0, (0.01, 0.0, 0.0)), p.RBMarker("m2", 0, (0.0, 0.02, 0.0))],
    )
    bone = p.RigidBodyDescription("hip", 1, -1, (0.0, 0.9, 0.0), [])
    return p.MoCapDescription(
        marker_sets=[p.MarkerSetDescription("drone1", ["m1", "m2"])],
        rigid_bodies=[rb, p.RigidBodyDescription("payload1", 101, -1, (0.0, 0.0, 0.0), [])],
        skeletons=[p.SkeletonDescription("walker", 7, [bone])],
        cameras=[p.CameraDescription("cam0", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))],
    )


for major, minor in ((3, 0), (4, 0)):  # 3.1 writes the same bytes as 3.0
    p.set_version(major, minor)
    (OUT / f"natnet_py_frame_v{major}{minor}.bin").write_bytes(p.pack(frame()))
    (OUT / f"natnet_py_modeldef_v{major}{minor}.bin").write_bytes(p.pack(modeldef()))
info = p.ServerInfo(
    "natnet_py",
    p.Version((1, 2, 3, 4)),
    p.Version((4, 0, 0, 0)),
    10_000_000,
    p.ConnectionInfo(1511, True, "239.255.42.99"),
)
p.set_version(4, 0)
(OUT / "natnet_py_serverinfo_v40.bin").write_bytes(p.pack(info))
