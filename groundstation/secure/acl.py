"""Zenoh ``access_control`` sections for each role of the bus (default deny).

Zenoh enforces access control in the node whose config holds it, on each of that node's links to
another node, per message kind (``put``, ``declare_subscriber``, ``query``, ``reply``,
``declare_queryable``, ...) and direction (``ingress``: arriving from the remote, ``egress``: sent
to it). The remote is identified by the common name of its TLS certificate
(``cert_common_names``, mutual TLS) or by its ``usrpwd`` user name (``usernames``). A message is
allowed when an ``allow`` rule's key expression *includes* its key expression and no ``deny`` rule
does; anything else is dropped (``default_permission: "deny"``). Declarations count: a
subscription that is not allowed to reach a publisher's node is never told about, so nothing is
routed to it; a wildcard subscription passes only a rule that includes the whole wildcard.

Every process of the star topology talks only to the station (peers do not forward for each
other, gossip is off), so the **station's** rules are the contract; the others' rules repeat their
side of it for defence in depth (a companion accepts setpoints, poses and commands only from the
station's current certificate, so a stolen older station key commands nothing after a rotation).

The contract, ``<T>`` the team, from the station's side:

====================  ========================================================================
remote                 allowed
====================  ========================================================================
``companion-<i>``      puts in: ``gs/T/drone/<i>/{telemetry,observer,event,ack}``;
                       its subscriptions in: ``gs/T/drone/<i>/{pose,setpoint,command}``;
                       puts out: the same three keys; the station's subscriptions out:
                       ``gs/T/drone/*/{telemetry,observer,event,ack}``
``sitl``               puts in: ``gs/T/sim/**`` except ``gs/T/sim/ack``, ``gs/T/payload/**``;
                       its subscription in: ``gs/T/sim/ack``; puts out: ``gs/T/sim/ack``;
                       the station's subscriptions out: ``gs/T/sim/**``, ``gs/T/payload/**``
operators              queries in and replies out: ``gs/T/station/api/**``; the station's
(``console``,          queryable out: ``gs/T/station/api/**``; their subscriptions in and the
``client``)            station's puts out: ``gs/T/station/**``
====================  ========================================================================

Nothing else: no role may publish another drone's keys, a setpoint, a command or a pose; an
operator reaches the drones only through the station's API.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from groundstation.bus import keys

FROM_COMPANION = (keys.Kind.TELEMETRY, keys.Kind.OBSERVER, keys.Kind.EVENT, keys.Kind.ACK)
"""What a companion publishes (its own drone's keys only)."""
TO_COMPANION = (keys.Kind.POSE, keys.Kind.SETPOINT, keys.Kind.COMMAND)
"""What a companion subscribes to (its own drone's keys only); only the station publishes them."""

INGRESS = "ingress"
EGRESS = "egress"


@dataclass(frozen=True)
class Rule:
    """One ``access_control.rules`` entry."""

    id: str
    messages: tuple[str, ...]
    flows: tuple[str, ...]
    key_exprs: tuple[str, ...]
    permission: str = "allow"

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "messages": list(self.messages),
            "flows": list(self.flows),
            "permission": self.permission,
            "key_exprs": list(self.key_exprs),
        }


@dataclass(frozen=True)
class Subject:
    """One ``access_control.subjects`` entry: who the rules apply to.

    ``identities`` are certificate common names (``auth="tls"``) or user names (``"usrpwd"``);
    empty means any remote (used where the remote cannot be identified, see
    :func:`member_acl`)."""

    id: str
    identities: tuple[str, ...]

    def to_json(self, auth: str) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id}
        if self.identities:
            field = "cert_common_names" if auth == "tls" else "usernames"
            out[field] = list(self.identities)
        return out


def _drone_keys(team: str, drone: int | str, kinds: Iterable[keys.Kind]) -> tuple[str, ...]:
    return tuple(f"{keys.PREFIX}/{team}/drone/{drone}/{k.value}" for k in kinds)


def _team_prefix(team: str) -> str:
    keys.team_wildcard(team, keys.Kind.POSE)  # validates the team name
    return f"{keys.PREFIX}/{team}"


def _section(auth: str, policies: Sequence[tuple[Subject, Sequence[Rule]]]) -> dict[str, Any]:
    rules = [r for _, rs in policies for r in rs]
    ids = [r.id for r in rules]
    if len(ids) != len(set(ids)):
        raise ValueError(f"duplicate rule ids: {sorted(ids)}")
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [r.to_json() for r in rules],
        "subjects": [s.to_json(auth) for s, _ in policies],
        "policies": [
            {"id": f"{s.id}-policy", "rules": [r.id for r in rs], "subjects": [s.id]}
            for s, rs in policies
        ],
    }


# --- the station's side ----------------------------------------------------------------------


def companion_rules(team: str, drone: int, prefix: str = "") -> list[Rule]:
    """The station's rules for companion ``drone`` (``prefix`` names them)."""
    p = prefix or f"companion-{drone}"
    t = _team_prefix(team)
    own_out = _drone_keys(team, drone, FROM_COMPANION)
    own_in = _drone_keys(team, drone, TO_COMPANION)
    return [
        Rule(f"{p}-puts-in", ("put",), (INGRESS,), own_out),
        Rule(f"{p}-subscriptions-in", ("declare_subscriber",), (INGRESS,), own_in),
        Rule(f"{p}-puts-out", ("put",), (EGRESS,), own_in),
        # the station subscribes with team wildcards: the whole wildcard must be allowed out
        Rule(
            f"{p}-station-subscriptions-out",
            ("declare_subscriber",),
            (EGRESS,),
            tuple(f"{t}/drone/*/{k.value}" for k in FROM_COMPANION),
        ),
    ]


