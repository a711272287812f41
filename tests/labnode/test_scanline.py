"""Scan-line: the target's column to sub-pixel accuracy, occluders told apart, real video."""

from __future__ import annotations

import numpy as np
import pytest

from labnode import synthetic as S
from labnode.scanline import (
    CameraProcessor,
    ScanlineConfig,
    column_sums,
    find_runs,
    foreground_mask,
    sample_rows,
    reaches_bottom,
    target_mask,
)

BASE = S.background(640, 480, seed=3)


def _learned(config: ScanlineConfig | None = None) -> CameraProcessor:
    """A processor whose background was learned from empty frames, as a node does at start."""
    p = CameraProcessor(config)
    for i in range(p.config.learn_frames):
        p.process(S.render(BASE, None, seed=100 + i), i, float(i))
    assert p.background.ready
    return p


@pytest.mark.parametrize("true_col", [40.0, 123.25, 319.5, 320.0, 407.8125, 600.6])
@pytest.mark.parametrize("row_step", [1, 4])
def test_known_target_column_within_half_a_pixel(true_col, row_step):
    p = _learned(ScanlineConfig(row_step=row_step))
    r = p.process(S.render(BASE, true_col, seed=7), 20, 20.0)
    assert r.seen
    assert abs(r.center_col - true_col) <= 0.5
    assert 12 <= r.width_px <= 18  # marker diameter 14 px
    assert r.occluder_runs == ()  # the tripod and marker themselves are not occluders


def test_centre_moves_smoothly_with_sub_pixel_shifts():
    """A quarter-pixel move of the marker moves the reported centre by about a quarter pixel."""
    p = _learned()
    cols = [p.process(S.render(BASE, 300 + f, seed=9), 30, 30.0).center_col for f in np.arange(0, 1.01, 0.25)]
    steps = np.diff(cols)
    assert np.all(steps > 0.1) and np.all(steps < 0.4), cols


@pytest.mark.parametrize("side", ["right", "left"])
def test_occluder_beside_the_target(side):
    true_col = 300.3
    person = S.Occluder(left=true_col + 9.0 if side == "right" else true_col - 9.0 - 60.0, width=60.0)
    p = _learned()
    r = p.process(S.render(BASE, true_col, occluders=(person,), seed=11), 40, 40.0)
    assert r.seen
    assert abs(r.center_col - true_col) <= 0.5
    assert len(r.occluder_runs) == 1
    start, end = r.occluder_runs[0]
    assert start <= person.left + 1 and end >= person.left + person.width - 1  # covers the person
    assert end - start <= person.width + 4  # ...and not the target beside it


def test_target_hidden_behind_an_occluder_is_not_seen():
    person = S.Occluder(left=270.0, width=60.0)
    p = _learned()
    r = p.process(S.render(BASE, 300.0, occluders=(person,), occluders_in_front=True, seed=12), 41, 41.0)
    assert not r.seen and r.center_col is None and r.width_px == 0.0
    assert len(r.occluder_runs) == 1


def test_target_in_front_of_an_occluder_is_seen():
    person = S.Occluder(left=270.0, width=60.0)
    p = _learned()
    r = p.process(S.render(BASE, 300.0, occluders=(person,), occluders_in_front=False, seed=12), 42, 42.0)
    assert r.seen and abs(r.center_col - 300.0) <= 0.5


def test_two_occluders_and_no_target():
    people = (S.Occluder(100.0, 50.0), S.Occluder(420.0, 70.0))
    p = _learned()
    r = p.process(S.render(BASE, None, occluders=people, seed=13), 43, 43.0)
    assert not r.seen
    assert len(r.occluder_runs) == 2
    for (s, e), o in zip(r.occluder_runs, people):
        assert abs(s - o.left) <= 2 and abs(e - (o.left + o.width)) <= 2


def test_target_present_from_the_first_frame_is_still_found():
    """A node started with the tripod already in place learns it into the background; the
    target is found by colour anyway, and its centre stays accurate."""
    p = CameraProcessor()
    frames = [S.render(BASE, 250.4, seed=50 + i) for i in range(15)]
    results = [p.process(f, i, float(i)) for i, f in enumerate(frames)]
    assert all(r.seen for r in results)
    assert all(abs(r.center_col - 250.4) <= 0.5 for r in results)
    assert results[-1].background_ready and results[-1].occluder_runs == ()


