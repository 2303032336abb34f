"""Motion-capture ingest for the ground station.

- :mod:`~groundstation.mocap.natnet`: OptiTrack NatNet 3.x/4.x parser and encoder (pure, struct).
- :mod:`~groundstation.mocap.ingest`: :class:`~groundstation.mocap.ingest.BodySample`, the
  :class:`~groundstation.mocap.ingest.MocapSource` protocol, axis conversion (Motive Y-up → ENU),
  :class:`~groundstation.mocap.ingest.NatNetSource` (UDP) and
  :class:`~groundstation.mocap.ingest.BusPoseSource` (the bus's poses).
- :mod:`~groundstation.mocap.health`: per-body health (rate, latency, dropouts, tracking, outliers)
  with the time passed in.
"""
