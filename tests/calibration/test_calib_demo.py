"""End to end on the bundled calibration session `recordings/calib-demo/` (rendered frames, the
lab node's scan-line, the nominal scene it ships with), checked against its `truth.toml`.

When the bundled session is not in the tree, three of its cameras are rendered from the same
recipe (recordings.build), so the test runs either way.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from calibration.cli import main
from camnet.scene import load_scene

from .conftest import REPO

BUNDLED = REPO / "recordings" / "calib-demo"


@pytest.fixture(scope="module")
def calib_demo(tmp_path_factory) -> Path:
    if (BUNDLED / "session.toml").is_file() and (BUNDLED / "truth.toml").is_file():
        return BUNDLED
    from recordings.build import recipe, render

    out = tmp_path_factory.mktemp("calib-demo") / "session"
    render(recipe("calib-demo"), out, only_cameras=["cam01", "cam06", "cam11"], progress=False)
    return out


@pytest.mark.slow  # calibrates the bundled demo session
def test_pose_and_noise_recover_the_truth(calib_demo, tmp_path, capsys):
    scene = tmp_path / "scene.toml"
    shutil.copy(calib_demo / "scene.toml", scene)  # the nominal scene: theta off by up to 2 deg
    truth = {c.id: c for c in load_scene(calib_demo / "truth.toml").cameras}
    nominal = {c.id: c for c in load_scene(scene).cameras}

    assert main(["pose", str(calib_demo), "--scene", str(scene), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    fitted = {c.id: c for c in load_scene(scene).cameras}
    errors = []
    for rep in res["cameras"]:
        cid = rep["camera"]
        err = math.degrees(fitted[cid].theta - truth[cid].theta)
        errors.append(abs(err))
        # 30 floor points visited 3 times, ~0.6 deg of noise per bearing: ~0.1 deg expected
        assert abs(err) < max(0.35, 3 * rep["theta_std_deg"]), (cid, err, rep["theta_std_deg"])
        before = abs(math.degrees(nominal[cid].theta - truth[cid].theta))
        if before > 0.5:
            assert abs(err) < before / 2
    assert np.median(errors) < 0.15

    assert main(["noise", str(calib_demo), "--scene", str(scene), "--pooled", "--json", "--bootstrap", "100"]) == 0
    res = json.loads(capsys.readouterr().out)
    pooled = res["pooled"]
    t = next(iter(truth.values()))
    assert pooled["zeta"] == pytest.approx(t.zeta, rel=0.3)
    assert pooled["sigma_o"] == pytest.approx(t.sigma_o, rel=0.5)
    assert pooled["zeta_ci95"][0] <= t.zeta <= pooled["zeta_ci95"][1]
    for c in load_scene(scene).cameras:
        if c.id in truth and c.id in {r["camera"] for r in res["cameras"]}:
            assert c.zeta == pytest.approx(pooled["zeta"], rel=1e-5)
