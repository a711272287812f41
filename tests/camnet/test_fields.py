"""camnet.fields.FieldReader, the one validating reader of users' files: a boolean is a TOML
boolean (node.toml's switches and scan-line flags read through it: tests/labnode/test_config_sweep.py)."""

from __future__ import annotations

import pytest

from camnet.errors import UserError
from camnet.fields import FieldReader


@pytest.mark.parametrize("value", ["false", "true", 0, 1, 1.0, None, []])
def test_a_boolean_is_a_toml_boolean_never_a_truthy_value(value):
    with pytest.raises(UserError) as err:
        FieldReader("node.toml").boolean(value, "insecure")
    assert str(err.value) == f"node.toml: insecure: must be true or false, got {value!r}"


def test_a_toml_boolean_reads_as_itself():
    reader = FieldReader("node.toml")
    assert reader.boolean(True, "client") is True and reader.boolean(False, "client") is False
