"""The people detector on hand-made scenes: runs made by projecting true cylinders, people found."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.camera import PinholeCamera
from camnet.errors import UserError
from camnet.scene import parse_scene
from clusterhead.core.people import PeopleDetector

SCENE = """
units = "cm"
[room]
boundary = [[0, 0], [1000, 0], [1000, 1000], [0, 1000]]
[[cameras]]
id = "A"
position = [10, 500]
theta_deg = 0
fov_deg = 65
sigma_o = 2
zeta = 0.001
height = 250
tilt_deg = 15
[cameras.intrinsics]
width = 640
height = 480
fx = 500
fy = 500
cx = 320
cy = 240
[[cameras]]
id = "B"
position = [500, 10]
theta_deg = 90
fov_deg = 65
sigma_o = 2
zeta = 0.001
height = 250
tilt_deg = 15
[cameras.intrinsics]
width = 640
height = 480
fx = 500
fy = 500
cx = 320
cy = 240
[target]
mean = [500, 500]
cov = [[100, 0], [0, 100]]
"""
PEOPLE = "[people]\nradius = 26\n"  # the cylinder the hand-made runs are drawn with


def true_runs(scene, camera: int, people: list[tuple[float, float]], with_rows: bool = True):
    """What a perfect foreground mask gives: each person's silhouette columns (a 26 cm, 183 cm
    cylinder drawn from 24 points around it), merged where they touch, the run's lowest foot row."""
    cam = scene.cameras[camera]
    model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
    w, h = cam.intrinsics.width, cam.intrinsics.height
    boxes = []
    for x, y in people:
        a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        ring = np.column_stack([x + 26 * np.cos(a), y + 26 * np.sin(a)])
        pts = np.vstack([np.column_stack([ring, np.zeros(12)]), np.column_stack([ring, np.full(12, 183.0)])])
        uv, _ = model.project(pts)
        foot, _ = model.project(np.array([[x, y, 0.0]]))
        lo, hi = max(0.0, uv[:, 0].min()), min(float(w), uv[:, 0].max())
        if lo < hi:
            boxes.append([lo, hi, min(float(foot[0, 1]), h - 1.0)])
    runs = []
    for lo, hi, foot in sorted(boxes):
        if runs and lo <= runs[-1][1]:
            runs[-1] = [runs[-1][0], max(runs[-1][1], hi), max(runs[-1][2], foot)]
        else:
            runs.append([lo, hi, foot])
    return [(a, b, f if with_rows else None) for a, b, f in runs]


@pytest.fixture(scope="module")
def scene():
    return parse_scene(SCENE + PEOPLE)


@pytest.fixture(scope="module")
def detector(scene):
    return PeopleDetector(scene)


def _matched(found, truth, tolerance):
    got = np.array([p.mean for p in found])
    return all(np.min(np.hypot(*(got - t).T)) <= tolerance for t in truth) and len(found) == len(truth)


def test_two_people_in_one_run_are_split_by_a_second_camera(scene, detector):
    people = [(500.0, 500.0), (700.0, 530.0)]
    runs = {0: true_runs(scene, 0, people), 1: true_runs(scene, 1, people)}
    assert len(runs[0]) == 1 and len(runs[1]) == 2  # one run in A holds both; B sees them apart
    found = detector.detect(runs)
    assert _matched(found, people, 15.0), [p.mean for p in found]
    assert all(p.cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(p.cov) > 0) for p in found)


def test_a_person_seen_by_one_camera_only_is_placed_by_its_foot_row(scene, detector):
    person = [(620.0, 430.0)]
    found = detector.detect({0: true_runs(scene, 0, person)})
    assert _matched(found, person, 15.0), [p.mean for p in found]
    assert found[0].cameras == (0,)


def test_nobody_when_no_camera_sees_foreground(detector):
    assert detector.detect({0: [], 1: []}) == []
    assert detector.detect({}) == []


def test_a_crowd_seen_by_both_cameras(scene, detector):
    people = [(420.0, 380.0), (450.0, 700.0), (700.0, 350.0), (800.0, 800.0)]
    found = detector.detect({c: true_runs(scene, c, people) for c in (0, 1)})
    assert _matched(found, people, 20.0), [p.mean for p in found]