def test_background_image_skips_learning():
    p = CameraProcessor(background_bgr=BASE)
    r = p.process(S.render(BASE, 200.0, occluders=(S.Occluder(400, 60),), seed=5), 0, 0.0)
    assert r.background_ready and len(r.occluder_runs) == 1 and r.seen


def test_background_follows_slow_lighting_drift_but_not_a_standing_person():
    cfg = ScanlineConfig(update_rate=0.2, update_every=1)
    p = CameraProcessor(cfg, background_bgr=BASE)
    person = S.Occluder(300.0, 60.0)
    brighter = np.clip(BASE.astype(int) + 40, 0, 255).astype(np.uint8)
    r = None
    for i in range(40):  # lights up by 40 levels over 40 frames, a person stands still all along
        level = np.clip(BASE.astype(int) + i, 0, 255).astype(np.uint8)
        r = p.process(S.render(level, None, occluders=(person,), noise_sigma=0), i, float(i))
    assert len(r.occluder_runs) == 1
    s, e = r.occluder_runs[0]
    assert abs(s - 300) <= 2 and abs(e - 360) <= 2
    r = p.process(S.render(brighter, None, noise_sigma=0), 41, 41.0)
    assert len(r.occluder_runs) <= 1  # the lit room is background; only the person's fading ghost may remain


def test_red_marker_with_hue_wrap():
    base = S.background(320, 240, seed=4)
    img = base.copy()
    img[100:112, 150:162] = (30, 30, 220)  # red: hue ~0/180
    cfg = ScanlineConfig(target_hsv_low=(170, 120, 60), target_hsv_high=(10, 255, 255), row_step=2)
    r = CameraProcessor(cfg, background_bgr=base).process(img, 0, 0.0)
    assert r.seen and abs(r.center_col - 155.5) <= 0.5
    assert not CameraProcessor(background_bgr=base).process(img, 0, 0.0).seen  # not green


def test_roi_rows_limit_the_scan():
    p = _learned(ScanlineConfig(roi_rows=(0, 150)))
    r = p.process(S.render(BASE, 300.0, target_row=200.0, seed=2), 20, 20.0)
    assert not r.seen  # the marker is below the region of interest


def test_gray_frames_and_bad_frames():
    p = CameraProcessor()
    gray = BASE[:, :, 1].copy()
    assert not p.process(gray, 0, 0.0).seen
    with pytest.raises(ValueError):
        p.process(BASE.astype(np.float32), 1, 0.0)
    with pytest.raises(ValueError):
        p.process(BASE[:, :, :2], 1, 0.0)


def test_frame_size_change_restarts_learning():
    p = _learned()
    small = S.background(320, 240, seed=3)
    r = p.process(small, 99, 99.0)
    assert not r.background_ready and r.image_width == 320


def test_config_validation_and_dict_round_trip():
    cfg = ScanlineConfig(row_step=2, target_hsv_low=(40, 90, 50))
    assert ScanlineConfig.from_dict(cfg.to_dict()) == cfg
    for bad in (dict(row_step=0), dict(diff_threshold=300), dict(update_rate=2.0), dict(roi_rows=(100, 50)),
                dict(target_hsv_low=(200, 0, 0)), dict(occluder_min_fraction=0.0)):
        with pytest.raises(ValueError):
            ScanlineConfig(**bad)
    with pytest.raises(ValueError, match="unknown"):
        ScanlineConfig.from_dict({"row_stepp": 2})


def test_find_runs():
    on = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1, 0, 1], bool)
    assert find_runs(on) == [(1, 3), (5, 6), (7, 10), (11, 12)]
    assert find_runs(on, merge_gap=1) == [(1, 3), (5, 12)]
    assert find_runs(on, merge_gap=2) == [(1, 12)]
    assert find_runs(on, min_width=2) == [(1, 3), (7, 10)]
    assert find_runs(np.zeros(5, bool)) == []
    assert find_runs(np.ones(4, bool)) == [(0, 4)]


def test_stages_on_a_known_frame():
    cfg = ScanlineConfig(row_step=1)
    img = BASE.copy()
    img[100:200, 50:80] = (0, 0, 0)
    fg = foreground_mask(sample_rows(img, cfg), sample_rows(BASE, cfg), cfg.diff_threshold)
    cols = column_sums(fg)
    assert cols[50:80].min() == 100 and cols[:50].max() == 0 and cols[80:].max() == 0
    img[300:310, 400:405] = S.TARGET_BGR
    tcols = column_sums(target_mask(sample_rows(img, cfg), cfg))
    assert tcols[400:405].tolist() == [10] * 5 and tcols.sum() == 50


