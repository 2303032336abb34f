"""The secure-bus directory ``groundstation secure init DIR`` writes, and its maintenance.

Layout (``auth="tls"``)::

    DIR/secure.json                 manifest: team, drones, auth, endpoint, each role's identity
    DIR/ca/ca.crt, ca.key           the certificate authority (keep ca.key offline in a lab)
    DIR/<role>/zenoh.json5          the role's Zenoh config (pass it as --bus)
    DIR/<role>/ca.crt               the CA certificate (a role's directory is self-contained)
    DIR/<role>/cert.pem, key.pem    the role's certificate and private key (0600)

and with ``auth="usrpwd"`` no CA and no certificates, but ``DIR/<role>/password`` (0600, the
role's credentials, also inlined in its zenoh.json5, then 0600 too) and the station's
``DIR/station/dictionary.txt`` (0600, ``user:password`` per line, what Zenoh checks).

Roles: ``station`` (listens, holds the access-control contract, :mod:`groundstation.secure.acl`),
``sitl`` (simulation only), ``companion-<id>`` per drone, ``console`` and ``client`` (operators: the
browser console and client scripts; two identities with the same rights so one can be rotated
without the other). Every directory is 0700. Config paths are absolute: deploy a role by copying
its directory to the same path on the target machine.

A rotated role gets a new key and, with TLS, a new certificate whose common name carries the
generation (``companion-2.r2``): Zenoh checks no revocation list, but the access-control rules
name only current identities, so an old certificate (still signed by the CA) can connect and do
nothing at all. The station's rules (and, for a rotated station, everybody's) are rewritten.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.bus import keys
from groundstation.secure import acl, pki

MANIFEST = "secure.json"
CONFIG = "zenoh.json5"
LAYOUT_VERSION = 1
AUTHS = ("tls", "usrpwd")
STATION = "station"
SITL = "sitl"
OPERATORS = ("console", "client")
DIR_MODE = 0o700


class SecureError(Exception):
    """A secure directory that cannot be created, read or changed as asked."""


def companion_role(drone: int) -> str:
    """``companion-<id>`` (validates the id as a bus drone id)."""
    keys.pose_key("t", drone)
    return f"companion-{drone}"


def endpoint(auth: str, host: str, port: int) -> str:
    """``tls/HOST:PORT`` (or ``tcp/`` for usrpwd); IPv6 hosts in brackets."""
    h = f"[{host}]" if ":" in host else host
    return f"{'tls' if auth == 'tls' else 'tcp'}/{h}:{int(port)}"


def _server_names(host: str) -> list[str]:
    return [host, "localhost"] if host in ("127.0.0.1", "::1") else [host]


@dataclass
class Layout:
    """A secure directory: where each role's files are, and what the manifest says."""

    directory: Path
    manifest: dict[str, Any]

    @property
    def team(self) -> str:
        return self.manifest["team"]

    @property
    def auth(self) -> str:
        return self.manifest["auth"]

    @property
    def drones(self) -> list[int]:
        return list(self.manifest["drones"])

    @property
    def host(self) -> str:
        return self.manifest["host"]

    @property
    def port(self) -> int:
        return int(self.manifest["port"])

    @property
    def endpoint(self) -> str:
        """Where the station listens and every other role connects."""
        return endpoint(self.auth, self.host, self.port)

    @property
    def roles(self) -> list[str]:
        return list(self.manifest["roles"])

    def identity(self, role: str) -> str:
        """The certificate common name or user name ``role`` currently has."""
        return self.manifest["roles"][self._known(role)]["identity"]

    def role_dir(self, role: str) -> Path:
        return self.directory / self._known(role)

    def config(self, role: str) -> Path:
        """The role's Zenoh config file (``--bus`` of its process)."""
        return self.role_dir(role) / CONFIG

    def cert(self, role: str) -> Path:
        return self.role_dir(role) / "cert.pem"

    def key(self, role: str) -> Path:
        return self.role_dir(role) / "key.pem"

    def password_file(self, role: str) -> Path:
        return self.role_dir(role) / "password"

    @property
    def mavlink_dir(self) -> Path:
        """The flight controllers' MAVLink 2 signing keys, one per vehicle (``sitl
        --signing-keys``; a real vehicle gets its key once over USB: SETUP_SIGNING)."""
        return self.directory / "mavlink"

    def mavlink_key(self, drone: int) -> Path:
        """Drone ``drone``'s companion's copy of its vehicle's key (``companion --signing-key``)."""
        return self.role_dir(companion_role(drone)) / "mavlink.key"

    def _issue_mavlink(self, drones: Iterable[int]) -> None:
        from groundstation.secure import signing

        for d, path in signing.generate_keys(self.mavlink_dir, drones).items():
            signing.write_key(self.mavlink_key(d), signing.load_key(path))

    @property
    def ca_cert(self) -> Path:
        return self.directory / "ca" / "ca.crt"

    @property
    def ca_key(self) -> Path:
        return self.directory / "ca" / "ca.key"

    @property
    def dictionary(self) -> Path:
        return self.directory / STATION / "dictionary.txt"

    def tls_endpoint(self, role: str) -> str:
        """The station's endpoint with ``role``'s TLS files in its ``#`` metadata, for a
        process that takes only an endpoint (no config file); TLS only."""
        if self.auth != "tls":
            raise SecureError("only a TLS directory's credentials fit in an endpoint")
        meta = {
            "root_ca_certificate_file": self.role_dir(role) / "ca.crt",
            "connect_certificate_file": self.cert(role),
            "connect_private_key_file": self.key(role),
            "enable_mtls": "true",  # without it the connecting side sends no certificate
        }
        for p in meta.values():
            if any(ch in str(p) for ch in "#;=?"):
                raise SecureError(f"{p}: a path with '#', ';' or '=' cannot go in an endpoint")
        return f"{self.endpoint}#" + ";".join(f"{k}={v}" for k, v in meta.items())

    def _known(self, role: str) -> str:
        if role not in self.manifest["roles"]:
            raise SecureError(f"{self.directory}: no role {role!r} (has {', '.join(self.roles)})")
        return role


