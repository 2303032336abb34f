"""A small private PKI for the bus: one certificate authority and one certificate per role.

Keys are ECDSA P-256 (what rustls, Zenoh's TLS, verifies fastest and every TLS 1.3 stack
accepts), written as unencrypted PKCS#8 PEM with mode 0600 (Zenoh reads key files without a
passphrase). Certificates are X.509 v3 PEM, SHA-256 signed:

- the CA: ``CN=<team> bus CA``, ``basicConstraints CA:TRUE, pathlen:0``, ``keyCertSign, cRLSign``;
- a role: ``CN=<role>`` (the name the Zenoh access-control rules match as ``cert_common_names``),
  ``CA:FALSE``, ``digitalSignature``, extended key usage ``clientAuth`` (a role connects) plus
  ``serverAuth`` and IP/DNS subject alternative names for the station (it listens; a connecting
  role with ``verify_name_on_connect`` checks that the address it dialled is in the station's
  certificate).

Nothing here talks to Zenoh; :mod:`groundstation.secure.layout` decides who gets what.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

KEY_MODE = 0o600
"""File mode of every private key (and of anything else secret this package writes)."""

DEFAULT_CA_DAYS = 5 * 365
DEFAULT_CERT_DAYS = 365


@dataclass(frozen=True)
class Issued:
    """A key pair and its certificate, in memory."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @property
    def common_name(self) -> str:
        return self.cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value

    def key_pem(self) -> bytes:
        return self.key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )

    def cert_pem(self) -> bytes:
        return self.cert.public_bytes(serialization.Encoding.PEM)


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(microsecond=0)


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def make_ca(common_name: str, days: int = DEFAULT_CA_DAYS) -> Issued:
    """A self-signed certificate authority that signs only end-entity certificates."""
    key = new_key()
    now = _now()
    ski = x509.SubjectKeyIdentifier.from_public_key(key.public_key())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(_name(common_name))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(ski, critical=False)
        .sign(key, hashes.SHA256())
    )
    return Issued(key, cert)


def issue(
    ca: Issued,
    common_name: str,
    *,
    server_names: Sequence[str] = (),
    days: int = DEFAULT_CERT_DAYS,
) -> Issued:
    """A certificate for ``common_name`` signed by ``ca``.

    ``server_names`` (IP addresses or DNS names) make it a server certificate as well: those
    names go in its subject alternative names and it gets ``serverAuth``. Every certificate has
    ``clientAuth`` (each role connects to the station, which requires one: mutual TLS).
    """
    key = new_key()
    now = _now()
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH]
    b = (
        x509.CertificateBuilder()
        .subject_name(_name(common_name))
        .issuer_name(ca.cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(min(now + dt.timedelta(days=days), ca.cert.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=False,
                crl_sign=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()),
            critical=False,
        )
    )
    if server_names:
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
        b = b.add_extension(
            x509.SubjectAlternativeName([_general_name(n) for n in server_names]), critical=False
        )
    b = b.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
    return Issued(key, b.sign(ca.key, hashes.SHA256()))


def _general_name(name: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def write_private(path: Path, data: bytes) -> None:
    """Write a secret file created with mode 0600 (never readable by others, even briefly)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, KEY_MODE)
    try:
        os.fchmod(fd, KEY_MODE)  # an existing file keeps its mode through O_CREAT
        os.write(fd, data)
    finally:
        os.close(fd)


def write_public(path: Path, data: bytes) -> None:
    """Write a file anyone on the machine may read (certificates, configs without secrets)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    path.chmod(0o644)


def save(issued: Issued, cert_path: Path, key_path: Path) -> None:
    """The certificate (0644) and its private key (0600)."""
    write_public(cert_path, issued.cert_pem())
    write_private(key_path, issued.key_pem())


def load(cert_path: Path, key_path: Path) -> Issued:
    """A key pair and certificate written by :func:`save` (e.g. the CA, to issue more)."""
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{key_path}: not an EC private key")
    return Issued(key, x509.load_pem_x509_certificate(cert_path.read_bytes()))
