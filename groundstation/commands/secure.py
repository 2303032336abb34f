"""``groundstation secure init|add|rotate|show``: credentials and Zenoh configs for a secure bus.

``init DIR`` writes a certificate authority, one certificate and key per role and one Zenoh
config per role (mutual TLS, or ``--auth usrpwd`` passwords for a lab without a PKI; multicast
and gossip scouting off; access control by certificate common name or user name, default deny).
Each process then takes its role's config as ``--bus DIR/<role>/zenoh.json5``, and
``groundstation sim MISSION --secure DIR`` runs the whole simulated stack with them. ``add``
issues companions for new drones, ``rotate`` replaces one role's key, ``show`` lists the roles.
See :mod:`groundstation.secure` (layout) and :mod:`groundstation.secure.acl` (the rules).
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

EPILOG = """\
roles: station (listens; holds the access-control contract), sitl (simulation only),
companion-<id> per drone, console and client (operators: the browser console and client
scripts; they reach only the station's API and streams). A companion may publish only its own
gs/<team>/drone/<id>/{telemetry,observer,event,ack} and subscribe only its own
.../{pose,setpoint,command}; only the station publishes setpoints, commands and poses.

examples:
  groundstation secure init lab-bus --team team1 --drones 1,2,3
  groundstation station MISSION --bus lab-bus/station/zenoh.json5
  groundstation companion --id 2 --bus lab-bus/companion-2/zenoh.json5
  groundstation sim MISSION --secure lab-bus
  groundstation secure add lab-bus 4          # a new drone (restart the station)
  groundstation secure rotate lab-bus companion-2
"""


def _drones(text: str) -> list[int]:
    try:
        ids = [int(x) for x in text.replace(" ", "").split(",") if x]
    except ValueError:
        raise argparse.ArgumentTypeError(f"drone ids as 1,2,3, got {text!r}") from None
    if not ids or any(not 1 <= i <= 255 for i in ids):
        raise argparse.ArgumentTypeError(f"drone ids in 1..255 (MAVLink system ids), got {text!r}")
    return ids


def configure(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)

    init = sub.add_parser(
        "init",
        help="create a CA, per-role credentials and Zenoh configs in DIR",
        description="Create DIR with a certificate authority, a certificate and key per role "
        "(keys 0600) and a Zenoh config per role: mutual TLS on tls/HOST:PORT (or usrpwd on "
        "tcp/HOST:PORT), multicast and gossip scouting off, access control by certificate "
        "common name (or user name), default deny. DIR must not exist (or be empty) unless "
        "--force.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    init.add_argument("dir", type=Path, help="directory to create")
    init.add_argument("--team", default="team1", help="team name in the bus keys")
    init.add_argument(
        "--drones", type=_drones, default=[1, 2, 3], help="drone ids, e.g. 1,2,3 (default)"
    )
    init.add_argument(
        "--auth",
        choices=("tls", "usrpwd"),
        default="tls",
        help="tls: mutual TLS with the CA's certificates (default); usrpwd: a user name and "
        "password per role, checked by the station, for a lab without a PKI (the traffic is not "
        "encrypted and the roles cannot authenticate the station)",
    )
    init.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the station listens on and the others connect to (also in the station's "
        "certificate); default 127.0.0.1",
    )
    init.add_argument("--port", type=int, default=7447, help="the station's port (default 7447)")
    init.add_argument(
        "--no-sitl", action="store_true", help="no sitl role (a lab without the simulator)"
    )
    init.add_argument(
        "--days", type=int, default=365, help="validity of the role certificates (default 365)"
    )
    init.add_argument(
        "--force",
        action="store_true",
        help="replace DIR if it exists (only a directory made by secure init)",
    )

    add = sub.add_parser(
        "add",
        help="add companions for new drones",
        description="Issue companion-<id> credentials and configs for new drones from DIR's CA "
        "and rewrite the station's config to accept them (restart the station).",
    )
    add.add_argument("dir", type=Path, help="a directory made by secure init")
    add.add_argument("drones", type=_drones, help="drone ids to add, e.g. 4 or 4,5")

    rot = sub.add_parser(
        "rotate",
        help="replace one role's key and certificate (or password)",
        description="Issue ROLE a new key and certificate (with TLS its common name gets the "
        "generation, e.g. companion-2.r2, and the access-control rules name only the new one, "
        "so the old certificate can connect but do nothing) or a new password, and rewrite "
        "every config. Restart ROLE's process and the station (after rotating the station: "
        "every process, whose rules name the station's common name).",
    )
    rot.add_argument("dir", type=Path, help="a directory made by secure init")
    rot.add_argument("role", help="station, sitl, companion-<id>, console or client")

    show = sub.add_parser("show", help="list the roles, their identities and files")
    show.add_argument("dir", type=Path, help="a directory made by secure init")


def run(args: argparse.Namespace) -> int:
    from groundstation import secure
    from groundstation.bus.keys import BusKeyError

    try:
        if args.action == "init":
            lay = secure.init(
                args.dir,
                team=args.team,
                drones=args.drones,
                auth=args.auth,
                host=args.host,
                port=args.port,
                sitl=not args.no_sitl,
                force=args.force,
                days=args.days,
            )
            print(f"created {lay.directory}: {_summary(lay)}")
            _print_roles(lay, lay.roles, ca=True)
            print(
                f"run the simulated stack with them: groundstation sim MISSION --secure {args.dir}"
            )
            return 0
        lay = secure.open_layout(args.dir)
        if args.action == "add":
            new = secure.add_drones(lay, args.drones)
            print(f"added {', '.join(new)} to {lay.directory}; rewrote the station's config:")
            _print_roles(lay, [*new, secure.STATION])
            print("restart the station so it accepts them")
        elif args.action == "rotate":
            changed = secure.rotate(lay, args.role)
            print(f"rotated {args.role} in {lay.directory} (now {lay.identity(args.role)!r})")
            _print_roles(lay, changed)
            print(f"restart: {', '.join(changed)}")
        else:
            print(f"{lay.directory}: {_summary(lay)}")
            _print_roles(lay, lay.roles, ca=True)
    except (secure.SecureError, BusKeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


def _summary(lay) -> str:
    how = "mutual TLS" if lay.auth == "tls" else "user/password (usrpwd)"
    drones = ",".join(str(d) for d in lay.drones)
    return f"team {lay.team}, drones {drones}, {how}, the station on {lay.endpoint}"


def _usage(lay, role: str) -> str:
    cfg = _rel(lay, lay.config(role))
    if role == "station":
        return f"groundstation station MISSION --bus {cfg}"
    if role == "sitl":
        return f"groundstation sitl MISSION --bus {cfg}   (simulation only)"
    if role.startswith("companion-"):
        return f"groundstation companion --id {role.split('-', 1)[1]} --bus {cfg}"
    return f"connect(None, {lay.team!r}, config_file={str(cfg)!r})"


def _rel(lay, path: Path) -> Path:
    try:
        return path.relative_to(Path.cwd())
    except ValueError:
        return path


def _print_roles(lay, roles: list[str], ca: bool = False) -> None:
    if ca and lay.auth == "tls":
        print(f"  {'ca':<12} {_rel(lay, lay.ca_cert)}, ca.key (0600: keep it offline)")
    for role in roles:
        files = ["zenoh.json5"]
        if lay.auth == "tls":
            files += ["cert.pem", "key.pem (0600)", "ca.crt"]
            extra = f"CN={lay.identity(role)}, until {_expiry(lay.cert(role))}"
        elif role == "station":
            files += ["dictionary.txt (0600)"]
            extra = "checks every role's password"
        else:
            files = ["zenoh.json5 (0600)", "password (0600)"]
            extra = f"user {lay.identity(role)}"
        print(f"  {role:<12} {_rel(lay, lay.role_dir(role))}/: {', '.join(files)}; {extra}")
        print(f"  {'':<12}   {_usage(lay, role)}")


def _expiry(cert: Path) -> str:
    from cryptography import x509

    try:
        c = x509.load_pem_x509_certificate(cert.read_bytes())
    except (OSError, ValueError):
        return "?"
    end = c.not_valid_after_utc
    left = (end - dt.datetime.now(dt.UTC)).days
    return f"{end:%Y-%m-%d} ({left} days)"
