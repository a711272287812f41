"""The lab's identities: one certificate authority, and a key + certificate for each camera, the
head and each read-only observer (X.509 through the `cryptography` package; no home-made scheme).

A keys folder holds `ca.pem` (the lab's CA certificate), `ca.key` (its private key: keep it on
the head's PC, never copy it to a node), `lab.json` (the room, the camera ids and the observers,
from which every process generates the same access-control rules, `camnet.access`), and
`<id>.pem` + `<id>.key` for each identity (`head` for the head). A camera PC needs `ca.pem`,
`lab.json` and its own pair only. Private keys are written 0600, atomically.

An identity's certificate names it: the common name is the camera id (or `head`, or the
observer's name), the organizational unit its role. zenoh's TLS link authenticates both sides
against `ca.pem` (mutual TLS) and its access control matches subjects by common name.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import stat
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from camnet.errors import UserError
from camnet.files import atomic_write_bytes, atomic_write_text
from camnet.protocol import ProtocolError, validate_name

HEAD = "head"
ROLES = ("camera", "head", "observer", "router")
CA_NAME = "camnet lab CA"
DEFAULT_DAYS = 825  # certificate lifetime (the CA's is ten times this)
PRIVATE = 0o600
LAB_FILE = "lab.json"
LOOPBACK_NAMES = ("localhost",)
LOOPBACK_ADDRESSES = ("127.0.0.1", "::1")


class KeysError(UserError):
    """A keys folder or identity that cannot be used (names the file and the reason)."""


@dataclass(frozen=True)
class Lab:
    """What the access-control rules are generated from: the room and who belongs to it."""

    room: str
    cameras: tuple[str, ...]
    observers: tuple[str, ...] = ()

    def role_of(self, name: str) -> str | None:
        if name == HEAD:
            return "head"
        if name in self.cameras:
            return "camera"
        if name in self.observers:
            return "observer"
        return None


@dataclass(frozen=True)
class Identity:
    """One identity's files in a keys folder, and what its certificate says."""

    name: str  # the certificate's common name
    role: str
    certificate: Path
    private_key: Path
    ca: Path
    not_after: dt.datetime

    @property
    def expired(self) -> bool:
        return self.not_after <= dt.datetime.now(dt.timezone.utc)


# ---------------------------------------------------------------------------- creating


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _cert_pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _name(common_name: str, role: str | None = None) -> x509.Name:
    attrs = [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "camnet"),
             x509.NameAttribute(NameOID.COMMON_NAME, common_name)]
    if role:
        attrs.insert(1, x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, role))
    return x509.Name(attrs)


def _alt_names(name: str, hosts: tuple[str, ...]) -> x509.SubjectAlternativeName:
    entries: list[x509.GeneralName] = []
    for host in (name, *LOOPBACK_NAMES, *LOOPBACK_ADDRESSES, *hosts):
        try:
            entry: x509.GeneralName = x509.IPAddress(ipaddress.ip_address(host))
        except ValueError:
            entry = x509.DNSName(host)
        if entry not in entries:
            entries.append(entry)
    return x509.SubjectAlternativeName(entries)


