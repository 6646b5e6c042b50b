"""A small certificate authority for a fleet's Zenoh links (mutual TLS), with ``cryptography``.

One self-signed CA per fleet; one certificate per service, its common name (CN) the service's
name (``router``, ``netem``, ``recorder``, ``gs``, ``plant-1``, ``agent-1``, ...). The router's
access control (``deploy.secure_configs``) identifies each client by that CN, so the CN is the
identity and the private key is the secret.

Keys are ECDSA P-256 (what rustls, Zenoh's TLS, accepts); every certificate carries the
``serverAuth`` and ``clientAuth`` extended key usages (a router is the server of its clients and
the client of the routers it connects to) and subject alternative names: DNS ``<cn>`` always,
plus the host names and IP addresses it is reached at (a router's listen addresses: Zenoh checks
them on connect, ``verify_name_on_connect``).

Files are PEM, written with explicit modes whatever the umask: private keys 0600,
certificates 0644, the directories that hold keys 0700 (:func:`private_dir`).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

CA_DAYS = 3650
CERT_DAYS = 825


@dataclass(frozen=True)
class Identity:
    """A key and its certificate (both as objects of ``cryptography``)."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @property
    def common_name(self) -> str:
        return self.cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value

    def write(self, cert_path: Path, key_path: Path) -> None:
        """The certificate (0644) and the private key (0600, never readable by others), in
        directories made 0700."""
        write_cert(self.cert, cert_path)
        private_dir(key_path.parent)
        pem = self.key.private_bytes(serialization.Encoding.PEM,
                                     serialization.PrivateFormat.PKCS8,
                                     serialization.NoEncryption())
        write_file(key_path, pem, KEY_MODE)


KEY_MODE, PUBLIC_MODE, DIR_MODE = 0o600, 0o644, 0o700


def private_dir(path: Path) -> Path:
    """``path`` made (with its parents) and set to 0700 whatever the umask."""
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, DIR_MODE)
    return path


def write_file(path: Path, data: bytes, mode: int) -> None:
    """``data`` into ``path`` with exactly ``mode`` (not the umask's say, and not a moment
    readable by others before the chmod: the file is created with the mode)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode & 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)


def write_cert(cert: x509.Certificate, path: Path) -> None:
    private_dir(path.parent)
    write_file(path, cert.public_bytes(serialization.Encoding.PEM), PUBLIC_MODE)


def load_identity(cert_path: Path, key_path: Path) -> Identity:
    """A CA (or any identity) from its PEM files; ValueError naming the file it cannot read."""
    try:
        key = serialization.load_pem_private_key(Path(key_path).read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise ValueError(f"{key_path}: not a readable unencrypted private key ({exc})") from None
    try:
        cert = load_cert(cert_path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{cert_path}: not a readable PEM certificate ({exc})") from None
    if cert.public_key() != key.public_key():
        raise ValueError(f"{key_path}: not the key of {cert_path}")
    return Identity(key, cert)


def holds_key_of(cert: x509.Certificate, path: Path) -> bool:
    """Whether the file ``path`` is a PEM private key whose public half is ``cert``'s."""
    try:
        data = Path(path).read_bytes()
        if b"PRIVATE KEY" not in data:
            return False
        key = serialization.load_pem_private_key(data, password=None)
    except (OSError, ValueError, TypeError):
        return False
    return key.public_key() == cert.public_key()


def _now() -> _dt.datetime:
    return _dt.datetime.now(_dt.timezone.utc)


def make_ca(common_name: str, days: int = CA_DAYS) -> Identity:
    """A self-signed CA (basicConstraints CA, path length 0: it signs leaf certificates only)."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    now = _now()
    cert = (x509.CertificateBuilder()
            .subject_name(name).issuer_name(name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5))
            .not_valid_after(now + _dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256()))
    return Identity(key, cert)


def _san(common_name: str, hosts: Iterable[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = [x509.DNSName(common_name)]
    for host in hosts:
        try:
            entry: x509.GeneralName = x509.IPAddress(ipaddress.ip_address(host))
        except ValueError:
            entry = x509.DNSName(host)
        if entry not in names:
            names.append(entry)
    return x509.SubjectAlternativeName(names)


def issue(ca: Identity, common_name: str, hosts: Iterable[str] = (), days: int = CERT_DAYS) -> Identity:
    """A leaf certificate for ``common_name`` signed by ``ca``; ``hosts``: extra SAN entries
    (IP addresses or DNS names the holder is reached at)."""
    if not common_name or any(c in common_name for c in "/\\,=\n"):
        raise ValueError(f"common name {common_name!r}: expected a service name such as agent-1")
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
            .issuer_name(ca.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - _dt.timedelta(minutes=5))
            .not_valid_after(now + _dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False, crl_sign=False,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
            .add_extension(_san(common_name, hosts), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()),
                           critical=False)
            .sign(ca.key, hashes.SHA256()))
    return Identity(key, cert)


def load_cert(path: str | Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(Path(path).read_bytes())


def common_name_of(path: str | Path) -> str:
    """The CN of the certificate in a PEM file."""
    return load_cert(path).subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
