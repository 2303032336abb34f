"""Bus authentication and access control (issue 13): a CA, per-role credentials, Zenoh configs.

``groundstation secure init DIR`` (:func:`init`) writes, for one team, a certificate authority and
a certificate per role (or, ``auth="usrpwd"``, a password per role and the station's dictionary)
and one Zenoh config per role: mutual TLS on ``tls/HOST:PORT`` (the station listens, every other
role connects to it and nothing else), multicast and gossip scouting off, shared memory off, and
``access_control`` rules by certificate common name (or user name) with default deny
(:mod:`groundstation.secure.acl` states the contract). Each process takes its role's file as
``--bus``; :meth:`Layout.config` says where it is, and
:meth:`groundstation.bus.session.BusConfig.from_file` opens it.
"""

from __future__ import annotations

from groundstation.secure.layout import (
    AUTHS,
    OPERATORS,
    SITL,
    STATION,
    Layout,
    SecureError,
    add_drones,
    companion_role,
    init,
    open_layout,
    role_config,
    rotate,
)

__all__ = [
    "AUTHS",
    "OPERATORS",
    "SITL",
    "STATION",
    "Layout",
    "SecureError",
    "add_drones",
    "companion_role",
    "init",
    "open_layout",
    "role_config",
    "rotate",
]