def _issue(subject: x509.Name, key, issuer: x509.Name, issuer_key, days: int, *, ca: bool,
           alt_names: x509.SubjectAlternativeName | None = None,
           not_before: dt.datetime | None = None) -> x509.Certificate:
    start = not_before or dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5)
    builder = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(key.public_key())
               .serial_number(x509.random_serial_number()).not_valid_before(start)
               .not_valid_after(start + dt.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False))
    if ca:
        builder = builder.add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False, False),
                                        critical=True)
    else:
        builder = (builder
                   .add_extension(x509.KeyUsage(True, False, False, False, False, False, False, False, False),
                                  critical=True)
                   .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                         ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
                   .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()),
                                  critical=False))
        if alt_names is not None:
            builder = builder.add_extension(alt_names, critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _check_name(name: str, what: str) -> str:
    try:
        return validate_name(name, what)
    except ProtocolError as exc:
        raise KeysError(str(exc)) from None


def init_lab(folder: str | Path, lab: Lab, *, hosts: tuple[str, ...] = (), days: int = DEFAULT_DAYS) -> list[Identity]:
    """A new keys folder: the CA, `lab.json`, and one identity per camera, the head and each observer.

    Refuses a folder that already holds a CA (adding identities is `add_identity`'s job)."""
    folder = Path(folder)
    if (folder / "ca.pem").exists():
        raise KeysError("already holds a lab CA: add identities with `clusterhead keys add`, or choose a new folder",
                        source=str(folder))
    _check_name(lab.room, "room")
    for name in (*lab.cameras, *lab.observers):
        _check_name(name, "identity")
    ca_key = _new_key()
    ca_cert = _issue(_name(CA_NAME), ca_key, _name(CA_NAME), ca_key, days * 10, ca=True)
    atomic_write_bytes(folder / "ca.key", _key_pem(ca_key), mode=PRIVATE)
    atomic_write_bytes(folder / "ca.pem", _cert_pem(ca_cert))
    write_lab(folder, lab)
    names = [(HEAD, "head")] + [(c, "camera") for c in lab.cameras] + [(o, "observer") for o in lab.observers]
    return [add_identity(folder, name, role, hosts=hosts, days=days, update_lab=False) for name, role in names]


def add_identity(folder: str | Path, name: str, role: str, *, hosts: tuple[str, ...] = (), days: int = DEFAULT_DAYS,
                 update_lab: bool = True, not_before: dt.datetime | None = None) -> Identity:
    """Issue `<name>.pem` + `<name>.key` signed by the folder's CA (and record a new camera or
    observer in lab.json, so every process's access rules know it)."""
    folder = Path(folder)
    if role not in ROLES:
        raise KeysError(f"unknown role {role!r} (expected one of {', '.join(ROLES)})")
    _check_name(name, "identity")
    ca_cert, ca_key = _load_ca(folder)
    if update_lab:
        lab = read_lab(folder)
        if role == "camera" and name not in lab.cameras:
            write_lab(folder, Lab(lab.room, (*lab.cameras, name), lab.observers))
        elif role == "observer" and name not in lab.observers:
            write_lab(folder, Lab(lab.room, lab.cameras, (*lab.observers, name)))
    key = _new_key()
    cert = _issue(_name(name, role), key, ca_cert.subject, ca_key, days, ca=False,
                  alt_names=_alt_names(name, hosts), not_before=not_before)
    atomic_write_bytes(folder / f"{name}.key", _key_pem(key), mode=PRIVATE)
    atomic_write_bytes(folder / f"{name}.pem", _cert_pem(cert))
    return Identity(name, role, folder / f"{name}.pem", folder / f"{name}.key", folder / "ca.pem",
                    cert.not_valid_after_utc)


def write_lab(folder: Path, lab: Lab) -> None:
    body = {"room": lab.room, "cameras": list(lab.cameras), "observers": list(lab.observers)}
    atomic_write_text(folder / LAB_FILE, json.dumps(body, indent=2) + "\n")


# ---------------------------------------------------------------------------- reading


def _read(path: Path, what: str) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise KeysError(f"no {what} here (make the lab's keys with `clusterhead keys init --scene SCENE --out DIR`)",
                        source=str(path)) from None
    except OSError as exc:
        raise KeysError(f"cannot read {what} ({exc.strerror})", source=str(path)) from None


def _load_certificate(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(_read(path, "certificate"))
    except ValueError:
        raise KeysError("is not a PEM certificate", source=str(path)) from None


def _load_ca(folder: Path):
    return _load_certificate(folder / "ca.pem"), _load_private_key(folder / "ca.key", "CA private key")


def read_lab(folder: str | Path) -> Lab:
    path = Path(folder) / LAB_FILE
    try:
        body = json.loads(_read(path, "lab file"))
        lab = Lab(str(body["room"]), tuple(str(c) for c in body["cameras"]),
                  tuple(str(o) for o in body.get("observers", ())))
    except (ValueError, KeyError, TypeError):
        raise KeysError("is not a camnet lab file (room, cameras, observers)", source=str(path)) from None
    return lab


def _common_name(cert: x509.Certificate) -> str:
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else ""


def _role(cert: x509.Certificate) -> str:
    units = cert.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)
    return str(units[0].value) if units else ""


def _reissue(folder: Path, name: str, role: str) -> str:
    """The command that issues `name` a new pair (what a refusal tells the user to run)."""
    flag = "--head" if name == HEAD or role == "head" else f"--{role if role in ROLES else 'camera'} {name}"
    return f"`clusterhead keys add --keys {folder} {flag}`"


def _load_private_key(path: Path, what: str = "private key"):
    """The private key at `path`, refused when others can read it (a key readable by the group or
    the world is a key someone may have copied: its certificate can no longer prove who speaks)."""
    mode = _mode(path, what)
    if mode & 0o077:
        raise KeysError(f"{what} can be read by others (mode {mode:04o}, expected {PRIVATE:04o}): "
                        f"`chmod 600 {path}` if nobody copied it, else issue a new pair", source=str(path))
    try:
        return serialization.load_pem_private_key(_read(path, what), password=None)
    except (ValueError, TypeError):
        raise KeysError(f"is not a PEM {what} (without a password)", source=str(path)) from None


def _mode(path: Path, what: str) -> int:
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        _read(path, what)  # the one wording of a missing file
        raise
    except OSError as exc:
        raise KeysError(f"cannot read {what} ({exc.strerror})", source=str(path)) from None


def _check_validity(cert: x509.Certificate, path: Path, name: str, role: str,
                    now: dt.datetime | None = None) -> None:
    """A certificate outside its validity period is refused, whichever side it is on: a peer would
    refuse the link anyway, silently, with every retry (a clock set wrong shows here too)."""
    now = now or dt.datetime.now(dt.timezone.utc)
    if cert.not_valid_after_utc <= now:
        raise KeysError(f"expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC: issue a new one with "
                        f"{_reissue(path.parent, name, role)}", source=str(path))
    if cert.not_valid_before_utc > now:
        raise KeysError(f"is not valid before {cert.not_valid_before_utc:%Y-%m-%d %H:%M} UTC (this machine's clock "
                        f"says {now:%Y-%m-%d %H:%M} UTC): set the clock right, or issue a new one with "
                        f"{_reissue(path.parent, name, role)}", source=str(path))


def load_identity(folder: str | Path, name: str) -> Identity:
    """The identity `name` of a keys folder, checked: its files exist, its private key is private
    (0600) and belongs to its certificate, the certificate is signed by the folder's CA, names
    `name` and is valid now. Each refusal is one KeysError naming the file."""
    folder = Path(folder)
    cert_path, key_path, ca_path = folder / f"{name}.pem", folder / f"{name}.key", folder / "ca.pem"
    cert = _load_certificate(cert_path)
    ca = _load_certificate(ca_path)
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, Exception) as exc:  # cryptography raises InvalidSignature or ValueError
        raise KeysError(f"is not signed by this lab's CA ({ca_path}): {type(exc).__name__}",
                        source=str(cert_path)) from None
    common = _common_name(cert)
    if common != name:
        raise KeysError(f"names {common!r}, not {name!r}", source=str(cert_path))
    key = _load_private_key(key_path)
    if _public_bytes(key.public_key()) != _public_bytes(cert.public_key()):
        raise KeysError(f"is not the private key of {cert_path.name} (another identity's key?): copy {name}'s own "
                        f"pair, or issue a new one with {_reissue(folder, name, _role(cert))}", source=str(key_path))
    ident = Identity(name, _role(cert), cert_path, key_path, ca_path, cert.not_valid_after_utc)
    _check_validity(cert, cert_path, name, ident.role)
    return ident


def _public_bytes(public_key) -> bytes:
    return public_key.public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)


def list_identities(folder: str | Path) -> list[tuple[str, str, dt.datetime, str]]:
    """(name, role, expiry, status) of every certificate in the folder (status: ok, expired, or why
    it cannot be used), for `clusterhead keys show`."""
    folder = Path(folder)
    out = []
    for path in sorted(folder.glob("*.pem")):
        if path.name == "ca.pem":
            continue
        try:
            cert = _load_certificate(path)
        except KeysError as exc:
            out.append((path.stem, "?", dt.datetime.min.replace(tzinfo=dt.timezone.utc), exc.reason))
            continue
        status = "ok"
        try:
            load_identity(folder, path.stem)
        except KeysError as exc:
            status = exc.reason
        out.append((_common_name(cert), _role(cert), cert.not_valid_after_utc, status))
    return out