def open_layout(directory: str | Path) -> Layout:
    """The secure directory ``directory`` (made by :func:`init`)."""
    d = Path(directory).resolve()
    try:
        manifest = json.loads((d / MANIFEST).read_text())
    except FileNotFoundError:
        raise SecureError(
            f"{d} is not a secure directory (no {MANIFEST}): "
            f"create one with `groundstation secure init {directory}`"
        ) from None
    except (OSError, ValueError) as e:
        raise SecureError(f"{d / MANIFEST}: {e}") from None
    if manifest.get("version") != LAYOUT_VERSION or manifest.get("auth") not in AUTHS:
        raise SecureError(f"{d / MANIFEST}: not a version {LAYOUT_VERSION} secure manifest")
    return Layout(d, manifest)


def init(
    directory: str | Path,
    *,
    team: str = "team1",
    drones: Sequence[int] = (1, 2, 3),
    auth: str = "tls",
    host: str = "127.0.0.1",
    port: int = 7447,
    sitl: bool = True,
    force: bool = False,
    days: int = pki.DEFAULT_CERT_DAYS,
) -> Layout:
    """Create the CA (TLS), every role's credentials and Zenoh config in ``directory``.

    Refuses an existing non-empty ``directory`` unless ``force``, and even then one that is not a
    secure directory (no manifest), so a mistyped path never deletes unrelated files. The tree
    is built beside the target and moved into place, so a failure leaves the old one intact."""
    if auth not in AUTHS:
        raise SecureError(f"auth must be one of {', '.join(AUTHS)}, got {auth!r}")
    keys.sim_ack_key(team)  # validates the team name
    ids = sorted(set(drones))
    if not ids:
        raise SecureError("at least one drone")
    for d in ids:
        companion_role(d)
    if not 1 <= int(port) <= 65535:
        raise SecureError(f"port must be in 1..65535, got {port}")
    target = Path(directory).resolve()
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        if not force:
            raise SecureError(f"{target} exists: give --force to replace it")
        if not (target / MANIFEST).is_file():
            raise SecureError(
                f"{target} exists and is not a secure directory (no {MANIFEST}): "
                "not replacing it, even with --force"
            )
    target.parent.mkdir(parents=True, exist_ok=True)
    roles = [STATION, *([SITL] if sitl else []), *(companion_role(d) for d in ids), *OPERATORS]
    manifest: dict[str, Any] = {
        "version": LAYOUT_VERSION,
        "team": team,
        "auth": auth,
        "host": host,
        "port": int(port),
        "drones": ids,
        "sitl": sitl,
        "days": int(days),
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "roles": {r: {"identity": r, "generation": 1} for r in roles},
    }
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        staging.chmod(DIR_MODE)
        lay = Layout(staging, manifest)
        if auth == "tls":
            ca = pki.make_ca(f"{team} bus CA", days=max(days, pki.DEFAULT_CA_DAYS))
            lay.ca_cert.parent.mkdir(mode=DIR_MODE)
            pki.save(ca, lay.ca_cert, lay.ca_key)
        for r in roles:
            _issue(lay, r)
        lay._issue_mavlink(ids)
        _write_manifest(lay)
        # configs name their files by absolute path: write them for where they will be
        final = Layout(target, manifest)
        _write_configs(final, into=staging)
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            target.rename(old)
            staging.rename(target)
            shutil.rmtree(old)
        else:
            staging.rename(target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return final


def add_drones(layout: Layout, drones: Iterable[int]) -> list[str]:
    """New companion roles for ``drones`` (existing ones are refused); rewrites the station's
    config (and dictionary) so the station accepts them once restarted. Returns the new roles."""
    new = [companion_role(d) for d in sorted(set(drones))]
    have = [r for r in new if r in layout.manifest["roles"]]
    if have:
        raise SecureError(f"already there: {', '.join(have)} (rotate a role instead)")
    if layout.auth == "tls":
        _ca(layout)  # fails early without the CA key
    for r in new:
        layout.manifest["roles"][r] = {"identity": r, "generation": 1}
    layout.manifest["drones"] = sorted({*layout.drones, *(int(r.split("-")[1]) for r in new)})
    for r in new:
        _issue(layout, r)
    layout._issue_mavlink(int(r.split("-")[1]) for r in new)
    _write_manifest(layout)
    _write_configs(layout)
    return new


def rotate(layout: Layout, role: str) -> list[str]:
    """A new key (and certificate, or password) for ``role``; every config is rewritten.
    Returns the roles whose files changed (restart those processes, and the station)."""
    entry = layout.manifest["roles"][layout._known(role)]
    if role == STATION and layout.auth == "usrpwd":
        raise SecureError("with usrpwd the station has no credentials of its own to rotate")
    entry["generation"] = int(entry["generation"]) + 1
    if layout.auth == "tls":
        entry["identity"] = f"{role}.r{entry['generation']}"
    _issue(layout, role)
    _write_manifest(layout)
    _write_configs(layout)
    if role == STATION and layout.auth == "tls":
        return layout.roles  # every member's rules name the station's common name
    return sorted({role, STATION})


# --- writing ---------------------------------------------------------------------------------


def _ca(layout: Layout) -> pki.Issued:
    try:
        return pki.load(layout.ca_cert, layout.ca_key)
    except OSError as e:
        raise SecureError(f"the CA is needed here: {e}") from None


def _issue(layout: Layout, role: str) -> None:
    """Fresh credentials for ``role`` in its directory."""
    d = layout.directory / role
    d.mkdir(mode=DIR_MODE, exist_ok=True)
    if layout.auth == "tls":
        names = _server_names(layout.host) if role == STATION else ()
        days = int(layout.manifest.get("days", pki.DEFAULT_CERT_DAYS))
        issued = pki.issue(_ca(layout), layout.identity(role), server_names=names, days=days)
        pki.save(issued, d / "cert.pem", d / "key.pem")
        pki.write_public(d / "ca.crt", layout.ca_cert.read_bytes())
    elif role != STATION:  # the station only accepts: it needs no password of its own
        pki.write_private(d / "password", (secrets.token_urlsafe(32) + "\n").encode())


def _write_manifest(layout: Layout) -> None:
    pki.write_public(
        layout.directory / MANIFEST, (json.dumps(layout.manifest, indent=2) + "\n").encode()
    )


def role_config(layout: Layout, role: str, *, read_from: Path | None = None) -> dict[str, Any]:
    """The Zenoh config of ``role`` as a dict (what :func:`init` writes as its zenoh.json5);
    usrpwd passwords are read from ``read_from`` (default: the layout's directory)."""
    station = role == STATION
    cfg: dict[str, Any] = {
        "mode": "peer",
        "listen": {"endpoints": [layout.endpoint] if station else []},
        "connect": {"endpoints": [] if station else [layout.endpoint]},
        # no discovery at all: the endpoints above are the whole topology (a gossiped peer
        # would be connected to directly, past the station's access control)
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        # payloads in shared memory would be readable outside the authenticated link
        "transport": {"shared_memory": {"enabled": False}},
    }
    d = layout.role_dir(role)
    if layout.auth == "tls":
        tls: dict[str, Any] = {
            "root_ca_certificate": str(d / "ca.crt"),
            "enable_mtls": True,
            "verify_name_on_connect": True,
            "close_link_on_expiration": True,
        }
        side = "listen" if station else "connect"
        tls[f"{side}_certificate"] = str(layout.cert(role))
        tls[f"{side}_private_key"] = str(layout.key(role))
        cfg["transport"]["link"] = {"tls": tls}
    elif station:
        cfg["transport"]["auth"] = {"usrpwd": {"dictionary_file": str(layout.dictionary)}}
    else:
        cfg["transport"]["auth"] = {
            "usrpwd": {
                "user": layout.identity(role),
                "password": _password(read_from or layout.directory, role),
            }
        }
    m = layout.manifest
    ids = {r: layout.identity(r) for r in layout.roles}
    if station:
        cfg["access_control"] = acl.station_acl(
            layout.team, layout.drones, ids, layout.auth, sitl=bool(m.get("sitl", True))
        )
    else:
        who = layout.identity(STATION) if layout.auth == "tls" else None
        cfg["access_control"] = acl.member_acl(role, layout.team, who, layout.auth)
    return cfg


def _password(base: Path, role: str) -> str:
    return (base / role / "password").read_text().strip()


def _write_configs(layout: Layout, into: Path | None = None) -> None:
    """Every role's zenoh.json5 (and the usrpwd dictionary) naming ``layout``'s paths, written
    under ``into`` (default: the layout's own directory; :func:`init` builds elsewhere)."""
    base = into or layout.directory
    for role in layout.roles:
        cfg = role_config(layout, role, read_from=base)
        header = (
            f"// Zenoh config of role {role!r}, team {layout.team!r} ({layout.auth}), written by "
            "`groundstation secure`\n// (edits are lost at the next add or rotate): pass it as "
            "--bus to the role's process.\n"
        )
        text = (header + json.dumps(cfg, indent=2) + "\n").encode()
        path = base / role / CONFIG
        if layout.auth == "usrpwd" and role != STATION:
            pki.write_private(path, text)  # the password is inline
        else:
            pki.write_public(path, text)
    if layout.auth == "usrpwd":
        lines = [f"{layout.identity(r)}:{_password(base, r)}" for r in layout.roles if r != STATION]
        pki.write_private(base / STATION / "dictionary.txt", ("\n".join(lines) + "\n").encode())