def sitl_rules(team: str) -> list[Rule]:
    """The station's rules for the simulator (clock and truth in, lockstep acks out)."""
    t = _team_prefix(team)
    ack = keys.sim_ack_key(team)
    return [
        Rule("sitl-puts-in", ("put",), (INGRESS,), (f"{t}/sim/**", f"{t}/payload/**")),
        Rule("sitl-no-forged-ack", ("put",), (INGRESS,), (ack,), permission="deny"),
        Rule("sitl-subscriptions-in", ("declare_subscriber",), (INGRESS,), (ack,)),
        Rule("sitl-puts-out", ("put",), (EGRESS,), (ack,)),
        Rule(
            "sitl-station-subscriptions-out",
            ("declare_subscriber",),
            (EGRESS,),
            (f"{t}/sim/**", f"{t}/payload/**"),
        ),
    ]


def operator_rules(team: str) -> list[Rule]:
    """The station's rules for consoles and client scripts: its API and its streams only."""
    t = _team_prefix(team)
    api = (f"{t}/station/api/**",)
    station = (f"{t}/station/**",)
    return [
        Rule("operator-queries-in", ("query",), (INGRESS,), api),
        Rule("operator-replies-out", ("reply",), (EGRESS,), api),
        Rule("operator-queryables-out", ("declare_queryable",), (EGRESS,), api),
        Rule("operator-subscriptions-in", ("declare_subscriber",), (INGRESS,), station),
        Rule("operator-puts-out", ("put",), (EGRESS,), station),
    ]


def station_acl(
    team: str,
    drones: Sequence[int],
    identities: dict[str, str],
    auth: str,
    *,
    sitl: bool = True,
    operators: Sequence[str] = ("console", "client"),
) -> dict[str, Any]:
    """The station's ``access_control`` section.

    ``identities`` maps a role (``companion-<i>``, ``sitl``, ``console``, ...) to the common name
    or user name its current credentials carry (they differ from the role after a rotation)."""
    policies: list[tuple[Subject, Sequence[Rule]]] = []
    for d in drones:
        role = f"companion-{d}"
        policies.append((Subject(role, (identities[role],)), companion_rules(team, d)))
    if sitl:
        policies.append((Subject("sitl", (identities["sitl"],)), sitl_rules(team)))
    if operators:
        ops = tuple(identities[r] for r in operators)
        policies.append((Subject("operators", ops), operator_rules(team)))
    return _section(auth, policies)


# --- the members' side (their only remote is the station) ------------------------------------


def member_acl(role: str, team: str, station_identity: str | None, auth: str) -> dict[str, Any]:
    """A non-station role's ``access_control`` section: its side of the station's contract.

    ``station_identity`` is the station certificate's common name; None (usrpwd: the station,
    which only accepts connections, presents no user name) makes the rules apply to any
    remote, i.e. to whatever the role's configured endpoint reached."""
    t = _team_prefix(team)
    station = Subject("station", (station_identity,) if station_identity else ())
    if role.startswith("companion-"):
        drone = int(role.removeprefix("companion-"))
        own_out = _drone_keys(team, drone, FROM_COMPANION)
        own_in = _drone_keys(team, drone, TO_COMPANION)
        rules = [
            Rule("puts-out", ("put",), (EGRESS,), own_out),
            Rule("subscriptions-out", ("declare_subscriber",), (EGRESS,), own_in),
            Rule("puts-in", ("put",), (INGRESS,), own_in),
            Rule(
                "station-subscriptions-in",
                ("declare_subscriber",),
                (INGRESS,),
                tuple(f"{t}/drone/*/{k.value}" for k in FROM_COMPANION),
            ),
        ]
    elif role == "sitl":
        ack = keys.sim_ack_key(team)
        rules = [
            Rule("puts-out", ("put",), (EGRESS,), (f"{t}/sim/**", f"{t}/payload/**")),
            Rule("no-ack-out", ("put",), (EGRESS,), (ack,), permission="deny"),
            Rule("subscriptions-out", ("declare_subscriber",), (EGRESS,), (ack,)),
            Rule("puts-in", ("put",), (INGRESS,), (ack,)),
            Rule(
                "station-subscriptions-in",
                ("declare_subscriber",),
                (INGRESS,),
                (f"{t}/sim/**", f"{t}/payload/**"),
            ),
        ]
    elif role in ("console", "client"):
        api = (f"{t}/station/api/**",)
        streams = (f"{t}/station/**",)
        rules = [
            Rule("queries-out", ("query",), (EGRESS,), api),
            Rule("replies-in", ("reply",), (INGRESS,), api),
            Rule("queryables-in", ("declare_queryable",), (INGRESS,), api),
            Rule("subscriptions-out", ("declare_subscriber",), (EGRESS,), streams),
            Rule("puts-in", ("put",), (INGRESS,), streams),
        ]
    else:
        raise ValueError(f"no member rules for role {role!r}")
    return _section(auth, [(station, rules)])