# --------------------------------------------------------------------------- real video


def test_real_video_person_on_treadmill(data_dir):
    """Pose2Sim cam03 (1088x1920): the man starts upright on the treadmill and bends to his left
    (image left) by frame 50. Checked by eye on frame 50 with a column grid: cap ~230-330, torso
    ~330-600, right foot out to ~710; the rest of the view (windows, box, mats, treadmill) is
    static. The foreground run must cover his torso and legs (the thin cap/arm rows stay below the
    10 % column threshold), and nothing in the static room may be called an occluder. The run may
    reach a little past his foot: where he stood during the first (learning) frames fades slowly."""
    from labnode.sources import open_source

    video = data_dir / "pose2sim-4cam-person" / "videos" / "cam03.mp4"
    p = CameraProcessor()
    results = {}
    with open_source(f"file:{video}", pace=False) as src:
        while (frame := src.read()) is not None and frame.index <= 50:
            results[frame.index] = p.process(frame.image, frame.index, frame.timestamp)
    r = results[50]
    assert r.image_width == 1088
    assert len(r.occluder_runs) >= 1
    assert any(s <= 380 and e >= 700 for s, e in r.occluder_runs), r.occluder_runs
    assert all(250 <= s and e <= 800 for s, e in r.occluder_runs), r.occluder_runs
    # while the background is learned (first frames) nothing is reported as an occluder
    assert results[0].occluder_runs == () and not results[0].background_ready


@pytest.mark.parametrize("true_row", [60.0, 200.0, 351.5])
@pytest.mark.parametrize("row_step,roi", [(1, None), (4, None), (3, (40, 400))])
def test_the_target_centre_row_is_reported(true_row, row_step, roi):
    """The node sends its target blob's centre row (a tilted camera needs it), to the row step."""
    p = _learned(ScanlineConfig(row_step=row_step, roi_rows=roi))
    r = p.process(S.render(BASE, 250.0, target_row=true_row, seed=4), 20, 20.0)
    assert r.seen and r.center_row is not None
    assert abs(r.center_row - true_row) <= 0.5 + row_step / 2
    missing = p.process(S.render(BASE, None, seed=5), 21, 21.0)
    assert not missing.seen and missing.center_row is None


def _person(img: np.ndarray, left: int, right: int, top: int, feet: int) -> np.ndarray:
    """A person-like block of columns [left, right) from row ``top`` down to row ``feet`` (inclusive)."""
    out = img.copy()
    out[top:feet + 1, left:right] = (70, 60, 150)
    return out


@pytest.mark.parametrize("row_step", [1, 4])
def test_every_run_carries_its_feet_row(row_step):
    """Each foreground run, the target's too, carries the lowest scanned row where it is foreground:
    where that person stands, to the row step (the far person's feet are higher in the image)."""
    p = _learned(ScanlineConfig(row_step=row_step))
    frame = _person(_person(S.render(BASE, 500.0, seed=6), 100, 160, 90, 420), 250, 300, 150, 330)
    r = p.process(frame, 20, 20.0)
    assert r.runs is not None and len(r.runs) == 3  # two people and the target's tripod
    (a0, a1, near), (b0, b1, far) = r.runs[0], r.runs[1]
    assert (a0, a1) == (100.0, 160.0) and (b0, b1) == (250.0, 300.0)
    assert 420 - row_step < near <= 420 and 330 - row_step < far <= 330
    assert r.runs[2][0] <= 500 <= r.runs[2][1]  # the target's run is in ``runs``, not in occluder_runs
    assert r.occluder_runs == ((100.0, 160.0), (250.0, 300.0))


def test_runs_have_no_feet_row_when_the_scan_stops_above_the_floor():
    config = ScanlineConfig(roi_rows=(40, 300))
    p = _learned(config)
    r = p.process(_person(S.render(BASE, None, seed=6), 100, 160, 90, 420), 20, 20.0)
    assert r.runs == ((100.0, 160.0, None),)
    assert not reaches_bottom(config, 480) and reaches_bottom(ScanlineConfig(row_step=4), 480)
    assert reaches_bottom(ScanlineConfig(roi_rows=(100, 480), row_step=3), 480)
    assert _learned().process(S.render(BASE, None, seed=1), 0, 0.0).runs == ()  # learned: known, none


def test_no_runs_are_claimed_while_the_background_is_learned():
    assert CameraProcessor().process(S.render(BASE, None, seed=2), 0, 0.0).runs is None
