"""Keys and certificates that cannot be used (issue 24), tried on real `labnode run` and
`clusterhead run` processes: each is refused before anything is opened, in one stderr line that
names the file, exit code 2; never a silent start on an open link or a link that fails at every retry.

The bad certificates are minted here with the `cryptography` package (another lab's CA, a
certificate past its end or before its start), not by the code under test."""

from __future__ import annotations

import datetime as dt
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Callable

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from camnet.keys import Lab, init_lab

from tests.support.net import free_port
from tests.support.processes import python_env

from .conftest import DEMO, REPO

ROOM = "faults-keys"
CAMERA = "cam01"
NOW = dt.datetime.now(dt.timezone.utc)


@pytest.fixture(scope="module")
def lab_keys(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("keys") / "lab-keys"
    init_lab(folder, Lab(ROOM, (CAMERA, "cam02")))
    return folder


def _pem_key(key) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _mint(folder: Path, name: str, *, issuer: x509.Name, issuer_key, start: dt.datetime, end: dt.datetime) -> None:
    """A fresh key and certificate for `name`, signed by `issuer_key`, valid from `start` to `end`."""
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "camnet"),
                         x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, "head" if name == "head" else "camera"),
                         x509.NameAttribute(NameOID.COMMON_NAME, name)])
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .sign(issuer_key, hashes.SHA256()))
    (folder / f"{name}.key").write_bytes(_pem_key(key))
    (folder / f"{name}.key").chmod(0o600)
    (folder / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _lab_ca(folder: Path):
    ca = x509.load_pem_x509_certificate((folder / "ca.pem").read_bytes())
    return ca.subject, serialization.load_pem_private_key((folder / "ca.key").read_bytes(), password=None)


def readable_key(folder: Path, name: str) -> tuple[str, str]:
    (folder / f"{name}.key").chmod(0o644)
    return f"{name}.key", "can be read by others (mode 0644"


def another_ca(folder: Path, name: str) -> tuple[str, str]:
    key = ec.generate_private_key(ec.SECP256R1())
    _mint(folder, name, issuer=x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "another lab CA")]), issuer_key=key,
          start=NOW - dt.timedelta(days=1), end=NOW + dt.timedelta(days=30))
    return f"{name}.pem", "is not signed by this lab's CA"


def expired(folder: Path, name: str) -> tuple[str, str]:
    issuer, ca_key = _lab_ca(folder)
    _mint(folder, name, issuer=issuer, issuer_key=ca_key, start=NOW - dt.timedelta(days=30),
          end=NOW - dt.timedelta(hours=1))
    return f"{name}.pem", "expired on "


def not_yet_valid(folder: Path, name: str) -> tuple[str, str]:
    issuer, ca_key = _lab_ca(folder)
    _mint(folder, name, issuer=issuer, issuer_key=ca_key, start=NOW + dt.timedelta(days=1),
          end=NOW + dt.timedelta(days=30))
    return f"{name}.pem", "is not valid before "


def another_identity_cert(folder: Path, name: str) -> tuple[str, str]:
    shutil.copy(folder / "cam02.pem", folder / f"{name}.pem")
    shutil.copy(folder / "cam02.key", folder / f"{name}.key")
    return f"{name}.pem", "names 'cam02'"


def another_identity_key(folder: Path, name: str) -> tuple[str, str]:
    shutil.copy(folder / "cam02.key", folder / f"{name}.key")
    return f"{name}.key", f"is not the private key of {name}.pem"


def another_room(folder: Path, name: str) -> tuple[str, str]:
    shutil.rmtree(folder)
    init_lab(folder, Lab("another-room", (CAMERA, "cam02")))
    return "", "another-room"


def missing_key(folder: Path, name: str) -> tuple[str, str]:
    (folder / f"{name}.key").unlink()
    return f"{name}.key", "no private key here"


def missing_ca(folder: Path, name: str) -> tuple[str, str]:
    (folder / "ca.pem").unlink()
    return "ca.pem", "no certificate here"


FAULTS: list[Callable[[Path, str], tuple[str, str]]] = [
    readable_key, another_ca, expired, not_yet_valid, another_identity_cert, another_identity_key, another_room,
    missing_key, missing_ca]


def _node_argv(keys: Path, endpoint: str) -> list[str]:
    return [sys.executable, "-m", "labnode", "run", "--camera", CAMERA, "--source", f"file:{DEMO / 'cam01.avi'}",
            "--loop", "--room", ROOM, "--connect", endpoint, "--keys", str(keys), "--duration", "20"]


def _head_argv(keys: Path, endpoint: str, scene: Path) -> list[str]:
    return [sys.executable, "-m", "clusterhead.cli", "run", "--scene", str(scene), "--listen", endpoint,
            "--keys", str(keys), "--duration", "20"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> Path:
    """The demo's scene in room ROOM (the keys' room)."""
    path = tmp_path_factory.mktemp("scene") / "room.toml"
    text = (DEMO / "scene.toml").read_text()
    path.write_text(text.replace('name = "paper-fig9"', f'name = "{ROOM}"', 1))
    return path


@pytest.mark.parametrize("fault", FAULTS, ids=lambda f: f.__name__)
def test_unusable_keys_stop_node_and_head_in_one_line_naming_the_file(fault, lab_keys, scene, tmp_path):
    if not (DEMO / "cam01.avi").is_file():
        pytest.skip("recordings/demo is not in this checkout")
    runs = {}
    for who, name in (("node", CAMERA), ("head", "head")):
        folder = tmp_path / f"{who}-keys"
        shutil.copytree(lab_keys, folder)
        file, reason = fault(folder, name)
        endpoint = f"tls/127.0.0.1:{free_port()}"
        argv = _node_argv(folder, endpoint) if who == "node" else _head_argv(folder, endpoint, scene)
        runs[who] = (folder / file if file else folder, reason,
                     subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                      env=python_env(), cwd=REPO))
    for who, (path, reason, proc) in runs.items():
        out, err = proc.communicate(timeout=60)
        lines = err.strip().splitlines()
        assert proc.returncode == 2, f"{who}: exit {proc.returncode}\n{err[-2000:]}"
        assert len(lines) == 1, f"{who}: {err}"
        assert str(path) in lines[0] and reason in lines[0], f"{who}: {lines[0]}"
        assert "Traceback" not in err and "serving" not in out + err and "INSECURE" not in err


FAKETIME_LIB = Path("/usr/lib/x86_64-linux-gnu/faketime/libfaketime.so.1")


@pytest.mark.skipif(not FAKETIME_LIB.is_file(), reason="libfaketime (Debian package faketime) is needed")
@pytest.mark.parametrize("shift, reason", [("+1000d", "expired on "), ("-2d", "is not valid before ")])
def test_good_keys_on_a_machine_whose_clock_is_wrong_are_refused_saying_the_clock(shift, reason, lab_keys):
    """The lab's own, valid keys on a PC whose clock is years ahead or days behind: the node says
    what its clock says instead of failing every TLS handshake in silence."""
    env = {**python_env(), "LD_PRELOAD": str(FAKETIME_LIB), "FAKETIME": shift, "DONT_FAKE_MONOTONIC": "1"}
    proc = subprocess.run(_node_argv(lab_keys, f"tls/127.0.0.1:{free_port()}"), capture_output=True, text=True,
                          timeout=60, env=env, cwd=REPO)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
    assert lines[0].startswith(f"error: {lab_keys / 'cam01.pem'}: {reason}"), lines[0]
