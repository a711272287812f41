"""The views' colours: labels that read on Rerun's dark theme, one fixed colour per series, one
stable colour per track id."""

from hypothesis import given
from hypothesis import strategies as st

from clusterhead.views.palette import (CAMERA_LABEL, LABEL_BACKGROUND, MIN_LABEL_CONTRAST, SERIES, contrast,
                                       label_contrast, readable, series_style, track_colour)

colours = st.tuples(*[st.integers(0, 255)] * 3)


def test_contrast_is_wcag():
    assert abs(contrast((255, 255, 255), (0, 0, 0)) - 21.0) < 1e-9
    assert contrast((120, 60, 200), (120, 60, 200)) == 1.0
    assert contrast((0, 0, 0), (255, 255, 255)) == contrast((255, 255, 255), (0, 0, 0))


@given(colours)
def test_readable_reads_on_the_dark_theme_and_keeps_readable_colours(c):
    r = readable(c)
    assert label_contrast(r) >= MIN_LABEL_CONTRAST
    assert all(v >= u for v, u in zip(r, c))  # only ever lighter
    if label_contrast(c) >= MIN_LABEL_CONTRAST:
        assert r == c


@given(st.integers(0, 10_000))
def test_a_track_colour_depends_on_its_id_only_reads_and_differs_from_its_neighbours(i):
    assert track_colour(i) == track_colour(i)
    assert label_contrast(track_colour(i)) >= MIN_LABEL_CONTRAST
    assert track_colour(i) != track_colour(i + 1)


def test_the_first_ids_have_distinct_colours():
    assert len({track_colour(i) for i in range(1, 41)}) == 40


def test_camera_labels_and_dark_blue_labels():
    assert label_contrast(CAMERA_LABEL) >= MIN_LABEL_CONTRAST
    assert contrast((40, 40, 200), LABEL_BACKGROUND) < MIN_LABEL_CONTRAST  # why readable() exists


def test_every_series_has_its_own_colour_and_name_and_others_a_stable_one():
    assert len({s.colour for s in SERIES.values()}) == len(SERIES)
    assert len({s.name for s in SERIES.values()}) == len(SERIES)
    assert series_style("/error/by_method/greedy") == SERIES["error/by_method/greedy"]
    other = series_style("clock/offset_ms/cam03")
    assert other.name == "cam03" and other == series_style("clock/offset_ms/cam03")
