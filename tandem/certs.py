"""``tandem certs --out DIR``: the credentials of a secured deployment (docs/deploy.md).

One certificate authority signs a server certificate for the router (subject
alternative names ``localhost`` and ``127.0.0.1``, plus any ``--router-host``)
and one client certificate per identity: every service, the launcher, the live
tools, teleop and ``guest`` (an identity the access-control list gives no
command right, to try the list with). An identity's certificate carries its
name as common name, which the router's access-control list matches, and the
identity gets a random password for Zenoh's user/password authentication.

What DIR holds, per identity ``<name>``: ``<name>.pem`` (its certificate),
``<name>.key`` (its private key, mode 0600), ``<name>.password``; and
``ca.pem``, ``ca.key`` (the authority's key: keep it off the robots) and
``users.txt`` (the router's ``user:password`` dictionary).

Idempotent: what is there and still valid (signed by the CA in DIR, for the
same names) is kept; only what is missing or stale is written, and each file
is reported as written or kept. A host of a multi-host deployment needs only
``ca.pem`` and its own identities' three files.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import pkgutil
import secrets
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from shared.errors import ConfigError

ROUTER = "router"
TOOLS = "tools"            # the live tools (tandem echo, list, hz, bw, info)
EXTRA_IDENTITIES = ("launcher", TOOLS, "teleop", "guest")
VALID_DAYS = 825


def service_names() -> list[str]:
    """Every service package (services/<name>/)."""
    import services

    return sorted(m.name for m in pkgutil.iter_modules(services.__path__) if m.ispkg)


def identities() -> list[str]:
    """Every client identity a certificate is made for."""
    return [*service_names(), *EXTRA_IDENTITIES]


@dataclass
class Report:
    written: list[str]
    kept: list[str]


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "tandem"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write(path: Path, data: bytes, private: bool = False) -> None:
    """Write ``data`` whole or not at all; a private file is readable by its owner only from the start."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    tmp.replace(path)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _load_cert(path: Path) -> x509.Certificate | None:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except (OSError, ValueError):
        return None


def _sans(cert: x509.Certificate) -> set[str]:
    try:
        ext = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return set()
    return {str(v) for v in ext.get_values_for_type(x509.DNSName)} | {
        str(v) for v in ext.get_values_for_type(x509.IPAddress)}


def _san_entries(hosts: list[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for h in hosts:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            out.append(x509.DNSName(h))
    return out


def _signed_by(cert: x509.Certificate, ca: x509.Certificate) -> bool:
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        return False
    return True


def _still_valid(cert: x509.Certificate) -> bool:
    return cert.not_valid_after_utc > datetime.datetime.now(datetime.UTC) + datetime.timedelta(days=1)


def make_certs(out: str | Path, router_hosts: list[str] | None = None) -> Report:
    """Make (or complete) the credentials in ``out``; see the module docstring."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = Report([], [])
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS)

    ca_cert_path, ca_key_path = out / "ca.pem", out / "ca.key"
    ca = _load_cert(ca_cert_path)
    if ca is not None and _still_valid(ca):
        if not ca_key_path.exists():
            missing = [n for n in [ROUTER, *identities()] if not (out / f"{n}.pem").exists()]
            if missing:
                raise ConfigError(f"{ca_key_path}: missing, so {missing[0]}'s certificate cannot be signed "
                                  f"(put the CA's key back, or start from an empty folder)")
            ca_key = None
        else:
            ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), password=None)
        report.kept += [ca_cert_path.name] + ([ca_key_path.name] if ca_key is not None else [])
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca = (x509.CertificateBuilder().subject_name(_name("tandem CA")).issuer_name(_name("tandem CA"))
              .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
              .not_valid_before(start).not_valid_after(end)
              .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
              .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                           content_commitment=False, key_encipherment=False,
                                           data_encipherment=False, key_agreement=False, encipher_only=False,
                                           decipher_only=False), critical=True)
              .sign(ca_key, hashes.SHA256()))
        _write(ca_key_path, _key_pem(ca_key), private=True)
        _write(ca_cert_path, ca.public_bytes(serialization.Encoding.PEM))
        report.written += [ca_cert_path.name, ca_key_path.name]

    def leaf(name: str, hosts: list[str], usage: x509.ObjectIdentifier) -> None:
        cert_path, key_path = out / f"{name}.pem", out / f"{name}.key"
        cert = _load_cert(cert_path)
        if (cert is not None and key_path.exists() and _signed_by(cert, ca) and _still_valid(cert)
                and cert.subject == _name(name) and set(hosts) <= _sans(cert)):
            report.kept += [cert_path.name, key_path.name]
            return
        if ca_key is None:
            raise ConfigError(f"{cert_path}: stale, and {ca_key_path} is missing to sign a new one")
        key = ec.generate_private_key(ec.SECP256R1())
        builder = (x509.CertificateBuilder().subject_name(_name(name)).issuer_name(ca.subject)
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage([usage]), critical=False))
        if hosts:
            builder = builder.add_extension(x509.SubjectAlternativeName(_san_entries(hosts)), critical=False)
        cert = builder.sign(ca_key, hashes.SHA256())
        _write(key_path, _key_pem(key), private=True)
        _write(cert_path, cert.public_bytes(serialization.Encoding.PEM))
        report.written += [cert_path.name, key_path.name]

    hosts = ["localhost", "127.0.0.1", *(router_hosts or [])]
    leaf(ROUTER, list(dict.fromkeys(hosts)), ExtendedKeyUsageOID.SERVER_AUTH)
    users = []
    for name in identities():
        leaf(name, [], ExtendedKeyUsageOID.CLIENT_AUTH)     # the common name is the identity
        pw_path = out / f"{name}.password"
        password = pw_path.read_text().strip() if pw_path.exists() else ""
        if password and ":" not in password:
            report.kept.append(pw_path.name)
        else:
            password = secrets.token_urlsafe(24)
            _write(pw_path, (password + "\n").encode(), private=True)
            report.written.append(pw_path.name)
        users.append(f"{name}:{password}\n")
    users_path = out / "users.txt"
    text = "".join(users)
    if users_path.exists() and users_path.read_text() == text:
        report.kept.append(users_path.name)
    else:
        _write(users_path, text.encode(), private=True)
        report.written.append(users_path.name)
    return report