def test_a_run_outside_the_image_is_a_one_line_error(detector):
    with pytest.raises(UserError, match="camera 'A': run \\[600, 700\\) is outside its image"):
        detector.detect({0: [(600.0, 700.0, 300.0)]})


def test_the_people_section_is_read_and_written():
    from camnet.scene import scene_to_toml

    defaults = parse_scene(SCENE).people
    assert defaults.radius == pytest.approx(18.0) and defaults.birth_hits == 2  # 0.18 m, in cm
    given = parse_scene(SCENE + "[people]\nradius = 30\nbirth_hits = 3\n")
    assert given.people.radius == 30 and given.people.birth_hits == 3 and given.people.height == pytest.approx(183)
    assert parse_scene(scene_to_toml(given)).people == given.people
    with pytest.raises(UserError, match="people.radius"):
        parse_scene(SCENE + "[people]\nradius = -1\n")
    with pytest.raises(UserError, match="people.speed"):
        parse_scene(SCENE + "[people]\nspeed = 1\n")


def test_a_track_s_prediction_makes_a_person_cheaper_there_and_a_diffuse_one_does_not(detector):
    nearest = int(np.argmin(np.hypot(*(detector.cells - [500.0, 500.0]).T)))
    mean = detector.cells[nearest]
    sharp = detector._prior_bonus([(mean, np.eye(2) * 100.0)])
    assert sharp[nearest] == pytest.approx(detector.config.prior_gain, rel=0.05)
    far = np.hypot(*(detector.cells - mean).T) > 60.0  # 6 sigma
    assert np.all(sharp[far] == 0.0)
    diffuse = detector._prior_bonus([(mean, np.eye(2) * 1e8)])  # a track unseen for a long time
    assert diffuse.max() < 0.01 * detector.config.prior_gain
    assert np.all(detector._prior_bonus([]) == 0.0)


def test_priors_at_the_people_keep_the_answer(scene, detector):
    people = [(420.0, 380.0), (450.0, 700.0), (700.0, 350.0), (800.0, 800.0)]
    runs = {c: true_runs(scene, c, people) for c in (0, 1)}
    priors = [(np.array(p) + 10.0, np.eye(2) * 400.0) for p in people]
    assert _matched(detector.detect(runs, priors=priors), people, 20.0)


def test_moves_after_the_greedy_keep_a_crowd_found(scene):
    from clusterhead.core.people import DetectorConfig

    moving = PeopleDetector(scene, config=DetectorConfig(refine_passes=3))
    people = [(420.0, 380.0), (450.0, 700.0), (700.0, 350.0), (800.0, 800.0)]
    found = moving.detect({c: true_runs(scene, c, people) for c in (0, 1)})
    assert _matched(found, people, 20.0), [p.mean for p in found]


def test_views_are_the_grid_s_projection_and_off_grid_is_unseen(scene, detector):
    seen, left, right, foot = detector.views(np.array([[620.0, 430.0], [-5000.0, 0.0]]))
    cam = scene.cameras[0]
    model = PinholeCamera.from_floor(cam.position, cam.height, cam.theta, cam.tilt, cam.intrinsics, cam.roll)
    uv, _ = model.project(np.array([[620.0, 430.0, 0.0]]))
    assert seen[0, 0] and abs(foot[0, 0] - uv[0, 1]) < 3.0 and left[0, 0] < uv[0, 0] < right[0, 0]
    assert not seen[:, 1].any()


def test_without_rows_two_people_apart_in_both_cameras_are_found_by_the_run_ends(scene, detector):
    people = [(420.0, 380.0), (700.0, 650.0)]
    runs = {c: true_runs(scene, c, people, with_rows=False) for c in (0, 1)}
    assert all(r[2] is None for rs in runs.values() for r in rs)
    assert _matched(detector.detect(runs), people, 25.0)


def test_each_person_s_evidence_is_what_leaving_it_out_would_cost(scene, detector):
    people = [(420.0, 380.0), (450.0, 700.0), (700.0, 350.0), (800.0, 800.0)]
    found = detector.detect({c: true_runs(scene, c, people) for c in (0, 1)})
    assert all(p.gain > 0.0 for p in found)  # each pays for its price: the greedy would not keep it otherwise
    alone = detector.detect({0: true_runs(scene, 0, [people[0]])})
    assert alone[0].gain > detector.config.min_gain  # one clear view: foot row, both ends, every column
