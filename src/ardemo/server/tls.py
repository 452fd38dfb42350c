"""A self-signed TLS certificate for serving the headset page beyond loopback.

Browsers only expose WebXR to secure contexts: ``https://`` or loopback. A headset on the lab
network reaches the server at its LAN address, so the server serves HTTPS/WSS with a certificate
whose subject alternative names are that address. The certificate is kept and reused while it is
valid and covers the same addresses, so the wearer trusts it once (see ``docs/headsets.md``).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
import socket
import struct
from dataclasses import dataclass
from pathlib import Path

from ..errors import ArdemoError

VALID_DAYS = 365


@dataclass(frozen=True)
class Certificate:
    """Paths of a PEM certificate and key, the SHA-256 fingerprint and the addresses it covers."""

    cert_path: Path
    key_path: Path
    fingerprint_sha256: str
    """Colon-separated upper-case hex, as browsers show it."""
    addresses: tuple[str, ...]
    created: bool
    """True when this call generated it (else an existing one was reused)."""


def default_cert_dir() -> Path:
    """``$XDG_CONFIG_HOME/ardemo/tls`` (``~/.config/ardemo/tls``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "ardemo" / "tls"


def _interface_addresses() -> list[str]:
    """IPv4 addresses of this machine's network interfaces (Linux ``SIOCGIFADDR``; [] elsewhere)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return []
    found: list[str] = []
    try:
        names = [name for _, name in socket.if_nameindex()]
    except OSError:
        return []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for name in names:
            try:
                raw = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))  # SIOCGIFADDR
            except OSError:
                continue  # no IPv4 address on this interface
            found.append(socket.inet_ntoa(raw[20:24]))
    return found


def _route_address() -> list[str]:
    """The address this machine would send from towards a private network (a UDP socket is
    connected, which sends nothing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))
            return [s.getsockname()[0]]
        except OSError:
            return []


def local_addresses() -> list[str]:
    """This machine's IPv4 addresses that others could reach, best first (interfaces, the routing
    table's choice, the host name's addresses; loopback and link-local excluded; nothing is sent)."""
    found: list[str] = []
    candidates = _route_address() + _interface_addresses()
    try:
        candidates += [info[4][0] for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)]
    except OSError:
        pass
    for ip in candidates:
        a = ipaddress.ip_address(ip)
        if ip not in found and not a.is_loopback and not a.is_link_local and not a.is_unspecified:
            found.append(ip)
    return found


def certificate_addresses(host: str) -> list[str]:
    """The IP addresses a certificate for a server bound to ``host`` must name."""
    if host in ("0.0.0.0", "::", ""):
        addrs = local_addresses()
    else:
        try:
            addrs = [str(ipaddress.ip_address(host))]
        except ValueError:
            try:
                addrs = [socket.gethostbyname(host)]
            except OSError as exc:
                raise ArdemoError(f"cannot resolve the host {host!r} to an address: {exc}.") from None
    for extra in ("127.0.0.1",):
        if extra not in addrs:
            addrs.append(extra)
    return addrs


def _fingerprint(cert) -> str:
    from cryptography.hazmat.primitives import hashes

    return ":".join(f"{b:02X}" for b in cert.fingerprint(hashes.SHA256()))


def _load_if_usable(cert_path: Path, key_path: Path, addresses: list[str]) -> Certificate | None:
    from cryptography import x509

    if not (cert_path.is_file() and key_path.is_file()):
        return None
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        ips = {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
    except Exception:  # unreadable or foreign: generate a fresh one
        return None
    now = _dt.datetime.now(_dt.timezone.utc)
    if not set(addresses) <= ips or cert.not_valid_after_utc < now + _dt.timedelta(days=1):
        return None
    return Certificate(cert_path, key_path, _fingerprint(cert), tuple(sorted(ips)), created=False)


def ensure_certificate(host: str, cert_dir: Path | None = None) -> Certificate:
    """A self-signed certificate for ``host`` (SAN = its IP addresses and ``localhost``).

    Reuses ``cert_dir/ardemo-cert.pem`` when it is still valid for a day and covers the
    addresses; otherwise generates an EC P-256 key and a certificate valid ``VALID_DAYS`` days.
    The key file is written with mode 0600.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    cert_dir = Path(cert_dir) if cert_dir is not None else default_cert_dir()
    addresses = certificate_addresses(host)
    cert_path, key_path = cert_dir / "ardemo-cert.pem", cert_dir / "ardemo-key.pem"
    existing = _load_if_usable(cert_path, key_path, addresses)
    if existing is not None:
        return existing
    try:
        cert_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArdemoError(f"cannot create the certificate folder {cert_dir}: {exc.strerror or exc}.") from None
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"ardemo live capture {addresses[0]}")])
    now = _dt.datetime.now(_dt.timezone.utc)
    san = [x509.IPAddress(ipaddress.ip_address(a)) for a in addresses] + [x509.DNSName("localhost")]
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - _dt.timedelta(minutes=5))
        .not_valid_after(now + _dt.timedelta(days=VALID_DAYS))
        .add_extension(x509.SubjectAlternativeName(san), critical=False)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(key, hashes.SHA256())
    )
    try:
        fd = os.open(key_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))
        cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    except OSError as exc:
        raise ArdemoError(f"cannot write the certificate in {cert_dir}: {exc.strerror or exc}.") from None
    return Certificate(cert_path, key_path, _fingerprint(cert), tuple(addresses), created=True)
