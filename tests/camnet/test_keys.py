"""The lab's identities (camnet.keys): what `clusterhead keys` writes and what a process accepts."""

from __future__ import annotations

import datetime as dt
import json
import shutil
import stat

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID

from camnet.keys import KeysError, Lab, add_identity, init_lab, list_identities, load_identity, read_lab

LAB = Lab("lab", ("cam01", "cam02"), ("viewer",))


@pytest.fixture
def keys(tmp_path):
    folder = tmp_path / "lab-keys"
    init_lab(folder, LAB)
    return folder


def test_init_writes_a_ca_and_one_pair_per_identity_with_private_keys_0600(keys):
    names = {p.name for p in keys.iterdir()}
    assert {"ca.pem", "ca.key", "lab.json", "head.pem", "head.key", "cam01.pem", "cam01.key", "cam02.pem",
            "cam02.key", "viewer.pem", "viewer.key"} <= names
    assert not any(n.startswith(".") for n in names), "no temporary file left behind"
    for key in keys.glob("*.key"):
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
    assert stat.S_IMODE((keys / "cam01.pem").stat().st_mode) == 0o644
    cert = x509.load_pem_x509_certificate((keys / "cam01.pem").read_bytes())
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "cam01"
    assert cert.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value == "camera"
    assert read_lab(keys) == LAB
    assert json.loads((keys / "lab.json").read_text())["room"] == "lab"


def test_each_identity_loads_and_names_itself(keys):
    for name, role in (("head", "head"), ("cam01", "camera"), ("viewer", "observer")):
        ident = load_identity(keys, name)
        assert (ident.name, ident.role) == (name, role)
        assert ident.not_after > dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=365)


def test_init_refuses_a_folder_that_has_a_ca(keys):
    with pytest.raises(KeysError, match="already holds a lab CA"):
        init_lab(keys, LAB)


def test_add_camera_records_it_for_the_access_rules(keys):
    add_identity(keys, "cam03", "camera")
    assert read_lab(keys).cameras == ("cam01", "cam02", "cam03")
    assert load_identity(keys, "cam03").role == "camera"


def test_a_certificate_under_another_name_is_refused(keys):
    shutil.copy(keys / "cam02.pem", keys / "cam01.pem")
    with pytest.raises(KeysError, match="names 'cam02', not 'cam01'") as err:
        load_identity(keys, "cam01")
    assert "\n" not in str(err.value) and "cam01.pem" in str(err.value)


def test_a_foreign_certificate_is_refused(keys, tmp_path):
    other = tmp_path / "other-lab"
    init_lab(other, LAB)
    shutil.copy(other / "cam01.pem", keys / "cam01.pem")
    with pytest.raises(KeysError, match="not signed by this lab's CA"):
        load_identity(keys, "cam01")


def test_an_expired_certificate_is_refused_and_shown(keys):
    past = dt.datetime.now(dt.timezone.utc) - dt.timedelta(days=10)
    add_identity(keys, "cam02", "camera", days=1, not_before=past)
    with pytest.raises(KeysError, match=r"expired on .*`clusterhead keys add --keys .*lab-keys --camera cam02`"):
        load_identity(keys, "cam02")
    shown = {name: (role, status) for name, role, _, status in list_identities(keys)}
    assert shown["cam02"][1].startswith("expired")
    assert shown["cam01"] == ("camera", "ok")


def test_missing_keys_say_how_to_make_them(tmp_path):
    with pytest.raises(KeysError, match="clusterhead keys init"):
        load_identity(tmp_path, "cam01")


def test_a_private_key_others_can_read_is_refused_with_the_fix(keys):
    (keys / "cam01.key").chmod(0o640)
    with pytest.raises(KeysError, match=r"can be read by others \(mode 0640, expected 0600\): `chmod 600 ") as err:
        load_identity(keys, "cam01")
    assert str(err.value).startswith(str(keys / "cam01.key")) and "\n" not in str(err.value)
    (keys / "ca.key").chmod(0o644)
    with pytest.raises(KeysError, match="ca.key: CA private key can be read by others"):
        add_identity(keys, "cam03", "camera")


def test_a_certificate_not_yet_valid_is_refused(keys):
    add_identity(keys, "cam02", "camera", days=10, not_before=dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=2))
    with pytest.raises(KeysError, match=r"cam02.pem: is not valid before .* UTC \(this machine's clock says"):
        load_identity(keys, "cam02")


def test_the_private_key_of_another_identity_is_refused(keys):
    shutil.copy(keys / "cam02.key", keys / "cam01.key")
    with pytest.raises(KeysError, match=r"cam01.key: is not the private key of cam01.pem") as err:
        load_identity(keys, "cam01")
    assert "--camera cam01" in str(err.value)
    (keys / "head.key").write_text("not a key\n")
    with pytest.raises(KeysError, match=r"head.key: is not a PEM private key"):
        load_identity(keys, "head")
